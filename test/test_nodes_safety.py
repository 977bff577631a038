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
Bad input, stale data, a missing estimator, restarted nodes and live parameters.

The controller's decisions themselves are tested without ROS in test_core_session.py
(a controller joining during the probe, the lock-out, every hold and wait); these tests
keep the nodes' part: parsing, gates, the join, publishing, timers, restarts end to end.

Single nodes are driven by a scripted harness node that plays the rest of the graph; the
graph-level cases run the four nodes in one process (own Context, one executor) and take
nodes away / bring them back as a killed and restarted process would.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from conftest import spin_until  # noqa: E402, I100
from continuum_control.core import params  # noqa: E402
from continuum_control.core.estimator import ModelEstimator  # noqa: E402
from continuum_control.core.loop import reference_at, run_closed_loop, total_steps  # noqa: E402
from continuum_control.core.paths import path_for  # noqa: E402
from continuum_control.core.probe import probe_step_count, surrogate_jacobian  # noqa: E402
from continuum_control.core.status import EstimatorCode, StepCode  # noqa: E402
from continuum_control.nodes import protocol  # noqa: E402
from continuum_control.nodes.common import stamp_from_step  # noqa: E402
from continuum_control.nodes.graph import InProcessGraph, make_node  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

RATE = 100.0
PARSERS = {
    'tip': lambda m: (protocol.ns_of(m), protocol.parse_point(m, 'tip')),
    'joint_states': lambda m: protocol.parse_joint_states(m),
    'reference': lambda m: (protocol.ns_of(m), protocol.parse_point(m, 'reference')),
    'command': lambda m: (protocol.ns_of(m), protocol.parse_command(m)),
    'controller/status': lambda m: protocol.parse_controller_status(m),
    'jacobian_estimator/status': lambda m: protocol.parse_estimator_status(m),
}


class Harness(Node):
    """Stand-in for the rest of the graph: publishes on any table topic, records what comes in."""

    def __init__(self, context, listen=(), publish=()):
        super().__init__('harness', context=context)
        self.got: dict[str, list] = {t: [] for t in listen}
        self.pubs = {t: protocol.publisher(self, t) for t in publish}
        self.subs = [protocol.subscription(self, t, lambda m, t=t: self.got[t].append(
            PARSERS[t](m))) for t in listen]

    def send(self, topic, msg):
        self.pubs[topic].publish(msg)


def _measurement(h, k, x, y, tau, vel=(0.0, 0.0, 0.0)):
    stamp = stamp_from_step(k, RATE)
    h.send('joint_states', protocol.joint_state_msg(stamp, y, vel, tau))
    h.send('tip', protocol.point_msg(stamp, x))


def _rig(ctx, section, cfg, listen, publish):
    node = make_node(section, cfg, context=ctx)
    h = Harness(ctx, listen, publish)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(h)
    # every endpoint matched both ways before the script starts
    assert spin_until(ex, lambda: all(p.get_subscription_count() >= 1 for p in h.pubs.values())
                      and all(s.get_publisher_count() >= 1 for s in h.subs), 10.0)
    return node, h, ex


def _close(ex, *nodes):
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()
    ex.shutdown()


# --------------------------------------------------------------------------------------
# single nodes
# --------------------------------------------------------------------------------------

