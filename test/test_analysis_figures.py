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

"""Figures: every figure for every path, and the drawn lines are the recorded series."""
from __future__ import annotations

from continuum_control.analysis import figures, runs
from continuum_control.core.loop import run_closed_loop
import numpy as np
import pytest

pytest.importorskip('rosbags')
MM = 1e3


@pytest.fixture(scope='module', params=['circle', 'pentagon', 'square'])
def run_and_log(request, tmp_path_factory):
    log = run_closed_loop({'path': request.param, 'laps': 0.5}, record_backbone=True)
    bag = runs.write_run_bag(tmp_path_factory.mktemp('bags') / request.param, log)
    return runs.load_run(bag), log


def _line(plot, label):
    """Return the Line2D with this label, from the figure itself (not the returned dict)."""
    found = [ln for ax in plot.fig.axes for ln in ax.get_lines() if ln.get_label() == label]
    assert len(found) == 1, (label, [ln.get_label() for ax in plot.fig.axes
                                     for ln in ax.get_lines()])
    return found[0]


def _xy(line):
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def test_every_figure_is_written_for_every_path(run_and_log, tmp_path):
    run, _ = run_and_log
    files = figures.save_all(run, tmp_path, formats=('png', 'svg'))
    assert len(files) == 2 * len(figures.FIGURES)
    for name in figures.FIGURES:
        png = tmp_path / f'{run.name}_{figures.FIGURES[name](run).name}.png'
        svg = png.with_suffix('.svg')
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert b'<svg' in svg.read_bytes()[:2000]
        assert png.stat().st_size > 5000


def test_tip_path_lines_are_the_recorded_tip_and_reference(run_and_log):
    run, log = run_and_log
    p = figures.tip_path(run)
    x, y = _xy(_line(p, 'tracked tip'))
    np.testing.assert_array_equal(x, log.x[:, 0] * MM)
    np.testing.assert_array_equal(y, log.x[:, 1] * MM)
    rx, ry = _xy(_line(p, 'reference'))
    np.testing.assert_array_equal(rx, log.path.polyline[:, 0] * MM)
    np.testing.assert_array_equal(ry, log.path.polyline[:, 1] * MM)
    np.testing.assert_array_equal(p.lines['tracked tip'][0], x)


def test_tension_lines_are_the_recorded_tensions(run_and_log):
    run, log = run_and_log
    p = figures.tensions(run)
    for i, name in ((1, 'tendon_left'), (2, 'tendon_right')):
        t, v = _xy(_line(p, name))
        np.testing.assert_allclose(t, log.t, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(v, log.tau[:, i])
    np.testing.assert_array_equal(_xy(_line(p, 'T_bb'))[1], log.t_bb)
    assert set(_xy(_line(p, 'tau_min'))[1]) == {log.cfg['tau_min']}
    assert set(_xy(_line(p, 'tau_max'))[1]) == {log.cfg['tau_max']}


def test_error_line_is_the_tracking_error_against_distance(run_and_log):
    run, log = run_and_log
    p = figures.error_vs_distance(run)
    m = log.tracking
    s, e = _xy(_line(p, 'tracking error'))
    np.testing.assert_array_equal(e, np.linalg.norm(log.x[m] - log.x_d[m], axis=1) * MM)
    ref = log.x_d[m]
    expected_s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(ref, axis=0), axis=1))])
    np.testing.assert_array_equal(s, expected_s * MM)
    np.testing.assert_allclose(s[-1] / MM, log.path.distance_along(int(m.sum()))[-1],
                               rtol=1e-9)
    _, d = _xy(_line(p, 'path deviation'))
    np.testing.assert_array_equal(d, log.path.deviation(log.x[m]) * MM)


def test_backbone_snapshots_are_recorded_shapes(run_and_log):
    run, log = run_and_log
    p = figures.backbone_snapshots(run, n=5)
    rows = figures.snapshot_rows(run.log, 5)
    assert len(rows) >= 4 and rows[0] == 0
    labels = [k for k in p.lines if k.startswith('backbone t=')]
    assert len(labels) == len(rows)
    for r, lab in zip(rows, labels):
        x, z = p.lines[lab]
        np.testing.assert_array_equal(x, log.backbone[r, :, 0] * MM)
        np.testing.assert_array_equal(z, log.backbone[r, :, 2] * MM)
        assert lab == f'backbone t={log.t[r]:.2f}s'
    L = log.cfg['backbone_length']
    # the reference as the paper draws it: laid flat at the tip's height (x_lat, x_ax, L)
    np.testing.assert_array_equal(p.lines['reference'][0], log.path.polyline[:, 0] * MM)
    np.testing.assert_array_equal(p.lines['reference'][1], log.path.polyline[:, 1] * MM)
    ref = next(ln for ln in p.fig.axes[0].get_lines() if ln.get_label().startswith('ref'))
    assert set(np.asarray(ref.get_data_3d()[2])) == {L * MM}


def test_internal_figures_show_the_recorded_series(run_and_log):
    run, log = run_and_log
    jp = figures.jacobian(run)
    for r in range(2):
        for c, name in enumerate(('insertion', 'tendon_left', 'tendon_right')):
            _, v = _xy(_line(jp, f'J[{r},{c}] {name}'))
            np.testing.assert_array_equal(v, log.J[:, r, c])
    sp = figures.solver(run)
    np.testing.assert_array_equal(_xy(_line(sp, 'solve time'))[1], log.qp_time * MM)
    np.testing.assert_array_equal(_xy(_line(sp, 'step code'))[1], log.qp_code)
    np.testing.assert_array_equal(_xy(_line(sp, 'estimator code'))[1], log.est_code)
    cp = figures.commands(run)
    for i, name in enumerate(('insertion', 'tendon_left', 'tendon_right')):
        np.testing.assert_array_equal(_xy(_line(cp, name))[1], log.dy[:, i] * MM)
        assert set(_xy(_line(cp, f'dy_max {name}'))[1]) == {log.cfg['dy_max'][i] * MM}


def test_figures_work_on_an_in_process_runlog(run_and_log):
    _, log = run_and_log
    for fn in figures.FIGURES.values():
        p = fn(log)
        assert p.fig.axes and p.lines


def test_unknown_figure_name_is_refused(run_and_log):
    run, _ = run_and_log
    with pytest.raises(ValueError, match='unknown figure'):
        figures.make_all(run, ['tip_path', 'nope'])
