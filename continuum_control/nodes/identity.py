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
The rclpy side of :mod:`continuum_control.core.identity`: one helper per node.

:class:`NodeIdentity` follows the other nodes' latched ``<node>/config`` reports (their
instance tokens, the run id, the plant's announced restarts), checks the statuses and
measurements the node receives (the node calls it at the top of its callbacks; every
drop goes through the node's ``BadInputGuard``: counted and named per topic) and watches
the publishers of the node's input topics: a publisher that is not the topic's owner (the
table's publisher, in this node's namespace) is logged once as a warning and named in the
node's status (``intruders``).

It also compares the robot's layout in each report it follows with the node's own
(:func:`layout_problem`: ``task_space``, the number of actuators, ``tendon_angles``): a
peer of another layout (a planar controller for a spatial plant) is named once in an
error (``mismatched``); its messages would be dropped anyway (wrong joint names or sizes),
and the plant's start gate does not start while one is known (``plant_node.py``).
"""
from __future__ import annotations

import time
from typing import Any, Callable, Iterable, Mapping

from continuum_control import topics as topic_table
from continuum_control.core import identity as core
from continuum_control.core.params import node_params, NODES
from continuum_control.nodes import protocol
from continuum_control.nodes.config import parse_report
from continuum_control.wire import BadInput, StampAhead
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, ParameterType

#: the start-up parameter naming the run (outside the table: a free string)
RUN_ID = 'run_id'

#: wall period [s] of the check of the input topics' publishers
WATCH_PERIOD = 0.5

#: the controller's status topics (every step, and the run state)
CONTROLLER_TOPICS = ('controller/status', 'controller/phase')


def declare_run_id(node: Any) -> str:
    """Declare the read-only ``run_id`` parameter of ``node`` and return its value."""
    node.declare_parameter(RUN_ID, '', ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        description='start-up only: the identity of the run (the bringup and the launch file '
        'set it); statuses of another run are dropped; empty: the plant makes one up and '
        'the other nodes take the one the plant announces'))
    return str(node.get_parameter(RUN_ID).value or '')


#: the parameters that make the robot's layout (the sizes of every message)
LAYOUT_PARAMS = ('task_space', 'tendon_angles', 'tau0')


def layout_text(values: Mapping[str, Any]) -> str:
    """
    Return the layout of a report's (or a config's) values, for a message.

    For example ``task_space = spatial, 5 actuators, tendon_angles (0, 90, 180, 270)`` (what it has
    of them).
    """
    parts = []
    if 'task_space' in values:
        parts.append(f'task_space = {values["task_space"]}')
    if values.get('tau0') is not None:
        parts.append(f'{len(values["tau0"])} actuators')
    if values.get('tendon_angles') is not None:
        parts.append('tendon_angles (' + ', '.join(
            f'{float(a):g}' for a in values['tendon_angles']) + ')')
    return ', '.join(parts)


def layout_problem(ours: Mapping[str, Any], theirs: Mapping[str, Any]) -> str | None:
    """
    Return why a peer's reported values ``theirs`` describe another robot than ``ours``.

    None: the same, as far as both have the layout parameters. Another robot has another
    ``task_space``, another number of actuators (``tau0``'s length) or other ``tendon_angles``.
    """
    def get(values, name):
        v = values.get(name)
        if v is None:
            return None
        if name == 'task_space':
            return str(v)
        try:
            vals = tuple(float(e) for e in v)
        except (TypeError, ValueError):
            return ('unreadable', repr(v))
        return len(vals) if name == 'tau0' else vals

    for name in LAYOUT_PARAMS:
        a, b = get(ours, name), get(theirs, name)
        if a is not None and b is not None and a != b:
            return name
    return None


def same_values(a: Any, b: Any) -> bool:
    """
    Whether two parsed measurements (arrays, or objects of arrays) are identical.

    Their stamps, an object's ``ns`` or ``stamp``, are not part of the value.
    """
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    fa, fb = getattr(a, '__dict__', None), getattr(b, '__dict__', None)
    if fa is None or fb is None:
        return a == b
    return all(same_values(fa[k], fb.get(k)) for k in fa if k not in ('ns', 'stamp'))


class NodeIdentity:
    """
    Identity checks of one node (see the module docstring).

    ``node``: the rclpy node; ``section``: its table section; ``run_id``: its configured
    run id (None: declare the ``run_id`` parameter and take it); ``guard``: its
    ``BadInputGuard``; ``inputs``: the table topics it subscribes to (watched for
    intruders); ``on_plant``: called with ``core.NEW_RUN`` /
    ``core.RESUMED`` when the plant announces a new instance; ``reports``: the nodes
    whose reports it follows (default: the plant and the owners of its input topics; a
    node that reads some reports already passes them on with :meth:`on_report`).

    No timer of its own (every entity costs the executor on every wake-up): the
    publishers are looked at from the checks, at most every :data:`WATCH_PERIOD`.
    """

    def __init__(self, node: Any, section: str, run_id: str | None, guard: Any,
                 inputs: Iterable[str] = (), lockstep: bool = True,
                 on_plant: Callable[[str, int], None] | None = None,
                 reports: Iterable[str] | None = None,
                 layout: Mapping[str, Any] | None = None):
        self.node = node
        #: this node's values of the layout parameters it declares (from its config;
        #: the others are table defaults it does not use); None: not compared
        declared = {p.name for p in node_params(section)} if section in NODES else set()
        self.layout = None if layout is None else {
            k: layout[k] for k in LAYOUT_PARAMS if k in declared and k in layout}
        #: peer node -> what differs of its layout (named once, in an error)
        self.mismatched: dict[str, str] = {}
        self.section = section
        self.guard = guard
        self.ids = core.RunIdentity(section, declare_run_id(node) if run_id is None
                                    else run_id)
        self.lockstep = bool(lockstep)
        self.order = core.StampOrder(lockstep, jump=None if lockstep else core.REALTIME_JUMP)
        self.loose = core.StampOrder(False)   # references, commands: any step ahead
        self.far = core.FarAhead()   # stamps too far ahead: rejoin on the plant's pair
        #: node -> its latest report taken (of this run's instance of that node)
        self.reports: dict[str, dict] = {}
        self.on_plant = on_plant
        self.inputs = tuple(inputs)
        self.seen_intruders: set[str] = set()
        self.current_intruders: list[str] = []
        self.drops = 0
        self._last_watch = -WATCH_PERIOD
        if reports is None:
            owners = {topic_table.entry(t).publisher for t in self.inputs}
            reports = [n for n in topic_table.CONFIG_NODES
                       if n != section and (n == 'plant' or n in owners)]
        self._subs = [
            protocol.subscription(node, topic_table.config_topic(n),
                                  lambda msg, n=n: self._on_report(n, msg))
            for n in reports]

    @property
    def run_id(self) -> str:
        return self.ids.run_id

    @property
    def instance(self) -> str:
        return self.ids.instance

    @property
    def intruder_text(self) -> str:
        return ','.join(self.current_intruders)

    def report_keys(self, start_step: int | None = None) -> dict[str, Any]:
        """
        Return the identity keys of this node's ``<node>/config`` report.

        With the intruders seen, when there are any: the report is published again when they
        change.
        """
        out = self.ids.report_keys(start_step)
        if self.current_intruders:
            out['intruders'] = ','.join(self.current_intruders)
        return out

    def stamp_values(self) -> dict[str, str]:
        """Return the identity keys of this node's statuses."""
        return {'run_id': self.run_id, 'instance': self.instance,
                'intruders': self.intruder_text}

    # ------------------------------------------------------------------ reports
    def _on_report(self, node: str, msg) -> None:
        doc = parse_report(msg.data)
        if doc is not None:
            self.on_report(node, doc)

    def on_report(self, node: str, doc: dict) -> None:
        """Take ``node``'s parsed report (the plant's restart announcement among them)."""
        self._check_layout(node, doc)
        event = self.ids.on_report(node, doc)
        if doc.get(core.REPORT_INSTANCE) and self.ids.owners.get(node) == doc.get(
                core.REPORT_INSTANCE):
            self.reports[node] = doc   # taken: of this run (or of no run id)
        if event is None:
            return
        start = self.ids.plant_start_step
        self.order.clear(start)
        self.loose.clear()
        self.far.clear()
        if event == core.NEW_RUN:
            self.node.get_logger().warning(
                f'the plant announces a new instance ({core.short(self.ids.plant_instance)}) '
                'starting from home: a new run')
        else:
            self.node.get_logger().warning(
                f'the plant announces a new instance ({core.short(self.ids.plant_instance)}) '
                f'resuming the run at step {start}: carrying on')
        if self.on_plant is not None:
            self.on_plant(event, start)

    def _check_layout(self, node: str, doc: Mapping[str, Any]) -> None:
        """
        Name a peer that runs another robot layout (an error, once per layout it reports).

        Forget it when its report agrees again.
        """
        if self.layout is None:
            return
        theirs = doc.get('params') or {}
        what = layout_problem(self.layout, theirs)
        if what is None:
            self.mismatched.pop(node, None)
            return
        text = (f'{node} runs another robot: {layout_text(theirs)}; this {self.section}: '
                f'{layout_text(self.layout)} ({what} differs)')
        if self.mismatched.get(node) != text:
            self.mismatched[node] = text
            self.node.get_logger().error(
                f'{text}: its messages do not fit this node (dropped); start every node '
                'of the graph with the same configuration')

    # ------------------------------------------------------------------ checks
    def tick(self) -> None:
        """Look at the input topics' publishers if the last look is old enough."""
        now = time.monotonic()
        if now - self._last_watch >= WATCH_PERIOD:
            self._last_watch = now
            self.watch()

    def step_of(self, topic: str, msg: Any, rate: float, last: int) -> int | None:
        """
        Return the step of ``msg``'s stamp at ``rate`` [Hz] (``protocol.step_of``).

        Checked against ``last`` (the node's last step) or the step it rejoined at; None after a
        drop on ``topic`` (named, counted) when it is off the grid or too far ahead. A far step
        that both parts of the plant's pair came with is taken (:class:`core.FarAhead`): the node
        rejoins there, logged; the order of the per-step topics (and, realtime, of the
        measurements) starts again from it (lockstep: the measurements resync on it,
        ``StampOrder.resync``).
        """
        try:
            return protocol.step_of(msg, rate, self.far.floor(last))
        except StampAhead as e:
            if not self.far.offer(topic, e.step):
                self.guard.drop(topic, f'{e}: refused (a node that stalled rejoins when '
                                'tip and joint_states both come with a far step)')
                return None
            self.node.get_logger().warning(
                f"{topic} and the other of the plant's pair both at step {e.step}, "
                f'{e.step - e.last} steps after step {e.last}: rejoining the run there')
            self.loose.clear()   # commands, references: ahead of what it saw before
            if not self.lockstep:
                self.order.clear()
            return e.step
        except BadInput as e:
            self.guard.drop(topic, str(e))
            return None

    def drop(self, topic: str, reason: str) -> None:
        self.drops += 1
        self.guard.drop(topic, reason)

    def measurement_ok(self, topic: str, k: int, value: Any,
                       hold: Callable[[str, int, Any, str], bool] | None = None) -> bool:
        """
        Whether measurement ``k`` on ``topic`` is plausible (else dropped, counted).

        ``hold(topic, k, value, why)``: offered a measurement that is only too far ahead
        (:class:`core.AheadStamp`); True when it keeps it (then not a drop: it drops or uses it
        later, see :meth:`resync`).
        """
        self.tick()
        why = self.order.problem(topic, k, value, same_values)
        if why is None:
            return True
        ahead = isinstance(why, core.AheadStamp)
        if ahead and hold is not None and hold(topic, k, value, why):
            return False
        self.drop(topic, why)
        return False

    def resync(self, k: int, values: Mapping[str, Any]) -> None:
        """
        Lockstep: go on from measurement ``k`` (``values``: topic -> its value).

        The steps before it since the newest are lost (``core.StampOrder.resync``).
        """
        self.order.resync(k, values)

    def per_step_ok(self, topic: str, k: int, value: Any,
                    hold: Callable[[str, int, Any, str], bool] | None = None) -> bool:
        """
        Return whether ``value`` for step ``k`` on a per-step topic is plausible.

        The topic is one that is not a measurement (reference, command). Plausible: not out of
        order, not the same step with other values, and (lockstep) not for a step after the next
        one measured (``hold``: as for :meth:`measurement_ok`, offered such a one).
        """
        newest = self.order.step
        if self.order.expected is not None:
            self.drop(topic, f'stamp of step {k}: no measurement of the restarted plant yet')
            return False
        if self.lockstep and newest >= 0 and k > newest + 1:
            why = f'stamp of step {k}: not measured yet (newest {newest})'
            if hold is None or not hold(topic, k, value, why):
                self.drop(topic, why)
            return False
        why = self.loose.problem(topic, k, value, same_values)
        if why is None:
            return True
        self.drop(topic, why)
        return False

    def status_ok(self, topic: str, owner: str, st: Any, last: int,
                  extra: str | None = None, track_start: int | None = None) -> bool:
        """
        Return whether the parsed status ``st`` of ``owner`` on ``topic`` is trusted.

        ``st`` carries ``run_id``, ``instance`` and ``step``. Trusted: this run, the owner's
        instance, a step near what was measured (``last`` -1: not behind anything); ``extra``: a
        further reason of the caller; a ``controller/status`` or ``controller/phase`` is also
        checked by :func:`core.controller_status_problem` (``track_start``: the node's). Else it is
        dropped.
        """
        self.tick()
        why = (self.ids.status_problem(owner, st.run_id, st.instance)
               or core.status_step_problem(st.step, self.order.step, last) or extra)
        if why is None and topic in CONTROLLER_TOPICS and hasattr(st, 'code'):
            why = core.controller_status_problem(st, track_start, self.ids.n_track)
        if why is None:
            return True
        self.drop(topic, f'status {why}')
        return False

    # ------------------------------------------------------------------ publishers
    def watch(self) -> None:
        """
        Name the publishers of the input topics that are not their owners.

        A warning once per new one; ``intruders`` is the current list.
        """
        node = self.node
        found: list[str] = []
        ns = node.get_namespace()
        for name in self.inputs:
            t = topic_table.entry(name)
            if t is None:
                continue
            try:
                infos = node.get_publishers_info_by_topic(node.resolve_topic_name(name))
            except Exception:  # the node is going away
                return
            found += core.intruders(name, [(i.node_name, i.node_namespace) for i in infos],
                                    t.publisher, ns)
        for who in found:
            if who not in self.seen_intruders:
                self.seen_intruders.add(who)
                node.get_logger().warning(
                    f'another publisher on an input topic: {who} is not the owner of '
                    f'{who.split("@", 1)[1]} in this graph; its messages are checked like '
                    'any other, but it should not be there')
        self.current_intruders = sorted(set(found))
