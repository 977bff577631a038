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
A lockstep estimator that lost the inputs of some steps re-synchronises.

In lockstep the estimator takes measurements one step at a time (``core/identity.py``
``StampOrder``). When every input of a step never reaches it (a DDS reader queue that
overflowed while the estimator lagged the probe, gates that dropped both measurements of
a step), the next measurement is more than one step ahead: it used to be dropped, and so
was every later one (the run went on with J0). Now it re-synchronises on the newest
complete measurement: no update across the gap, counted (``resyncs``) and named once in
its status reason and log, then updates from the next consecutive pair.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from conftest import spin_until  # noqa: E402, I100
from continuum_control.core import params  # noqa: E402
from continuum_control.core.estimator import ModelEstimator  # noqa: E402
from continuum_control.core.probe import surrogate_jacobian  # noqa: E402
from continuum_control.core.status import EstimatorCode, StepCode  # noqa: E402
from continuum_control.nodes import protocol  # noqa: E402
from continuum_control.nodes.common import stamp_from_step  # noqa: E402
from test_nodes_safety import _close, _measurement, _rig, RATE  # noqa: E402

EST_INPUTS = ('tip', 'joint_states', 'command', 'controller/status')


def _script(cfg, steps, seed=3):
    """Tips (steps+1, m), positions, tensions and commands (steps, n) of a made-up run."""
    rng = np.random.default_rng(seed)
    n = cfg.n_act
    dy = rng.uniform(-3e-4, 3e-4, (steps, n))
    y = cfg.y0 + np.vstack([np.zeros(n), np.cumsum(dy, axis=0)])
    J, K = surrogate_jacobian(cfg)
    x = (J @ (y - cfg.y0).T).T + rng.normal(0.0, 2e-5, (steps + 1, cfg.m))
    tau = cfg.arr('tau0') + (y - cfg.y0) * 50.0 + rng.normal(0.0, 1e-3, (steps + 1, n))
    return x, y, tau, dy


def _pair(h, k, dy):
    s = stamp_from_step(k, RATE)
    h.send('command', protocol.command_msg(s, dy))
    h.send('controller/status', protocol.ControllerStatus(
        k, StepCode.SOLVED, 'solved', 'track', dy).to_msg(s))


def assert_estimator_followed(mon, later, N: int) -> None:
    """
    Assert that after its return the estimator updates again on every step of ``later``.

    Also that the controller takes its J at every one of them (age 0, the same J), and that every
    step of the N-step run was answered.
    """
    assert all(k in mon.est and mon.est[k].code in (EstimatorCode.UPDATED,
                                                    EstimatorCode.SKIPPED) for k in later)
    assert all(mon.status[k].values['jacobian_age_steps'] == '0' for k in later)
    assert all(np.array_equal(mon.status[k].J, mon.est[k].J) for k in later)
    assert sorted(k for k in mon.status if k < N) == list(range(N))


def test_estimator_resyncs_after_losing_every_input_of_a_step(ros_context, capfd):
    cfg = params.validate({'jacobian_init': 'surrogate', 'estimate_stiffness': True})
    est, h, ex = _rig(ros_context, params.ESTIMATOR, cfg, ('jacobian_estimator/status',),
                      EST_INPUTS)
    out = h.got['jacobian_estimator/status']
    steps, gap = 14, (6, 7)            # every input of steps 6 and 7 never arrives
    x, y, tau, dy = _script(cfg, steps)
    try:
        for k in range(steps + 1):
            if k > 0 and k - 1 not in (gap[0] - 1, gap[1] - 1):
                _pair(h, k - 1, dy[k - 1])
            if k not in gap:
                _measurement(h, k, x[k], y[k], tau[k], np.zeros(cfg.n_act))
            # one step at a time, like the plant: wait for the answer when there is one
            if k not in gap:
                assert spin_until(ex, lambda: any(s.step == k for s in out), 5.0), \
                    f'no estimator status for step {k} (last {est.last_k})'
    finally:
        _close(ex, est, h)
    got = {s.step: s for s in out}
    assert sorted(got) == [k for k in range(steps + 1) if k not in gap]
    # the same updates as a model fed the consecutive pairs only (none across the gap)
    model = ModelEstimator(cfg)
    model.initialise(*surrogate_jacobian(cfg))
    for k in range(1, steps + 1):
        if k in gap or k == gap[1] + 1:
            continue
        res = model.update(dy[k - 1], x[k] - x[k - 1], tau[k] - tau[k - 1])
        assert got[k].code == res.code
        assert np.array_equal(got[k].J, model.J) and np.array_equal(got[k].K, model.K)
    k = gap[1] + 1
    assert got[k].code == EstimatorCode.NO_PAIR
    assert 'resync' in got[k].reason and f'{gap[0] - 1}' in got[k].reason
    assert '(resync 1)' in got[k].reason
    assert all('resync' not in got[j].reason for j in got if j != k)
    assert est.resyncs == 1 and est._report_keys()['resyncs'] == 1
    # the pair of step 7 came without measurement 7: the command, ahead of every
    # measurement, is held and dropped at the resync, or (and the status) comes after it
    # and is dropped as too late; counted and named either way, nothing else dropped
    counts = est.guard.counts
    assert counts['command'] == 1 and counts.get('controller/status', 0) <= 1
    assert set(counts) <= {'command', 'controller/status'}
    assert any(t in est.guard.last_reason['command'] for t in (
        'resynchronised on it', 'step 8 was answered without it'))
    err = capfd.readouterr().err
    assert err.count('resynchronised at step 8 after step 5') == 1


