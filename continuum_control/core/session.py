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
The controller's decisions, one joined measurement at a time: the session of a run.

:class:`ControllerSession` is the controller without ROS and without its inputs' plumbing.
The node (``nodes/controller_node.py``) parses, gates and joins the inputs of step k and
hands them over as one :class:`Inputs`; the in-process loop (``core/loop.py``) builds the
same from its plant and estimator. :meth:`ControllerSession.decide` returns a
:class:`Decision`: the status of step k (:class:`~.status.StepStatus`, the keys of
``controller/status``) and the increment dy to command (None: no command), or "wait for
more input" (no status); plus the lines to log and whether the run ended with this step
(:class:`RunEnd`: done, or failed with the reason). One method per state:

- **refused** (:meth:`_refused`): a measurement part of step k dropped (NaN, a gate): hold
  (dy = 0, HELD_BAD_INPUT); when no usable measurement came for ``measurement_timeout x
  rate`` steps (``gates.RefusalStreak``) the run fails: FAULT_REFUSED, nothing commanded
  from then on (:meth:`_faulted` answers every later step);
- **joining** (:meth:`_join`): the first measurement is k > 0 with ``jacobian_init =
  probe`` (a restarted controller): ``track_start`` and the delay come from the
  estimator's status, the probe's noise and dead band from its latched report
  (:attr:`wants_report`, waited for up to :data:`REPORT_WAIT`); a reference of step k says
  it is a tracking step (the end of the run is then the nominal one until the estimator
  says); neither within 5 s: it joined during the probe, which cannot resume
  (PROBE_FAILED);
- **done** (:meth:`_done`): past ``track_start + tracking_steps``: DONE, no command;
- **failed** (:meth:`_failed`): after PROBE_FAILED: that status again, no command;
- **probe** (:meth:`_probe_step`): ``Probe.command(x, tau)``; on the step it completes, J0 /
  K0 (which must pass the gates the estimates will be held to) and the probe report on
  the status, ``ControllerCore.set_probe`` / ``set_tip_noise``, ``track_start = k + 1``;
- **track** (:meth:`_track_step`): a dropped reference or estimator status holds the step;
  lockstep waits for the estimator status and the reference of step k, however long
  (past ``measurement_timeout`` it says so, once; no wall-clock timeout changes what a
  lockstep run computes), except for a node that is gone (nobody publishes the input:
  ``Inputs.gone``) and in a restarted controller that has commanded nothing yet (past
  the timeout: the last J, or HELD_STALE for want of a reference, as realtime);
  no J yet: lockstep waits for one (latched, or an estimator status), realtime holds
  (HELD_NO_JACOBIAN); else
  ``ControllerCore.step(x, x_d, tau, y, J, K)`` with K the estimator's (with
  ``estimate_stiffness``) or diag(stiffness).

Outside :meth:`decide`: :meth:`gate_estimate` (an estimator status whose J / K fails its
gates, against the probed J0 / K0, is used without them), :meth:`take_estimate`
(realtime: the newest J as it comes), :meth:`take_latched` (the latched J / K of a
restarted controller), :meth:`stale` (the timer's HELD_STALE), :meth:`skipped` (realtime:
a measurement never answered counts as a late cycle).

The session keeps no clock: the caller gives the time (``Inputs.now``, monotonic [s]) and
how long step k has waited (``Inputs.waited`` [s]).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import time
from typing import Any, Mapping

import numpy as np

from . import gates
from .controller import ControllerCore
from .params import Config
from .paths import (  # noqa: F401 (re-exported)
    path_for, reference_at, ReferencePath, tracking_steps)
from .probe import Probe, probe_step_count, surrogate_jacobian
from .status import Phase, StepCode, StepStatus

#: the measurement parts of a step (the other inputs: ``reference``, ``estimate``)
MEASUREMENT = ('tip', 'joint_states')


class _Occluded:
    """
    The tip of a step the tracker did not see (``Inputs.x`` is :data:`OCCLUDED`).

    The joint states came, the tip did not (realtime, ``occlusion_max``).
    """

    def __repr__(self) -> str:
        return 'OCCLUDED'


#: the tip of a step whose tracker saw nothing (the node's join puts it)
OCCLUDED = _Occluded()
#: realtime, ``occlusion_max``: joint states without their tip while the last tip is this many
#: periods old: the tracker lost (not a tip a moment behind its joint states)
OCCLUDED_AFTER = 2.5
#: seen steps whose J gives the trend the tip is predicted on while the tracker is lost
J_TREND = 50
#: lockstep, the operator holds: the paused step's status again after this long [s]
PAUSE_SAY = 1.0
#: the inputs of a step besides the measurement, as ``Inputs.bad`` names them
REFERENCE, ESTIMATE = 'reference', 'jacobian_estimator/status'
#: tolerance [m] when comparing the increment the plant applied with the one commanded
APPLIED_ATOL = 1e-12
#: joining mid-run: wait this long [s] for the estimator's latched report (probe report)
REPORT_WAIT = 2.0
#: joining mid-run: give up on learning the tracking start after this long [s]
JOIN_WAIT = 5.0
PROBE, TRACK, DONE, HOLD = (p.text for p in (Phase.PROBE, Phase.TRACK, Phase.DONE, Phase.HOLD))


