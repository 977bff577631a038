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
The controller as a node: inputs joined by step, decided by the core's session.

Every decision of a step (probe, tracking start, tracking, holds, lock-out, end, mid-run
join) is :class:`core.session.ControllerSession`'s (docs/DESIGN.md, "One controller
step"). This node parses and gates the inputs (``nodes/inputs.py``: a bad message is
dropped, named, and marks its step's input bad), joins them by step (``core.join``:
lockstep the oldest complete step, realtime the newest), hands each to
:meth:`ControllerSession.decide` and publishes the answer: per measurement k one
``controller/status`` and, unless nothing is commanded, one ``command`` (dy [m]), both
stamped t_k, status first; ``controller/phase`` (latched) repeats it when the run state
(phase, or DONE / PROBE_FAILED / FAULT_REFUSED, and ``track_start``) changes, and at most
once per :data:`PHASE_PERIOD` while steps are answered. A measurement received twice gets
the cached answer again; no measurement for ``measurement_timeout`` [s] (steady clock):
HELD_STALE once, stamped with the step waited for, on ``controller/phase`` (realtime also
on ``controller/status``). Lockstep waits for a step's inputs however long, re-publishing
its last answer once per timeout for a restarted node that missed it. A restarted plant
at step 0 starts a new session; joining mid-run it takes the latched ``jacobian`` /
``stiffness`` until the first estimator status. ``exit_when_done``: ``nodes.run.EndOfRun``.
"""
from __future__ import annotations

import math
import time

from continuum_control import topics as topic_table
from continuum_control import wire
from continuum_control.core import gates, params
from continuum_control.core.hardware import STALE_KEY
from continuum_control.core.identity import NEW_RUN
from continuum_control.core.join import StepJoin
from continuum_control.core.session import (
    ControllerSession,
    ESTIMATE,
    Inputs,
    MEASUREMENT,
    OCCLUDED,
    REFERENCE,
)
from continuum_control.core.status import controller_health, StepCode
from continuum_control.nodes import inputs, protocol
from continuum_control.nodes.common import (
    BadInput,
    BadInputGuard,
    declare_table_params,
    run_node,
    stamp_from_step,
)
from continuum_control.nodes.config import ConfigReporter
from continuum_control.nodes.diagnostics import Diagnostics
from continuum_control.nodes.guard import log_lines
from continuum_control.nodes.identity import NodeIdentity
from continuum_control.nodes.inputs import Input, InputPort
from continuum_control.nodes.operator_services import OperatorServices
from continuum_control.nodes.run import EndOfRun, FAST_EXIT
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

#: the inputs of a step: measurement parts (required), reference and estimator status
INPUTS = {'tip': 0, 'joint_states': 0, 'reference': 0, ESTIMATE: 0}
#: the latched inputs, only until the first estimator status (joining a run in progress)
LATCHED_INPUTS = ('jacobian', 'stiffness')
#: wall time [s] between the end of the run and the exit (``exit_when_done``)
EXIT_GRACE = 1.0
#: the exit code of a run that failed (``exit_when_done``: PROBE_FAILED, FAULT_REFUSED)
EXIT_RUN_FAILED = 1
#: wall time [s] at most between two ``controller/phase`` of one run state (steps answered)
PHASE_PERIOD = 1.0
#: the codes that are a run state of their own on ``controller/phase``
_RUN_CODES = (StepCode.DONE, StepCode.PROBE_FAILED, StepCode.FAULT_REFUSED)


class ControllerNode(Node):
    """The controller node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.cfg = declare_table_params(self, params.CONTROLLER, on_change=self._on_params)
        self.end = EndOfRun(self, EXIT_GRACE, EXIT_RUN_FAILED)
        self.guard = BadInputGuard(self.get_logger())
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.rate = float(self.cfg['rate'])
        self.realtime = self.cfg['timing'] == 'realtime'
        self.n, self.m, self.names = self.cfg.n_act, self.cfg.m, self.cfg.actuator_names
        self.pub_status = protocol.publisher(self, 'controller/status')
        self.pub_phase = protocol.publisher(self, 'controller/phase')
        self.pub_cmd = protocol.publisher(self, 'command')
        self.ident = NodeIdentity(self, params.CONTROLLER, None, self.guard,
                                  topic_table.SUBSCRIPTIONS['controller'],
                                  lockstep=not self.realtime, on_plant=self._on_plant,
                                  layout=self.cfg)
        self.reporter = ConfigReporter(self, params.CONTROLLER, self.cfg,
                                       self.ident.report_keys)
        self._reset_run()
        self.port = InputPort(self.guard, self.ident, self.rate, self._inputs(),
                              last=lambda: self.last_k, join=lambda: self.join,
                              advance=self._try)
        subs = self.port.subscribe(lambda t, cb: protocol.subscription(self, t, cb))
        # latched J / K: only for joining a run in progress; dropped at the first status
        self.latched_subs = [subs.pop(t) for t in LATCHED_INPUTS]
        self.subs = list(subs.values())
        self.timer = self.create_timer(min(0.05, self.session.timeout / 10.0),
                                       self._on_timer, clock=self.steady)
        # the operator: ~/enable, ~/hold, ~/resume (std_srvs/Trigger; the session decides)
        self.operator = OperatorServices(self, lambda: self.session)
        self.last_status = None
        self.diagnostics = Diagnostics(self, lambda: controller_health(
            self.last_status, time.monotonic() - self.last_meas_time, self.session.timeout,
            self.session.late_cycles))
        self.get_logger().info(
            f'controller {self.cfg["timing"]} at {self.rate:g} Hz: '
            f'{"probe" if self.cfg["jacobian_init"] == "probe" else "surrogate Jacobian"}, '
            f'then {self.session.n_track} tracking steps on the {self.session.path.shape}')

    def _reset_run(self) -> None:
        before = getattr(self, 'session', None)
        self.session = ControllerSession(self.cfg, self.m, self.guard.rejections,
                                         protocol.ControllerStatus, time.monotonic())
        if before is not None:   # a new run of the plant: the operator's word stands
            self.session.enabled = before.enabled
            self.session.operator_hold = before.operator_hold
        # inputs by step until answered (tip, joint_states, reference, estimator status)
        self.join = StepJoin(INPUTS, required=MEASUREMENT)
        self.cache: tuple | None = None   # (status msg, command msg or None) of last_k
        self.remind_time = -math.inf      # (monotonic) the last answer re-published
        self.stale, self.stale_why = False, ''
        self.last_tip_time = time.monotonic()
        self.last_meas_time = time.monotonic()
        self.phase_key: tuple | None = None   # the run state last on controller/phase
        self.phase_time = -PHASE_PERIOD       # (monotonic) when
        self.tip_gate = gates.TipJumpGate(self.session.bounds.tip_jump)

    @property
    def last_k(self) -> int:   # the last measurement answered (-1: none)
        return self.join.last

    def _on_plant(self, event: str, start: int) -> None:
        if event == NEW_RUN:
            self.get_logger().warning(f'the plant restarted from home after step '
                                      f'{self.last_k}: starting a new run')
            self._reset_run()

    def _on_params(self, cfg) -> None:
        self.session.configure(cfg)
        self.tip_gate.jump = self.session.bounds.tip_jump

    def _inputs(self) -> tuple[Input, ...]:
        """
        Return the inputs (``nodes/inputs.py``).

        A message that does not parse or that a gate refuses marks its step's input bad
        (``mark_bad``), unless a good value is there.
        """
        m, n, b = self.m, self.n, lambda: self.session.bounds
        frame = self.cfg['task_frame']   # read-only: a point in another frame is refused
        return (
            Input('tip', lambda msg: protocol.parse_point(msg, 'tip', m, frame),
                  gates=lambda k, x: (gates.check_tip(x, b()), self.tip_gate.check(k, x)),
                  order=inputs.MEASUREMENT, take=self._take_tip, join='tip',
                  joined=lambda k, x: self.tip_gate.accept(k, x), mark_bad=True),
            Input('joint_states', lambda msg: protocol.parse_joint_states(msg, n),
                  gates=lambda k, jm: (gates.check_tensions(jm.tau, b()),
                                       gates.check_positions(jm.y, self.cfg.y0, b())),
                  order=inputs.MEASUREMENT, take=self._measured, join='joint_states',
                  mark_bad=True, skip_answered=True),
            Input('reference', lambda msg: protocol.parse_point(msg, 'reference', m, frame),
                  gates=lambda k, x_d: gates.check_reference(x_d, b()),
                  order=inputs.PER_STEP, join='reference', mark_bad=True),
            Input(ESTIMATE, lambda msg: protocol.parse_estimator_status(msg, m, n),
                  order=inputs.STATUS, owner=params.ESTIMATOR, take=self._take_estimate,
                  join=ESTIMATE, mark_bad=True),
            *(Input(t, lambda msg, t=t, shape=shape: protocol.parse_matrix(msg, shape, t),
                    step=inputs.NO_STEP, gates=lambda k, M, check=check: check(M, b()),
                    order=inputs.LATCHED, take=lambda k, M, t=t: self.session.take_latched(
                        **{t: M}, now=time.monotonic()))
              for t, shape, check in (('jacobian', (m, n), gates.check_jacobian),
                                      ('stiffness', (n, n), gates.check_stiffness))),
        )

    def _measured(self, k: int, value):
        """Take a measurement part that came in order: the measurements are not stale."""
        self.last_meas_time = time.monotonic()
        return value

    def _take_tip(self, k: int, x):
        """Take a tip that came in order; a re-published one is answered again from the cache."""
        self.last_tip_time = time.monotonic()
        self._measured(k, x)
        if self.stale:
            self.stale = False
            self.get_logger().info(f'measurements are back (step {k}): resuming')
        if k == self.last_k and self.cache is not None:
            self._answer_again()   # a re-published measurement: answer again
            return None
        return x   # joined (a good value replaces a dropped one)

    def _gone(self) -> frozenset:
        """Return the waited-for inputs (reference, estimator status) nobody publishes now."""
        return frozenset(t for t in (REFERENCE, ESTIMATE) if self.count_publishers(t) == 0)

    def _answer_again(self) -> None:
        """Re-publish the last answer (status, then its command)."""
        status, cmd = self.cache
        self.pub_status.publish(status)
        if cmd is not None:
            self.pub_cmd.publish(cmd)

    def _take_estimate(self, k: int, st) -> None:
        """
        Take an estimator status of this run.

        The session gates it (a refused J / K is counted; a good status of the step stands) and the
        latched inputs are dropped; lockstep it is joined, realtime taken at once.
        """
        gated, refused, log = self.session.gate_estimate(k, st)
        log_lines(self.get_logger(), log)
        for s in self.latched_subs:
            self.destroy_subscription(s)
        self.latched_subs = []
        if refused is not None:
            self.guard.reject(ESTIMATE, refused)
            if self.join.has(ESTIMATE, k):
                return None   # a good status of this step stands
        if self.realtime:
            self.session.take_estimate(k, gated, time.monotonic())
        else:
            self.join.put(ESTIMATE, k, gated)
        self._try()
        return None

    def _probe_report(self) -> tuple | None:
        """
        Return (sigma_tau, deadband) of the estimator's latched report.

        None: no report; None each when not in it, or malformed: dropped, named.
        """
        report = self.ident.reports.get(params.ESTIMATOR)
        try:
            return None if report is None else wire.parse_probe_report(report, self.n)
        except BadInput as e:
            self.guard.drop('jacobian_estimator/config', str(e))
            return None, None

    def _try(self) -> None:
        """Hand the step to answer to the session, and answer it unless it waits."""
        k = self._next_step()
        if k is None:
            return
        now, j = time.monotonic(), self.join
        waited = now - j.first_seen(k, now)
        d = self.session.decide(Inputs(
            k, j.get('tip', k), j.get('joint_states', k), j.get('reference', k),
            j.get(ESTIMATE, k), j.bad_at(k), waited, now,
            self._probe_report() if self.session.wants_report else None,
            self._gone() if waited >= self.session.timeout else frozenset()))
        log_lines(self.get_logger(), d.log)
        if d.pause:   # lockstep, the operator holds: say why, do not answer (plant waits)
            self._pause(k, d.status)
        elif not d.waiting:
            self._answer(k, d)
        elif d.remind and self.cache is not None and \
                now - self.remind_time >= self.session.timeout:
            # lockstep waits for a node past the timeout: a restarted one (the estimator)
            # missed the answer it needs (the status and command of step k-1)
            self.remind_time = now
            self._answer_again()

    def _next_step(self) -> int | None:
        """
        Return the step to answer: lockstep the oldest complete one, realtime the newest.

        Realtime skips the older ones; steps the tracker did not see get their tip OCCLUDED first.
        """
        if self.session.tracker_lost(time.monotonic() - self.last_tip_time):
            self.join.fill('tip', OCCLUDED, where='joint_states')
        pending = self.join.complete()
        if not pending or not self.realtime:
            return pending[0] if pending else None
        for s in pending[:-1]:   # a newer measurement came first
            self.session.skipped()
            self.join.drop(s)
        return pending[-1]

    def _pause(self, k: int, st) -> None:
        """
        Publish the status of step k, which the operator holds (lockstep), on the run state only.

        The status (if any) goes on ``controller/phase`` only; ``controller/status`` is the step's
        answer, which the estimator pairs, and comes once the operator lets the run go on.
        """
        if st is None:
            return
        self.last_status = st
        self._sign(st)
        self.pub_phase.publish(st.to_msg(stamp_from_step(k, self.rate), self.m, self.n))
        self.phase_key, self.phase_time = None, time.monotonic()

    def _answer(self, k: int, d) -> None:
        """
        Publish the session's answer to step k.

        Its status goes out first (also on ``controller/phase`` when due), then the command if any;
        the inputs up to k are forgotten.
        """
        st = d.status
        self.last_status = st
        stamp = stamp_from_step(k, self.rate)
        self._sign(st)
        status = st.to_msg(stamp, self.m, self.n)
        self.pub_status.publish(status)
        self._phase(st, status)
        cmd = None
        if d.dy is not None:
            cmd = protocol.command_msg(stamp, d.dy, self.names)
            self.pub_cmd.publish(cmd)
        self.cache = (status, cmd) if d.resend else None
        self.join.done(k)
        if d.end is not None:
            if not d.end.failed:
                self.get_logger().info(f'done at step {k}' + (
                    f': exiting in {EXIT_GRACE:g} s' if self.end.enabled else ''))
            self.end.schedule(d.end.reason if d.end.failed else None)

    def _phase(self, st: protocol.ControllerStatus, status) -> None:
        """
        Publish ``status`` (the message of ``st``) on ``controller/phase`` when it is due.

        It is due when the run state changed, or :data:`PHASE_PERIOD` after the last one.
        """
        key = (st.code if st.code in _RUN_CODES else st.phase, st.track_start)
        now = time.monotonic()
        if key != self.phase_key or now - self.phase_time >= PHASE_PERIOD:
            self.phase_key, self.phase_time = key, now
            self.pub_phase.publish(status)

    def _sign(self, st: protocol.ControllerStatus) -> None:
        """Set the identity keys of a status: this run, this process, the intruders seen."""
        st.run_id, st.instance = self.ident.run_id, self.ident.instance
        st.intruders = self.ident.intruder_text

    def _on_timer(self) -> None:
        if self.join.complete():
            self._try()
            return
        now, s = time.monotonic(), self.session
        # what the plant says is missing (a robot's stale sensors): said when it changes
        why = str(self.ident.reports.get(params.PLANT, {}).get(STALE_KEY, ''))
        if (s.started and not s.finished and (not self.stale or why != self.stale_why)
                and now - self.last_meas_time > s.timeout):
            self.stale, self.stale_why = True, why
            k = self.last_k + 1   # stamped with the step it waits for
            st = s.stale(k, now - self.last_meas_time, now, why)
            self.get_logger().warning(st.reason)
            self._sign(st)
            msg = st.to_msg(stamp_from_step(k, self.rate), self.m, self.n)
            # a run state; realtime also a step's answer (the core held). Lockstep not: the
            # estimator would take it as the answer to step k, still to come
            if self.realtime:
                self.pub_status.publish(msg)
            self.phase_key, self.phase_time = None, time.monotonic()
            self.pub_phase.publish(msg)


def main(args=None):
    run_node(ControllerNode, args, exit_within=FAST_EXIT)


if __name__ == '__main__':
    main()
