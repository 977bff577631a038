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
The Jacobian estimator as a node: a core ``ModelEstimator`` fed by the graph.

The decisions below (the initial J, the statuses taken, each step's update and the status
it says) are :class:`core.estimator_session.EstimatorSession`'s; this node gates the
measurements, joins the inputs by step, holds and resynchronises across lost steps, and
publishes.

Initial J (and K):

- ``jacobian_init = surrogate``: at start, ``core.probe.surrogate_jacobian(cfg)``;
- ``jacobian_init = probe``: the ``J0``/``K0`` carried by the controller's status of the
  step the probe completed, with the probe report: ``model.set_probe(delay, sigma_tau,
  deadband)`` first, then ``model.initialise(J0, K0)``. With the surrogate the delay is
  ``max(0, measurement_delay)``.

``track_start`` (the first tracking step, from the controller's statuses; 0 with the
surrogate) and the delay in use are echoed on every status once known, so that a
restarted controller can learn them.

``timing = lockstep``: for measurement k (``tip`` and ``joint_states`` with stamp t_k) it
needs, when k > 0, measurement k-1, ``command`` k-1 and ``controller/status`` k-1. Each is
buffered by stamp and steps are processed in stamp order whatever the arrival order. If
status k-1 carries J0 the model is initialised; if its phase is ``track`` the model is
updated with (dy_{k-1}, x_k - x_{k-1}, tau_k - tau_{k-1}). Then ``jacobian_estimator/status``
(stamp t_k, J and K exact) is published, and the latched ``jacobian`` / ``stiffness`` when
they changed, at most once per ``matrix_period`` of simulated time (the first at once; a
changed one is published once the period is over, so the latched one is at most that
stale; every revision is on the status, which the controller and the analysis use). A
measurement received twice re-publishes the cached status. If the graph moves on without
some input of step k-1 (a newer complete measurement arrives), step k is published without
an update.