def test_plant_drops_bad_commands_ignores_old_ones_and_republishes(ros_context, capfd):
    cfg = params.validate({'measurement_timeout': 0.3})
    plant, h, ex = _rig(ros_context, params.PLANT, cfg, ('tip', 'joint_states'), ('command',))
    try:
        tips = h.got['tip']
        assert spin_until(ex, lambda: len(tips) >= 1, 10.0)
        assert tips[0][0] == 0
        y0 = cfg.y0
        s0 = stamp_from_step(0, RATE)
        bad = [protocol.command_msg(s0, [math.nan, 0.0, 0.0]),
               protocol.command_msg(s0, [0.0, math.inf, 0.0]),
               protocol.command_msg(s0, [1e-4, 1e-4]),
               protocol.joint_state_msg(s0, [1e-4, 0.0, 0.0], names=('a', 'b', 'c'))]
        for m in bad:
            h.send('command', m)
        assert spin_until(ex, lambda: plant.guard.counts.get('command', 0) == 4, 5.0)
        assert plant.k == 0                                 # nothing applied
        dy0 = np.array([2e-4, -1e-5, 3e-5])
        h.send('command', protocol.command_msg(s0, dy0))
        js = h.got['joint_states']
        assert spin_until(ex, lambda: any(j.ns == 10_000_000 for j in js), 5.0)
        m1 = next(j for j in js if j.ns == 10_000_000)
        assert np.array_equal(m1.y, y0 + dy0)               # exactly one step, the good one
        assert np.allclose(m1.velocity / RATE, dy0, rtol=1e-12, atol=0)
        # an old (already answered) stamp and a future one are ignored
        h.send('command', protocol.command_msg(s0, dy0))
        h.send('command', protocol.command_msg(stamp_from_step(5, RATE), dy0))
        dy1 = np.array([-1e-4, 2e-5, 0.0])
        h.send('command', protocol.command_msg(stamp_from_step(1, RATE), dy1))
        assert spin_until(ex, lambda: any(j.ns == 20_000_000 for j in js), 5.0)
        assert plant.k == 2
        m2 = next(j for j in js if j.ns == 20_000_000)
        assert np.array_equal(m2.y, y0 + dy0 + dy1)
        # nobody answers step 2: it comes again, same stamp, after measurement_timeout
        assert spin_until(ex, lambda: sum(1 for t in tips if t[0] == 20_000_000) >= 2, 5.0)
        assert plant.k == 2 and plant.republished >= 1
    finally:
        _close(ex, plant, h)
    err = capfd.readouterr().err
    assert 'dropped a message on command' in err


def _est_status(k, J, K, code=EstimatorCode.UPDATED):
    return protocol.estimator_status_msg(stamp_from_step(k, RATE), k, code, 'test', 1, J, K, 0.0)


def test_controller_holds_on_each_bad_input_and_recovers(ros_context, capfd):
    cfg = params.validate({'jacobian_init': 'surrogate', 'path': 'circle'})
    ctrl, h, ex = _rig(ros_context, params.CONTROLLER, cfg, ('command', 'controller/status'),
                       ('tip', 'joint_states', 'reference', 'jacobian_estimator/status'))
    J, K = surrogate_jacobian(cfg)
    y, tau, x = cfg.y0, cfg.arr('tau0'), np.zeros(2)
    path = path_for(cfg)
    status = h.got['controller/status']

    def answer(k):
        assert spin_until(ex, lambda: any(s.step == k for s in status), 5.0), f'no status {k}'
        st = next(s for s in status if s.step == k)
        cmd = next(c for c in h.got['command'] if c[0] == st.ns)
        return st, cmd[1]

    def send_step(k, tip=None, joints=None, ref=None, est=None):
        stamp = stamp_from_step(k, RATE)
        h.send('reference', ref or protocol.point_msg(stamp, reference_at(path, 0, k)))
        h.send('jacobian_estimator/status', est or _est_status(k, J, K))
        h.send('joint_states', joints or protocol.joint_state_msg(stamp, y, [0.0] * 3, tau))
        h.send('tip', tip or protocol.point_msg(stamp, x))

    try:
        cases = [
            ('tip', {'tip': protocol.point_msg(stamp_from_step(0, RATE), [math.nan, 0.0])}),
            ('joint_states', {'joints': protocol.joint_state_msg(
                stamp_from_step(1, RATE), y[:2], [0.0] * 2, tau[:2])}),
            ('reference', {'ref': protocol.point_msg(stamp_from_step(2, RATE),
                                                     [math.inf, 0.0])}),
            ('jacobian_estimator/status', {'est': _est_status(3, np.ones((1, 5)), K)}),
        ]
        for k, (topic, bad) in enumerate(cases):
            send_step(k, **bad)
            st, dy = answer(k)
            assert st.code == StepCode.HELD_BAD_INPUT, (topic, st.reason)
            assert topic in st.reason and st.level == 1
            assert np.array_equal(dy, np.zeros(3))          # held: zero increment
            assert ctrl.guard.counts.get(topic, 0) >= 1
        send_step(4)
        st, dy = answer(4)
        assert st.code == StepCode.SOLVED and np.linalg.norm(dy) > 1e-5
        assert np.array_equal(st.J, J)
        # a measurement stamp that is not on the step grid is dropped too
        h.send('tip', protocol.point_msg(stamp_from_step(5, RATE * 3), [0.0, 0.0]))
        assert spin_until(ex, lambda: ctrl.guard.counts.get('tip', 0) >= 2, 5.0)
    finally:
        _close(ex, ctrl, h)
    err = capfd.readouterr().err
    for topic in ('tip', 'joint_states', 'reference', 'jacobian_estimator/status'):
        assert f'dropped a message on {topic}' in err


