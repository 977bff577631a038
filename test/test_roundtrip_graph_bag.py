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
Round trip: a run recorded from the node graph, read back from the bag alone, scored.

The scores from the bag equal the in-process loop's for the same configuration (lockstep
makes the graph compute exactly what the loop computes); only the timings differ.
"""
import numpy as np
import pytest

pytest.importorskip('rclpy')

from conftest import spin_until  # noqa: E402, I100
from continuum_control.analysis.runs import load_run  # noqa: E402
from continuum_control.core import params  # noqa: E402
from continuum_control.core.loop import run_closed_loop  # noqa: E402
from continuum_control.core.scoring import score_log  # noqa: E402
from continuum_control.nodes.graph import InProcessGraph  # noqa: E402
from continuum_control.nodes.recorder_node import RecorderNode  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402


@pytest.mark.parametrize('values', [
    {'path': 'square', 'max_steps': 220, 'tip_noise': 5e-5, 'seed': 3},
    {'path': 'pentagon', 'max_steps': 200, 'plant': 'mechanics', 'estimate_stiffness': True},
    {'path': 'square', 'max_steps': 200, 'delay_steps': 2, 'backlash': 5e-5},
])
def test_recorded_graph_run_scores_like_the_in_process_run(ros_context, tmp_path, values):
    cfg = params.validate(values)
    overrides = [Parameter('output_dir', value=str(tmp_path)),
                 Parameter('run_name', value='rt'), Parameter('flush_period', value=0.2)]
    for name, v in cfg.items():
        overrides.append(Parameter(name, value=[float(e) for e in v] if isinstance(v, tuple)
                                   else v))
    # everything but the plant first, then the recorder, then the plant: step 0 is recorded
    sections = (params.TRAJECTORY, params.ESTIMATOR, params.CONTROLLER)
    g = InProcessGraph(cfg, ros_context, sections=sections)
    rec = RecorderNode(context=ros_context, parameter_overrides=overrides)
    g.executor.add_node(rec)
    try:
        subs = ('joint_states', 'tip', 'command', 'controller/status', 'reference',
                'jacobian_estimator/status')
        assert spin_until(g.executor, lambda: all(
            rec.count_publishers(rec.resolve_topic_name(t)) > 0 for t in
            ('command', 'controller/status', 'jacobian_estimator/status', 'reference_path')),
            timeout=20)
        g.start(params.PLANT)
        assert spin_until(g.executor, lambda: all(
            g.nodes[params.PLANT].count_subscribers(g.nodes[params.PLANT].resolve_topic_name(t))
            >= 1 for t in subs[:2]), timeout=20)
        assert g.run(60), f'graph did not finish: last step {g.monitor.last_step}'
        # let the last messages reach the recorder before closing the bag
        n_steps = g.monitor.last_step + 1
        assert spin_until(g.executor, lambda: rec.stats.get('/tip', 0) >= n_steps, timeout=10)
    finally:
        g.executor.remove_node(rec)
        rec.destroy_node()
        g.close()

    run = load_run(tmp_path / 'rt', warn=False)
    log = run_closed_loop(cfg)
    s_bag, s_mem = run.score, score_log(log)
    assert run.cfg['path'] == cfg['path'] and run.cfg['plant'] == cfg['plant']
    assert run.log.probe_steps == log.probe_steps      # the announced track_start
    # same rows, same numbers
    m = log.tracking
    np.testing.assert_allclose(run.log.x[run.log.tracking], log.x[m], atol=1e-12)
    # the plant published the true tensions (ground_truth/joint_states): scored as such
    np.testing.assert_allclose(run.log.tau_true[run.log.tracking], log.tau_true[m], atol=1e-12)
    assert s_bag.tip_source == s_bag.tension_source == 'true'
    for field in ('steps', 'converged', 'convergence_step', 'tension_violations',
                  'slack_steps', 'status_counts', 'path', 'tip_source', 'tension_source',
                  'measured_tension_violations', 'held_steps', 'recovering_steps',
                  'longest_frozen', 'failed', 'fail_reasons'):
        assert getattr(s_bag, field) == getattr(s_mem, field), field
    for field in ('error', 'deviation', 'edge_deviation'):
        a, b = getattr(s_bag, field), getattr(s_mem, field)
        if a is None:
            assert b is None
            continue
        np.testing.assert_allclose([a.mean, a.rms, a.p95, a.max], [b.mean, b.rms, b.p95, b.max],
                                   rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(s_bag.tension_min, s_mem.tension_min, rtol=1e-12)
    np.testing.assert_allclose(s_bag.tension_max, s_mem.tension_max, rtol=1e-12)
    np.testing.assert_allclose([s_bag.t_bb_min, s_bag.t_bb_max], [s_mem.t_bb_min, s_mem.t_bb_max],
                               rtol=1e-12)
