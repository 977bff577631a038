"""The controller as a node: the core ``Probe`` then ``ControllerCore`` behind the protocol.

For every measurement k (``tip`` + ``joint_states``, stamp t_k) it publishes one
``controller/status`` (stamp t_k; keys in ``nodes/protocol.py``) and, unless it stops
commanding, one ``command`` (increment dy [m], stamp t_k), status first.

Run state (``controller/phase``, latched): the same status message again, but only when
the run state changes, that is (phase, or the code DONE / PROBE_FAILED, and
``track_start``): the first answer of a run (phase probe, or track with the surrogate),
the probe complete (the status with J0 and ``track_start``), tracking (or the start
learned by a restarted controller), done (the first DONE), a failed probe; and, while
steps are answered, at most once per :data:`PHASE_PERIOD` of wall time (the current step
and ``late_cycles``: progress, and a stall shows as silence). The plant (done), the
trajectory (``track_start``) and the bringup's observer read only this topic: a rare
event no longer costs them a reception every step, and a late joiner (latched, depth 1)
gets the whole state known from the last one. A stalled graph answers nothing, so nothing
is published (the per-step ``HELD_STALE`` of the timer is on ``controller/status`` only).

- Probe (``jacobian_init = probe``, from measurement 0 until the probe says it is done):
  ``Probe.command(x, tau)``, every move recorded in the core (``ControllerCore.record``).
  The probe's length depends on what it measures (noise, delay, dead band), so the first
  tracking step is announced, not computed: the status of the step k the probe completes
  carries J0, K0 and the probe report (``delay``, ``sigma_x``, ``sigma_tau``,
  ``deadband``), the core takes ``set_probe(delay, sigma_tau, K_probe, K_used)``, and
  ``track_start`` = k + 1 is on that status and every later one. ``jacobian_init = surrogate``:
  ``track_start`` = 0. A failed probe (a tension out of bounds) returns home, says why
  (PROBE_FAILED) and stops commanding.
- Tracking (lockstep): waits for ``reference`` k and ``jacobian_estimator/status`` k, then
  ``ControllerCore.step(x, x_d, tau, y, J, K)`` with J (and, with ``estimate_stiffness``,
  K; otherwise diag(stiffness)) parsed exactly from that status. Realtime: uses the latest
  J it has and does not wait for the estimator.
- Past the last tracking step (``track_start + core.loop.tracking_steps``): one status
  DONE (phase done) per measurement, no command, and one log line ``done at step N``.
  With ``exit_when_done`` (a start-up parameter outside the table, false by default; the
  launch file sets it) the node then ends: :data:`EXIT_GRACE` seconds after the first
  DONE (so the status reaches the recorder) it shuts its context down and its spin
  returns (exit code 0; the launch file's handler on that exit ends the launch). A run
  that failed (PROBE_FAILED, FAULT_REFUSED: the controller holds for good) ends the node
  the same way but with exit code :data:`EXIT_RUN_FAILED` and ``fatal: <reason>`` on
  stderr, so the launch ends with that reason instead of waiting for ever.

Safety:

- a message with NaN / inf / a wrong size is dropped with a throttled warning naming its
  topic; a measurement, reference or estimator status of the current step that was
  dropped makes the controller hold that step (dy = 0, HELD_BAD_INPUT);
- plausibility gates (``core/gates.py``): a tip outside the workspace or further from the
  last accepted one than ``tip_jump_max`` per step, tensions outside the sensor range,
  positions beyond the workspace bound and a reference outside the workspace are dropped
  like NaN (unless a good value of the same step is already there, which stands); an
  estimator status whose J (or K, with ``estimate_stiffness``) fails its gates (gain,
  condition number, positive stiffness diagonal, within ``model_scale_factor`` of the
  probed J0 / K0) is used without its J / K: the step goes on with the last good one.
  Each rejection is counted per gate on every later status (``rejected``,
  ``rejected_last``), as are OSQP's resets (``qp_resets``);
- no usable measurement (refused by a gate, or NaN) for ``measurement_timeout x rate``
  consecutive steps (``gates.RefusalStreak``: a plant out of the gates' range, which a
  hold leaves there): FAULT_REFUSED (phase hold, on ``controller/phase`` at once; the
  reason names topic, gate, value and steps), one error line, and no command from then
  on (hold for good: the run failed);
- no measurement for ``measurement_timeout`` [s] (steady wall clock) while nothing is
  pending: it stops commanding and publishes HELD_STALE (phase hold) once, stamped with
  the step it waits for; it answers again when measurements return;
- no estimator status for the current step within ``measurement_timeout``: it proceeds
  with the last J it has, reports its age (``jacobian_age_steps``, ``jacobian_age_s``,
  WARN past ``jacobian_max_age``) and stops waiting for the estimator until its statuses
  come back;
- no reference within ``measurement_timeout``: it holds (dy = 0, HELD_STALE, reason says
  so);
- a measurement received twice re-sends the cached answer (status, command).

Restarted mid-run (first measurement k > 0, ``jacobian_init = probe``): it cannot see its
own earlier statuses, so it takes ``track_start`` (and the delay) from the estimator's
status, which echoes them. A reference for step k also says that k is a tracking step
(the trajectory publishes none during the probe); with a reference but no estimator status
the end of the run is taken from the nominal probe length (``probe_step_count``) until an
estimator status gives ``track_start``. Tracking: it takes J/K from the estimator status
(or the latched ``jacobian``/``stiffness`` topics), restores the previous increment from
``joint_states`` velocity and carries on (OSQP starts cold and the increments in flight
are not known, so the answers are close to, not bit-identical with, an uninterrupted
run). Neither (an estimator status without ``track_start``, or nothing within
``measurement_timeout``): it joined during the probe, which cannot resume; it reports
PROBE_FAILED and stops commanding. A restarted plant is announced (a new instance in its
``plant/config`` report, ``nodes/identity.py``): with start_step 0 it starts a new run,
with start_step k > 0 the run carries on; a measurement stamped 0 after a later one is
only an implausible stamp (dropped). Statuses of the estimator are taken only from the
estimator of this run (``run_id``, its announced ``instance``), measurements only in
stamp order (``core/identity.py``); other publishers on the inputs are named
(``intruders``).

``late_cycles`` counts cycles in which the plant did not apply this controller's answer to
the previous measurement (realtime: the answer missed the plant's tick), plus
measurements never answered because a newer one came first.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from continuum_control.core import gates, params
from continuum_control.core.controller import ControllerCore, StepResult
from continuum_control.core.join import StepJoin
from continuum_control.core.loop import reference_at, tracking_steps
from continuum_control.core.paths import path_for
from continuum_control.core.probe import Probe, probe_step_count, surrogate_jacobian
from continuum_control.core.status import StepCode
from continuum_control.nodes import protocol
from continuum_control import topics as topic_table, wire
from continuum_control.core.identity import NEW_RUN
from continuum_control.nodes.config import ConfigReporter
from continuum_control.nodes.identity import NodeIdentity
from continuum_control.nodes.common import (
    BadInput, BadInputGuard, declare_table_params, run_node, stamp_from_step)
from continuum_control.nodes.run import FAST_EXIT, FatalNodeError

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

#: the inputs of a step: measurement parts (required), reference and estimator status
INPUTS = {'tip': 0, 'joint_states': 0, 'reference': 0, 'jacobian_estimator/status': 0}
MEASUREMENT = ('tip', 'joint_states')
#: tolerance [m] when comparing the increment the plant applied with the one commanded
APPLIED_ATOL = 1e-12
#: wall time [s] between the first DONE status and the exit (``exit_when_done``)
EXIT_GRACE = 1.0
#: the exit code of a run that failed (``exit_when_done``: PROBE_FAILED, FAULT_REFUSED)
EXIT_RUN_FAILED = 1
#: joining mid-run: wait this long [s] for the estimator's latched report (probe report)
REPORT_WAIT = 2.0
#: wall time [s] between two ``controller/phase`` messages of an unchanged run state (at
#: most; only when a step is answered)
PHASE_PERIOD = 1.0


class ControllerNode(Node):
    """The controller node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.cfg = declare_table_params(self, params.CONTROLLER, on_change=self._on_params)
        self.declare_parameter('exit_when_done', False, ParameterDescriptor(
            type=ParameterType.PARAMETER_BOOL, read_only=True,
            description='start-up only: end the node (exit code 0) once the path is done'))
        self.exit_when_done = bool(self.get_parameter('exit_when_done').value)
        self._exit_timer = None
        self.exit_requested = False
        self._exit_failure: str | None = None   # the reason a failed run ends the node
        self.guard = BadInputGuard(self.get_logger())
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.rate = float(self.cfg['rate'])
        self.realtime = self.cfg['timing'] == 'realtime'
        self.n = self.cfg.n_act
        self.m = self.cfg.m
        self.names = self.cfg.actuator_names
        self.timeout = float(self.cfg['measurement_timeout'])
        self.max_age = float(self.cfg['jacobian_max_age'])
        self.estimate_stiffness = bool(self.cfg['estimate_stiffness'])
        self.K_fixed = np.diag(self.cfg.arr('stiffness'))
        self.path = path_for(self.cfg)
        self.n_track = tracking_steps(self.cfg, self.path)
        self.bounds = gates.Bounds.from_cfg(self.cfg)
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
        self.subs = [
            protocol.subscription(self, 'tip', self._on_tip),
            protocol.subscription(self, 'joint_states', self._on_joints),
            protocol.subscription(self, 'reference', self._on_reference),
            protocol.subscription(self, 'jacobian_estimator/status', self._on_est_status),
        ]
        # latched J / K: only for joining a run in progress; dropped at the first status
        self.latched_subs = [
            protocol.subscription(self, 'jacobian', self._on_latched_J),
            protocol.subscription(self, 'stiffness', self._on_latched_K),
        ]
        self.timer = self.create_timer(min(0.05, self.timeout / 10.0), self._on_timer,
                                       clock=self.steady)
        self.get_logger().info(
            f'controller {self.cfg["timing"]} at {self.rate:g} Hz: '
            f'{"probe" if self.cfg["jacobian_init"] == "probe" else "surrogate Jacobian"}, '
            f'then {self.n_track} tracking steps on the {self.path.shape}')

    # ------------------------------------------------------------------ state
    def _reset_run(self) -> None:
        self.core = ControllerCore(self.cfg, self.m)
        self.probe: Probe | None = None
        # inputs by step until answered (tip, joint_states, reference, estimator status)
        self.join = StepJoin(INPUTS, required=MEASUREMENT)
        self.started = False
        self.cache: tuple | None = None   # (status msg, command msg or None) of last_k
        self.sent: dict[int, np.ndarray] = {}   # dy commanded per step (recent)
        self.counted: set[int] = set()          # steps already checked for lateness
        self.J: np.ndarray | None = None
        self.K: np.ndarray | None = None
        self.J_step = -1              # step of the estimator status J came from
        self.J_time = 0.0             # monotonic time it arrived
        self.est_alive = True
        self.stale = False
        self.finished = False         # done or probe failed: no more commands
        self.done_logged = False      # 'done at step N' said (once a run)
        self.fail_reason = ''
        # consecutive steps without a usable measurement: a lock-out ends the run
        self.streak = gates.RefusalStreak(gates.lockout_steps(self.cfg))
        self.faulted = False          # FAULT_REFUSED: holding for good
        self.last_meas_time = time.monotonic()
        self.late_cycles = 0
        self.answered = 0
        self.phase_key: tuple | None = None   # the run state last on controller/phase
        self.phase_time = -PHASE_PERIOD       # (monotonic) when
        # first tracking step: 0 with the surrogate, announced by the probe otherwise
        self.track_start: int | None = None
        self.joined_tracking = False   # joined mid-run on a reference, track_start unknown
        self.est_track_start: int | None = None   # echoed by the estimator (for a restart)
        self.est_delay: int | None = None
        self.tip_gate = gates.TipJumpGate(self.bounds.tip_jump)
        self.J0: np.ndarray | None = None   # the gates' reference: probed (or first) J, K
        self.K0: np.ndarray | None = None
        if self.cfg['jacobian_init'] == 'surrogate':
            self.track_start = 0
            J0, K0 = surrogate_jacobian(self.cfg)
            self._take_J(J0, K0, 0)

    @property
    def last_k(self) -> int:
        """The last measurement answered (-1: none)."""
        return self.join.last

    @property
    def N(self) -> int | None:
        """Steps of the whole run (probe + tracking); None while not known."""
        if self.track_start is not None:
            return self.track_start + self.n_track
        if self.joined_tracking:
            return probe_step_count(self.cfg) + self.n_track
        return None

    def _on_plant(self, event: str, start: int) -> None:
        if event == NEW_RUN:
            self.get_logger().warning(f'the plant restarted from home after step '
                                      f'{self.last_k}: starting a new run')
            self._reset_run()

    def _on_params(self, cfg) -> None:
        self.bounds = gates.Bounds.from_cfg(cfg)
        self.tip_gate.jump = self.bounds.tip_jump
        self.core.configure(cfg)
        self.timeout = float(cfg['measurement_timeout'])
        self.streak.limit = gates.lockout_steps(cfg)
        self.max_age = float(cfg['jacobian_max_age'])

    def _take_J(self, J: np.ndarray, K: np.ndarray | None, step: int | None) -> None:
        """Use J (and K) from now on; ``step``: the step of the status it came with (None:
        unknown, a latched message)."""
        self.J = J
        if K is not None:
            self.K = K
        if self.J0 is None:
            self.J0 = np.asarray(J, dtype=float).copy()
        if self.K0 is None and K is not None:
            self.K0 = np.asarray(K, dtype=float).copy()
        self.J_step = step
        self.J_time = time.monotonic()

    # ------------------------------------------------------------------ input
    def _step_of(self, msg, topic: str) -> int | None:
        return self.ident.step_of(topic, msg, self.rate, self.last_k)

    def _mark_bad(self, msg, topic: str, reason: str) -> None:
        self.guard.drop(topic, reason)
        try:
            k = int(round(protocol.ns_of(msg) * self.rate / 1e9))
        except (AttributeError, TypeError, ValueError):
            return
        if self.join.mark_bad(topic, k, reason):
            self._try()

    def _gate(self, msg, topic: str, k: int, check) -> bool:
        """Run ``check()`` (a gate of ``core/gates.py``); on :class:`gates.Implausible` the
        message is dropped (counted per gate, throttled warning) and, unless a good value
        of step ``k`` is there already, step ``k``'s input marked bad. True when passed."""
        try:
            check()
            return True
        except gates.Implausible as e:
            self.guard.reject(topic, e)
            if not self.join.has(topic, k) and self.join.mark_bad(
                    topic, k, f'implausible {e}'):
                self._try()
            return False

    def _gate_model(self, st):
        """The estimator status ``st`` with its J (and K) removed when they fail the gates
        (counted): the step then goes on with the last good J / K."""
        topic = 'jacobian_estimator/status'
        if st.J is None:
            return st
        try:
            gates.check_jacobian(st.J, self.bounds, self.J0)
            if self.estimate_stiffness and st.K is not None:
                gates.check_stiffness(st.K, self.bounds, self.K0)
        except gates.Implausible as e:
            self.guard.reject(topic, e)
            return replace(st, J=None, K=None)
        return st

    def _on_tip(self, msg) -> None:
        try:
            x = protocol.parse_point(msg, 'tip', self.m)
        except BadInput as e:
            self._mark_bad(msg, 'tip', str(e))
            return
        k = self._step_of(msg, 'tip')
        if k is None:
            return
        b = self.bounds
        if not self._gate(msg, 'tip', k,
                          lambda: (gates.check_tip(x, b), self.tip_gate.check(k, x))):
            return
        if not self.ident.measurement_ok('tip', k, x):
            return
        self.last_meas_time = time.monotonic()
        if self.stale:
            self.stale = False
            self.get_logger().info(f'measurements are back (step {k}): resuming')
        if k == self.last_k and self.cache is not None:
            status, cmd = self.cache  # a re-published measurement: answer again
            self.pub_status.publish(status)
            if cmd is not None:
                self.pub_cmd.publish(cmd)
            return
        if self.join.put('tip', k, x):   # (a good value replaces a dropped one)
            self.tip_gate.accept(k, x)
            self._try()

    def _on_joints(self, msg) -> None:
        try:
            jm = protocol.parse_joint_states(msg, self.n)
        except BadInput as e:
            self._mark_bad(msg, 'joint_states', str(e))
            return
        k = self._step_of(msg, 'joint_states')
        if k is None:
            return
        if self.join.accepts('joint_states', k):
            if not self._gate(msg, 'joint_states', k, lambda: (
                    gates.check_tensions(jm.tau, self.bounds),
                    gates.check_positions(jm.y, self.cfg.y0, self.bounds))):
                return
            if not self.ident.measurement_ok('joint_states', k, jm):
                return
            self.last_meas_time = time.monotonic()
            self.join.put('joint_states', k, jm)
            self._try()

    def _on_reference(self, msg) -> None:
        try:
            x_d = protocol.parse_point(msg, 'reference', self.m)
        except BadInput as e:
            self._mark_bad(msg, 'reference', str(e))
            return
        k = self._step_of(msg, 'reference')
        if k is None or not self._gate(msg, 'reference', k,
                                       lambda: gates.check_reference(x_d, self.bounds)):
            return
        if not self.ident.per_step_ok('reference', k, x_d):
            return
        if self.join.put('reference', k, x_d):
            self._try()

    def _on_est_status(self, msg) -> None:
        try:
            st = protocol.parse_estimator_status(msg, self.m, self.n)
        except BadInput as e:
            self._mark_bad(msg, 'jacobian_estimator/status', str(e))
            return
        k = self._step_of(msg, 'jacobian_estimator/status')
        if k is None or not self.ident.status_ok('jacobian_estimator/status',
                                                 params.ESTIMATOR, st, self.last_k):
            return
        if not self.est_alive:
            self.est_alive = True
            self.get_logger().info(f'estimator status is back (step {k})')
        if st.track_start is not None:
            self.est_track_start = st.track_start
            if st.delay is not None:
                self.est_delay = st.delay
        if self.latched_subs:
            for s in self.latched_subs:
                self.destroy_subscription(s)
            self.latched_subs = []
        gated = self._gate_model(st)
        if gated is not st:
            if self.join.has('jacobian_estimator/status', k):
                return   # a good status of this step stands
            st = gated
        if self.realtime:
            if st.J is not None and (self.J_step is None or k >= self.J_step):
                self._take_J(st.J, st.K, k)
        else:
            self.join.put('jacobian_estimator/status', k, st)
        self._try()

    def _on_latched_J(self, msg) -> None:
        J = self.guard.parse('jacobian', lambda: gates.check_jacobian(
            protocol.parse_matrix(msg, (self.m, self.n), 'jacobian'), self.bounds))
        if J is None:
            return
        if self.J is None:
            # a latched J has no stamp: its age counts from the next step answered
            self._take_J(J, None, None)

    def _on_latched_K(self, msg) -> None:
        K = self.guard.parse('stiffness', lambda: gates.check_stiffness(
            protocol.parse_matrix(msg, (self.n, self.n), 'stiffness'), self.bounds))
        if K is None:
            return
        if self.K is None:
            self.K = K

    # ------------------------------------------------------------------ stepping
    def _pending(self) -> list[int]:
        """Measurements (both parts there, good or bad) not answered yet, oldest first."""
        return self.join.complete()

    def _try(self, timed_out: bool = False) -> None:
        pending = self._pending()
        if not pending:
            return
        if self.realtime:
            k = pending[-1]
            for s in pending[:-1]:  # skipped: a newer measurement came first
                self.late_cycles += 1
                self.join.drop(s)
        else:
            k = pending[0]
        now = time.monotonic()
        since = self.join.first_seen(k, now)
        self._decide(k, timed_out or now - since >= self.timeout)

    def _decide(self, k: int, timed_out: bool) -> None:
        bad = self.join.bad_at(k)
        meas_bad = self.join.bad_at(k, MEASUREMENT)
        first = not self.started
        if first:
            self.started = True
            if k == 0 and self.cfg['jacobian_init'] == 'probe':
                self.probe = Probe(self.cfg)
        if self.faulted:   # say so once per measurement, no command
            self._answer(k, protocol.ControllerStatus(
                k, StepCode.FAULT_REFUSED, self.fail_reason, protocol.PHASE_HOLD,
                np.zeros(self.n), late_cycles=self.late_cycles), None, cache=False)
            return
        if meas_bad:
            if not self.finished and self.streak.refused(
                    k, '; '.join(f'{t}: {r}' for t, r in meas_bad.items())):
                self._fault(k)
            else:
                self._hold_bad(k, meas_bad, self._phase_now(k))
            return
        self.streak.accepted()
        x, jm = self.join.get('tip', k), self.join.get('joint_states', k)
        if k not in self.counted:
            self.counted.add(k)
            self._count_late(k, jm)
        if first and k > 0:
            self.core.dy_prev = jm.velocity / self.rate  # the increment applied last
        if self.track_start is None and self.probe is None and not self.finished:
            if not self._learn_track_start(k, timed_out):
                return
        N = self.N
        if N is not None and k >= N:
            self._answer(k, protocol.ControllerStatus(
                k, StepCode.DONE, f'path complete after {self.n_track} tracking steps',
                protocol.PHASE_DONE, np.zeros(self.n), late_cycles=self.late_cycles),
                None, cache=False)
            self.finished = True
            if not self.done_logged:
                self.done_logged = True
                self.get_logger().info(f'done at step {k}'
                                       + (f': exiting in {EXIT_GRACE:g} s'
                                          if self.exit_when_done else ''))
                self._schedule_exit()
            return
        if self.finished:  # the probe failed: say so once per measurement, no command
            self._answer(k, protocol.ControllerStatus(
                k, StepCode.PROBE_FAILED, self.fail_reason, protocol.PHASE_HOLD,
                np.zeros(self.n), late_cycles=self.late_cycles), None, cache=False)
            return
        if self.probe is not None and not self.probe.done:
            self._probe_step(k, x, jm)
            return
        self._track_step(k, x, jm, bad, timed_out)

    def _learn_track_start(self, k: int, timed_out: bool) -> bool:
        """Joined mid-run without its probe: find out whether step k is a tracking step.
        True: go on (``track_start`` or ``joined_tracking`` set, or the step answered
        PROBE_FAILED); False: wait for more input."""
        now = time.monotonic()
        waited = now - self.join.first_seen(k, now)
        if self.est_track_start is not None:
            # the probe's noise and dead band are in the estimator's latched report
            report = self.ident.reports.get(params.ESTIMATOR)
            if report is None and waited < REPORT_WAIT:
                return False
            sigma_tau, deadband = self._probe_report(report)
            self.track_start = self.est_track_start
            self.joined_tracking = False
            delay = self.est_delay if self.est_delay is not None else max(
                0, int(self.cfg['measurement_delay']))
            self.core.set_probe(delay, sigma_tau, deadband=deadband)
            self.get_logger().info(
                f'joined mid-run at step {k}: tracking started at step {self.track_start} '
                f'(from the estimator), delay {delay} steps'
                + ('' if deadband is None else f', dead band {deadband.tolist()} m')
                + ('' if sigma_tau is None else f', tension noise {sigma_tau.tolist()} N')
                + (' (no estimator report: without the probe\'s noise and dead band)'
                   if report is None else ''))
            return True
        if self.joined_tracking or self.join.has('reference', k):
            # joined on a reference: every later step tracks too (its reference may come
            # after the estimator's status of the step)
            if not self.joined_tracking:
                self.joined_tracking = True
                self.get_logger().warning(
                    f'joined mid-run at step {k}: a reference says it is a tracking step; '
                    'the first tracking step is not known yet (no estimator status): the end '
                    'of the run is the nominal one until the estimator says')
            return True
        # a restarted controller's subscriptions may match a few seconds late: wait
        # that long for a reference or the estimator's track_start before giving up
        if self.join.has('jacobian_estimator/status', k) or (timed_out and waited >= 5.0):
            self._fail(k, f'controller started at step {k}, during the probe: the probe '
                          'cannot resume; restart the run')
            return True
        return False

    def _probe_report(self, report) -> tuple:
        """(sigma_tau (n,) [N], deadband (n,) [m]) of the estimator's report (None each
        when not there; a malformed one is dropped, named)."""
        if report is None:
            return None, None
        try:
            return wire.parse_probe_report(report, self.n)
        except BadInput as e:
            self.guard.drop('jacobian_estimator/config', str(e))
            return None, None

    def _phase_now(self, k: int) -> str:
        if self.probe is not None and not self.probe.done:
            return protocol.PHASE_PROBE
        if self.track_start is None:
            return protocol.PHASE_TRACK if self.joined_tracking else protocol.PHASE_PROBE
        return protocol.PHASE_PROBE if k < self.track_start else protocol.PHASE_TRACK

    def _count_late(self, k: int, jm: protocol.JointMeasurement) -> None:
        """One more late cycle when the plant reports applying something other than our
        answer to measurement k-1 (called once per measurement, when answering it)."""
        want = self.sent.pop(k - 1, None)
        if want is not None:
            applied = (jm.velocity / self.rate).tolist()
            if max(abs(a - b) for a, b in zip(applied, want.tolist())) > APPLIED_ATOL:
                self.late_cycles += 1

    def _probe_step(self, k: int, x: np.ndarray, jm: protocol.JointMeasurement) -> None:
        t0 = time.perf_counter()
        probe = self.probe
        dy = probe.command(x, jm.tau)
        self.core.observe(jm.y, jm.tau)
        wall = time.perf_counter() - t0
        if probe.failed:
            self._fail(k, probe.reason, dy)
            return
        st = protocol.ControllerStatus(k, StepCode.PROBING, probe.reason, protocol.PHASE_PROBE,
                                       dy, wall_time=wall, late_cycles=self.late_cycles)
        if probe.done:
            try:   # what the probe measured must pass the gates it will be held to
                gates.check_jacobian(probe.J, self.bounds, what='the probed J0')
                if self.estimate_stiffness:
                    gates.check_stiffness(probe.K, self.bounds, what='the probed K0')
            except gates.Implausible as e:
                self.guard.rejections.add(e.gate, str(e), 'probe')
                self._fail(k, f'probe failed: it measured an implausible model ({e})', dy)
                return
            rep = probe.report
            st.J0, st.K0 = probe.J, probe.K
            st.delay, st.sigma_x, st.sigma_tau, st.deadband = (
                rep.delay, rep.sigma_x, rep.sigma_tau, rep.deadband)
            # the stiffness the QP will use: the probe's when K is estimated, else the
            # configured one (a large mismatch starts the trust factor, as in the loop)
            K_used = probe.K if self.estimate_stiffness else self.K_fixed
            self.core.set_probe(rep.delay, rep.sigma_tau, probe.K, K_used,
                                deadband=rep.deadband)
            self.core.set_tip_noise(rep.sigma_x)
            self.track_start = k + 1
            self._take_J(probe.J, probe.K, k)
            self.get_logger().info(
                f'probe complete at step {k} ({probe.steps_taken} steps, delay {rep.delay}, '
                f'dead band {rep.deadband.tolist()}): tracking from step {self.track_start}; '
                f'J0 = {probe.J.tolist()}')
        self._answer(k, st, dy)

    def _fail(self, k: int, reason: str, dy: np.ndarray | None = None) -> None:
        """PROBE_FAILED: send ``dy`` (the way home) if given, then stop commanding."""
        self.get_logger().error(reason)
        self.finished = True
        self.fail_reason = reason
        self._schedule_exit(reason)
        st = protocol.ControllerStatus(k, StepCode.PROBE_FAILED, reason,
                                       protocol.PHASE_HOLD if dy is None else
                                       protocol.PHASE_PROBE,
                                       np.zeros(self.n) if dy is None else dy,
                                       late_cycles=self.late_cycles)
        self._answer(k, st, dy)

    def _fault(self, k: int) -> None:
        """FAULT_REFUSED: no usable measurement for ``streak.limit`` steps (a gate refuses
        what the plant reads, the plant holds where it is): hold for good (nothing more
        commanded: moving blind on refused readings is not safe) and fail the run."""
        reason = self.streak.reason()
        self.get_logger().error(f'step {k}: {reason}')
        self.core.hold(StepCode.FAULT_REFUSED, reason)
        self.finished = self.faulted = True
        self.fail_reason = reason
        self._schedule_exit(reason)
        self._answer(k, protocol.ControllerStatus(
            k, StepCode.FAULT_REFUSED, reason, protocol.PHASE_HOLD, np.zeros(self.n),
            J=self.J, K=self._K(), late_cycles=self.late_cycles, **self._age(k)), None,
            cache=False)

    def _hold_bad(self, k: int, bad: dict[str, str], phase: str) -> None:
        why = '; '.join(f'{t}: {r}' for t, r in bad.items())
        if phase == protocol.PHASE_TRACK:
            self.core.hold(StepCode.HELD_BAD_INPUT, why)
        st = protocol.ControllerStatus(
            k, StepCode.HELD_BAD_INPUT, f'bad input dropped, holding: {why}', phase,
            np.zeros(self.n), J=self.J, K=self._K(), late_cycles=self.late_cycles,
            **self._age(k))
        self._answer(k, st, np.zeros(self.n))

    def _K(self) -> np.ndarray:
        if self.estimate_stiffness and self.K is not None:
            return self.K
        return self.K_fixed

    def _age(self, k: int) -> dict:
        if self.J is None:
            return {'jacobian_age_steps': -1, 'jacobian_age_s': float('nan')}
        age_s = time.monotonic() - self.J_time
        if self.J_step is None:
            self.J_step = k
        return {'jacobian_age_steps': k - self.J_step, 'jacobian_age_s': age_s,
                'jacobian_stale': age_s > self.max_age}

    def _track_step(self, k: int, x: np.ndarray, jm: protocol.JointMeasurement,
                    bad: dict[str, str], timed_out: bool) -> None:
        other_bad = {t: r for t, r in bad.items()
                     if t in ('reference', 'jacobian_estimator/status')}
        if other_bad:
            self._hold_bad(k, other_bad, protocol.PHASE_TRACK)
            return
        x_d = self.join.get('reference', k)
        if not self.realtime:
            est = self.join.get('jacobian_estimator/status', k)
            if est is not None:
                if est.J is not None:
                    self._take_J(est.J, est.K, k)
            elif self.est_alive:
                if not timed_out:
                    return  # wait for the estimator
                self.est_alive = False
                self.get_logger().warning(
                    f'no estimator status for step {k} within {self.timeout:g} s: '
                    f'proceeding with the Jacobian of step {self.J_step} and not waiting '
                    'for the estimator until it is back')
        if x_d is None:
            if not timed_out:
                return
            ref_expected = (reference_at(self.path, self.track_start, k)
                            if self.track_start is not None else self.path.points[0])
            self.core.hold(StepCode.HELD_STALE, 'no reference', jm.y)
            st = protocol.ControllerStatus(
                k, StepCode.HELD_STALE,
                f'no reference for step {k} within {self.timeout:g} s: holding'
                + ('' if ref_expected is not None else ' (no reference expected)'),
                protocol.PHASE_TRACK, np.zeros(self.n), J=self.J, K=self._K(),
                late_cycles=self.late_cycles, **self._age(k))
            self._answer(k, st, np.zeros(self.n))
            return
        age = self._age(k)
        if self.J is None:
            res = self.core.hold(StepCode.HELD_NO_JACOBIAN, 'no Jacobian yet: holding', jm.y)
            self._answer(k, protocol.ControllerStatus(
                k, res.code, res.reason, protocol.PHASE_TRACK, res.dy, dx_cmd=res.dx_cmd,
                K=self._K(), late_cycles=self.late_cycles, **age), res.dy)
            return
        K = self._K()
        t0 = time.perf_counter()
        res: StepResult = self.core.step(x, x_d, jm.tau, jm.y, self.J, K)
        wall = time.perf_counter() - t0
        reason = res.reason
        if age['jacobian_age_steps'] > 0:
            reason += (f' (Jacobian {age["jacobian_age_steps"]} steps, '
                       f'{age["jacobian_age_s"]:.3f} s old)')
        qp = res.qp
        st = protocol.ControllerStatus(
            k, res.code, reason, protocol.PHASE_TRACK, res.dy, dx_cmd=res.dx_cmd,
            tau_pred=None if qp is None else qp.tau_pred, J=self.J, K=K,
            solve_time=float('nan') if qp is None else qp.solve_time, wall_time=wall,
            iterations=0 if qp is None else qp.iterations, late_cycles=self.late_cycles,
            violation=float('nan') if qp is None else qp.violation,
            stiffness_factor=res.stiffness_factor,
            tension_margin=self.core.bounds.margin, **age)
        self._answer(k, st, res.dy)

    def _answer(self, k: int, st: protocol.ControllerStatus, dy: np.ndarray | None,
                cache: bool = True) -> None:
        """Publish status (then command) for step k; forget the inputs up to k."""
        stamp = stamp_from_step(k, self.rate)
        if st.track_start is None:
            st.track_start = self.track_start
        rej = self.guard.rejections
        if rej.total:
            st.rejected, st.rejected_last = rej.text(), rej.last
        st.qp_resets = self.core.qp.resets
        x_used, jm_used = self.join.get('tip', k), self.join.get('joint_states', k)
        if st.x_used is None and x_used is not None and jm_used is not None:
            st.x_used, st.tau_used = x_used, jm_used.tau   # what this step used (analysis)
        self._sign(st)
        status = st.to_msg(stamp, self.m, self.n)
        self.pub_status.publish(status)
        self._phase(st, status)
        cmd = None
        if dy is not None:
            cmd = protocol.command_msg(stamp, dy, self.names)
            self.pub_cmd.publish(cmd)
            self.sent[k] = np.asarray(dy, dtype=float)
        self.cache = (status, cmd) if cache else None
        self.join.done(k)
        self.answered += 1
        if len(self.sent) > 1:
            for s in [s for s in self.sent if s < k]:
                del self.sent[s]
        self.counted = {s for s in self.counted if s > k}

    def _phase(self, st: protocol.ControllerStatus, status) -> None:
        """Publish the status message ``status`` (of ``st``) on ``controller/phase`` when
        the run state changed, or :data:`PHASE_PERIOD` after the last one."""
        key = (st.code if st.code in (StepCode.DONE, StepCode.PROBE_FAILED,
                                      StepCode.FAULT_REFUSED) else st.phase,
               st.track_start)
        now = time.monotonic()
        if key != self.phase_key or now - self.phase_time >= PHASE_PERIOD:
            self.phase_key, self.phase_time = key, now
            self.pub_phase.publish(status)

    def _sign(self, st: protocol.ControllerStatus) -> None:
        """The identity keys of a status: this run, this process, the intruders seen."""
        st.run_id, st.instance = self.ident.run_id, self.ident.instance
        st.intruders = self.ident.intruder_text

    def _schedule_exit(self, failure: str | None = None) -> None:
        """``exit_when_done``: end the node :data:`EXIT_GRACE` s from now (the last status
        reaches the recorder first); ``failure``: the run failed for this reason."""
        if not self.exit_when_done or self._exit_timer is not None:
            return
        self._exit_failure = failure
        self._exit_timer = self.create_timer(EXIT_GRACE, self._exit, clock=self.steady)

    def _exit(self) -> None:
        """``exit_when_done``: end the spin (the context's shutdown), once; a failed run
        ends with :data:`EXIT_RUN_FAILED` and its reason (``FatalNodeError``)."""
        if self.exit_requested:
            return
        self.exit_requested = True
        self._exit_timer.cancel()
        if self._exit_failure is not None:
            raise FatalNodeError(f'the run failed: {self._exit_failure}', EXIT_RUN_FAILED)
        self.get_logger().info('path done: exiting (exit_when_done)')
        self.context.try_shutdown()

    # ------------------------------------------------------------------ timer
    def _on_timer(self) -> None:
        now = time.monotonic()
        if self._pending():
            self._try()
            return
        if (self.started and not self.finished and not self.stale
                and now - self.last_meas_time > self.timeout):
            self.stale = True
            self.core.hold(StepCode.HELD_STALE, 'stale')
            # stamped with the step it waits for: the answer to step last_k stays the
            # last word on t_last_k (a bag reader keeps the last status of a stamp)
            k = self.last_k + 1
            reason = (f'no measurement for {now - self.last_meas_time:.2f} s '
                      f'(> measurement_timeout {self.timeout:g} s) after step {self.last_k}: '
                      'not commanding until measurements return')
            self.get_logger().warning(reason)
            st = protocol.ControllerStatus(k, StepCode.HELD_STALE, reason, protocol.PHASE_HOLD,
                                           np.zeros(self.n), J=self.J, K=self._K(),
                                           late_cycles=self.late_cycles,
                                           track_start=self.track_start, **self._age(k))
            self._sign(st)
            self.pub_status.publish(st.to_msg(stamp_from_step(k, self.rate), self.m, self.n))


def main(args=None):
    run_node(ControllerNode, args, exit_within=FAST_EXIT)


if __name__ == '__main__':
    main()