def test_estimator_drops_bad_inputs_and_pairs_the_good_ones(ros_context):
    cfg = params.validate({'jacobian_init': 'surrogate', 'estimate_stiffness': True})
    est, h, ex = _rig(ros_context, params.ESTIMATOR, cfg,
                      ('jacobian_estimator/status',),
                      ('tip', 'joint_states', 'command', 'controller/status'))
    out = h.got['jacobian_estimator/status']
    y0, tau0 = cfg.y0, cfg.arr('tau0')
    try:
        _measurement(h, 0, [0.0, 0.0], y0, tau0)
        assert spin_until(ex, lambda: any(s.step == 0 for s in out), 5.0)
        assert out[0].code == EstimatorCode.INITIALISED
        s0 = stamp_from_step(0, RATE)
        h.send('command', protocol.command_msg(s0, [math.nan, 0.0, 0.0]))
        broken = protocol.ControllerStatus(0, StepCode.SOLVED, 'x', 'track',
                                           np.zeros(3)).to_msg(s0)
        broken.status[0].values.append(protocol.KeyValue(key='J0', value='1.0,2.0'))
        h.send('controller/status', broken)
        h.send('tip', protocol.point_msg(stamp_from_step(1, RATE), [math.nan, 0.0]))  # NaN
        h.send('joint_states', protocol.joint_state_msg(      # effort of 2 values
            stamp_from_step(1, RATE), y0, [0.0] * 3, tau0[:2]))
        assert spin_until(ex, lambda: sum(est.guard.counts.values()) >= 4, 5.0)
        assert set(est.guard.counts) == {'command', 'controller/status', 'tip',
                                         'joint_states'}
        assert not any(s.step == 1 for s in out)           # nothing to publish for step 1
        dy = np.array([3e-4, -2e-4, 2e-4])
        h.send('command', protocol.command_msg(s0, dy))
        h.send('controller/status', protocol.ControllerStatus(
            0, StepCode.SOLVED, 'solved', 'track', dy).to_msg(s0))
        x1, tau1 = np.array([7e-3, 3e-4]), tau0 + np.array([0.01, -0.08, 0.09])
        _measurement(h, 1, x1, y0 + dy, tau1)
        assert spin_until(ex, lambda: any(s.step == 1 for s in out), 5.0)
        got = next(s for s in out if s.step == 1)
        model = ModelEstimator(cfg)
        model.initialise(*surrogate_jacobian(cfg))
        res = model.update(dy, x1, tau1 - tau0)
        assert got.code == res.code == EstimatorCode.UPDATED
        assert np.array_equal(got.J, model.J) and np.array_equal(got.K, model.K)
    finally:
        _close(ex, est, h)


