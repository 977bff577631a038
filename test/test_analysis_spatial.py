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
The analysis of a spatial run (issue #11): n and m from the recorded configuration.

A 4-tendon and a 3-tendon spatial surrogate run in process, written as bags
(``runs.write_run_bag``) and read back (``runs.load_run``): the tip is (x, y, z), the
tensions n + 1 columns, J 3 x n; the figures, the report, ``analyze`` and
``paper_compare`` take them without a planar assumption.
"""
from __future__ import annotations

import json
import math

from continuum_control.analysis import cli, figures, paper, report, runs
from continuum_control.core import scoring
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
import numpy as np
import pytest

pytest.importorskip('rosbags')
from rosbags.rosbag2 import Reader  # noqa: E402

MM = 1e3
FIELDS = ('k', 'phase', 'x', 'x_true', 'x_d', 'y', 'tau', 't_bb', 'dy', 'dx_cmd', 'qp_code',
          'qp_time', 'step_time', 'tau_pred', 'J', 'K', 'est_code', 'tau_true', 'backbone')
ANGLES = {4: [0.0, 90.0, 180.0, 270.0], 3: [90.0, 210.0, 330.0]}


def spatial_config(n: int, **over) -> dict:
    """Return a spatial surrogate configuration with ``n`` tendons (the brief's 4-tendon one)."""
    na = n + 1
    cfg = {'task_space': 'spatial', 'tendon_angles': ANGLES[n], 'tau0': [1.65] * na,
           'plant_stiffness': [90.0] + [400.0] * n, 'stiffness': [90.0] + [400.0] * n,
           'dy_max': [1e-3] * na, 'dy_min': [-1e-3] * na,
           'travel_min': [-0.1] + [-0.02] * n, 'travel_max': [0.1] + [0.02] * n,
           'probe_delta': [5e-4] + [2e-5] * n, 'probe_delta_max': [1e-2] + [2e-3] * n,
           'actuator_step_max': [1e-2] + [2e-3] * n, 'path': 'square',
           'path_center': [0, 0, -0.02], 'max_steps': 150, 'tip_noise': 5e-5}
    cfg.update(over)
    return cfg


@pytest.fixture(scope='module', params=[4, 3])
def spatial(request, tmp_path_factory):
    """(in-process log, its bag, the bag loaded) of an n-tendon spatial run."""
    n = request.param
    log = run_closed_loop(spatial_config(n), record_backbone=True)
    bag = runs.write_run_bag(tmp_path_factory.mktemp(f'sp{n}') / f'spatial_{n}', log)
    return log, bag, runs.load_run(bag)


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == 'f')


def _eq(x, y, where='score'):
    if isinstance(x, dict):
        assert x.keys() == y.keys(), where
        for k in x:
            _eq(x[k], y[k], f'{where}.{k}')
    elif isinstance(x, (list, tuple)):
        assert len(x) == len(y), where
        for i, (u, v) in enumerate(zip(x, y)):
            _eq(u, v, f'{where}[{i}]')
    elif isinstance(x, float) and math.isnan(x):
        assert isinstance(y, float) and math.isnan(y), where
    else:
        assert x == y, (where, x, y)


def _first_message(bag, topic: str):
    from continuum_control.analysis import bagio

    store = bagio.typestore()
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == topic]
        for c, _, raw in r.messages(connections=conns):
            return store.deserialize_cdr(raw, c.msgtype)
    raise AssertionError(f'no {topic} message')


def test_spatial_bag_gives_back_the_runlog_and_its_score(spatial):
    log, _, run = spatial
    n_act = log.cfg.n_act
    assert run.notes == [] and run.missing == []
    assert dict(run.cfg) == dict(log.cfg) and run.cfg.spatial
    assert run.log.x.shape == (len(log), 3) and run.log.tau.shape == (len(log), n_act)
    assert run.log.J.shape == (len(log), 3, n_act)
    for f in FIELDS:
        assert _same(getattr(run.log, f), getattr(log, f)), f
    # the tip really leaves the x-z plane: y is read from the PointStamped, not dropped
    assert np.nanmax(np.abs(log.x[:, 1])) > 5e-3
    np.testing.assert_array_equal(run.recorded_path, log.path.polyline)
    assert run.recorded_path.shape[1] == 3
    _eq(run.score.as_dict(), scoring.score_log(log, run.score.step_rate_hz).as_dict())
    assert len(run.score.tension_min) == log.cfg.n_tendons
    assert run.score.converged and run.score.deviation.n > 0


