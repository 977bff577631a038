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
Live parameter changes.

Recorded on /parameter_events, listed by analyze, and the score counts tension violations against
the bounds in force at each step.
"""
from __future__ import annotations

from continuum_control.analysis import paramevents as pe
from continuum_control.core import params
from continuum_control.core.scoring import score_log
import numpy as np
import pytest


def test_score_uses_per_step_bounds():
    from continuum_control.core.loop import run_closed_loop

    log = run_closed_loop(params.validate({'path': 'square', 'max_steps': 80}))
    tau_max = float(log.tau[log.tracking][:, 1:].max())
    base = score_log(log)
    assert base.tension_violations == 0
    lo = np.full(len(log), float(log.cfg['tau_min']))
    hi = np.full(len(log), float(log.cfg['tau_max']))
    assert score_log(log, bounds=(lo, hi)).tension_violations == 0
    hi[len(log) // 2:] = tau_max - 1e-3           # tightened live half-way
    tight = score_log(log, bounds=(lo, hi))
    assert 0 < tight.tension_violations <= int(np.sum(log.tracking[len(log) // 2:]))


def test_changes_from_events_track_the_old_value():
    from types import SimpleNamespace as NS

    def par(name, v):
        return NS(name=name, value=NS(type=3, double_value=v))

    events = [(10, NS(node='/controller', new_parameters=[par('tau_max', 3.0)],
                      changed_parameters=[], deleted_parameters=[])),
              (20, NS(node='/controller', new_parameters=[],
                      changed_parameters=[par('tau_max', 2.5)], deleted_parameters=[])),
              (30, NS(node='/ns/controller', new_parameters=[],
                      changed_parameters=[par('tau_max', 2.0)], deleted_parameters=[]))]
    ch = pe.changes_from_events(events, {'tau_max': 2.8})
    assert [(c.node, c.name, c.old, c.new) for c in ch] == [
        ('controller', 'tau_max', 3.0, 2.5), ('controller', 'tau_max', 2.5, 2.0)]
    ch = pe.step_of_changes(ch, np.arange(5), np.array([5, 15, 25, 35, np.nan]))
    assert [c.step for c in ch] == [2, 3]
    lo, hi = pe.tension_bounds(ch, np.arange(5), 0.3, 3.0)
    assert hi.tolist() == [3.0, 3.0, 2.5, 2.0, 2.0] and (lo == 0.3).all()
    assert 'from step 2: controller tau_max 3 -> 2.5' == ch[0].format()
    assert 'from step 2 (t = 0.02 s): controller tau_max 3 -> 2.5' == ch[0].format(100.0)


@pytest.mark.ros
def test_live_tau_max_change_is_recorded_and_shows_in_analyze(ros_context, tmp_path, capsys):
    pytest.importorskip('rclpy')
    from conftest import spin_until
    from continuum_control.analysis import cli
    from continuum_control.analysis.runs import load_run
    from continuum_control.nodes.graph import InProcessGraph
    from continuum_control.nodes.recorder_node import RecorderNode
    from rclpy.parameter import Parameter

    cfg = params.validate({'path': 'square', 'max_steps': 200, 'jacobian_init': 'surrogate'})
    overrides = [Parameter('output_dir', value=str(tmp_path)),
                 Parameter('run_name', value='pe'), Parameter('flush_period', value=0.2)]
    for name, v in cfg.items():
        overrides.append(Parameter(name, value=[float(e) for e in v] if isinstance(v, tuple)
                                   else v))
    g = InProcessGraph(cfg, ros_context, sections=(params.TRAJECTORY, params.ESTIMATOR,
                                                   params.CONTROLLER))
    rec = RecorderNode(context=ros_context, parameter_overrides=overrides)
    g.executor.add_node(rec)
    try:
        assert spin_until(g.executor, lambda: all(
            rec.count_publishers(rec.resolve_topic_name(t)) > 0 for t in
            ('command', 'controller/status', 'jacobian_estimator/status', 'reference_path',
             '/parameter_events')), timeout=20)
        g.start(params.PLANT)
        plant = g.nodes[params.PLANT]
        assert spin_until(g.executor, lambda: all(
            plant.count_subscribers(plant.resolve_topic_name(t)) >= 1
            for t in ('joint_states', 'tip')), timeout=20)
        assert g.spin_until(lambda: g.monitor.last_step >= 60, 30)
        ctrl = g.nodes[params.CONTROLLER]
        r = ctrl.set_parameters([Parameter('tau_max', value=2.5)])
        assert r[0].successful
        k_change = g.monitor.last_step
        assert g.run(60)
        n_steps = g.monitor.last_step + 1
        assert spin_until(g.executor, lambda: rec.stats.get('/tip', 0) >= n_steps
                          and rec.stats.get('/parameter_events', 0) >= 1, timeout=10)
    finally:
        g.executor.remove_node(rec)
        rec.destroy_node()
        g.close()
    run = load_run(tmp_path / 'pe', warn=False)
    mine = [c for c in run.param_changes if c.name == 'tau_max']
    assert len(mine) == 1, run.param_changes
    c = mine[0]
    assert (c.node, c.old, c.new) == ('controller', 3.0, 2.5)
    assert k_change <= c.step <= k_change + 3
    lo, hi = run.tension_bounds
    k = run.log.k
    assert (hi[k < c.step] == 3.0).all() and (hi[k >= c.step] == 2.5).all()
    assert (lo == float(cfg['tau_min'])).all()
    assert any('tension bounds changed live' in n for n in run.notes)
    assert cli.main([str(tmp_path / 'pe')]) == 0
    out = capsys.readouterr().out
    assert 'live parameter changes' in out
    t = c.step / float(cfg['rate'])
    assert f'from step {c.step} (t = {t:.2f} s): controller tau_max 3 -> 2.5' in out
