# Copyright 2026 continuum_control maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
One run, one graph: the identity checks every node makes on what it receives (no ROS).

Who is who:

- every node process has an ``instance`` token (:func:`new_token`, new each time the
  process starts), announced in its latched ``<node>/config`` report together with the
  ``run_id`` it runs with (the start-up parameter ``run_id``; empty: the plant makes one
  up, the other nodes take the one the plant announces, also a restarted plant's new
  one); the plant's report also carries ``start_step``, the step of its first
  measurement (0: a fresh run from home; k > 0: it resumed the run);
- every status (``controller/status``, ``jacobian_estimator/status``) carries the
  sender's ``run_id`` and ``instance`` (``wire.IDENTITY_KEYS``).

What a node trusts (:class:`RunIdentity`):

- a report of another run (its ``run_id`` is not ours) is ignored; a report of the
  owner of a status topic names the owner's instance; a new plant instance is a restart,
  announced, never guessed from a stamp: :meth:`RunIdentity.on_report` says
  ``NEW_RUN`` (start_step 0: reset) or ``RESUMED`` (start_step k > 0: carry on);
- a status of another run, or not from the announced owner's instance, is dropped
  (:meth:`RunIdentity.status_problem`); while no owner is announced a status without a
  run id or of this run is taken (a harness, an older node);
- a status for a step far from what was measured (:func:`status_step_problem`) is
  dropped.

Measurements (:class:`StampOrder`): per topic the newest step and its value; a stamp older
than the newest (out of order), the newest again with other values, or, in lockstep, more
than one step ahead (the plant moves one step per command) is dropped. A plant announced
as new clears it. The last of these problems is an :class:`AheadStamp`: a node that lost
every input of some steps (they never came) may hold such measurements and, once one
step is complete, :meth:`StampOrder.resync` to it (the estimator does; nothing else
moves the order on across a gap).

Stamps far ahead (``wire.MAX_AHEAD``, checked before all this) are refused, unless both
parts of the plant's pair came with the same far step (:class:`FarAhead`): a node that
stalled for longer than that rejoins there.

Every drop is counted and named by the node (its ``BadInputGuard``: one warning per topic
and period, the count in total).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import secrets
from typing import Any, Callable, Mapping

from .paths import path_for
from .status import StepCode

#: the identity keys of a node's ``<node>/config`` report
REPORT_INSTANCE, REPORT_RUN_ID, REPORT_START_STEP = 'instance', 'run_id', 'start_step'
#: what :meth:`RunIdentity.on_report` says about a new plant instance
NEW_RUN, RESUMED = 'new_run', 'resumed'
#: a status more than this many steps ahead of the newest measurement, or behind the last
#: step answered, is implausible (the estimator may lag the controller during the probe)
STATUS_SLACK = 200
#: realtime: a measurement more than this many steps ahead of the newest is implausible
REALTIME_AHEAD = 1000
#: realtime: a measurement more than this many steps (but at most REALTIME_AHEAD) ahead
#: of the newest is taken once the next one on its topic continues from it: a gap that
#: long (the plant or the node stalled) is real when the measurements go on from there;
#: one stray far-ahead stamp is dropped and the node stays on the real steps
REALTIME_JUMP = 25


def new_token() -> str:
    """Return a fresh random token (16 hex digits): a process instance or a run id."""
    return secrets.token_hex(8)


def short(token: str) -> str:
    """
    Return a token as log lines show it.

    A bare token (16 hex digits) shows as its first 8. A run id that begins with its run's name and
    date (``20261224-030316_..._<8 hex>``) shows as its last 8, the random part, so that two runs
    of one day are told apart.
    """
    if not token:
        return '(none)'
    return token[:8] if len(token) <= 16 else '...' + token[-8:]


