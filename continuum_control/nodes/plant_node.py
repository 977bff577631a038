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
The simulated robot as a node: ``core.plants`` behind the graph's lockstep/realtime protocol.

Publishes, per step k (stamp t_k = round(k * 1e9 / rate) ns): ``joint_states`` (y [m],
velocity = applied increment / dt [m/s], tension [N]), ``tip`` (measured, frame task),
``ground_truth/tip``, ``ground_truth/joint_states`` (as ``joint_states``, effort = the
true tension [N]), ``backbone_load`` [N] and ``/clock``; ``backbone_shape`` (21 poses,
frame base) on the steps k that are a multiple of ``shape_period`` and on the first step
this process publishes (it is by far the costliest message to build). Subscribes to
``command`` (increment dy [m], stamped with the measurement it answers) and
``controller/phase`` (the controller's run state, latched, published when it changes: only
to learn that the run is done; not ``controller/status``, every step). The robot's layout
comes from the configuration (``nodes/protocol.py``): one joint per actuator named
``Config.actuator_names``, the tip of ``Config.m`` task coordinates (spatial: x, y, z), the
backbone in 3-D; a peer of another layout is named and holds the start (below).

``timing = lockstep`` (default): measurement 0 once the graph is connected; then each
command whose stamp equals the last measurement's stamp is applied (``plant.step``) and
measurement k+1 published. Older or duplicate stamps are ignored. When nothing answers the
current measurement for ``measurement_timeout`` [s] (wall clock) it is published again,
same stamp, so a lost message or a restarted node never stalls the graph. Once the
controller's run state for the current step says DONE, the run is over: the plant says so
once and stops re-publishing (a measurement stamped 0 from a restarted plant is a new
run; a later command still steps it).