def test_spatial_bag_names_joints_and_task_rows_from_the_config(spatial):
    log, bag, _ = spatial
    js = _first_message(bag, '/joint_states')
    assert tuple(js.name) == log.cfg.actuator_names
    assert js.name[1] == 'tendon_1' and len(js.name) == log.cfg.n_act
    J = _first_message(bag, '/jacobian')
    assert [d.label for d in J.layout.dim] == [
        'x,y,z', ','.join(log.cfg.actuator_names)]
    assert [d.size for d in J.layout.dim] == [3, log.cfg.n_act]
    tip = _first_message(bag, '/tip')
    np.testing.assert_array_equal([tip.point.x, tip.point.y, tip.point.z], log.x[0])


def _line(plot, label):
    found = [ln for ax in plot.fig.axes for ln in ax.get_lines() if ln.get_label() == label]
    assert len(found) == 1, (label, [ln.get_label() for ax in plot.fig.axes
                                     for ln in ax.get_lines()])
    return found[0]


def test_spatial_tip_path_is_3d_with_the_deviation_over_time(spatial):
    log, _, run = spatial
    p = figures.tip_path(run)
    assert p.fig.axes[0].name == '3d'
    x, y, z = _line(p, 'tracked tip').get_data_3d()
    np.testing.assert_array_equal(np.column_stack([x, y, z]), log.x * MM)
    np.testing.assert_array_equal(np.column_stack(p.lines['reference']),
                                  log.path.polyline * MM)
    np.testing.assert_array_equal(np.column_stack(p.lines['true tip']), log.x_true * MM)
    t, d = _line(p, 'path deviation').get_data()
    np.testing.assert_allclose(t, log.t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(d, log.path.deviation(log.x) * MM)
    _, dt = p.lines['true path deviation']
    np.testing.assert_array_equal(dt, log.path.deviation(log.x_true) * MM)


def test_spatial_tensions_one_line_per_named_tendon(spatial):
    log, _, run = spatial
    p = figures.tensions(run)
    names = log.cfg.actuator_names
    assert [k for k in p.lines if k.startswith('tendon')] == list(names[1:])
    for i, name in enumerate(names[1:], start=1):
        np.testing.assert_array_equal(_line(p, name).get_data()[1], log.tau[:, i])
    np.testing.assert_array_equal(_line(p, 'T_bb').get_data()[1], log.t_bb)
    assert set(p.lines['tau_min'][1]) == {log.cfg['tau_min']}


def test_spatial_backbone_snapshots_are_the_recorded_3d_shapes(spatial):
    log, _, run = spatial
    p = figures.backbone_snapshots(run, n=5)
    rows = figures.shape_rows(log.backbone, figures.snapshot_rows(log, 5))
    labels = [k for k in p.lines if k.startswith('backbone t=')]
    assert len(labels) == len(rows) >= 4
    for r, lab in zip(rows, labels):
        np.testing.assert_array_equal(np.column_stack(p.lines[lab]), log.backbone[r] * MM)
    L = log.cfg['backbone_length']
    ref = np.column_stack(p.lines['reference'])
    np.testing.assert_array_equal(ref, (log.path.polyline + [0.0, 0.0, L]) * MM)
    # the tip of each recorded backbone is the measured-free true tip at (x, y, L + z)
    for r in rows:
        np.testing.assert_allclose(log.backbone[r, -1], log.x_true[r] + [0.0, 0.0, L],
                                   atol=1e-9)


def test_spatial_internal_figures_name_rows_and_columns_from_the_config(spatial):
    log, _, run = spatial
    names = log.cfg.actuator_names
    jp = figures.jacobian(run)
    assert len(jp.fig.axes) == 3
    for r in range(3):
        for c, name in enumerate(names):
            np.testing.assert_array_equal(_line(jp, f'J[{r},{c}] {name}').get_data()[1],
                                          log.J[:, r, c])
    assert [ax.get_ylabel() for ax in jp.fig.axes] == [f'd {a} / dy [m/m]' for a in 'xyz']
    cp = figures.commands(run)
    assert len(cp.fig.axes) == log.cfg.n_act
    for i, name in enumerate(names):
        np.testing.assert_array_equal(_line(cp, name).get_data()[1], log.dy[:, i] * MM)


def test_every_figure_and_the_report_for_a_spatial_run(spatial, tmp_path):
    log, bag, run = spatial
    files = figures.save_all(run, tmp_path / 'figs', formats=('png',), dpi=40)
    assert len(files) == len(figures.FIGURES)
    assert all(f.read_bytes()[:4] == b'\x89PNG' for f in files)
    for fn in figures.FIGURES.values():   # a bare in-process RunLog too
        assert fn(log).lines
    out, failures = report.write_report([bag], tmp_path / 'r.html', dpi=40)
    page = out.read_text(encoding='utf-8')
    assert failures == []
    assert page.count('src="data:image/png;base64,') == len(figures.FIGURES)
    assert 'task space: spatial, tip (x, y, z)' in page
    for j in range(1, log.cfg.n_tendons + 1):
        assert f'<td class="metric">tendon {j} min / max [N]</td>' in page
    assert 'tendon L min' not in page


def test_analyze_reports_the_task_space(spatial, capsys):
    log, bag, _ = spatial
    assert cli.main([str(bag)]) == 0
    out = capsys.readouterr().out
    assert f'{log.cfg.n_tendons} tendons: tendon_1 at {ANGLES[log.cfg.n_tendons][0]:g} deg' \
        in out
    assert cli.main([str(bag), '--json']) == 0
    doc = json.loads(capsys.readouterr().out)[0]
    assert doc['task_space'] == 'spatial' and doc['task_names'] == ['x', 'y', 'z']
    assert doc['actuator_names'] == list(log.cfg.actuator_names)


def test_paper_compare_says_the_papers_figures_are_planar(spatial, tmp_path, capsys):
    _, bag, run = spatial
    planar = run_closed_loop(validate({'path': 'square', 'max_steps': 250}), record_backbone=True)
    pbag = runs.write_run_bag(tmp_path / 'planar_square', planar)
    assert paper.main(['--bags', str(bag), str(pbag)]) == 0
    out = capsys.readouterr().out
    assert "square (spatial): the paper's figures are planar" in out
    rows = paper.comparison_rows({'square (spatial)': run.score, 'square': planar_score(pbag)},
                                 spatial={'square (spatial)'})
    spatial_rows = [r for r in rows if r[0] == 'square (spatial)']
    assert spatial_rows == [('square (spatial)', "the paper's figures", 'planar (x_lat, x_ax)',
                             'spatial run (x, y, z)', 'not compared')]
    # the planar run's rows are those of a planar-only comparison
    assert [r for r in rows if r[0] == 'square'] == paper.comparison_rows(
        {'square': planar_score(pbag)})
    for row in rows:
        assert row[3] in out and row[4] in out


def planar_score(bag):
    return runs.load_run(bag, warn=False).score


def test_without_backbone_load_t_bb_is_the_mean_tendon_tension(spatial, tmp_path):
    log, _, _ = spatial
    keep = ('/clock', 'joint_states', 'tip', 'ground_truth/tip', 'reference', 'command',
            'controller/status', 'jacobian_estimator/status', 'run_config', 'reference_path')
    run = runs.load_run(runs.write_run_bag(tmp_path / 'no_bl', log, topics=keep), warn=False)
    assert 'no backbone_load: T_bb computed as the mean tendon tension' in run.notes
    np.testing.assert_allclose(run.log.t_bb, log.tau[:, 1:].mean(axis=1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.log.t_bb, log.t_bb, rtol=0, atol=1e-12)


def test_a_planar_and_a_spatial_run_in_one_report(spatial, tmp_path):
    log, bag, run = spatial
    planar = run_closed_loop({'path': 'square', 'laps': 0.2}, record_backbone=True)
    pbag = runs.write_run_bag(tmp_path / 'planar', planar)
    out, failures = report.write_report([pbag, bag], tmp_path / 'both.html', dpi=30)
    page = out.read_text(encoding='utf-8')
    assert failures == [] and page.count('data:image/png') == 2 * len(figures.FIGURES)
    assert 'tendon L min / max [N]' in page and 'tendon 1 min / max [N]' in page
    assert page.count('task space: spatial') == 1    # the planar section has no such line