@dataclass
class RunIdentity:
    """
    The identity state of one node (see the module docstring).

    ``node``: this node's name (table section); ``run_id``: the configured run id ('' =
    take the plant's; the plant makes one up).
    """

    node: str
    run_id: str = ''
    instance: str = field(default_factory=new_token)
    #: node -> instance token of its latest report (of this run)
    owners: dict[str, str] = field(default_factory=dict)
    #: the plant's instance and start_step as announced
    plant_instance: str | None = None
    plant_start_step: int = 0
    #: tracking steps of the run, from the controller's report (None: not known)
    n_track: int | None = None

    def __post_init__(self):
        self.run_id = str(self.run_id or '')
        #: the run id was given (else it follows the plant's announcements)
        self.configured = bool(self.run_id)
        if self.node == 'plant' and not self.run_id:
            self.run_id = new_token()

    # ------------------------------------------------------------------ reports
    def report_keys(self, start_step: int | None = None) -> dict[str, Any]:
        """Return the identity keys of this node's own report."""
        out: dict[str, Any] = {REPORT_INSTANCE: self.instance, REPORT_RUN_ID: self.run_id}
        if start_step is not None:
            out[REPORT_START_STEP] = int(start_step)
        return out

    def on_report(self, node: str, doc: Mapping[str, Any]) -> str | None:
        """
        Take ``node``'s report.

        Returns :data:`NEW_RUN` / :data:`RESUMED` when it announces a new plant instance after an
        earlier one (start_step 0 / k > 0), else None. A report without an instance (an older node)
        or of another run is ignored.
        """
        inst = doc.get(REPORT_INSTANCE)
        rid = doc.get(REPORT_RUN_ID) or ''
        if not isinstance(inst, str) or not inst:
            return None
        if self.run_id and rid and rid != self.run_id and (
                node != 'plant' or self.configured):
            return None
        if node == 'plant' and not self.configured and rid:
            self.run_id = str(rid)   # not configured: the plant's run id is the run's
        prev = self.owners.get(node)
        self.owners[node] = inst
        if node == 'controller':
            self.n_track = tracking_steps_of(doc.get('params') or {})
        if node != 'plant':
            return None
        try:
            start = max(0, int(doc.get(REPORT_START_STEP, 0) or 0))
        except (TypeError, ValueError):
            start = 0
        self.plant_instance, self.plant_start_step = inst, start
        if prev is None or prev == inst:
            return None
        return NEW_RUN if start == 0 else RESUMED

    # ------------------------------------------------------------------ statuses
    def status_problem(self, owner: str, run_id: str, instance: str) -> str | None:
        """Why a status that ``owner`` publishes is not to be trusted (None: trusted)."""
        if self.run_id and run_id and run_id != self.run_id:
            return f'of run {short(run_id)}, not this run ({short(self.run_id)})'
        known = self.owners.get(owner)
        if known is not None and instance != known:
            return (f'not from the {owner} of this run (instance {short(instance)}; the '
                    f'{owner} announced {short(known)})')
        if known is None and self.run_id and not run_id and instance:
            return f'without a run id (instance {short(instance)})'
        return None


def tracking_steps_of(values: Mapping[str, Any]) -> int | None:
    """
    Return the tracking steps of a run from the controller's reported parameters.

    Those are path, path_size, ref_spacing, laps and max_steps; None when they are not all there.
    """
    # start-up cost: core.loop brings the controller, estimator and QP solver into every node
    from .loop import tracking_steps

    try:
        return int(tracking_steps(values, path_for(values)))
    except Exception:  # an older or partial report: not known
        return None


def controller_status_problem(st: Any, track_start: int | None, n_track: int | None
                              ) -> str | None:
    """
    Why a parsed ``controller/status`` (owner and run already checked) makes no sense.

    A DONE before the path can be complete, a J0 whose ``track_start`` is not the next step, a
    PROBE_FAILED after tracking started (``track_start``: what this node knows).
    """
    start = st.track_start if st.track_start is not None else track_start
    if st.code == StepCode.DONE or st.phase == 'done':
        return done_problem(st.step, start, n_track)
    if getattr(st, 'J0', None) is not None and st.track_start != st.step + 1:
        return f'with J0 at step {st.step} but track_start {st.track_start}'
    if st.code == StepCode.PROBE_FAILED and track_start is not None \
            and st.step >= track_start:
        return f'PROBE_FAILED for step {st.step}, after tracking started ({track_start})'
    return None


