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
The four nodes in one process (own Context, one SingleThreadedExecutor).

The lockstep graph computes exactly what core.loop.run_closed_loop computes, and says so on every
topic.
"""
from __future__ import annotations

import importlib.util

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from continuum_control.core import params  # noqa: E402, I100
from continuum_control.core.loop import run_closed_loop, total_steps, TRACK  # noqa: E402
from continuum_control.core.paths import path_for  # noqa: E402
from continuum_control.core.probe import probe_step_count  # noqa: E402
from continuum_control.core.status import EstimatorCode, StepCode  # noqa: E402
from continuum_control.nodes import protocol  # noqa: E402
from continuum_control.nodes.common import step_ns  # noqa: E402
from continuum_control.nodes.graph import InProcessGraph, Monitor  # noqa: E402


def _run_graph(cfg, ctx, timeout=60.0) -> Monitor:
    with InProcessGraph(cfg, ctx) as g:
        assert g.run(timeout), f'graph did not finish: last step {g.monitor.last_step}'
        return g.monitor


@pytest.mark.parametrize('values', [
    {'path': 'square', 'max_steps': 250},                                    # probe, surrogate
    {'path': 'circle', 'max_steps': 250, 'plant': 'mechanics', 'estimate_stiffness': True},
    {'path': 'pentagon', 'max_steps': 200, 'jacobian_init': 'surrogate', 'tip_noise': 2e-5,
     'tension_noise': 1e-3},
    pytest.param({'path': 'circle', 'max_steps': 160, 'plant': 'mujoco',
                  'estimate_stiffness': True},
                 marks=pytest.mark.skipif(importlib.util.find_spec('mujoco') is None,
                                          reason='mujoco not installed')),
], ids=['surrogate-probe', 'mechanics-estimate-K', 'surrogate-init-noise', 'mujoco'])
def test_lockstep_graph_equals_in_process_loop(ros_context, values):
    cfg = params.validate(values)
    log = run_closed_loop(cfg)
    mon = _run_graph(cfg, ros_context)
    _assert_same_run(log, mon)


def test_lockstep_graph_beside_busy_processes_with_every_timeout_passed(ros_context):
    """
    Check the lockstep graph beside busy processes, with every timeout passed.

    Issue 22 item 14: two processes burning both cores beside the graph, and a measurement timeout
    of 10 ms (every wait of a step passes it, as on a machine at a load of 20): the plant
    re-publishes, the controller says it waits and reminds, and the run is still the in-process
    loop's, step for step (a slow machine only makes lockstep slower).
    """
    import subprocess
    import sys

    cfg = params.validate({'path': 'circle', 'max_steps': 200, 'plant': 'mechanics',
                           'estimate_stiffness': True, 'measurement_timeout': 0.01})
    log = run_closed_loop(cfg)
    burn = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(2)]
    try:
        mon = _run_graph(cfg, ros_context, timeout=600.0)
    finally:
        for p in burn:
            p.kill()
            p.wait()
    _assert_same_run(log, mon)


def _assert_same_run(log, mon):
    N = len(log)
    x, dy = mon.series(N)
    assert not np.isnan(x).any() and not np.isnan(dy).any()
    assert np.max(np.abs(x - log.x)) <= 1e-9            # same tip trajectory [m]
    assert np.max(np.abs(dy - log.dy)) <= 1e-12         # same increments [m]
    codes = np.array([int(mon.status[k].code) for k in range(N)])
    assert np.array_equal(codes, log.qp_code)
    for k in np.flatnonzero(log.phase == TRACK):       # the J / K each step used
        assert np.array_equal(mon.status[k].J, log.J[k])
        assert np.array_equal(mon.status[k].K, log.K[k])
    # and it stopped where the loop stops: one DONE, no command past the last step
    assert mon.status[N].code == StepCode.DONE and mon.status[N].phase == 'done'
    assert max(mon.cmds) == N - 1
    # the tracking is real (not two identical failures): the tip got onto the path
    err = np.linalg.norm(log.x[-50:] - log.x_d[-50:], axis=1)
    assert err.max() < 2e-3
    # every status once the start is known says where tracking started
    start = log.probe_steps
    assert all(mon.status[k].track_start == start for k in range(max(start - 1, 0), N + 1))
    assert sorted(mon.refs) == list(range(start, N + 1))


@pytest.mark.parametrize('values', [
    {'path': 'square', 'max_steps': 250, 'delay_steps': 2},
    {'path': 'circle', 'max_steps': 250, 'plant': 'mechanics', 'estimate_stiffness': True,
     'backlash': 1e-4},
], ids=['delay-2', 'backlash'])
def test_lockstep_graph_with_delay_or_dead_band_equals_in_process_loop(ros_context, values):
    """
    The probe's length depends on what it measures (the delay, the dead band).

    The graph learns the tracking start from the controller's status and still computes what the
    loop computes.
    """
    cfg = params.validate(values)
    log = run_closed_loop(cfg)
    assert log.probe_steps > probe_step_count(cfg)       # longer than the nominal probe
    mon = _run_graph(cfg, ros_context)
    _assert_same_run(log, mon)
    # the probe-complete status carries J0 / K0 and the probe report, exactly
    with_j0 = [k for k, st in mon.status.items() if st.J0 is not None]
    assert with_j0 == [log.probe_steps - 1]
    st = mon.status[with_j0[0]]
    assert st.delay == log.meta['delay'] == int(cfg['delay_steps'])
    for key in ('sigma_x', 'sigma_tau', 'deadband'):
        assert np.array_equal(getattr(st, key), log.meta[key]), key
    assert np.array_equal(st.J0, log.meta['J0'])
    if cfg['backlash'] > 0:
        assert np.all(st.deadband[1:] > 0.5 * cfg['backlash'])
    # the estimator echoes the start and the delay it pairs across
    est = mon.est[len(log) - 1]
    assert est.track_start == log.probe_steps and est.delay == log.meta['delay']


def test_lockstep_protocol_on_every_topic(ros_context):
    cfg = params.validate({'path': 'square', 'max_steps': 60})
    P = probe_step_count(cfg)
    N = total_steps(cfg, path_for(cfg))
    with InProcessGraph(cfg, ros_context) as g:
        assert g.run(30)
        mon = g.monitor
        # a node that joins late still gets the latched path (one lap, frame task)
        late = Monitor(cfg['rate'], context=ros_context, name='late_joiner')
        got = []
        sub = protocol.subscription(late, 'reference_path', got.append)
        g.executor.add_node(late)
        assert g.spin_until(lambda: bool(got), 10.0)
        lap = protocol.parse_path(got[0], 'reference_path')
        assert got[0].header.frame_id == 'task'
        assert np.allclose(lap[:, [0, 2]], path_for(cfg.with_(laps=1.0)).points)
        late.destroy_subscription(sub)
        g.executor.remove_node(late)
        late.destroy_node()
    # one measurement per step 0..N, stamped t_k = round(k * 1e9 / rate)
    assert sorted(mon.tips) == list(range(N + 1))
    assert sorted(mon.joints) == list(range(N + 1))
    assert all(mon.joints[k].ns == step_ns(k, cfg['rate']) for k in mon.joints)
    # no reference while probing, one per tracking step (and the one past the end)
    assert sorted(mon.refs) == list(range(P, N + 1))
    assert np.array_equal(mon.refs[P], path_for(cfg).points[0])
    # J0 / K0 only on the step the probe completes; phases probe -> track -> done
    with_j0 = [k for k, st in mon.status.items() if st.J0 is not None]
    assert with_j0 == [P - 1]
    assert [mon.status[k].phase for k in (0, P - 1, P, N - 1, N)] == [
        'probe', 'probe', 'track', 'track', 'done']
    keys = set(mon.status[P + 5].values)
    assert {'code', 'reason', 'phase', 'solve_time', 'wall_time', 'iterations', 'dy', 'dx_cmd',
            'tau_pred', 'J', 'K', 'jacobian_age_steps', 'jacobian_age_s', 'late_cycles',
            'step'} <= keys
    assert mon.status[P + 5].values['jacobian_age_steps'] == '0'
    # estimator: waits through the probe, takes J0 at step P, then updates
    est = mon.est
    assert est[0].code == EstimatorCode.WAITING and est[P - 1].code == EstimatorCode.WAITING
    assert est[P].code == EstimatorCode.INITIALISED
    # J = (J0 / w) * w: the estimator's normalisation, equal to J0 up to rounding
    assert np.allclose(est[P].J, mon.status[P - 1].J0, rtol=1e-14, atol=0.0)
    codes = {est[k].code for k in range(P + 1, N)}
    assert codes <= {EstimatorCode.UPDATED, EstimatorCode.SKIPPED}
    assert est[N - 1].revision > 0
    # the tracking start and the probe report are on the wire
    assert all(mon.status[k].track_start is None for k in range(P - 1))
    assert all(mon.status[k].track_start == P for k in range(P - 1, N + 1))
    st = mon.status[P - 1]
    assert st.delay == 0 and st.sigma_x.shape == (2,) and st.sigma_tau.shape == (3,)
    assert np.array_equal(st.deadband, np.zeros(3))
    assert mon.status[P].delay is None
    assert est[P].track_start == P and est[0].track_start is None


def test_run_state_on_its_own_latched_topic_when_it_changes(ros_context):
    """
    Check that the run state is on its own latched topic whenever it changes.

    The topic controller/phase carries the status of each change of the run state (the first
    answer, the probe complete, tracking, done) and at most one more per PHASE_PERIOD of wall
    time; every one equals the controller/status of its step; a node that joins after the run
    gets the last one, with the whole state. Only the estimator (and the monitor) follow
    controller/status; the plant and the trajectory take the run state.
    """
    import time

    from continuum_control.nodes.controller_node import PHASE_PERIOD

    cfg = params.validate({'path': 'square', 'max_steps': 60})
    P = probe_step_count(cfg)
    N = total_steps(cfg, path_for(cfg))
    with InProcessGraph(cfg, ros_context) as g:
        ctrl = g.nodes['controller']
        t0 = time.monotonic()
        assert g.run(30)
        wall = time.monotonic() - t0
        mon = g.monitor
        assert g.spin_until(lambda: mon.phase_log and mon.phase_log[-1].phase == 'done', 5.0)
        subs = {t: sorted(i.node_name for i in ctrl.get_subscriptions_info_by_topic(
            ctrl.resolve_topic_name(t))) for t in ('controller/status', 'controller/phase',
                                                   'jacobian_estimator/status')}
        late = Monitor(cfg['rate'], context=ros_context, name='late_joiner')
        got = []
        sub = protocol.subscription(late, 'controller/phase', got.append)
        g.executor.add_node(late)
        assert g.spin_until(lambda: bool(got), 10.0)
        g.spin_until(lambda: False, 0.2)
        late.destroy_subscription(sub)
        g.executor.remove_node(late)
        late.destroy_node()
    assert subs == {'controller/status': ['graph_monitor', 'jacobian_estimator'],
                    'controller/phase': ['graph_monitor', 'plant', 'trajectory'],
                    'jacobian_estimator/status': ['controller', 'graph_monitor']}
    phases = mon.phase_log

    def key(st):
        return (st.code.name if st.code in (StepCode.DONE, StepCode.PROBE_FAILED)
                else st.phase, st.track_start)

    changes = [st for i, st in enumerate(phases) if i == 0 or key(st) != key(phases[i - 1])]
    assert [(st.step, key(st)) for st in changes] == [
        (0, ('probe', None)), (P - 1, ('probe', P)), (P, ('track', P)), (N, ('DONE', P))]
    assert changes[1].J0 is not None
    assert len(phases) - len(changes) <= wall / PHASE_PERIOD + 1
    for st in phases:   # a copy of the status of its step, identity keys included
        assert any(s.values == st.values for s in mon.status_log if s.step == st.step)
        assert (st.run_id, st.instance) == (ctrl.ident.run_id, ctrl.ident.instance)
    # the late joiner: the last run state only, everything in it
    assert len(got) == 1
    last = protocol.parse_controller_status(got[0])
    assert (last.phase, last.code, last.step, last.track_start) == ('done', StepCode.DONE, N, P)
    assert last.values == phases[-1].values


def test_realtime_graph_runs_and_counts_late_cycles(ros_context):
    cfg = params.validate({'path': 'circle', 'timing': 'realtime', 'rate': 100.0, 'max_steps': 120,
                           'jacobian_init': 'surrogate'})
    N = total_steps(cfg, path_for(cfg))
    with InProcessGraph(cfg, ros_context) as g:
        assert g.run(30)
        mon = g.monitor
        plant = g.nodes['plant']
        assert plant.ticks >= N
    # behaviour, not rates (a busy machine misses ticks; bench_graph.py reports the rate):
    # every tick the plant applied something other than the answer to the previous
    # measurement is counted late, and the count is reported in the status
    tracked = [st for st in mon.status.values() if st.phase == 'track']
    assert tracked
    late = mon.status[max(mon.status)].late_cycles
    misses = sum(1 for k in range(1, N) if k in mon.joints and (k - 1) in mon.cmds
                 and k in mon.status and not np.allclose(
                     mon.joints[k].velocity / cfg['rate'], mon.cmds[k - 1], atol=1e-12))
    assert misses <= late <= N
    # and the tip moved toward the path (not a frozen graph)
    last = max(k for k in mon.tips if k < N)
    start_err = np.linalg.norm(mon.tips[0] - path_for(cfg).points[0])
    assert np.linalg.norm(mon.tips[last] - mon.refs.get(last, path_for(cfg).points[-1])) < \
        0.5 * start_err


def test_realtime_graph_with_a_delay_probes_it_and_tracks(ros_context):
    """
    Realtime, measurements one step late.

    The probe measures the delay (at least 1: a late answer adds to it), announces the start, and
    the loop tracks the path to the end.
    """
    cfg = params.validate({'path': 'circle', 'timing': 'realtime', 'rate': 100.0, 'max_steps': 200,
                           'delay_steps': 1})
    with InProcessGraph(cfg, ros_context) as g:
        assert g.run(60), f'graph did not finish: last step {g.monitor.last_step}'
        mon = g.monitor
    assert not mon.failed
    with_j0 = [st for st in mon.status.values() if st.J0 is not None]
    assert len(with_j0) == 1
    st0 = with_j0[0]
    start = st0.step + 1
    assert st0.delay >= 1 and st0.track_start == start
    done = [st for st in mon.status.values() if st.phase == 'done']
    assert done and done[0].track_start == start
    assert done[0].step >= start + 200 - 1
    # references only from the announced start
    assert min(mon.refs) >= start
    # how many ticks get answered, and how closely a late-answering loop follows, are
    # rates: a busy machine skips some and answers late (1.0 mm median on a quiet one;
    # 12-115 mm at a load of 8, with the probe's delay 2-3 steps: late answers add to it,
    # before and after the late-command work of issue #22 alike): not asserted here;
    # bench_graph.py reports them. Behaviour: it tracks, neither frozen nor diverging:
    # over the last 50 tracking steps the tip moves along (the circle goes about 12 mm in
    # them) and stays inside the workspace around its reference (the path is 80 mm across)
    tracked = [st for st in mon.status.values() if st.phase == 'track']
    assert tracked
    ks = sorted(k for k in mon.refs if k in mon.tips and start + 150 <= k < start + 200)
    assert len(ks) >= 10
    err = np.array([np.linalg.norm(mon.tips[k] - mon.refs[k]) for k in ks])
    moved = sum(np.linalg.norm(mon.tips[b] - mon.tips[a]) for a, b in zip(ks, ks[1:]))
    assert moved > 2e-3, f'the tip moved {1e3 * moved:.2f} mm in the last tracking steps'
    assert np.median(err) < 0.15, f'median error {1e3 * np.median(err):.1f} mm: diverged'