def total_steps(cfg: Mapping, path: ReferencePath, track_start: int | None = None) -> int:
    """
    Probe steps plus tracking steps.

    ``track_start``: the first tracking step (the probe's length, known when it is done); None: the
    nominal probe length.
    """
    start = probe_step_count(cfg) if track_start is None else int(track_start)
    return start + tracking_steps(cfg, path)


@dataclass(frozen=True)
class Estimate:
    """
    The estimator's output for a step (what ``jacobian_estimator/status`` carries).

    J (m, n) and K (n, n) (None: none yet); ``track_start`` and ``delay`` echoed once known. The
    node passes the parsed status itself (the same attributes).
    """

    J: np.ndarray | None
    K: np.ndarray | None = None
    track_start: int | None = None
    delay: int | None = None


@dataclass(frozen=True)
class Joints:
    """
    The actuator part of a measurement.

    Its y (n,) [m], tau (n,) [N] and velocity (n,) [m/s] (the increment applied in the step that
    led here / dt; None: not known). The node passes its parsed ``JointMeasurement`` (the same
    attributes).
    """

    y: np.ndarray
    tau: np.ndarray
    velocity: np.ndarray | None = None


@dataclass(frozen=True)
class Inputs:
    """
    One joined measurement.

    Step ``k``, the tip x (m,) [m] and ``joints`` (either None when dropped), the ``reference`` x_d
    (m,) [m] and the ``estimate`` of step k (None: not there), ``bad`` {input: why} of the inputs
    of step k dropped (``MEASUREMENT``, ``REFERENCE``, ``ESTIMATE``), ``waited`` [s] since step k
    was first looked at, ``now`` the time [s] (monotonic), ``report`` the estimator's probe report
    (sigma_tau (n,), deadband (n,), either None) or None when there is none (read only when
    :attr:`ControllerSession.wants_report`); ``gone``: the inputs (``REFERENCE``, ``ESTIMATE``)
    nobody publishes any more (their node is gone: lockstep does not wait for them past the
    timeout), filled by the caller once the step has waited ``measurement_timeout``.
    """

    k: int
    x: np.ndarray | None
    joints: Any
    reference: np.ndarray | None = None
    estimate: Any = None
    bad: Mapping[str, str] = field(default_factory=dict)
    waited: float = 0.0
    now: float = 0.0
    report: tuple | None = None
    gone: frozenset = frozenset()


@dataclass(frozen=True)
class RunEnd:
    """The run ended at this step: done (``failed`` False) or failed, with the reason."""

    failed: bool
    reason: str


@dataclass
class Decision:
    """
    What the session decided for one step.

    ``status`` None: wait for more input (nothing else is set). Otherwise the step is
    answered: publish ``status``, then ``dy`` (n,) [m] unless None (no command);
    ``resend``: a re-published measurement of the step gets the same answer again;
    ``log`` [(level, text)] with level ``info`` / ``warning`` / ``error``; ``end``: the run
    ended with this step (once a run); ``remind`` (waiting only): lockstep has waited
    ``measurement_timeout`` or longer for another node: the caller re-publishes its last
    answer once per timeout (a restarted node that missed it answers on it).
    """

    status: StepStatus | None = None
    dy: np.ndarray | None = None
    resend: bool = True
    log: list = field(default_factory=list)
    end: RunEnd | None = None
    remind: bool = False
    #: lockstep, the operator holds: the step is not answered (the plant waits); a
    #: ``status`` (about once a second) says why, published without answering
    pause: bool = False

    @property
    def waiting(self) -> bool:
        return self.status is None