def status_step_problem(step: int, newest: int, last: int, slack: int = STATUS_SLACK
                        ) -> str | None:
    """
    Return why a status for ``step`` makes no sense to the node, else None.

    The node's newest measurement is ``newest`` and its last answered step is ``last`` (-1: none
    yet).
    """
    if newest >= 0 and step > newest + slack:
        return f'for step {step}, far ahead of the newest measurement ({newest})'
    if last >= 0 and step < last - slack:
        return f'for step {step}, far behind the last step answered ({last})'
    return None


def done_problem(step: int, track_start: int | None, n_track: int | None) -> str | None:
    """
    Why a DONE for ``step`` cannot be true.

    The path cannot be complete before ``track_start + n_track`` (None: unknown: DONE needs a
    track_start).
    """
    if track_start is None:
        return f'DONE for step {step} without a tracking start'
    if n_track is not None and step < track_start + n_track:
        return (f'DONE for step {step}, before the path can be complete (step '
                f'{track_start + n_track})')
    if step < track_start:
        return f'DONE for step {step}, before tracking started ({track_start})'
    return None


def track_start_problem(known: int | None, said: int | None) -> str | None:
    """
    Why a status saying ``track_start = said`` is not of this run.

    This run started tracking at ``known`` (None: not known yet): a run has one tracking start (a
    new run is announced by the plant, not by a status).
    """
    if known is None or said is None or said == known:
        return None
    return f'with track_start {said}: this run tracks from step {known}'


class AheadStamp(str):
    """
    The problem text of a measurement too far ahead of the newest one.

    More than ``StampOrder.ahead`` steps ahead (a ``str``; ``gap``: how many steps ahead).
    """

    gap: int = 0


def ahead_stamp(text: str, gap: int) -> AheadStamp:
    out = AheadStamp(text)
    out.gap = int(gap)
    return out


class StampOrder:
    """
    The newest step (and its value) seen per measurement topic (module docstring).

    ``lockstep``: the next measurement is at most one step ahead of the newest.
    """

    def __init__(self, lockstep: bool, ahead: int | None = None, jump: int | None = None):
        self.lockstep = bool(lockstep)
        self.ahead = (1 if lockstep else REALTIME_AHEAD) if ahead is None else int(ahead)
        #: a larger step ahead needs the next measurement of its topic to follow it
        #: (None: no such rule); per topic, the far step waiting for that
        self.jump = None if jump is None else int(jump)
        self.far_step: dict[str, int] = {}
        self.newest: dict[str, tuple[int, Any]] = {}
        #: after a restart is announced: the step the next measurement must have
        self.expected: int | None = None

    def clear(self, start: int | None = None) -> None:
        """
        Forget every topic (``start``: the first step of a new plant instance).

        ``start`` is given when a new plant instance announced its first step: what the old
        instance still had in flight is dropped until that step comes.
        """
        self.newest.clear()
        self.expected = start

    @property
    def step(self) -> int:
        """The newest step measured on any topic (-1: none)."""
        return max((k for k, _ in self.newest.values()), default=-1)

    def problem(self, topic: str, k: int, value: Any,
                same: Callable[[Any, Any], bool]) -> str | None:
        """
        Why measurement ``k`` (``value``) on ``topic`` is dropped, or None (then it is the newest).

        ``same(a, b)``: whether two values are the same measurement.
        """
        if self.expected is not None:
            if k != self.expected:
                return (f'stamp of step {k}: the restarted plant announced its first step '
                        f'{self.expected}')
            self.expected = None
        prev = self.newest.get(topic)
        if prev is not None:
            pk, pv = prev
            if k < pk:
                return f'stamp of step {k} after step {pk} (out of order)'
            if k == pk:
                if not same(pv, value):
                    return f'step {k} again with other values (a second publisher?)'
                return None
        newest = self.step   # over every topic (a dropped bad message leaves a gap)
        if newest >= 0 and k > newest + self.ahead:
            return ahead_stamp(f'stamp of step {k}, {k - newest} steps ahead of step {newest}'
                               + (' (lockstep: one step at a time)' if self.lockstep else ''),
                               k - newest)
        if self.jump is not None and newest >= 0 and k > newest + self.jump:
            far = self.far_step.get(topic)
            if far is None or not 0 < k - far <= self.jump:
                self.far_step[topic] = k
                return ahead_stamp(f'stamp of step {k}, {k - newest} steps ahead of step '
                                   f'{newest}: taken once the next {topic} follows it',
                                   k - newest)
        self.far_step.pop(topic, None)
        self.newest[topic] = (k, value)
        return None

    def resync(self, k: int, values: Mapping[str, Any]) -> None:
        """
        Take step ``k`` as the newest of each topic of ``values`` (topic -> value).

        The steps between the newest and ``k`` are lost (their inputs never came), the node goes on
        from ``k``. ``k`` must not be older than the newest step.
        """
        if k < self.step:
            raise ValueError(f'resync to step {k}: older than the newest step {self.step}')
        if self.expected is not None and k != self.expected:
            raise ValueError(f'resync to step {k}: the restarted plant announced its first '
                             f'step {self.expected}')
        self.expected = None
        for topic, value in values.items():
            self.newest[topic] = (int(k), value)