@pytest.mark.parametrize('during', ['track', 'probe'])
def test_estimator_that_lost_its_queue_resyncs_and_the_controller_follows_it_again(
        ros_context, capfd, during):
    # the estimator stops reading (not destroyed: its DDS queues, ``state`` depth 100,
    # overflow while the controller goes on without it: lockstep_wait off), then reads
    # again: what it gets
    # first is many steps ahead of the last step it answered. During the probe (the
    # controller does not wait for the estimator then) it also loses the J0 of the probe:
    # it joins from the J the controller tracks with.
    from continuum_control.core.loop import total_steps
    from continuum_control.core.paths import path_for
    from continuum_control.core.probe import probe_step_count
    from continuum_control.nodes.graph import InProcessGraph
    from continuum_control.topics import QOS_DEPTH, STATE

    cfg = params.validate({'path': 'circle', 'max_steps': 700, 'measurement_timeout': 0.25,
                           'lockstep_wait': False})
    P = probe_step_count(cfg)
    N = total_steps(cfg, path_for(cfg))
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        assert g.spin_until(lambda: mon.last_step >= (P + 20 if during == 'track' else 10),
                            30.0)
        est = g.nodes[params.ESTIMATOR]
        g.executor.remove_node(est)
        k_gone = est.last_k
        assert g.spin_until(lambda: mon.last_step >= max(k_gone + QOS_DEPTH[STATE], P) + 40,
                            30.0)
        assert mon.last_step < N - 100, 'run ended before the estimator came back'
        g.executor.add_node(est)
        k_back = mon.last_step
        assert g.run(60)
    assert_estimator_followed(mon, range(k_back + 10, N), N)
    # after saying so: once per resync, in the status and the log
    resynced = sorted(k for k, e in mon.est.items() if 'resynchronised at step' in e.reason)
    assert resynced and k_gone < resynced[0] <= k_back
    assert len(resynced) == est.resyncs
    assert capfd.readouterr().err.count('resynchronised at step') == est.resyncs
    if during == 'probe':   # initialised after the resync: from the probe's J0 if its
        # controller status was still queued, else from the J the controller tracks with
        inits = [e.reason for k, e in mon.est.items() if k >= resynced[0]
                 and ('initial Jacobian from the probe' in e.reason
                      or 'joined mid-run' in e.reason)]
        assert len(inits) == 1


def test_a_measurement_ahead_is_held_until_the_late_one_before_it_comes(ros_context):
    # tip 6 is lost, joint_states 6 comes late (after tip 7): tip 7 is held, not dropped,
    # and taken once joint_states 6 moved the order on; no resync (step 7 is not ahead
    # any more), step 7 has no pair (no tip 6), step 8 updates again
    cfg = params.validate({'jacobian_init': 'surrogate', 'estimate_stiffness': True})
    est, h, ex = _rig(ros_context, params.ESTIMATOR, cfg, ('jacobian_estimator/status',),
                      EST_INPUTS)
    out = h.got['jacobian_estimator/status']
    x, y, tau, dy = _script(cfg, 9)
    zero = np.zeros(cfg.n_act)

    def tip(k):
        h.send('tip', protocol.point_msg(stamp_from_step(k, RATE), x[k]))

    def joints(k):
        h.send('joint_states', protocol.joint_state_msg(stamp_from_step(k, RATE), y[k], zero,
                                                        tau[k]))
    try:
        for k in range(6):
            if k > 0:
                _pair(h, k - 1, dy[k - 1])
            _measurement(h, k, x[k], y[k], tau[k], zero)
            assert spin_until(ex, lambda: any(s.step == k for s in out), 5.0)
        _pair(h, 5, dy[5])
        _pair(h, 6, dy[6])
        tip(7)
        assert spin_until(ex, lambda: 7 in est.held, 5.0)
        joints(6)
        joints(7)
        assert spin_until(ex, lambda: any(s.step == 7 for s in out), 5.0)
        _pair(h, 7, dy[7])
        _measurement(h, 8, x[8], y[8], tau[8], zero)
        assert spin_until(ex, lambda: any(s.step == 8 for s in out), 5.0)
    finally:
        _close(ex, est, h)
    got = {s.step: s for s in out}
    assert sorted(got) == [0, 1, 2, 3, 4, 5, 7, 8]
    assert got[7].code == EstimatorCode.NO_PAIR and 'no measurement 6' in got[7].reason
    assert got[8].code == EstimatorCode.UPDATED
    assert est.resyncs == 0 and not est.held and est.guard.total == 0