class ControllerSession:
    """
    The decisions of one controller run (see the module docstring).

    ``cfg`` the controller's (validated) configuration, ``m`` the task dimension,
    ``rejections`` where the gates' refusals are counted (the node's guard's, so the
    statuses carry the input gates' counts too), ``status`` the status class to build (a
    subclass of :class:`StepStatus`: the node's carries ``to_msg``), ``now`` the time the
    run starts (the surrogate's J ages from it).
    """

    def __init__(self, cfg: Config, m: int | None = None,
                 rejections: gates.Rejections | None = None,
                 status: type = StepStatus, now: float = 0.0):
        self.cfg = cfg
        self.m = cfg.m if m is None else int(m)
        self.n = cfg.n_act
        self.rate = float(cfg['rate'])
        self.realtime = cfg['timing'] == 'realtime'
        self.estimate_stiffness = bool(cfg['estimate_stiffness'])
        self.K_fixed = np.diag(cfg.arr('stiffness'))
        self.path = path_for(cfg)
        self.n_track = tracking_steps(cfg, self.path)
        self.rejections = gates.Rejections() if rejections is None else rejections
        self.Status = status
        self.core = ControllerCore(cfg, self.m)
        self.probe: Probe | None = None
        self.streak = gates.RefusalStreak(gates.lockout_steps(cfg))
        self.configure(cfg)
        self.started = False
        self.sent: dict[int, np.ndarray] = {}   # dy commanded per step (recent)
        self.commanded = False                  # a step of this session was commanded
        self.counted: set[int] = set()          # steps already checked for lateness
        self.late_cycles = 0
        self.J: np.ndarray | None = None
        self.K: np.ndarray | None = None
        self.J_step: int | None = -1   # step of the estimator status J came from
        self.J_time = 0.0              # when it came (the caller's clock)
        self.J0: np.ndarray | None = None   # the gates' reference: probed (or first) J, K
        self.K0: np.ndarray | None = None
        self.est_alive = True
        self._waiting_said: tuple[str, int] | None = None   # (input, step) said waiting
        self.finished = False          # done or failed: no more commands
        self.faulted = False           # FAULT_REFUSED: holding for good
        #: the operator: enabled (require_enable: not before ~/enable), held (why) or not
        self.enabled = not bool(cfg['require_enable'])
        self.operator_hold: str | None = None
        self._paused_said: tuple | None = None   # ((step, why), when) said last
        #: the tracker lost: the last tip seen and the positions then, steps predicted
        self._x_seen: np.ndarray | None = None
        self._seen_step = -1
        #: the actuator positions of the recent steps, {k: (n,)} (the tip of step k answers
        #: the positions of step k - delay)
        self._y_of: dict[int, np.ndarray] = {}
        self._J_of: dict[int, np.ndarray] = {}
        self.predicted = 0
        #: the tip predicted last (m,) [m] (None: none yet)
        self.x_predicted: np.ndarray | None = None
        self.ended = False             # the run's end said (RunEnd, once)
        self.fail_reason = ''
        # first tracking step: 0 with the surrogate, announced by the probe otherwise
        self.track_start: int | None = None
        self.joined_tracking = False   # joined mid-run on a reference, track_start unknown
        self.est_track_start: int | None = None   # echoed by the estimator (for a restart)
        self.est_delay: int | None = None
        self._log: list = []           # (level, text) said while deciding
        if cfg['jacobian_init'] == 'surrogate':
            self.track_start = 0
            self._take_J(*surrogate_jacobian(cfg), 0, now)

    def configure(self, cfg: Config) -> None:
        """Take new (validated) live parameters."""
        self.cfg = cfg
        self.bounds = gates.Bounds.from_cfg(cfg)
        self.core.configure(cfg)
        self.timeout = float(cfg['measurement_timeout'])
        self.wait_forever = bool(cfg['lockstep_wait'])
        self.streak.limit = gates.lockout_steps(cfg)
        self.max_age = float(cfg['jacobian_max_age'])

    @property
    def N(self) -> int | None:
        """Steps of the whole run (probe + tracking); None while not known."""
        if self.track_start is not None:
            return self.track_start + self.n_track
        if self.joined_tracking:
            return probe_step_count(self.cfg) + self.n_track
        return None

    @property
    def wants_report(self) -> bool:
        """Joining mid-run: the next :meth:`decide` reads ``Inputs.report``."""
        return (self.track_start is None and self.probe is None and not self.finished
                and self.est_track_start is not None)

    # ------------------------------------------------------------------ J and K
    def _take_J(self, J: np.ndarray, K: np.ndarray | None, step: int | None,
                now: float) -> None:
        """
        Use J (and K) from now on.

        ``step``: the step of the status it came with (None: unknown, a latched message: its age
        counts from the next step answered).
        """
        self.J = J
        if K is not None:
            self.K = K
        if self.J0 is None:
            self.J0 = np.asarray(J, dtype=float).copy()
        if self.K0 is None and K is not None:
            self.K0 = np.asarray(K, dtype=float).copy()
        self.J_step = step
        self.J_time = now

    def _K(self) -> np.ndarray:
        if self.estimate_stiffness and self.K is not None:
            return self.K
        return self.K_fixed

    def gate_estimate(self, k: int, est: Any) -> tuple[Any, gates.Implausible | None, list]:
        """
        Gate an estimator status of step ``k`` as it comes.

        Returns the status (without its J and K when they fail the gates), the refusal or None, and
        lines to log. It also learns the ``track_start`` and delay it echoes (a restarted
        controller needs them).
        """
        log = []
        if not self.est_alive:
            self.est_alive = True
            log.append(('info', f'estimator status is back (step {k})'))
        if est.track_start is not None:
            self.est_track_start = est.track_start
            if est.delay is not None:
                self.est_delay = est.delay
        if est.J is None:
            return est, None, log
        try:
            gates.check_jacobian(est.J, self.bounds, self.J0)
            if self.estimate_stiffness and est.K is not None:
                gates.check_stiffness(est.K, self.bounds, self.K0)
        except gates.Implausible as e:
            return replace(est, J=None, K=None), e, log
        return est, None, log

    def take_estimate(self, k: int, est: Any, now: float) -> None:
        """
        Realtime: use the J (and K) of the (gated) estimator status of step ``k``.

        They are not taken when a newer one is in use.
        """
        if est.J is not None and (self.J_step is None or k >= self.J_step):
            self._take_J(est.J, est.K, k, now)

    def take_latched(self, *, now: float, jacobian: np.ndarray | None = None,
                     stiffness: np.ndarray | None = None) -> None:
        """
        Take the latched J (m, n) / K (n, n) for a restarted controller.

        They are gated and named as their topics; each is used while the controller has none.
        ``now`` [s].
        """
        if jacobian is not None and self.J is None:
            self._take_J(jacobian, None, None, now)
        if stiffness is not None and self.K is None:
            self.K = stiffness

    def _age(self, k: int, now: float) -> dict:
        if self.J is None:
            return {'jacobian_age_steps': -1, 'jacobian_age_s': float('nan')}
        age_s = now - self.J_time
        if self.J_step is None:
            self.J_step = k
        return {'jacobian_age_steps': k - self.J_step, 'jacobian_age_s': age_s,
                'jacobian_stale': age_s > self.max_age}

    # ------------------------------------------------------------------ steps
    def decide(self, inp: Inputs) -> Decision:
        """
        Return the answer to step ``inp.k`` (see the module docstring), or wait.

        The decision carries the lines said on the way (``Decision.log``, a waiting one's too).
        """
        d = self._decide(inp)
        d.log, self._log = self._log, []
        return d

    def _say(self, level: str, text: str) -> None:
        self._log.append((level, text))

    def _start(self, k: int) -> bool:
        """Return True for the first step answered: a run probes only from its step 0."""
        if self.started:
            return False
        self.started = True
        if k == 0 and self.cfg['jacobian_init'] == 'probe':
            self.probe = Probe(self.cfg)
        return True

    def _decide(self, inp: Inputs) -> Decision:
        first = self._start(inp.k)
        if self.faulted:
            return self._faulted(inp.k)
        why = self.operator_held
        if why and not self.finished:
            return self._hold_operator(inp, why)
        if inp.x is OCCLUDED:
            return self._occluded(inp, first)
        meas_bad = {t: r for t, r in inp.bad.items() if t in MEASUREMENT}
        if meas_bad:
            return self._refused(inp, meas_bad)
        self.streak.accepted()
        self._measured(inp, first)
        self.predicted = 0
        if self.cfg['occlusion_max'] > 0.0:   # what a prediction starts from (_occluded)
            self._remember_y(inp)
            self._x_seen, self._seen_step = np.array(inp.x, dtype=float), inp.k
            if self.J is not None:   # the J in use at each seen step (its trend)
                self._J_of[inp.k] = np.array(self.J, dtype=float)
                while next(iter(self._J_of)) < inp.k - J_TREND:   # (steps in order)
                    del self._J_of[next(iter(self._J_of))]
        if self.track_start is None and self.probe is None and not self.finished:
            d = self._join(inp)
            if d is not None:
                return d
        return self._measured_step(inp)

    def _measured_step(self, inp: Inputs) -> Decision:
        """Answer a step with a usable measurement, its place in the run known."""
        N = self.N
        if N is not None and inp.k >= N:
            return self._done(inp.k)
        if self.finished:
            return self._failed(inp.k)
        if self.probe is not None and not self.probe.done:
            return self._probe_step(inp)
        return self._track_step(inp)

    def _measured(self, inp: Inputs, first: bool) -> None:
        """
        Take the increment that a usable measurement reports as applied.

        One more late cycle when the plant reports applying something other than the answer to step
        k-1 (once per step); a controller joining mid-run takes the increment applied last as its
        previous one.
        """
        k, jm = inp.k, inp.joints
        if jm.velocity is None:
            return
        applied = jm.velocity / self.rate
        if k not in self.counted:
            self.counted.add(k)
            want = self.sent.pop(k - 1, None)
            if want is not None and max(abs(a - b) for a, b in zip(
                    applied.tolist(), want.tolist())) > APPLIED_ATOL:
                self.late_cycles += 1
        if first and k > 0:
            self.core.dy_prev = applied

    def skipped(self) -> None:
        """Realtime: a measurement never answered (a newer one came first)."""
        self.late_cycles += 1

    def _answer(self, st: StepStatus, dy: np.ndarray | None, inp: Inputs | None = None,
                resend: bool = True, end: RunEnd | None = None) -> Decision:
        """
        Return the decision answering step ``st.step``.

        The status completed with what every status carries (``track_start``, the gates' counts,
        OSQP's resets, the measurement used), the command remembered (lateness).
        """
        k = st.step
        self._complete(st, inp)
        if dy is not None:
            self.sent[k] = np.asarray(dy, dtype=float)
            self.commanded = True
        if len(self.sent) > 1:
            for s in [s for s in self.sent if s < k]:
                del self.sent[s]
        self.counted = {s for s in self.counted if s > k}
        return Decision(st, dy, resend, end=end)

    def _complete(self, st: StepStatus, inp: Inputs | None) -> None:
        if st.track_start is None:
            st.track_start = self.track_start
        if self.rejections.total:
            st.rejected, st.rejected_last = self.rejections.text(), self.rejections.last
        st.qp_resets = self.core.qp.resets
        # what this step used (an occluded tip is none: the tracker saw nothing)
        if inp is not None and inp.x is not None and inp.x is not OCCLUDED \
                and inp.joints is not None:
            st.x_used, st.tau_used = inp.x, inp.joints.tau

    def _status(self, k: int, code: StepCode, reason: str, phase: str, **kw) -> StepStatus:
        dy = kw.pop('dy', None)
        return self.Status(k, code, reason, phase, np.zeros(self.n) if dy is None else dy,
                           late_cycles=self.late_cycles, **kw)

    def _end(self, failed: bool, reason: str) -> RunEnd | None:
        if self.ended:
            return None
        self.ended = True
        return RunEnd(failed, reason)

    def _faulted(self, k: int) -> Decision:
        """After FAULT_REFUSED: say so once per measurement, no command."""
        return self._answer(self._status(k, StepCode.FAULT_REFUSED, self.fail_reason, HOLD),
                            None, resend=False)

    def _refused(self, inp: Inputs, meas_bad: dict[str, str]) -> Decision:
        """
        Answer a step whose measurement part was dropped: hold, or FAULT_REFUSED.

        Once the refusal streak tripped, FAULT_REFUSED: hold for good (moving blind on refused
        readings is not safe) and fail the run.
        """
        k = inp.k
        if self.finished or not self.streak.refused(
                k, '; '.join(f'{t}: {r}' for t, r in meas_bad.items())):
            return self._hold_bad(inp, meas_bad, self._phase_now(k))
        reason = self.streak.reason()
        self.core.hold(StepCode.FAULT_REFUSED, reason)
        self.finished = self.faulted = True
        self.fail_reason = reason
        st = self._status(k, StepCode.FAULT_REFUSED, reason, HOLD, J=self.J, K=self._K(),
                          **self._age(k, inp.now))
        self._say('error', f'step {k}: {reason}')
        return self._answer(st, None, inp, resend=False, end=self._end(True, reason))

    def _hold_bad(self, inp: Inputs, bad: dict[str, str], phase: str) -> Decision:
        why = '; '.join(f'{t}: {r}' for t, r in bad.items())
        return self._hold(inp, StepCode.HELD_BAD_INPUT, why, phase,
                          f'bad input dropped, holding: {why}')

    def _hold(self, inp: Inputs, code: StepCode, why: str, phase: str,
              reason: str | None = None) -> Decision:
        """
        Answer step ``inp.k`` with no motion (a zero command).

        ``code`` and ``reason`` (default ``why``); while tracking the core holds too (``why``).
        """
        k = inp.k
        if phase == TRACK:
            self.core.hold(code, why)
        st = self._status(k, code, why if reason is None else reason, phase, J=self.J,
                          K=self._K(), **self._age(k, inp.now))
        return self._answer(st, np.zeros(self.n), inp)

    # -- the tracker lost (occlusion_max) ----------------------------------------------------
    def tracker_lost(self, tip_age: float) -> bool:
        """
        Return True when a step with joint states and no tip is occluded.

        Only realtime, with ``occlusion_max``: the last tip is ``tip_age`` [s] old, more than
        :data:`OCCLUDED_AFTER` periods.
        """
        return (self.realtime and float(self.cfg['occlusion_max']) > 0.0
                and tip_age >= OCCLUDED_AFTER / self.rate)

    def _occluded(self, inp: Inputs, first: bool) -> Decision:
        """
        Answer a step without a tip.

        While tracking, for up to ``occlusion_max`` [s], the tip is predicted from the last one
        seen, moved by J times the actuators' motion since (the tensions are measured), and the
        step is tracked on it, marked ``predicted``; otherwise, or longer, the robot holds
        (HELD_STALE, saying since when).
        """
        k = inp.k
        self.predicted += 1
        self._measured(inp, first)
        limit = int(round(float(self.cfg['occlusion_max']) * self.rate))
        if limit:
            self._remember_y(inp)
        tracking = (self.track_start is not None and k >= self.track_start
                    and (self.probe is None or self.probe.done))
        # what the tracker would have measured: the tip answers the positions of ``delay``
        # steps back (the core predicts on from there, as for a seen tip)
        d = self.core.delay
        y_now, y_prev = self._y_of.get(k - d), self._y_of.get(k - d - 1)
        if self.predicted == 1:
            self.x_predicted = self._x_seen
            y_prev = self._y_of.get(self._seen_step - d)
        if tracking and self.J is not None and self._x_seen is not None and \
                y_now is not None and y_prev is not None and \
                self.predicted <= limit and not self.finished:
            # the tip moved by J times the motion, step by step, J on its trend of the
            # seen steps before (J changes along the path: a fixed one drifts further)
            x = self.x_predicted + self._J_trend(k) @ (y_now - y_prev)
            self.x_predicted = x
            ref = inp.reference
            if ref is None:   # the trajectory answers tips: none came, the path says it
                ref = reference_at(self.path, self.track_start, k)
            d = self._measured_step(replace(inp, x=x, reference=ref))
            if d.status is not None and d.status.code != StepCode.DONE:
                d.status.predicted = self.predicted
                d.status.x_used = None      # no tip of this step was used: none came
                d.status.reason = (f'predicted tip (the tracker lost for {self.predicted} '
                                   f'steps): {d.status.reason}')
            return d
        why = (f'the tracker lost for {self.predicted} steps'
               + (f' (more than occlusion_max = {float(self.cfg["occlusion_max"]):g} s)'
                  if tracking and limit else '') + ': holding until it is back')
        return self._hold(replace(inp, x=None), StepCode.HELD_STALE, why,
                          self._phase_now(k))

    def _J_trend(self, k: int) -> np.ndarray:
        """
        Return the J (m, n) of step ``k``, extrapolated from the recent J in use.

        From the J in use over the last :data:`J_TREND` seen steps (a straight line in the step;
        the J in use when there are fewer than half of them).
        """
        steps = sorted(self._J_of)
        if len(steps) < J_TREND // 2:
            return np.asarray(self.J, dtype=float)
        t = np.array(steps, dtype=float)
        Js = np.stack([self._J_of[s] for s in steps])
        tc = t - t.mean()
        slope = np.tensordot(tc, Js - Js.mean(axis=0), axes=(0, 0)) / float(tc @ tc)
        return Js.mean(axis=0) + slope * (k - t.mean())

    def _remember_y(self, inp: Inputs) -> None:
        """Remember the positions of step ``inp.k`` (the last ``delay`` + a margin kept)."""
        self._y_of[inp.k] = np.array(inp.joints.y, dtype=float)
        keep = inp.k - self.core.delay - 2 - max(0, inp.k - self._seen_step)
        for s in [s for s in self._y_of if s < keep]:
            del self._y_of[s]

    # -- the operator (the controller's enable / hold / resume services) ------------------
    @property
    def operator_held(self) -> str:
        """Why the operator holds the robot now ('' when it may move)."""
        if not self.enabled:
            return "not enabled yet (require_enable): call the controller's ~/enable service"
        if self.operator_hold is not None:
            return f'held by the operator ({self.operator_hold}): call ~/resume to go on'
        return ''

    def enable(self) -> tuple[bool, str]:
        """Enable the robot for the operator; return (done, what happened or why refused)."""
        if self.faulted or self.finished:
            return False, f'refused: the run is over ({self.fail_reason or "done"})'
        if self.enabled:
            return False, 'refused: already enabled'
        self.enabled = True
        self._say('warning', 'enabled by the operator: the robot moves')
        return True, 'enabled: the robot moves from the next step'

    def hold(self, why: str = 'the hold service') -> tuple[bool, str]:
        """Hold the robot where it is for the operator (no motion until :meth:`resume`)."""
        if not self.enabled:
            return False, 'refused: not enabled (nothing moves yet)'
        if self.operator_hold is not None:
            return False, f'refused: already held ({self.operator_hold})'
        if self.faulted or self.finished:
            return False, f'refused: the run is over ({self.fail_reason or "done"})'
        self.operator_hold = str(why) or 'the hold service'
        self._say('warning', f'held by the operator ({self.operator_hold})')
        return True, 'held: nothing moves until ~/resume'

    def resume(self) -> tuple[bool, str]:
        """Let a held robot go on, for the operator."""
        if self.operator_hold is None:
            return False, ('refused: not held' if self.enabled else
                           'refused: not enabled (call ~/enable)')
        self.operator_hold = None
        self._say('warning', 'resumed by the operator')
        return True, 'resumed: the robot moves from the next step'

    def _hold_operator(self, inp: Inputs, why: str) -> Decision:
        """
        Not enabled, or held: no motion.

        Realtime: a zero command (the robot's clock goes on); lockstep: no command, so the plant
        does not advance either (the run pauses at this step: its numbers do not depend on when the
        operator acts).
        """
        k = inp.k
        phase = self._phase_now(k)
        if self.realtime:
            return self._hold(inp, StepCode.HELD_OPERATOR, why, phase)
        # (lockstep: the step is decided again once allowed, the controller as it was)
        st = self._status(k, StepCode.HELD_OPERATOR, why, phase, J=self.J, K=self._K(),
                          **self._age(k, inp.now))
        said = self._paused_said
        if said is not None and said[0] == (k, why) and inp.now - said[1] < PAUSE_SAY:
            return Decision(pause=True)
        self._paused_said = ((k, why), inp.now)
        self._complete(st, inp)
        return Decision(st, None, pause=True)

    def _phase_now(self, k: int) -> str:
        if self.probe is not None and not self.probe.done:
            return PROBE
        if self.track_start is None:
            return TRACK if self.joined_tracking else PROBE
        return PROBE if k < self.track_start else TRACK

    def _done(self, k: int) -> Decision:
        """Past the last tracking step: DONE, no command; the run ends (once)."""
        reason = f'path complete after {self.n_track} tracking steps'
        self.finished = True
        return self._answer(self._status(k, StepCode.DONE, reason, DONE), None,
                            resend=False, end=self._end(False, reason))

    def _failed(self, k: int) -> Decision:
        """After PROBE_FAILED: say so once per measurement, no command."""
        return self._answer(self._status(k, StepCode.PROBE_FAILED, self.fail_reason, HOLD),
                            None, resend=False)

    def _fail(self, inp: Inputs, reason: str, dy: np.ndarray | None = None,
              resend: bool = True) -> Decision:
        """PROBE_FAILED: send ``dy`` (the way home) if given, then stop commanding."""
        self.finished = True
        self.fail_reason = reason
        st = self._status(inp.k, StepCode.PROBE_FAILED, reason,
                          HOLD if dy is None else PROBE, dy=dy)
        self._say('error', reason)
        return self._answer(st, dy, inp, resend=resend, end=self._end(True, reason))

    def _join(self, inp: Inputs) -> Decision | None:
        """
        Find out, joined mid-run without the probe, whether step k is a tracking step.

        None: go on (``track_start`` or ``joined_tracking`` set); else the decision (wait, or
        PROBE_FAILED: it joined during the probe).
        """
        k = inp.k
        if self.est_track_start is not None:
            return self._join_estimator(inp)
        if self.joined_tracking or inp.reference is not None:
            # joined on a reference: every later step tracks too (its reference may come
            # after the estimator's status of the step)
            if not self.joined_tracking:
                self.joined_tracking = True
                self._say('warning', (
                    f'joined mid-run at step {k}: a reference says it is a tracking step; '
                    'the first tracking step is not known yet (no estimator status): the '
                    'end of the run is the nominal one until the estimator says'))
            return None
        # a restarted controller's subscriptions may match a few seconds late: wait
        # that long for a reference or the estimator's track_start before giving up
        if inp.estimate is not None or (self.timed_out(inp) and inp.waited >= JOIN_WAIT):
            return self._fail(inp, f'controller started at step {k}, during the probe: the '
                                   'probe cannot resume; restart the run', resend=False)
        return Decision()

    def _join_estimator(self, inp: Inputs) -> Decision | None:
        """
        Join the run from what the estimator echoes, or wait for its report.

        It takes the tracking start and the delay the estimator echoes, and the probe's noise and
        dead band from its latched report (waited for up to REPORT_WAIT).
        """
        if inp.report is None and inp.waited < REPORT_WAIT:
            return Decision()
        sigma_tau, deadband = inp.report or (None, None)
        self.track_start = self.est_track_start
        self.joined_tracking = False
        delay = self.est_delay if self.est_delay is not None else max(
            0, int(self.cfg['measurement_delay']))
        self.core.set_probe(delay, sigma_tau, deadband=deadband)
        self._say('info', (
            f'joined mid-run at step {inp.k}: tracking started at step {self.track_start} '
            f'(from the estimator), delay {delay} steps'
            + ('' if deadband is None else f', dead band {deadband.tolist()} m')
            + ('' if sigma_tau is None else f', tension noise {sigma_tau.tolist()} N')
            + (" (no estimator report: without the probe's noise and dead band)"
               if inp.report is None else '')))
        return None

    def timed_out(self, inp: Inputs) -> bool:
        """Step ``inp.k`` has waited ``measurement_timeout`` or longer."""
        return inp.waited >= self.timeout

    def _probe_step(self, inp: Inputs) -> Decision:
        k, x, jm = inp.k, inp.x, inp.joints
        t0 = time.perf_counter()
        probe = self.probe
        dy = probe.command(x, jm.tau)
        self.core.observe(jm.y, jm.tau)
        wall = time.perf_counter() - t0
        if probe.failed:
            return self._fail(inp, probe.reason, dy)
        st = self._status(k, StepCode.PROBING, probe.reason, PROBE, dy=dy, wall_time=wall)
        if not probe.done:
            return self._answer(st, dy, inp)
        try:   # what the probe measured must pass the gates it will be held to
            gates.check_jacobian(probe.J, self.bounds, what='the probed J0')
            if self.estimate_stiffness:
                gates.check_stiffness(probe.K, self.bounds, what='the probed K0')
        except gates.Implausible as e:
            self.rejections.add(e.gate, str(e), 'probe')
            return self._fail(inp, f'probe failed: it measured an implausible model ({e})', dy)
        rep = probe.report
        st.J0, st.K0 = probe.J, probe.K
        st.delay, st.sigma_x, st.sigma_tau, st.deadband = (
            rep.delay, rep.sigma_x, rep.sigma_tau, rep.deadband)
        # the stiffness the QP will use: the probe's when K is estimated, else the
        # configured one (a large mismatch starts the trust factor)
        K_used = probe.K if self.estimate_stiffness else self.K_fixed
        self.core.set_probe(rep.delay, rep.sigma_tau, probe.K, K_used, deadband=rep.deadband)
        self.core.set_tip_noise(rep.sigma_x)
        self.track_start = k + 1
        self._take_J(probe.J, probe.K, k, inp.now)
        self._say('info', f'probe complete at step {k} ({probe.steps_taken} steps, delay '
                          f'{rep.delay}, dead band {rep.deadband.tolist()}): tracking from '
                          f'step {self.track_start}; J0 = {probe.J.tolist()}')
        return self._answer(st, dy, inp)

    def _track_step(self, inp: Inputs) -> Decision:
        other_bad = {t: r for t, r in inp.bad.items() if t in (REFERENCE, ESTIMATE)}
        if other_bad:
            return self._hold_bad(inp, other_bad, TRACK)
        if not self.realtime and self._wait_estimate(inp):
            return (self._still_waiting(inp, 'estimator status') if self.timed_out(inp)
                    else Decision())
        if inp.reference is None:
            if not self.timed_out(inp):
                return Decision()
            if self._waits_on(inp, REFERENCE):   # lockstep waits for a live trajectory
                return self._still_waiting(inp, 'reference')
            return self._no_reference(inp)
        age = self._age(inp.k, inp.now)
        if self.J is None and not self.realtime:
            # lockstep (a restarted controller before the latched J came, or before the
            # restarted estimator latched its saved one): wait for it, however long
            return self._still_waiting(inp, 'Jacobian') if self.timed_out(inp) \
                else Decision()
        if self.J is None:
            res = self.core.hold(StepCode.HELD_NO_JACOBIAN, 'no Jacobian yet: holding',
                                 inp.joints.y)
            st = self._status(inp.k, res.code, res.reason, TRACK, dy=res.dy,
                              dx_cmd=res.dx_cmd, K=self._K(), **age)
            return self._answer(st, res.dy, inp)
        return self._solve(inp, age)

    def _wait_estimate(self, inp: Inputs) -> bool:
        """
        Lockstep: take the J (and K) of the estimator status of step k.

        True: wait for it, however long (:meth:`_waits_on`). A controller that has commanded
        nothing yet goes on past the timeout with the last J, and waits no more until the
        estimator's statuses are back.
        """
        est = inp.estimate
        if est is not None:
            if est.J is not None:
                self._take_J(est.J, est.K, inp.k, inp.now)
            return False
        if not self.est_alive:
            return False
        if not self.timed_out(inp) or self._waits_on(inp, ESTIMATE):
            return True
        self.est_alive = False
        why = ('nobody publishes its status any more' if ESTIMATE in inp.gone else
               'lockstep_wait is off' if not self.wait_forever else
               'this controller joined the run and has commanded nothing yet')
        self._say('warning', (
            f'no estimator status for step {inp.k} within {self.timeout:g} s ({why}): '
            f'proceeding with the Jacobian of step {self.J_step} and not waiting for the '
            'estimator until it is back'))
        return False

    def _waits_on(self, inp: Inputs, what: str) -> bool:
        """
        Return whether lockstep goes on waiting for input ``what`` past ``measurement_timeout``.

        It waits on while the input's node is there (slow, stopped or restarting: a lockstep run's
        numbers do not depend on the machine's speed). Not for a node that is gone
        (``Inputs.gone``), nor while this session has commanded nothing yet (a restarted controller
        joining the run: nobody else holds the answer a node restarted with it would need); then it
        goes on as realtime does.
        """
        return (not self.realtime and self.wait_forever and self.commanded
                and what not in inp.gone)

    def _still_waiting(self, inp: Inputs, what: str) -> Decision:
        """
        Keep waiting for ``what`` after step ``inp.k`` waited ``measurement_timeout`` (lockstep).

        A lockstep run goes on waiting (it computes the same numbers on any machine, only slower;
        no wall-clock timeout decides anything); this is said once per step and input.
        """
        if self._waiting_said != (what, inp.k):
            self._waiting_said = (what, inp.k)
            self._say('warning', (
                f'no {what} for step {inp.k} within {self.timeout:g} s: lockstep waits for '
                'it (a slow or restarting node only makes the run slower; timing realtime '
                'goes on without it)'))
        return Decision(remind=True)

    def _solve(self, inp: Inputs, age: dict) -> Decision:
        """Run the tracking step proper: ``ControllerCore.step`` with the J and K in use."""
        k, jm = inp.k, inp.joints
        K = self._K()
        t0 = time.perf_counter()
        res = self.core.step(inp.x, inp.reference, jm.tau, jm.y, self.J, K)
        wall = time.perf_counter() - t0
        reason = res.reason
        if age['jacobian_age_steps'] > 0:
            reason += (f' (Jacobian {age["jacobian_age_steps"]} steps, '
                       f'{age["jacobian_age_s"]:.3f} s old)')
        qp = res.qp
        st = self._status(
            k, res.code, reason, TRACK, dy=res.dy, dx_cmd=res.dx_cmd,
            tau_pred=None if qp is None else qp.tau_pred, J=self.J, K=K,
            solve_time=float('nan') if qp is None else qp.solve_time, wall_time=wall,
            iterations=0 if qp is None else qp.iterations,
            violation=float('nan') if qp is None else qp.violation,
            stiffness_factor=res.stiffness_factor, tension_margin=self.core.bounds.margin,
            **age)
        return self._answer(st, res.dy, inp)

    def _no_reference(self, inp: Inputs) -> Decision:
        """No reference within the timeout: hold (HELD_STALE)."""
        k = inp.k
        ref_expected = (reference_at(self.path, self.track_start, k)
                        if self.track_start is not None else self.path.points[0])
        self.core.hold(StepCode.HELD_STALE, 'no reference', inp.joints.y)
        st = self._status(
            k, StepCode.HELD_STALE, f'no reference for step {k} within {self.timeout:g} s: '
            'holding' + ('' if ref_expected is not None else ' (no reference expected)'),
            TRACK, J=self.J, K=self._K(), **self._age(k, inp.now))
        return self._answer(st, np.zeros(self.n), inp)

    def stale(self, k: int, silent: float, now: float, why: str = '') -> StepStatus:
        """
        Stop commanding: no measurement came for ``silent`` [s] > ``measurement_timeout``.

        Returns the status (HELD_STALE, phase hold) of step ``k``, the one waited for: the answer
        to step k-1 stays the last word on its stamp (a bag reader keeps the last status of a
        stamp). Lockstep leaves the controller's state as it is (the step is answered when it
        comes, as on a fast machine); realtime holds (``dy_prev`` = 0). ``why``: what the plant
        says is missing (a real robot's stale sensors), named.
        """
        reason = (f'no measurement for {silent:.2f} s (> measurement_timeout '
                  f'{self.timeout:g} s) after step {k - 1}'
                  + (f' (the plant: {why})' if why else '')
                  + ': not commanding until measurements return')
        if self.realtime:   # lockstep: the step is still to come, its answer unchanged
            self.core.hold(StepCode.HELD_STALE, 'stale')
        return self._status(k, StepCode.HELD_STALE, reason, HOLD, J=self.J, K=self._K(),
                            track_start=self.track_start, **self._age(k, now))