def test_restarted_controller_takes_the_latched_jacobian(ros_context):
    """A controller that joins mid-run with no estimator status takes the latched J/K."""
    cfg = params.validate({'path': 'circle', 'measurement_timeout': 0.2,
                           'estimate_stiffness': True})
    P = probe_step_count(cfg)
    k = P + 5
    h = Harness(ros_context, ('command', 'controller/status'),
                ('tip', 'joint_states', 'reference', 'jacobian', 'stiffness'))
    J = np.array([[0.01, -19.0, 21.0], [1.0, -12.0, -13.0]])
    K = np.diag([80.0, 420.0, 380.0])
    h.send('jacobian', protocol.matrix_msg(J))              # latched, published before
    h.send('stiffness', protocol.matrix_msg(K, protocol.COL_LABEL, protocol.COL_LABEL))
    ctrl = make_node(params.CONTROLLER, cfg, context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(ctrl)
    ex.add_node(h)
    try:
        s = ctrl.session
        assert spin_until(ex, lambda: s.J is not None and s.K is not None, 10.0)
        assert spin_until(ex, lambda: all(p.get_subscription_count() >= 1 for n, p in
                                          h.pubs.items() if n in ('tip', 'reference')), 10.0)
        stamp = stamp_from_step(k, RATE)
        h.send('reference', protocol.point_msg(stamp, reference_at(path_for(cfg), P, k)))
        _measurement(h, k, [0.0, 0.0], cfg.y0, cfg.arr('tau0'))
        status = h.got['controller/status']
        assert spin_until(ex, lambda: any(st.step == k for st in status), 5.0)
        st = next(st for st in status if st.step == k)
        assert st.code == StepCode.SOLVED and st.phase == 'track'
        assert np.array_equal(st.J, J) and np.array_equal(st.K, K)
        assert st.values['jacobian_age_steps'] == '0'
    finally:
        _close(ex, ctrl, h)


def test_trajectory_drops_bad_tips_and_answers_good_ones(ros_context):
    """
    Check that the trajectory drops bad tips and answers good ones.

    It answers nothing until the controller's run state announces the tracking start, then the
    buffered tips from that start on (not the probe's, not the bad one), then each tip.
    """
    cfg = params.validate({'path': 'pentagon'})
    traj, h, ex = _rig(ros_context, params.TRAJECTORY, cfg, ('reference',),
                       ('tip', 'controller/phase'))
    P = 37   # announced, whatever the nominal probe length
    refs = h.got['reference']
    try:
        h.send('tip', protocol.point_msg(stamp_from_step(P + 3, RATE), [math.nan, 0.0]))
        # probing (within REALTIME_JUMP of the next: a larger jump waits for a second tip)
        h.send('tip', protocol.point_msg(stamp_from_step(P - 7, RATE), [0.0, 0.0]))
        h.send('tip', protocol.point_msg(stamp_from_step(P + 4, RATE), [0.0, 0.0]))
        assert spin_until(ex, lambda: traj.guard.counts == {'tip': 1} and len(traj.pending)
                          == 2, 5.0)
        assert not spin_until(ex, lambda: len(refs) >= 1, 0.3)    # start not known yet
        st = protocol.ControllerStatus(P - 1, StepCode.PROBING, 'probe done', 'probe',
                                       np.zeros(3), track_start=P)
        h.send('controller/phase', st.to_msg(stamp_from_step(P - 1, RATE)))
        assert spin_until(ex, lambda: len(refs) >= 1, 5.0)
        assert traj.guard.counts == {'tip': 1}
        assert refs[0][0] == stamp_from_step(P + 4, RATE).nanosec + 10**9 * stamp_from_step(
            P + 4, RATE).sec
        assert np.array_equal(refs[0][1], reference_at(path_for(cfg), P, P + 4))
        assert len(refs) == 1 and traj.track_start == P
        h.send('tip', protocol.point_msg(stamp_from_step(P + 5, RATE), [0.0, 0.0]))
        assert spin_until(ex, lambda: len(refs) >= 2, 5.0)
        assert np.array_equal(refs[1][1], path_for(cfg).points[5])
        # issue 22: one stray tip 500 steps ahead is dropped; the real ones go on answered
        h.send('tip', protocol.point_msg(stamp_from_step(P + 505, RATE), [0.0, 0.0]))
        for j in (6, 7):
            h.send('tip', protocol.point_msg(stamp_from_step(P + j, RATE), [0.0, 0.0]))
        assert spin_until(ex, lambda: len(refs) >= 4, 5.0)
        assert [np.array_equal(r[1], path_for(cfg).points[j]) for r, j in
                zip(refs[2:], (6, 7))] == [True, True]
        assert 'taken once the next tip follows' in traj.guard.last_reason['tip']
    finally:
        _close(ex, traj, h)


def test_trajectory_realtime_sends_each_reference_one_step_ahead(ros_context):
    """
    Check that the realtime trajectory sends each reference one step ahead.

    Realtime: tip k brings the reference of step k+1 (and k's only when it was not sent ahead):
    each step's reference once, in step order, each the path's point for its step.
    """
    cfg = params.validate({'path': 'square', 'timing': 'realtime', 'jacobian_init': 'surrogate'})
    traj, h, ex = _rig(ros_context, params.TRAJECTORY, cfg, ('reference',),
                       ('tip', 'controller/phase'))
    refs = h.got['reference']
    path = path_for(cfg)

    def ns(k):
        t = stamp_from_step(k, RATE)
        return t.sec * 10**9 + t.nanosec
    try:
        h.send('tip', protocol.point_msg(stamp_from_step(0, RATE), [0.0, 0.0]))
        assert spin_until(ex, lambda: len(refs) >= 2, 5.0)
        for k in (1, 2, 5):   # 3 and 4 never measured: a gap
            h.send('tip', protocol.point_msg(stamp_from_step(k, RATE), [0.0, 0.0]))
        assert spin_until(ex, lambda: len(refs) >= 6, 5.0)
        assert not spin_until(ex, lambda: len(refs) > 6, 0.3)
        assert [r[0] for r in refs] == [ns(k) for k in (0, 1, 2, 3, 5, 6)]
        for (_, x_d), k in zip(refs, (0, 1, 2, 3, 5, 6)):
            assert np.array_equal(x_d, reference_at(path, 0, k))
    finally:
        _close(ex, traj, h)


def test_live_parameter_changes_reach_the_core(ros_context):
    cfg = params.validate({'jacobian_init': 'surrogate'})
    ctrl = make_node(params.CONTROLLER, cfg, context=ros_context)
    est = make_node(params.ESTIMATOR, cfg, context=ros_context)
    try:
        r = ctrl.set_parameters([Parameter('tau_max', value=2.5),
                                 Parameter('lambda_t', value=0.05)])
        assert all(x.successful for x in r)
        assert ctrl.session.core.bounds.tau_max == 2.5 and ctrl.session.core.weights.l_t == 0.05
        r = ctrl.set_parameters([Parameter('tau_max', value=0.2)])   # below tau_min 0.3
        assert not r[0].successful and 'tau_min < tau_max' in r[0].reason
        assert ctrl.session.core.bounds.tau_max == 2.5
        r = ctrl.set_parameters([Parameter('measurement_timeout', value=0.8)])
        assert r[0].successful and ctrl.session.timeout == 0.8
        r = est.set_parameters([Parameter('alpha_j', value=0.3)])
        assert r[0].successful and est.model.j_est.alpha == 0.3
        r = est.set_parameters([Parameter('alpha_j', value=1.5)])
        assert not r[0].successful and est.model.j_est.alpha == 0.3
    finally:
        ctrl.destroy_node()
        est.destroy_node()


# --------------------------------------------------------------------------------------
# the graph
# --------------------------------------------------------------------------------------

def _tracking_from(g, step, timeout=30.0):
    mon = g.monitor
    assert g.spin_until(lambda: mon.last_step >= step, timeout), f'stuck at {mon.last_step}'


def test_stale_measurements_stop_the_controller_until_they_return(ros_context):
    cfg = params.validate({'path': 'square', 'max_steps': 120, 'measurement_timeout': 0.25})
    P = probe_step_count(cfg)
    N = total_steps(cfg, path_for(cfg))
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        _tracking_from(g, P + 20)
        plant = g.nodes[params.PLANT]
        g.executor.remove_node(plant)           # the plant stops talking (not destroyed)
        n_cmd = len(mon.cmds)
        # a run state (lockstep: not a step's answer on controller/status)
        assert g.spin_until(lambda: any(s.code == StepCode.HELD_STALE
                                        for s in mon.phase_log), 5.0)
        assert not any(s.code == StepCode.HELD_STALE for s in mon.status_log)
        stale = next(s for s in mon.phase_log if s.code == StepCode.HELD_STALE)
        assert stale.phase == 'hold' and 'no measurement' in stale.reason
        assert len(mon.cmds) <= n_cmd + 1       # stopped commanding
        g.executor.add_node(plant)              # data returns: the plant publishes again
        assert g.run(30)
    assert sorted(k for k in mon.status if mon.status[k].phase != 'done') == list(range(N))
    assert mon.status[N].code == StepCode.DONE


def test_estimator_gone_then_restarted_rejoins(ros_context):
    cfg = params.validate({'path': 'circle', 'max_steps': 400, 'measurement_timeout': 0.25,
                           'jacobian_max_age': 0.3})
    P = probe_step_count(cfg)
    N = total_steps(cfg, path_for(cfg))
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        _tracking_from(g, P + 20)
        g.stop(params.ESTIMATOR)
        k_gone = mon.last_step
        # the controller goes on with the last J and says how old it is
        # (step k_gone + 1 may still have the estimator's last status: wait past it)
        assert g.spin_until(lambda: any(s.level == 1 and s.phase == 'track'
                                        and s.step > k_gone + 1
                                        for s in mon.status.values()), 10.0)
        old = [s for s in mon.status.values() if s.step > k_gone + 1]
        assert old and all(int(s.values['jacobian_age_steps']) >= 1 for s in old)
        assert any(float(s.values['jacobian_age_s']) > 0.3 for s in old)
        assert all(s.code in (StepCode.SOLVED, StepCode.RECOVERING) for s in old)
        # and it stops waiting for the estimator: steps go on at graph speed, not one per
        # measurement_timeout
        k_now = mon.last_step
        assert g.spin_until(lambda: mon.last_step >= k_now + 20, 2.0)
        assert mon.last_step < N - 20, 'run ended before the restart could be tested'
        g.start(params.ESTIMATOR)
        k_back = mon.last_step
        assert g.run(60)
    joined = [e for e in mon.est.values() if 'joined mid-run' in e.reason]
    assert joined and joined[0].step > k_back - 2
    after = [mon.status[k] for k in range(joined[0].step + 2, N)]
    assert after and all(s.values['jacobian_age_steps'] == '0' for s in after)
    assert all(mon.est[k].code in (EstimatorCode.UPDATED, EstimatorCode.SKIPPED)
               for k in range(joined[0].step + 1, N))
    assert sorted(k for k in mon.status if k < N) == list(range(N))
    x, _ = mon.series(N)
    ref = np.array([mon.refs[k] for k in range(N - 30, N)])
    assert np.linalg.norm(x[N - 30:N] - ref, axis=1).max() < 2e-3


def test_controller_restarted_mid_run_carries_on(ros_context):
    cfg = params.validate({'path': 'square', 'max_steps': 250, 'measurement_timeout': 0.25})
    P = probe_step_count(cfg)
    N = total_steps(cfg, path_for(cfg))
    log = run_closed_loop(cfg)
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        _tracking_from(g, P + 60)
        g.stop(params.CONTROLLER)
        k_stop = mon.last_step
        g.start(params.CONTROLLER)
        assert g.run(60)
    assert not mon.failed
    assert sorted(k for k in mon.status if k < N) == list(range(N))
    assert max(mon.cmds) == N - 1
    assert mon.status[N].code == StepCode.DONE
    resumed = [s for s in mon.status_log if s.step > k_stop]
    assert resumed and all(s.code in (StepCode.SOLVED, StepCode.RECOVERING)
                           for s in resumed if s.step < N)
    assert all(s.track_start == P for s in resumed)     # learned from the estimator
    # up to the restart the run is the in-process loop exactly; after it, close to it
    x, _ = mon.series(N)
    assert np.max(np.abs(x[:k_stop] - log.x[:k_stop])) <= 1e-9
    assert np.max(np.linalg.norm(x - log.x, axis=1)) < 5e-4


def test_controller_restarted_after_a_measured_delay_learns_start_and_delay(ros_context):
    """
    With a delay the probe is longer than nominal.

    A restarted controller takes the tracking start and the delay from the estimator's echo, not
    from the nominal length.
    """
    cfg = params.validate({'path': 'square', 'max_steps': 200, 'measurement_timeout': 0.25,
                           'delay_steps': 2})
    log = run_closed_loop(cfg)
    start = log.probe_steps
    assert start > probe_step_count(cfg)
    N = len(log)
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        _tracking_from(g, start + 40)
        g.stop(params.CONTROLLER)
        k_stop = mon.last_step
        g.start(params.CONTROLLER)
        ctrl = g.nodes[params.CONTROLLER]
        assert g.run(60)
        assert ctrl.session.track_start == start and ctrl.session.core.delay == 2
    assert not mon.failed
    assert sorted(k for k in mon.status if k < N) == list(range(N))
    assert mon.status[N].code == StepCode.DONE and max(mon.cmds) == N - 1
    resumed = [s for s in mon.status_log if k_stop < s.step < N]
    assert resumed and all(s.track_start == start for s in resumed)
    assert all(s.code in (StepCode.SOLVED, StepCode.RECOVERING) for s in resumed)
    x, _ = mon.series(N)
    assert np.max(np.abs(x[:k_stop] - log.x[:k_stop])) <= 1e-9
    assert np.max(np.linalg.norm(x - log.x, axis=1)) < 1e-3


def test_trajectory_restarted_mid_run_learns_the_start_from_the_statuses(ros_context):
    """
    A restarted trajectory does not know where tracking started.

    It learns it from the controller's latched run state (controller/phase) as it subscribes (at
    most one step held for want of a reference) and the run goes on.
    """
    cfg = params.validate({'path': 'square', 'max_steps': 200, 'measurement_timeout': 0.25,
                           'delay_steps': 1})
    log = run_closed_loop(cfg)
    start, N = log.probe_steps, len(log)
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        _tracking_from(g, start + 30)
        g.stop(params.TRAJECTORY)
        k_stop = mon.last_step
        traj = g.start(params.TRAJECTORY)
        assert traj.track_start is None
        assert g.run(60)
        assert traj.track_start == start
    assert not mon.failed and mon.status[N].code == StepCode.DONE
    assert sorted(k for k in mon.status if k < N) == list(range(N))
    held = [s for s in mon.status_log if s.step > k_stop and s.code == StepCode.HELD_STALE]
    assert len(held) <= 1 and all('no reference' in s.reason for s in held)
    assert all(np.array_equal(mon.refs[k], log.x_d[k]) for k in range(start, N) if k in mon.refs)
    assert set(range(k_stop + 3, N)) <= set(mon.refs)


def test_plant_restart_starts_a_new_run_from_home(ros_context):
    cfg = params.validate({'path': 'pentagon', 'max_steps': 80, 'jacobian_init': 'surrogate'})
    N = total_steps(cfg, path_for(cfg))
    log = run_closed_loop(cfg)
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        _tracking_from(g, 40)
        g.stop(params.PLANT)
        g.start(params.PLANT)
        assert g.spin_until(lambda: mon.status_log[-1].step < 40, 10.0)
        assert g.run(30)
    firsts = [s for s in mon.status_log if s.step == 0]
    assert len(firsts) >= 2                   # step 0 answered in both runs
    x, dy = mon.series(N)                      # the second run overwrote the first
    assert np.max(np.abs(x - log.x)) <= 1e-9 and np.max(np.abs(dy - log.dy)) <= 1e-12