def _send_pair(h, k: int, dy, phase: str) -> None:
    """Send the controller's answer to step k: its command dy [m] and a SOLVED status."""
    s = stamp_from_step(k, RATE)
    h.send('command', protocol.command_msg(s, dy))
    h.send('controller/status', protocol.ControllerStatus(
        k, StepCode.SOLVED, 'solved', phase, dy).to_msg(s))


@pytest.mark.ros
@pytest.mark.parametrize('phase', ['probe', 'track'])
def test_a_pair_later_than_the_next_measurements_is_waited_for(ros_context, capfd, phase):
    """
    Check that a pair later than the next measurements is waited for.

    Measurements 3 and 4 come before the pairs of steps 2 and 3 (different DDS writers: any order;
    the free-running probe outruns a slow estimator): lockstep waits for the pair (each topic
    comes in order, so it can still come), and every step is answered with its pair: nothing
    dropped, nothing counted, the same answers as in order (issue 22 item 14: a slow machine
    changes nothing).
    """
    track = phase == 'track'
    cfg = params.validate({'jacobian_init': 'surrogate' if track else 'probe',
                           'estimate_stiffness': True})
    est, h, ex = _rig(ros_context, params.ESTIMATOR, cfg, ('jacobian_estimator/status',),
                      EST_INPUTS)
    out = h.got['jacobian_estimator/status']
    x, y, tau, dy = _script(cfg, 8)

    def pair(k):
        _send_pair(h, k, dy[k], phase)

    def measurement(k, wait=True):
        _measurement(h, k, x[k], y[k], tau[k], np.zeros(cfg.n_act))
        if wait:
            assert spin_until(ex, lambda: any(s.step == k for s in out), 5.0), k

    try:
        for k in range(3):
            if k:
                pair(k - 1)
            measurement(k)
        measurement(3, wait=False)       # the pairs of steps 2 and 3 are late ...
        measurement(4, wait=False)
        spin_until(ex, lambda: False, 0.5)
        assert not any(s.step == 3 for s in out)   # ... step 3 waits for its pair
        pair(2)
        assert spin_until(ex, lambda: any(s.step == 3 for s in out), 5.0)
        pair(3)
        assert spin_until(ex, lambda: any(s.step == 4 for s in out), 5.0)
    finally:
        _close(ex, est, h)
    err = capfd.readouterr().err
    assert est.guard.counts == {}, (est.guard.counts, est.guard.last_reason)
    assert 'answered without it' not in err and 'dropped a message' not in err
    assert est.late_in_probe == 0
    st3 = next(s for s in out if s.step == 3)
    if track:
        assert st3.code == EstimatorCode.UPDATED, st3.reason


@pytest.mark.ros
def test_a_pair_lost_for_good_is_not_waited_for(ros_context, capfd):
    """
    Check that a pair lost for good is not waited for.

    The pair of step 2 never comes and that of step 3 does (each topic in order: 2 cannot come any
    more): step 3 is answered without an update, step 4 with its pair.
    """
    cfg = params.validate({'jacobian_init': 'surrogate', 'estimate_stiffness': True})
    est, h, ex = _rig(ros_context, params.ESTIMATOR, cfg, ('jacobian_estimator/status',),
                      EST_INPUTS)
    out = h.got['jacobian_estimator/status']
    x, y, tau, dy = _script(cfg, 8)

    def pair(k):
        _send_pair(h, k, dy[k], 'track')

    try:
        for k in range(3):
            if k:
                pair(k - 1)
            _measurement(h, k, x[k], y[k], tau[k], np.zeros(cfg.n_act))
            assert spin_until(ex, lambda: any(s.step == k for s in out), 5.0), k
        for k in (3, 4):
            _measurement(h, k, x[k], y[k], tau[k], np.zeros(cfg.n_act))
        pair(3)                          # the pair of step 2 is lost
        assert spin_until(ex, lambda: any(s.step == 4 for s in out), 5.0)
    finally:
        _close(ex, est, h)
    st = {s.step: s for s in out}
    assert st[3].code != EstimatorCode.UPDATED and st[4].code == EstimatorCode.UPDATED