class FarAhead:
    """
    Rejoining after a long stall.

    Stamps more than ``wire.MAX_AHEAD`` steps ahead of a node's last step are refused one by one (a
    stray or hostile far-future stamp), but a step that both parts of the plant's pair (``tip`` and
    ``joint_states``) came stamped with is the plant's own: the node takes it as its new base
    (:meth:`floor`), and every later stamp is checked against that base. A single far stamp, or far
    stamps of other topics, never move it.

    ``keep``: how many refused far steps are remembered per pair topic (more than a
    reader queue holds, ``topics.QOS_DEPTH``, so the pair matches whatever the order the
    queues are read in).
    """

    PAIR = ('tip', 'joint_states')

    def __init__(self, keep: int = 256):
        self.keep = int(keep)
        self.seen: dict[str, list[int]] = {t: [] for t in self.PAIR}
        self.base = -1   # the step the node rejoined at (-1: never)
        self.rejoins = 0

    def clear(self) -> None:
        """Forget everything (a new run)."""
        for v in self.seen.values():
            v.clear()
        self.base = -1

    def floor(self, last: int) -> int:
        """
        Return the step a stamp is compared with.

        That is the node's ``last`` step, or the step it rejoined at when that is newer.
        """
        return max(int(last), self.base)

    def offer(self, topic: str, k: int) -> bool:
        """
        Offer a stamp of step ``k`` on ``topic`` that was refused as too far ahead.

        True: the other topic of the plant's pair came with step ``k`` too, and ``k`` is the new
        base (the caller takes the stamp). False: refused, and remembered (pair topics only).
        """
        if topic not in self.seen:
            return False
        other = self.seen[self.PAIR[1 - self.PAIR.index(topic)]]
        if k in other:
            self.clear()
            self.base = int(k)
            self.rejoins += 1
            return True
        mine = self.seen[topic]
        mine.append(int(k))
        del mine[:-self.keep]
        return False


#: what rmw reports as a publisher's node name and namespace while the publisher is
#: discovered but its node is not yet (``get_publishers_info_by_topic``): not known yet,
#: so neither owner nor intruder (the next look names it)
UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'
UNKNOWN_NODE_NAMESPACE = '_NODE_NAMESPACE_UNKNOWN_'


def node_known(name: str, namespace: str) -> bool:
    """Return False for a publisher whose node discovery has not reported yet."""
    return name != UNKNOWN_NODE_NAME and \
        (namespace or '').strip('/') != UNKNOWN_NODE_NAMESPACE


def intruders(topic: str, publishers: list[tuple[str, str]], owner: str, namespace: str
              ) -> list[str]:
    """
    Return the publishers of ``topic`` that are not its owner, named ``ns/name@topic``.

    ``publishers`` holds ``(node name, node namespace)`` pairs. Not the owner: another node, the
    owner's name in another namespace, or a second node of the owner's name. A publisher whose node
    is not discovered yet (:func:`node_known`) is left out until it is.
    """
    ns = namespace.rstrip('/') or ''
    out = []
    owned = 0
    for name, pns in publishers:
        if not node_known(name, pns):
            continue
        pns = (pns or '/').rstrip('/') or ''
        if name == owner and pns == ns:
            owned += 1
            if owned == 1:
                continue
        out.append(f'{pns}/{name}@{topic}')
    return out