Lost steps (lockstep): when no complete measurement of some steps ever comes (every input
of them lost: a DDS reader queue, ``state`` depth 100, that overflowed while the estimator
lagged the free-running probe; both measurements of a step dropped by the gates), the next
measurements are more than one step ahead of the stamp order. They (and the commands
ahead of them) are held, the newest :data:`HOLD_STEPS` steps; held inputs become usable
when the order reaches them (a late measurement of the step between), and once a held
step has both measurements the estimator re-synchronises on it: the steps still waiting
are published as the graph moved on, the held inputs older than it are dropped (counted,
named), step s is published without an update (``NO_PAIR``, or ``INITIALISED`` by the
controller status s-1) with the reason ``resynchronised at step s after step k ...``
(logged once per resync, counted in ``resyncs`` and in the node's report), and updates go
on from the pair (s, s+1). Per-topic delivery is in order, so once step s is complete the
steps before it cannot come any more; an uninterrupted run never resyncs.

Late inputs. Measurements (the plant's writers) and the command and controller status of
the step before (the controller's) reach the estimator over different DDS writers, in
either order; a step answered without its pair (a newer measurement came complete first)
makes the pair's late arrival a drop (counted, warned). During the probe (no model yet, or
not tracking) such a step makes no update either way: the late input changes nothing, so
it is neither counted nor warned about (one debug line), and a late controller status with
the probe's J0 still initialises the model.

``timing = realtime``: each measurement is paired with the previous one and the increment
the plant reports it applied (``joint_states`` velocity / rate); the latest controller
status says whether the loop is tracking.

Restarted mid-run (first measurement k > 0, no model): the model is initialised from the
J and K the controller used at step k-1 (its status), then runs on. The column norms W
are then those of that J, not of J0 (the one difference from an uninterrupted run).

Plausibility gates (``core/gates.py``, the same bounds as the controller's): a tip outside
the workspace or further from the last accepted one than ``tip_jump_max`` per step, and
tensions outside the sensor range, are dropped like NaN; a controller status whose J0 / K0
(or, when joining, J / K) fails its gates, or once initialised lies outside
``model_scale_factor`` of the J0 / K0 in use, is taken without them (no re-initialisation);
the model refuses its own implausible updates (``ModelEstimator``). Every status carries
the counts per gate (``rejected``, ``rejected_last``).
A restarted plant is announced (a new instance in its ``plant/config`` report,
``nodes/identity.py``): start_step 0 starts a new run, start_step k > 0 carries on; a
measurement stamped 0 after a later one is only an implausible stamp (dropped). Controller
statuses are taken only from the controller of this run (``run_id``, its announced
``instance``), and a J0 only once a run (a J0 after the model has its initial J, or with
the surrogate, is dropped); measurements only in stamp order (``core/identity.py``). The
value gates come first: an implausible measurement never takes its step's place in the
stamp order.
"""
from __future__ import annotations

import collections
import time

from continuum_control import topics as topic_table
from continuum_control import wire
from continuum_control.core import gates, params
from continuum_control.core.estimator_session import EstimatorAnswer, EstimatorSession
from continuum_control.core.identity import NEW_RUN
from continuum_control.core.join import StepJoin
from continuum_control.core.status import EstimatorCode
from continuum_control.nodes import inputs, protocol
from continuum_control.nodes.common import (
    BadInputGuard,
    declare_table_params,
    run_node,
    stamp_from_step,
)
from continuum_control.nodes.config import ConfigReporter
from continuum_control.nodes.diagnostics import Diagnostics, Level
from continuum_control.nodes.identity import NodeIdentity, same_values
from continuum_control.nodes.inputs import Input, InputPort
from continuum_control.nodes.run import FAST_EXIT
from continuum_control.nodes.statefile import NodeStateFile
import numpy as np
from rclpy.node import Node

#: the inputs of step k: measurement k (required), command and controller status k-1
INPUTS = {'tip': 0, 'joint_states': 0, 'command': 1, 'controller/status': 1}
MEASUREMENT = ('tip', 'joint_states')
PAIR = ('command', 'controller/status')
#: lockstep: complete measurements waiting for their pair before the estimator moves on
#: without it (the ``state`` reader queue's depth: older ones may have been lost)
PAIR_BACKLOG = topic_table.QOS_DEPTH[topic_table.STATE]
#: lockstep: the newest steps of inputs held while too far ahead of the stamp order
HOLD_STEPS = 4


class EstimatorNode(Node):
    """The jacobian_estimator node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('jacobian_estimator', **kwargs)
        self.cfg = declare_table_params(self, params.ESTIMATOR, on_change=self._on_params)
        self.guard = BadInputGuard(self.get_logger())
        self.bounds = gates.Bounds.from_cfg(self.cfg)
        self.rate = float(self.cfg['rate'])
        self.realtime = self.cfg['timing'] == 'realtime'
        self.n = self.cfg.n_act
        self.m = self.cfg.m
        #: the labels of J's rows and of J's and K's columns
        self.row_label = protocol.label(self.cfg.task_names)
        self.col_label = protocol.label(self.cfg.actuator_names)
        self._set_matrix_period(self.cfg)
        self.pub_status = protocol.publisher(self, 'jacobian_estimator/status')
        self.last_answer: tuple | None = None   # (monotonic time, step, code, reason)
        self.diagnostics = Diagnostics(self, self._diagnose)
        self.pub_J = protocol.publisher(self, 'jacobian')
        self.pub_K = protocol.publisher(self, 'stiffness')
        self.ident = NodeIdentity(self, params.ESTIMATOR, None, self.guard,
                                  topic_table.SUBSCRIPTIONS['jacobian_estimator'],
                                  lockstep=not self.realtime, on_plant=self._on_plant,
                                  layout=self.cfg)
        #: re-synchronisations after lost steps (lockstep), in the node's life
        self.resyncs = 0
        #: inputs of the probe that came after their step was answered (harmless: no update)
        self.late_in_probe = 0
        self.probe_keys: dict[str, str] = {}   # the probe report (wire.PROBE_REPORT_KEYS)
        self.reporter = ConfigReporter(self, params.ESTIMATOR, self.cfg, self._report_keys)
        self._reset_state()
        self._resume()
        self.port = InputPort(self.guard, self.ident, self.rate, self._inputs(),
                              last=lambda: self.last_k, join=lambda: self.join,
                              advance=self._process)
        self.subs = list(self.port.subscribe(
            lambda t, cb: protocol.subscription(self, t, cb)).values())
        self.get_logger().info(
            f'estimator ({self.cfg["jacobian_init"]} init, '
            f'{"J and K" if self.cfg["estimate_stiffness"] else "J"}), {self.cfg["timing"]}')

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        #: the decisions of the run (initial J, statuses taken, updates, the status said)
        self.session = EstimatorSession(self.cfg, self.guard.rejections)
        # inputs by step until step k (k-1 for command / controller status) is published
        self.join = StepJoin(INPUTS, required=MEASUREMENT)
        #: lockstep: the last steps whose command / controller status a step was paired
        #: with (the controller re-sends its last answer while it waits)
        self.paired: collections.deque = collections.deque(maxlen=4)
        self.cached = None
        self.processed = 0
        self._sent_J: tuple[int, np.ndarray] | None = None   # (step, J) last published
        self._sent_K: tuple[int, np.ndarray] | None = None
        self.tip_gate = gates.TipJumpGate(self.bounds.tip_jump)
        #: lockstep: inputs too far ahead, step -> topic -> (value, why), until a resync
        self.held: dict[int, dict[str, tuple]] = {}

    def _resume(self) -> None:
        """
        Declare ``state_file`` and continue from the state saved there, if any.

        ``state_file`` is start-up only, outside the table; the bringup sets it. The session is
        saved after every step answered; a restarted estimator continues from the state there (J,
        K, their covariances, the probe's noise, delay and band, the tracking start) and publishes
        its latched J and K at once, so that a controller restarted with it finds them (issue 22
        item 8).
        """
        self.state = NodeStateFile(self, self.cfg, 'the estimator state',
                                   'a restarted estimator keeps its J and K')
        if self.state.file is None:
            return
        got, why = self.state.load(
            lambda: EstimatorSession(self.cfg, self.guard.rejections))
        if got is None:
            self.get_logger().info(f'state_file: a new model ({why})')
            return
        k, self.session, _ = got
        J, K = self.session.model.J, self.session.model.K
        self.get_logger().warning(
            f'resuming with the model of step {k} from {self.state.path} (J revision '
            f'{self.session.model.revision}, tracking from step {self.session.track_start})')
        self._report_probe(*self.session.probe_report)
        if J is not None:
            self.pub_J.publish(protocol.matrix_msg(J, self.row_label, self.col_label))
            self._sent_J = (k, J)
            if K is not None:
                self.pub_K.publish(protocol.matrix_msg(K, self.col_label, self.col_label))
                self._sent_K = (k, K)

    def _save_state(self, k: int) -> None:
        self.state.save(k, self.session, None)

    def finalise(self) -> None:
        """Make the node's own work final before the DDS teardown (``run_node``); once."""
        state = getattr(self, 'state', None)
        if state is not None:
            state.close()

    def destroy_node(self):
        self.finalise()
        return super().destroy_node()

    @property
    def model(self):
        """The run's ``ModelEstimator`` (the session's)."""
        return self.session.model

    @property
    def track_start(self) -> int | None:
        return self.session.track_start

    @property
    def last_k(self) -> int:
        """The last measurement processed (-1: none)."""
        return self.join.last

    def _report_keys(self) -> dict:
        out = dict(self.ident.report_keys())
        if self.resyncs:
            out['resyncs'] = self.resyncs
        out.update(self.probe_keys)
        return out

    def _report_probe(self, sigma_tau, deadband) -> None:
        """
        Put the probe's tension noise and dead band in this node's latched report.

        The tension noise is (n,) [N] and the dead band (n,) [m], those known, under the keys
        ``wire.PROBE_REPORT_KEYS``. A controller that joins the run later takes them from it (its
        statuses stay as they were).
        """
        keys = wire.probe_report_values(sigma_tau, deadband)
        if keys != self.probe_keys:
            self.probe_keys = keys
            self.reporter.publish_if_changed()

    def _set_matrix_period(self, cfg) -> None:
        # matrix_period [s] of simulated time in steps (a small tolerance for the product)
        self.matrix_steps = float(cfg['matrix_period']) * self.rate - 1e-9

    def _on_params(self, cfg) -> None:
        self._set_matrix_period(cfg)
        self.bounds = gates.Bounds.from_cfg(cfg)
        self.tip_gate.jump = self.bounds.tip_jump
        self.session.configure(cfg)

    # ------------------------------------------------------------------ input
    def _inputs(self) -> tuple[Input, ...]:
        """
        Return the inputs (``nodes/inputs.py``).

        They are dropped when they do not parse or a gate refuses them (counted; a step waits for
        its inputs, it is not answered held); lockstep, the ones only too far ahead of the stamp
        order are held (:meth:`_hold`) and fed again by :meth:`_catch_up`.
        """
        m, n, b = self.m, self.n, lambda: self.bounds
        return (
            Input('tip', lambda msg: protocol.parse_point(msg, 'tip', m, self.cfg['task_frame']),
                  gates=lambda k, x: (gates.check_tip(x, b()), self.tip_gate.check(k, x)),
                  order=inputs.MEASUREMENT, hold=self._hold, take=self._take_tip,
                  join='tip', joined=lambda k, x: self.tip_gate.accept(k, x),
                  then=self._catch_up),
            Input('joint_states', lambda msg: protocol.parse_joint_states(msg, n),
                  gates=lambda k, jm: (gates.check_tensions(jm.tau, b()),
                                       gates.check_positions(jm.y, self.cfg.y0, b())),
                  order=inputs.MEASUREMENT, hold=self._hold, join='joint_states',
                  then=self._catch_up),
            Input('command', lambda msg: protocol.parse_command(msg, n),
                  order=inputs.PER_STEP, hold=self._hold, join='command',
                  late=lambda k, dy: self._too_late('command', k), then=self._catch_up),
            Input('controller/status',
                  lambda msg: protocol.parse_controller_status(msg, m, n),
                  order=inputs.STATUS, owner=params.CONTROLLER,
                  extra=lambda k, st: self.session.status_problem(st),
                  track_start=lambda: self.track_start, take=self._take_status,
                  join='controller/status', late=self._late_status),
        )

    def _take_tip(self, k: int, x: np.ndarray) -> np.ndarray | None:
        """Take a tip in order; a re-published measurement re-publishes the cached status."""
        if k == self.last_k and self.cached is not None:
            self.pub_status.publish(self.cached)  # a re-published measurement
            return None
        return x

    def _too_late(self, topic: str, k: int) -> None:
        """
        Drop input ``k`` of the pair (k, k+1) that came after step k+1 was answered without it.

        It came late because a newer measurement came first, or after a resync. In the probe (no
        model, or not tracking: step k+1 would have made no update with it) it is harmless: one
        debug line, not counted (module docstring, "Late inputs").
        """
        if k in self.paired:   # the controller re-sent the answer this step used
            return
        why = f'stamp of step {k}: step {k + 1} was answered without it (last {self.last_k})'
        if not self.session.model.ready or self.session.latest_phase != protocol.PHASE_TRACK:
            self.late_in_probe += 1
            self.get_logger().debug(f'{topic}: {why}; in the probe: no update lost')
            return
        self.guard.drop(topic, why)

    def _take_status(self, k: int, st):
        """
        Gate a controller status of this run (:meth:`_gate_model`) and give it to the session.

        Lockstep, it is also joined (realtime: only taken).
        """
        st = self._gate_model(st)
        if st is None:
            return None
        self.session.take_status(st)
        self._report_probe(*self.session.probe_report)
        return None if self.realtime else st

    def _late_status(self, k: int, st) -> None:
        if st.J0 is not None:   # the probe's result counts, late or not
            self.session.init_note = (self.session.init_from_status(st)
                                      or self.session.init_note)
        self._too_late('controller/status', k)

    def _gate_model(self, st):
        """
        Return ``st`` without its J0 / K0 (and J / K) when they fail the gates (counted).

        None when a good status of this step is there already (it stands).
        """
        topic = 'controller/status'
        gated, refused = self.session.gate_status(st)
        if refused is None:
            return st
        self.guard.reject(topic, refused)
        return None if self.join.has(topic, st.step) else gated

    def _on_plant(self, event: str, start: int) -> None:
        self._drop_held(lambda k: True, 'the plant restarted')
        if event == NEW_RUN:
            self.get_logger().warning(f'the plant restarted from home after step '
                                      f'{self.last_k}: starting a new run')
            self._reset_state()
            self._report_probe(None, None)

    # ------------------------------------------------------------------ lost steps
    def _hold(self, topic: str, k: int, value, why: str) -> bool:
        """
        Lockstep: hold input ``k`` that is too far ahead of the stamp order, for :meth:`_catch_up`.

        ``why``: the reason it is ahead. The newest :data:`HOLD_STEPS` steps are held (older ones
        are dropped, counted). A second one of a held step and topic is a re-published measurement
        (the first stands) or, with other values, dropped like any such one.
        """
        if self.realtime:
            return False
        got = self.held.setdefault(k, {})
        if topic not in got:
            got[topic] = (value, why)
        elif not same_values(got[topic][0], value):
            self.guard.drop(topic, f'step {k} again with other values (a second publisher?)')
        top = max(self.held)
        self._drop_held(lambda s: s <= top - HOLD_STEPS,
                        f'held, then {HOLD_STEPS} newer steps came without a complete one')
        return True

    def _drop_held(self, which, why: str) -> None:
        """Drop the held inputs of the steps ``which(step)`` is true for (counted)."""
        for s in sorted(k for k in self.held if which(k)):
            for topic, (_, first) in self.held.pop(s).items():
                self.guard.drop(topic, f'{first}; {why}')

    def _catch_up(self) -> None:
        """
        Lockstep: feed the held inputs the stamp order takes now (the oldest step first).

        Then resynchronise on the newest held step with both measurements, if any.
        """
        order = ('tip', 'joint_states', 'command')
        while self.held:
            newest = self.ident.order.step
            s = min(self.held)
            if s <= newest + 1:
                got = self.held.pop(s)
                for topic in order:
                    if topic in got:
                        self.port.take(topic, s, got[topic][0])
                continue
            full = [k for k, got in self.held.items() if all(t in got for t in MEASUREMENT)]
            if not full:
                return
            self._resync(max(full))

    def _resync(self, s: int) -> None:
        """
        Go on from held step ``s`` (both measurements held).

        The steps waiting before it are published as the graph moved on, held inputs older than it
        are dropped, and step ``s`` is published without an update (module docstring).
        """
        for k in self.join.complete():
            if k >= s:
                break
            self._step_lockstep(k, k == 0 or not self.join.missing(k - 1, PAIR))
        after = self.last_k
        got = self.held.pop(s)
        self._drop_held(lambda k: k < s, f'step {s} came complete first (resynchronised on it)')
        x, jm = got['tip'][0], got['joint_states'][0]
        self.ident.resync(s, {'tip': x, 'joint_states': jm})
        self.tip_gate.accept(s, x)
        self.join.done(s - 1)
        self.join.put('tip', s, x)
        self.join.put('joint_states', s, jm)
        self.resyncs += 1
        if after < 0:   # joined mid-run: nothing answered yet
            note = f'resynchronised at step {s}: no complete measurement before it came'
        else:
            lost = f'step {after + 1}' if s == after + 2 else f'steps {after + 1}..{s - 1}'
            note = (f'resynchronised at step {s} after step {after}: no complete measurement '
                    f'of {lost} came')
        note += f', no update across the gap (resync {self.resyncs})'
        self.get_logger().warning(f'{note}; updating again from the pair ({s}, {s + 1})')
        self._finish(self.session.resync(s, x, jm, self.join.get('controller/status', s - 1),
                                         note))
        self.reporter.publish_if_changed()
        if 'command' in got:
            self.port.take('command', s, got['command'][0])

    # ------------------------------------------------------------------ steps
    def _process(self) -> None:
        while True:
            ready = self.join.complete()
            if not ready:
                return
            k = ready[0]
            if self.realtime:
                self._step_realtime(k)
                continue
            has_inputs = k == 0 or not self.join.missing(k - 1, PAIR)
            if not has_inputs and not self._pair_lost(k, len(ready)):
                return  # wait for command / controller status k-1
            self._step_lockstep(k, has_inputs)

    def _pair_lost(self, k: int, backlog: int) -> bool:
        """
        Return True when the command / controller status of step k-1 cannot come any more.

        Lockstep, that is when one of a later step came (each topic is delivered in order), or
        ``backlog`` complete measurements wait (a reader queue's depth: what is older may have
        overflowed). Not merely a newer measurement: the plant's and the controller's writers
        arrive in either order, and moving on then would make the run depend on the machine's speed
        (the free-running probe outruns a slow estimator).
        """
        if backlog >= PAIR_BACKLOG:
            return True
        return any(s >= k for t in PAIR for s in self.join.values[t])

    def _step_lockstep(self, k: int, has_inputs: bool) -> None:
        j = self.join
        if has_inputs:   # a re-sent copy of the pair k-1 is no late input (_too_late)
            self.paired.append(k - 1)
        self._finish(self.session.step(k, j.get('tip', k), j.get('joint_states', k),
                                       j.get('controller/status', k - 1),
                                       j.get('command', k - 1), has_inputs))

    def _diagnose(self) -> tuple[Level, str, dict]:
        """
        Return the ``/diagnostics`` status: OK while it updates or skips.

        WARN while it waits for a J or rejects pairs, STALE without a step for
        ``measurement_timeout``.
        """
        if self.last_answer is None:
            return Level.STALE, 'no step answered yet', {}
        t, k, code, reason = self.last_answer
        values = {'step': k, 'code': getattr(code, 'name', code)}
        if time.monotonic() - t > float(self.cfg['measurement_timeout']):
            return Level.STALE, f'no step for {time.monotonic() - t:.1f} s', values
        if int(code) in (EstimatorCode.UPDATED, EstimatorCode.SKIPPED):
            return Level.OK, reason, values
        return Level.WARN, reason, values

    def _step_realtime(self, k: int) -> None:
        self._finish(self.session.step(k, self.join.get('tip', k),
                                       self.join.get('joint_states', k)))

    def _finish(self, a: EstimatorAnswer) -> None:
        """Publish the session's status of step k (and J, K when due); drop older inputs."""
        k = a.k
        self.last_answer = (time.monotonic(), k, a.code, a.reason)
        self._report_probe(*self.session.probe_report)
        stamp = stamp_from_step(k, self.rate)
        J, K = a.J, a.K
        msg = protocol.estimator_status_msg(
            stamp, k, a.code, a.reason, a.revision, J, K, a.norm_v, self.m, self.n,
            track_start=a.track_start, delay=a.delay,
            **self._rejected(), **self.ident.stamp_values())
        self.pub_status.publish(msg)
        if J is not None:  # latched: when they changed, at most once per matrix_period
            if self._matrix_due(self._sent_J, J, k):
                self.pub_J.publish(protocol.matrix_msg(J, self.row_label, self.col_label))
                self._sent_J = (k, J)
            if self._matrix_due(self._sent_K, K, k):
                self.pub_K.publish(protocol.matrix_msg(K, self.col_label, self.col_label))
                self._sent_K = (k, K)
        self.cached = msg
        self.join.done(k)
        self.processed += 1
        self._save_state(k)

    def _matrix_due(self, sent: tuple[int, np.ndarray] | None, M: np.ndarray, k: int
                    ) -> bool:
        """
        Return whether to publish ``M`` on its latched topic at step ``k``.

        It is due when it differs from the one ``sent`` (step, matrix) last and that was at least
        ``matrix_period`` of simulated time ago (or at a later step: a new run). So the latched
        topic is at most that stale, and a J that stops changing is published once the period is
        over.
        """
        if sent is None:
            return True
        age = k - sent[0]
        if 0 <= age < self.matrix_steps:
            return False
        return not np.array_equal(M, sent[1])

    def _rejected(self) -> dict:
        """
        Return ``rejected`` / ``rejected_last`` of the status.

        They count the inputs the gates dropped and the model's own refused updates.
        """
        rej = self.guard.rejections   # the model counts into the same (_reset_state)
        if not rej.total:
            return {}
        return {'rejected': rej.text(), 'rejected_last': rej.last}


def main(args=None):
    run_node(EstimatorNode, args, exit_within=FAST_EXIT)


if __name__ == '__main__':
    main()