``timing = realtime``: a steady timer at ``rate`` applies the newest command received
since the previous tick once (zero when none came) and publishes; ticks that start more
than half a period late are counted (``late_ticks``) and reported in the log. A command
that answers an older measurement than the newest one (it came late) moves the actuators
to the target it meant, the positions of the measurement it answers plus its increment
(``core/actuation.py``), never on top of a move its controller did not see; each move is
at most ``actuator_step_max`` (a servo's speed); a command older than the kept steps is
dropped (counted).

Start (the start gate). Measurement 0 goes out once every (publisher node, topic,
subscriber node) of ``topics.SUBSCRIPTIONS`` among the plant and the nodes named in
``wait_for_nodes`` (a start-up parameter outside the table; default: every node of the
graph, recorder included; the bringup and the launch file name the nodes they start; the
bringup names its observer too, ``topics.OBSERVERS``: it must not miss "done") is
matched: the graph shows the subscriber node's subscription and the publisher has matched
it (the plant's own publishers directly, the others' from the ``matched`` counts of their
latched ``<node>/config`` report, see ``nodes/config.py``), and ``command`` has a
publisher, and no node of the graph has reported another robot layout
(``NodeIdentity.mismatched``: ``task_space``, the number of actuators, ``tendon_angles``).
After ``start_timeout`` [s] it starts anyway and names what is still missing.
DDS discovery between processes can take a few seconds (a lost announcement is repeated
every 3 s), and a measurement published before a subscriber is matched never reaches it.

Identity (``core/identity.py``): the plant's latched ``plant/config`` report carries its
``instance`` (new each time the process starts), the ``run_id`` (the parameter; made up
when empty, and the other nodes take it) and ``start_step`` (the step of its first
measurement: 0 from home). A restarted plant starts again at home, step 0, and the new
instance in its report tells the other nodes that a new run starts. Unless it resumes: with
``state_file`` (a start-up parameter outside the table, '' = off; the bringup sets it) the
plant saves its state after every step (:class:`continuum_control.core.resume.StateFile`)
and a plant started with a state of the same configuration in that file continues the
run from it: its first measurement is step k of the saved state (``start_step`` = k in its
``plant/config`` report: the others carry on), which the controller answers (again, from
cache, if it had). Only a DONE of the controller of this run (its run id and announced
instance) for a tracking step ends the re-publishing; other publishers on ``command`` /
``controller/phase`` are named in the log.

Command gate (``core/gates.check_command``): a command for the current step with an
increment beyond ``actuator_step_max`` or one that would take an actuator outside its
travel (``travel_min``/``travel_max`` around home; further outside, when it is outside
already) is refused, not applied: the plant holds (applies zero, so the lockstep goes
on), counts it (``refused``, per gate in ``guard.rejections``) and warns (throttled). The
plant has no status topic: its ``plant/config`` report carries the counts (``rejected``,
``rejected_last``, ``dropped``: ``BadInputGuard.report_keys``), so the bag records them.
"""
from __future__ import annotations

import time

from continuum_control import topics as topic_table
from continuum_control.core import gates, params
from continuum_control.core.actuation import TargetCommands
from continuum_control.core.hardware import HardwareError, STALE_KEY
from continuum_control.core.plants import make_plant, PlantFailure
from continuum_control.core.status import StepCode
from continuum_control.nodes import inputs, protocol
from continuum_control.nodes.common import (
    BadInputGuard,
    declare_table_params,
    NodeConfigError,
    run_node,
    stamp_from_step,
    stamp_to_ns,
)
from continuum_control.nodes.config import ConfigReporter, parse_report
from continuum_control.nodes.diagnostics import Diagnostics, Level
from continuum_control.nodes.identity import NodeIdentity
from continuum_control.nodes.inputs import Input, InputPort
from continuum_control.nodes.run import FAST_EXIT, FatalNodeError
from continuum_control.nodes.statefile import NodeStateFile
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64

#: exit code of a plant that cannot go on (``PlantFailure``: a simulation that became
#: unstable); the bringup does not restart it (it would fail the same way)
EXIT_PLANT_FAILED = 4
#: wall period [s] of the start check (are the graph's endpoints matched?)
START_POLL = 0.02
#: publishers that must be matched (and the command subscription) before step 0
REQUIRED = ('joint_states', 'tip')
#: the nodes of the graph the start gate waits for by default (``wait_for_nodes``)
GRAPH_NODES = tuple(n for n in topic_table.SUBSCRIPTIONS if n != 'plant')
BACKBONE_POINTS = 21


class PlantNode(Node):
    """
    The plant node (see the module docstring).

    ``kwargs`` go to ``rclpy.node.Node``.
    """

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        self.cfg = declare_table_params(self, params.PLANT, on_change=self._on_params)
        self.declare_parameter('wait_for_nodes', list(GRAPH_NODES),  # [''] = none
                               ParameterDescriptor(
                                   type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
                                   description='start-up only: nodes whose table '
                                   'subscriptions (and publications to the others) must be '
                                   'matched before measurement 0 (names; [""]: none)'))
        self.declare_parameter('start_timeout', 30.0, ParameterDescriptor(
            type=ParameterType.PARAMETER_DOUBLE, read_only=True,
            description='start-up only: publish measurement 0 after this long even if '
            'wait_for_nodes are not all there [s]'))
        self.wait_for = [n for n in (self.get_parameter('wait_for_nodes').value or []) if n]
        self.start_timeout = float(self.get_parameter('start_timeout').value)
        self.t_created = time.monotonic()
        self.guard = BadInputGuard(self.get_logger())
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.rate = float(self.cfg['rate'])
        self.realtime = self.cfg['timing'] == 'realtime'
        self.timeout = float(self.cfg['measurement_timeout'])
        #: plant = hardware: the robot's topics (nodes/hardware_io.py), else None
        self.hw = None
        try:
            if self.cfg['plant'] == 'hardware':
                # start-up cost: the robot's message types only for a real robot
                from continuum_control.nodes.hardware_io import HardwareIO
                self.hw = HardwareIO(self, self.cfg, self.guard)
                self.plant = self.hw.plant
            else:
                self.plant = make_plant(self.cfg)
        except PlantFailure as e:
            raise FatalNodeError(f'plant failed: {e}', EXIT_PLANT_FAILED) from None
        except HardwareError as e:
            raise NodeConfigError(f'node {self.get_name()!r}: {e}') from None
        self.n = self.plant.n_act
        self.meas = self.plant.reset()
        self.k = 0
        self._resume()
        self.stamp = stamp_from_step(self.k, self.rate)
        self.ns = stamp_to_ns(self.stamp)
        self.started = False
        self.last_publish = time.monotonic()
        self.pending: tuple[int, np.ndarray] | None = None  # realtime: newest command
        self.targets = TargetCommands()   # realtime: a late command goes to its target
        self.late_ticks = 0
        self.refused = 0          # commands refused by the command gate (held instead)
        self._limits(self.cfg)
        self.ticks = 0
        self.republished = 0
        self.run_done = False     # the controller's status said DONE for the current step
        self._next_tick = 0.0

        self.pubs = {name: protocol.publisher(self, name) for name in (
            'joint_states', 'tip', 'ground_truth/tip', 'ground_truth/joint_states',
            'backbone_load', 'backbone_shape', '/clock')}
        # the command: matched by its stamp (ns) with the measurement it answers
        self.port = InputPort(self.guard, None, self.rate, (
            Input('command', lambda msg: protocol.parse_command(msg, self.n),
                  step=inputs.STAMP, order=inputs.COMMAND, take=self._on_command),))
        self.sub_cmd = self.port.subscribe(
            lambda t, cb: protocol.subscription(self, t, cb))['command']
        self.sub_status = protocol.subscription(self, 'controller/phase', self._on_status)
        # the other nodes' reports: what their publishers have matched (the start gate)
        self.reports: dict[str, dict] = {}
        self._report_subs = [
            protocol.subscription(self, topic_table.config_topic(n),
                                  lambda msg, n=n: self._on_report(n, msg))
            for n in self.wait_for if n in topic_table.CONFIG_NODES and n != 'plant']
        # self.start_step (set by _resume): the step of the first measurement (0: from
        # home); announced in the report
        self.ident = NodeIdentity(self, params.PLANT, None, self.guard,
                                  topic_table.SUBSCRIPTIONS['plant'],
                                  lockstep=not self.realtime,
                                  reports=[n for n in ('controller',) if n not in self.wait_for],
                                  layout=self.cfg)
        self.port.ident = self.ident
        self.reporter = ConfigReporter(
            self, params.PLANT, self.cfg,
            lambda: {**self.ident.report_keys(start_step=self.start_step),
                     **self.guard.report_keys(), **self._sensor_keys()})
        self.names = self.cfg.actuator_names
        self._js = protocol.joint_state_msg(self.stamp, np.zeros(self.n), np.zeros(self.n),
                                            np.zeros(self.n), self.names)
        self._shape = protocol.path_msg(self.stamp, np.zeros((BACKBONE_POINTS, 3)),
                                        protocol.BASE_FRAME)
        self._start_timer = self.create_timer(START_POLL, self._try_start, clock=self.steady)
        self.diagnostics = Diagnostics(self, self._diagnose)
        self._watch = None
        self._tick_timer = None
        self.get_logger().info(
            f'plant {self.cfg["plant"]}, {self.cfg["timing"]} at {self.rate:g} Hz; waiting '
            'for the graph before publishing measurement 0')

    def _sensor_keys(self) -> dict[str, str]:
        """
        Return the report keys naming a real robot's stale sensors; none while all are fresh.

        The controller's HELD_STALE says them.
        """
        names = self.plant.stale_names() if self.hw is not None else ''
        return {STALE_KEY: names} if names else {}

    def _diagnose(self) -> tuple[Level, str, dict]:
        """
        Return the ``/diagnostics`` status: STALE before measurement 0 (what it waits for).

        WARN while a real robot's sensor is stale, OK otherwise.
        """
        values = {'step': self.k, 'plant': self.cfg['plant'], 'timing': self.cfg['timing']}
        if self.realtime:
            values['late ticks'] = f'{self.late_ticks} of {self.ticks}'
        if self.hw is not None:
            values['stale ticks'] = self.hw.stale_ticks
            values['commands sent'] = self.hw.sent
            # each sensor's newest sample, how old now [s] (the tick measures these)
            values.update({f'{name} age [s]': f'{age:.4f}' for name, age in
                           self.plant.staleness()[0].items()})
        if not self.started:
            return Level.STALE, 'waiting for ' + self._missing_text(), values
        if self.hw is not None and self.plant.stale:
            return Level.WARN, f'no measurement: {self.plant.stale}', values
        return Level.OK, f'at step {self.k}', values

    # ------------------------------------------------------------------ start
    def _resume(self) -> None:
        """
        Declare ``state_file`` and continue from the saved state when there is one.

        Sets ``self.k``, ``self.plant``, ``self.meas`` and ``self.start_step``.
        """
        self.state = NodeStateFile(self, self.cfg, 'the state', 'a restarted plant continues '
                                   'the run')
        #: the step of the first measurement this process publishes (0: from home)
        self.start_step = 0
        if self.state.file is None:
            return
        if self.hw is not None:   # the robot is where it is: nothing to resume
            self.get_logger().info('state_file: not used by a real robot (plant = hardware)')
            self.state.file = None
            return
        got, why = self.state.load(lambda: make_plant(self.cfg))
        if got is None:
            self.get_logger().info(f'state_file: starting from home ({why})')
            return
        self.k, self.plant, self.meas = got
        self.start_step = self.k
        self.get_logger().warning(f'resuming the run at step {self.k} from {self.state.path}')

    def _save_state(self) -> None:
        if self.hw is None:
            self.state.save(self.k, self.plant, self.meas)

    def _on_report(self, node: str, msg) -> None:
        doc = parse_report(msg.data)
        if doc is not None:
            self.reports[node] = doc
            self.ident.on_report(node, doc)

    def missing_nodes(self) -> list[str]:
        """Nodes of ``wait_for_nodes`` that show none of their table subscriptions yet."""
        return sorted({sub for _, _, sub in self.missing() if self._absent(sub)})

    def _absent(self, node: str) -> bool:
        names = topic_table.SUBSCRIPTIONS.get(node) or topic_table.OBSERVERS.get(node, ())
        return not any(node in self._subscriber_nodes(t) for t in names)

    def _subscriber_nodes(self, topic: str) -> list[str]:
        return [i.node_name for i in self.get_subscriptions_info_by_topic(
            self.resolve_topic_name(topic))]

    def missing(self) -> list[tuple[str, str, str]]:
        """Return the (publisher, topic, subscriber) pairs of the start gate not matched yet."""
        nodes = {'plant', *self.wait_for}
        # an observer (the bringup's) counts when it is waited for
        ours = set(topic_table.SUBSCRIPTIONS) | (set(topic_table.OBSERVERS) & nodes)
        out = []
        subs_cache: dict[str, list[str]] = {}
        for pub_node, topic, sub in topic_table.matched_pairs() + topic_table.observer_pairs():
            if pub_node not in nodes or sub not in nodes:
                continue
            if topic not in subs_cache:
                subs_cache[topic] = self._subscriber_nodes(topic)
            shown = subs_cache[topic]
            if sub not in shown:
                out.append((pub_node, topic, sub))
                continue
            # every subscription of a node of the graph must be matched by the publisher
            need = sum(1 for n in shown if n in ours)
            if pub_node == 'plant':
                pub = self.pubs.get(topic)
                have = pub.get_subscription_count() if pub is not None else need
            elif pub_node == 'recorder':
                continue  # run_config: latched, nobody waits for it
            else:
                have = self.reports.get(pub_node, {}).get('matched', {}).get(topic, -1)
            if have < need:
                out.append((pub_node, topic, sub))
        return out

    def _connected(self) -> bool:
        """Return whether the controller side is there and every start-gate pair is matched."""
        if self.sub_cmd.get_publisher_count() < 1:
            return False
        for name in REQUIRED:
            if self.pubs[name].get_subscription_count() < 1:
                return False
        for name, pub in self.pubs.items():
            if pub.get_subscription_count() < self.count_subscribers(pub.topic_name):
                return False
        if self.hw is not None and self.hw.missing():
            return False
        return not self.ident.mismatched and not self.missing()

    def _missing_text(self) -> str:
        pairs = self.missing()
        absent = sorted({s for _, _, s in pairs if self._absent(s)})
        parts = [f'{n} (not in the graph)' for n in absent]
        parts += [f'{topic} {pub} -> {sub}' for pub, topic, sub in pairs if sub not in absent]
        parts += [text for _, text in sorted(self.ident.mismatched.items())]
        if self.hw is not None:
            parts += self.hw.missing()
        return ', '.join(parts) or 'every subscriber matched'

    def _try_start(self) -> None:
        if self.started:
            return
        if not self._connected():
            if time.monotonic() - self.t_created < self.start_timeout:
                return
            if self.hw is not None and self.hw.missing():
                # a real robot never starts blind or unheard: it waits, saying for what
                now = time.monotonic()
                if now - getattr(self, '_hw_said', -1e9) >= self.start_timeout:
                    self._hw_said = now
                    self.get_logger().error('not starting: waiting for '
                                            + ', '.join(self.hw.missing()))
                return
            self.get_logger().warning(
                f'starting after {self.start_timeout:g} s without '
                + self._missing_text())
        self.started = True
        self._start_timer.cancel()
        self.destroy_timer(self._start_timer)
        if self.hw is not None:   # measurement 0: the robot as its sensors say now
            self.meas = self.plant.reset()
        self._save_state()
        self.publish_measurement()
        if self.realtime:
            self._next_tick = time.monotonic() + 1.0 / self.rate
            self._tick_timer = self.create_timer(1.0 / self.rate, self._on_tick,
                                                 clock=self.steady)
        else:
            self._watch = self.create_timer(max(0.005, self.timeout / 5.0), self._on_watch,
                                            clock=self.steady)

    # ------------------------------------------------------------------ output
    def publish_measurement(self) -> None:
        """Publish the current measurement (step ``self.k``) on every plant topic."""
        m = self.meas
        tip_too = True
        if self.hw is not None and self.hw.stale(self.k):
            if not self.plant.tracker_only:
                return   # a sensor too old: no measurement this step (the controller holds)
            tip_too = False   # the tracker lost: the joint states alone (occlusion_max)
        if self.realtime:
            self.targets.measured(self.ns, self.plant.y)
        stamp = self.stamp
        js = self._js
        js.header.stamp = stamp
        js.position = m.y.tolist()
        js.velocity = (m.dy_applied * self.rate).tolist()
        js.effort = m.tau.tolist()
        frame = self.cfg['task_frame'] or protocol.TASK_FRAME
        tip = protocol.point_msg(stamp, m.x, frame)
        pubs = self.pubs
        pubs['joint_states'].publish(js)
        if tip_too:
            pubs['tip'].publish(tip)
        if self.hw is not None:   # a real robot: no truth, no shape sensor, the lab's clock
            self.last_publish = time.monotonic()
            return
        # the rest is for recorders and viewers: not built when nobody listens
        if pubs['/clock'].get_subscription_count():
            pubs['/clock'].publish(ClockMsg(clock=stamp))
        if pubs['ground_truth/tip'].get_subscription_count():
            pubs['ground_truth/tip'].publish(protocol.point_msg(stamp, m.x_true, frame))
        if pubs['ground_truth/joint_states'].get_subscription_count():
            pubs['ground_truth/joint_states'].publish(protocol.joint_state_msg(
                stamp, m.y, m.dy_applied * self.rate, m.tau_true, self.names))
        if pubs['backbone_load'].get_subscription_count():
            pubs['backbone_load'].publish(Float64(data=float(m.t_bb)))
        # the shape (the costliest message to build) every shape_period steps, and on the
        # first step this process publishes
        if (self.k % self.shape_period == 0 or self.k == self.start_step) and \
                pubs['backbone_shape'].get_subscription_count():
            pubs['backbone_shape'].publish(
                protocol.fill_path(self._shape, stamp, self.plant.backbone(BACKBONE_POINTS)))
        self.last_publish = time.monotonic()

    def _advance(self, dy: np.ndarray) -> None:
        try:
            self.meas = self.plant.step(dy)
        except PlantFailure as e:
            # nothing of that step is published (never a NaN on the wire): the run fails
            self.get_logger().error(f'plant failed at step {self.k + 1}: {e}')
            raise FatalNodeError(f'plant failed: {e}', EXIT_PLANT_FAILED) from None
        self.k += 1
        self.stamp = stamp_from_step(self.k, self.rate)
        self.ns = stamp_to_ns(self.stamp)
        self._save_state()
        self.publish_measurement()

    # ------------------------------------------------------------------ input
    def _on_command(self, ns: int, dy: np.ndarray) -> None:
        if not self.started:
            return
        if self.realtime:
            if self.pending is None or ns >= self.pending[0]:
                self.pending = (ns, np.asarray(dy, dtype=float))
            return
        if ns != self.ns:
            return  # older, duplicate or not ours: ignored
        self._advance(self._checked(dy))

    def _limits(self, cfg) -> None:
        y0 = cfg.y0
        self.step_max = cfg.arr('actuator_step_max')
        self.y_min = y0 + cfg.arr('travel_min')
        self.y_max = y0 + cfg.arr('travel_max')
        self.shape_period = int(cfg['shape_period'])

    def _checked(self, dy: np.ndarray) -> np.ndarray:
        """``dy`` when the command gate passes it, else zero (refused: counted, warned)."""
        ok = self._gate(dy, self.plant.y)
        return np.zeros(self.n) if ok is None else ok

    def _gate(self, dy: np.ndarray, y: np.ndarray) -> np.ndarray | None:
        """
        Pass ``dy`` (n,) [m] from the positions ``y`` (n,) [m] through the command gate.

        Returns ``dy`` when it passes, None when refused (counted, warned).
        """
        try:
            return gates.check_command(dy, y, self.step_max, self.y_min, self.y_max)
        except gates.Implausible as e:
            self.refused += 1
            self.guard.reject('command', e)
            return None

    def _on_status(self, msg) -> None:
        """
        Handle the controller's run state (``controller/phase``).

        When it says the path is done (for this step or a later one), stop re-publishing. Only the
        code is read; anything unreadable is ignored.
        """
        if self.run_done or not self.started:
            return
        try:
            vals = protocol.status_values(msg)
            done = (vals.get('phase') == protocol.PHASE_DONE
                    or vals.get('code') == str(int(StepCode.DONE)))
            ns = protocol.ns_of(msg)
        except Exception:
            return
        if not done:
            return
        try:
            st = protocol.parse_controller_status(msg, self.cfg.m, self.n)
        except Exception as e:
            self.ident.drop('controller/phase', f'unreadable DONE: {e}')
            return
        if not self.ident.status_ok('controller/phase', params.CONTROLLER, st, self.k):
            return
        if ns >= self.ns:
            self.run_done = True
            self.get_logger().info(
                f'the controller says the path is done at step {self.k}: not publishing '
                'it again')

    def _on_watch(self) -> None:
        """
        Lockstep: re-publish the measurement nobody answered for ``measurement_timeout``.

        Not once the run is done.
        """
        if self.run_done:
            return
        if time.monotonic() - self.last_publish >= self.timeout:
            self.republished += 1
            if self.republished == 1 or self.republished % 20 == 0:
                self.get_logger().warning(
                    f'no command for step {self.k} within {self.timeout:g} s: publishing it '
                    f'again ({self.republished} times so far)')
            self.publish_measurement()

    def _on_tick(self) -> None:
        """realtime: apply the newest command once (zero if none) and publish."""
        now = time.monotonic()
        period = 1.0 / self.rate
        self.ticks += 1
        if now - self._next_tick > 0.5 * period:
            self.late_ticks += 1
            if self.late_ticks == 1 or self.late_ticks % 100 == 0:
                self.get_logger().warning(
                    f'{self.late_ticks} of {self.ticks} ticks late (> half a period '
                    f'{0.5e3 * period:.2f} ms)')
            # re-anchor so one stall counts once, not for every tick after it
            self._next_tick = now
        self._next_tick += period
        self._advance(self._realtime_increment())

    def _realtime_increment(self) -> np.ndarray:
        """
        Return the newest command as the increment of this tick (realtime).

        It is zero when none came or it was refused. A command that came late goes to its target
        (``core/actuation.py``), checked by the command gate at the positions it answered.
        """
        if self.pending is None:
            return np.zeros(self.n)
        ns, dy = self.pending
        self.pending = None
        base = self.targets.base(ns)
        if base is None or base.shape != dy.shape:
            act = self.targets.increment(ns, dy, self.plant.y)
            self.guard.drop('command', f'not applied: {act.why}')
            return np.zeros(self.n)
        if self._gate(dy, base) is None:
            return np.zeros(self.n)
        act = self.targets.increment(ns, dy, self.plant.y)
        if not act.late:
            return act.dy
        return np.clip(act.dy, -self.step_max, self.step_max)

    def _on_params(self, cfg) -> None:
        self.timeout = float(cfg['measurement_timeout'])
        self._limits(cfg)

    def finalise(self) -> None:
        """Make the node's own work final before the DDS teardown (``run_node``); once."""
        if getattr(self, '_finalised', False):
            return
        self._finalised = True
        state = getattr(self, 'state', None)
        if state is not None:
            state.close()
        if self.realtime and self.ticks:
            self.get_logger().info(
                f'{self.late_ticks} of {self.ticks} ticks were late; {self.targets.late} '
                f'commands came late (applied to their target), {self.targets.dropped} too '
                'late to apply')

    def destroy_node(self):
        self.finalise()
        return super().destroy_node()


def main(args=None):
    run_node(PlantNode, args, exit_within=FAST_EXIT)


if __name__ == '__main__':
    main()
