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
A node that stalled for longer than ``wire.MAX_AHEAD`` steps rejoins the run.

A stamp more than ``MAX_AHEAD`` steps ahead of a node's last step is refused (a stray or
hostile far-future stamp). A node that stalled (or was withheld) for longer used to be
locked out for good: every later stamp was that far ahead. Now a far step that both parts
of the plant's pair (``tip`` and ``joint_states``) come with is taken as the node's new
base (``core/identity.py`` ``FarAhead``); a single far stamp is still dropped and named.
"""
from __future__ import annotations

from continuum_control import wire
from continuum_control.core.identity import FarAhead
import numpy as np
import pytest


def test_a_far_step_is_taken_only_when_both_parts_of_the_plants_pair_come_with_it():
    far = FarAhead()
    assert far.floor(7) == 7
    assert not far.offer('tip', 5007)                 # a single stray: refused
    assert not far.offer('command', 2000)             # not of the pair: never taken
    assert not far.offer('controller/status', 2000)
    assert far.floor(7) == 7
    assert not far.offer('joint_states', 2001)        # another step: refused
    assert not far.offer('tip', 2000)
    assert far.offer('joint_states', 2000)            # the pair agrees: the new base
    assert far.floor(7) == 2000 and far.floor(2500) == 2500 and far.rejoins == 1
    assert not far.offer('joint_states', 5007)        # what was refused before is gone
    far.clear()
    assert far.floor(7) == 7


def test_a_far_stamp_says_its_step():
    rate = 20.0
    assert wire.step_of(wire.step_ns(1007, rate), rate, 7) == 1007
    with pytest.raises(wire.StampAhead) as e:
        wire.step_of(wire.step_ns(1008, rate), rate, 7)
    assert (e.value.step, e.value.last) == (1008, 7)
    assert isinstance(e.value, wire.BadInput) and 'more than 1000 ahead of 7' in str(e.value)


@pytest.mark.ros
def test_estimator_rejoins_far_ahead_on_the_plants_pair_and_drops_a_single_stray(
        ros_context, capfd):
    pytest.importorskip('rclpy')
    from conftest import spin_until
    from continuum_control.core import params
    from continuum_control.core.estimator import ModelEstimator
    from continuum_control.core.probe import surrogate_jacobian
    from continuum_control.core.status import EstimatorCode
    from continuum_control.nodes import protocol
    from continuum_control.nodes.common import stamp_from_step
    from test_nodes_resync import _pair, _script, EST_INPUTS
    from test_nodes_safety import _close, _measurement, _rig, RATE

    cfg = params.validate({'jacobian_init': 'surrogate', 'estimate_stiffness': True})
    est, h, ex = _rig(ros_context, params.ESTIMATOR, cfg, ('jacobian_estimator/status',),
                      EST_INPUTS)
    out = h.got['jacobian_estimator/status']
    jump = 1500                      # the estimator "stalled" after step 4
    steps = 12
    x, y, tau, dy = _script(cfg, steps)
    ks = list(range(5)) + [jump + j for j in range(steps - 4)]   # step of each row
    stray = 4 + 5000

    def answered(k):
        return spin_until(ex, lambda: any(s.step == k for s in out), 5.0)

    try:
        for i, k in enumerate(ks):
            if i > 0:
                _pair(h, ks[i - 1], dy[i - 1])
            if i == 5:   # a single stray tip far in the future first: dropped
                h.send('tip', protocol.point_msg(stamp_from_step(stray, RATE), x[4] + 1e-3))
                assert spin_until(ex, lambda: est.guard.counts.get('tip', 0) >= 1, 5.0)
                assert est.last_k == 4
            _measurement(h, k, x[i], y[i], tau[i], np.zeros(cfg.n_act))
            if i != 5:   # the first far tip is refused (only its joint_states confirm it)
                assert answered(k), f'no estimator status for step {k} (last {est.last_k})'
    finally:
        _close(ex, est, h)
    got = {s.step: s for s in out}
    assert sorted(got) == [k for i, k in enumerate(ks) if i != 5]
    assert f'step {stray} is more than 1000 ahead of 4' in capfd.readouterr().err
    # updates after the gap as a model fed the consecutive pairs only
    model = ModelEstimator(cfg)
    model.initialise(*surrogate_jacobian(cfg))
    for i in range(1, len(ks)):
        if i in (5, 6):
            continue
        res = model.update(dy[i - 1], x[i] - x[i - 1], tau[i] - tau[i - 1])
        k = ks[i]
        assert got[k].code == res.code
        assert np.array_equal(got[k].J, model.J) and np.array_equal(got[k].K, model.K)
    assert got[jump + 1].code == EstimatorCode.NO_PAIR and 'resync' in got[jump + 1].reason
    assert est.resyncs == 1 and est.ident.far.rejoins == 1


@pytest.mark.ros
def test_estimator_withheld_for_more_than_max_ahead_steps_rejoins_the_graph(
        ros_context, capfd):
    # the estimator stops reading for longer than MAX_AHEAD steps (removed from the
    # executor, its queues overflow while the controller goes on without it:
    # lockstep_wait off), then reads
    # again: everything it gets is far ahead of its last step. It rejoins on the plant's
    # pair, resyncs, and the controller takes its J at every step again.
    pytest.importorskip('rclpy')
    from continuum_control.core import params
    from continuum_control.core.loop import total_steps
    from continuum_control.core.paths import path_for
    from continuum_control.core.probe import probe_step_count
    from continuum_control.nodes.graph import InProcessGraph
    from test_nodes_resync import assert_estimator_followed

    cfg = params.validate({'path': 'circle', 'max_steps': 1400, 'measurement_timeout': 0.25,
                           'lockstep_wait': False})
    P = probe_step_count(cfg)
    N = total_steps(cfg, path_for(cfg))
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        assert g.spin_until(lambda: mon.last_step >= P + 20, 30.0)
        est = g.nodes[params.ESTIMATOR]
        g.executor.remove_node(est)
        k_gone = est.last_k
        assert g.spin_until(lambda: mon.last_step >= k_gone + wire.MAX_AHEAD + 100, 60.0)
        assert mon.last_step < N - 150, 'run ended before the estimator came back'
        g.executor.add_node(est)
        k_back = mon.last_step
        assert g.run(90)
    assert est.ident.far.rejoins == 1 and est.resyncs >= 1
    assert_estimator_followed(mon, range(k_back + 20, N), N)
    err = capfd.readouterr().err
    assert err.count('rejoining the run there') == 1
    assert err.count('resynchronised at step') == est.resyncs


@pytest.mark.ros
def test_a_stopped_estimator_only_makes_lockstep_slower(ros_context, capfd):
    """
    Check that a stopped estimator only makes lockstep slower.

    Issue 22 item 14: the estimator stops reading for 3 s (ten measurement timeouts; its node is
    there: a stopped or starved process): the lockstep graph waits for it, says so once,
    re-publishes its last answer, and the run equals the in-process loop to 1e-9 m, every step.
    """
    pytest.importorskip('rclpy')
    from continuum_control.core import params
    from continuum_control.core.loop import run_closed_loop
    from continuum_control.nodes.graph import InProcessGraph

    cfg = params.validate({'path': 'circle', 'max_steps': 300, 'measurement_timeout': 0.25})
    log = run_closed_loop(cfg)
    P, N = log.probe_steps, len(log)
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        assert g.spin_until(lambda: mon.last_step >= P + 20, 60.0)
        est = g.nodes[params.ESTIMATOR]
        g.executor.remove_node(est)
        k_stop = mon.last_step
        g.spin_until(lambda: False, 3.0)
        assert mon.last_step <= k_stop + 1, 'lockstep went on without the estimator'
        g.executor.add_node(est)
        assert g.run(90)
    assert sorted(k for k in mon.status if k < N) == list(range(N))
    x, _ = mon.series(N)
    assert np.max(np.abs(x - log.x)) <= 1e-9
    err = capfd.readouterr().err
    assert err.count('lockstep waits for it') == 1
    assert 'proceeding with the Jacobian' not in err


@pytest.mark.ros
def test_controller_restarted_mid_run_takes_the_probes_dead_band_and_noise(
        ros_context, capfd):
    # the probe's report (tension noise, dead band) was on the controller status of the
    # step the probe completed only: a controller restarted later gets it from the
    # estimator's latched report, so it tracks with the same dead band model
    pytest.importorskip('rclpy')
    from continuum_control.core import params
    from continuum_control.core.status import StepCode
    from continuum_control.nodes.graph import InProcessGraph
    from test_nodes_safety import _tracking_from

    cfg = params.validate({'path': 'square', 'max_steps': 250, 'measurement_timeout': 0.25,
                           'backlash': 1e-4})
    with InProcessGraph(cfg, ros_context) as g:
        mon = g.monitor
        first = g.nodes[params.CONTROLLER]
        assert g.spin_until(lambda: first.session.track_start is not None, 30.0)
        start = first.session.track_start
        _tracking_from(g, start + 40)
        half0, sigma_tau = first.session.core._half0.copy(), first.session.core.sigma_tau.copy()
        g.stop(params.CONTROLLER)
        k_stop = mon.last_step
        g.start(params.CONTROLLER)
        ctrl = g.nodes[params.CONTROLLER]
        assert ctrl is not first
        assert g.run(60)
        assert ctrl.session.track_start == start
        assert np.all(half0[1:] > 0.0)       # the probe measured the band: it is modelled
        assert np.array_equal(ctrl.session.core._half0, half0)
        assert np.array_equal(ctrl.session.core.sigma_tau, sigma_tau) and np.any(sigma_tau > 0)
        est = g.nodes[params.ESTIMATOR]
        assert np.array_equal(est.model.deadband, 2.0 * half0)
    assert not mon.failed
    N = max(mon.status)
    assert mon.status[N].code == StepCode.DONE
    resumed = [s for s in mon.status_log if k_stop < s.step < N]
    assert resumed and all(s.code in (StepCode.SOLVED, StepCode.RECOVERING) for s in resumed)
    assert 'dead band [' in capfd.readouterr().err


@pytest.mark.ros
def test_controller_and_estimator_killed_together_rejoin_with_the_saved_model(
        ros_context, capfd, tmp_path):
    """
    Issue 22 item 8: the controller and the estimator gone at once (kill -9 of both).

    The latched J went with its writer, the new controller has none. The estimator saved its model
    after every step (``state_file``, as the bringup runs it): restarted, it takes it back and
    latches J and K at once, so the new controller tracks with them; no step waits for a Jacobian
    and the run ends on the path.
    """
    pytest.importorskip('rclpy')
    from continuum_control.core import params
    from continuum_control.core.loop import total_steps
    from continuum_control.core.paths import path_for
    from continuum_control.core.probe import probe_step_count
    from continuum_control.core.status import StepCode
    from continuum_control.nodes.graph import InProcessGraph
    from rclpy.parameter import Parameter

    cfg = params.validate({'path': 'circle', 'max_steps': 500, 'measurement_timeout': 0.25,
                           'estimate_stiffness': True, 'plant': 'mechanics'})
    P = probe_step_count(cfg)
    N = total_steps(cfg, path_for(cfg))
    state = [Parameter('state_file', value=str(tmp_path / 'jacobian_estimator.state'))]
    others = [n for n in params.NODES if n != params.ESTIMATOR]
    with InProcessGraph(cfg, ros_context, sections=others) as g:
        g.start(params.ESTIMATOR, extra=state)
        mon = g.monitor
        assert g.spin_until(lambda: mon.last_step >= P + 60, 60.0)
        g.stop(params.CONTROLLER)
        g.stop(params.ESTIMATOR)
        k_gone = mon.last_step
        g.spin_until(lambda: False, 1.0)
        est = g.start(params.ESTIMATOR, extra=state)
        g.start(params.CONTROLLER)
        assert g.run(120)
    assert est.session.model.J is not None and est.track_start == P
    after = [mon.status[k] for k in sorted(mon.status) if k_gone < k < N]
    assert after and not any(s.code == StepCode.HELD_NO_JACOBIAN for s in after)
    assert mon.status[N].code == StepCode.DONE
    x, _ = mon.series(N)
    ref = np.array([mon.refs[k] for k in range(N - 30, N)])
    assert np.linalg.norm(x[N - 30:N] - ref, axis=1).max() < 2e-3
    err = capfd.readouterr().err
    assert err.count('resuming with the model of step') == 1
