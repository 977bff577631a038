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
A bag recorded with the lower rates is analysed as the full one.

A bag with ``backbone_shape`` every ``shape_period`` steps and ``jacobian`` / ``stiffness``
thinned or absent gives the same scores, the same figures; the backbone figure draws the recorded
shape nearest each of its moments, which is the moment itself when every step has a shape.
"""
from __future__ import annotations

from continuum_control.analysis import figures, runs
from continuum_control.core.loop import run_closed_loop
import numpy as np
import pytest

pytest.importorskip('rosbags')
MM = 1e3
PERIOD = 10


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """(log, full run, run of the bag with shapes every PERIOD steps and no latched J/K)."""
    log = run_closed_loop({'path': 'pentagon', 'laps': 0.3, 'plant': 'mechanics',
                           'estimate_stiffness': True, 'shape_period': PERIOD},
                          record_backbone=True)
    d = tmp_path_factory.mktemp('rates')
    full = runs.load_run(runs.write_run_bag(d / 'full', log), warn=False)
    sparse_log = runs.load_run(runs.write_run_bag(d / 'tmp', log), warn=False).log
    due = np.asarray(sparse_log.k) % PERIOD == 0
    sparse_log.backbone[~due] = np.nan
    names = [t.name for t in runs.topic_table.TOPICS if t.name not in ('jacobian', 'stiffness')]
    sparse = runs.load_run(runs.write_run_bag(d / 'sparse', sparse_log, topics=names),
                           warn=False)
    return log, full, sparse


def test_the_sparse_bag_has_a_shape_every_period_only(bags):
    log, full, sparse = bags
    assert full.info.counts['/backbone_shape'] == len(log)
    assert sparse.info.counts['/backbone_shape'] == int(np.sum(np.asarray(log.k) % PERIOD == 0))
    assert '/jacobian' not in sparse.info.counts and '/stiffness' not in sparse.info.counts


def test_same_scores_and_series(bags):
    log, full, sparse = bags
    assert repr(sparse.score) == repr(full.score)
    for key in ('x', 'x_true', 'x_d', 'tau', 'tau_true', 't_bb', 'dy', 'J', 'K', 'phase',
                'qp_code', 'est_code'):
        np.testing.assert_array_equal(getattr(sparse.log, key), getattr(full.log, key), key)
    # J and K per step come from the statuses, exact, with no latched topic in the bag
    m = log.tracking
    np.testing.assert_array_equal(sparse.log.J[m], log.J[m])
    np.testing.assert_array_equal(sparse.log.K[m], log.K[m])


@pytest.mark.parametrize('name', [n for n in figures.FIGURES if n != 'backbone'])
def test_same_figures(bags, name):
    _, full, sparse = bags
    a, b = figures.FIGURES[name](full), figures.FIGURES[name](sparse)
    assert list(a.lines) == list(b.lines)
    for label in a.lines:
        for u, v in zip(a.lines[label], b.lines[label]):
            np.testing.assert_array_equal(u, v, f'{name}: {label}')


def test_backbone_figure_draws_the_nearest_recorded_shape(bags):
    log, full, sparse = bags
    want = figures.snapshot_rows(full.log, 6)
    # the full bag: exactly the moments, as before
    assert figures.shape_rows(full.log.backbone, want) == list(want)
    a, b = figures.backbone_snapshots(full), figures.backbone_snapshots(sparse)
    got = figures.shape_rows(sparse.log.backbone, want)
    assert len(got) == len(want)
    for r, g in zip(want, got):
        assert g % PERIOD == 0 and abs(g - r) <= PERIOD // 2
    labels = [k for k in b.lines if k.startswith('backbone t=')]
    assert len(labels) == len(got) == len([k for k in a.lines if k.startswith('backbone t=')])
    for r, lab in zip(got, labels):
        assert lab == f'backbone t={log.t[r]:.2f}s'
        np.testing.assert_array_equal(b.lines[lab][0], log.backbone[r, :, 0] * MM)
        np.testing.assert_array_equal(b.lines[lab][1], log.backbone[r, :, 2] * MM)
    for label in ('reference', 'tip'):
        for u, v in zip(a.lines[label], b.lines[label]):
            np.testing.assert_array_equal(u, v)


def test_shape_rows():
    bb = np.full((30, 2, 3), np.nan)
    bb[[0, 10, 20, 29]] = 1.0
    assert figures.shape_rows(bb, np.array([0, 4, 6, 16, 27, 29])) == [0, 10, 20, 29]
    assert figures.shape_rows(bb, np.array([15, 5])) == [10, 0]    # a tie: the earlier one
    assert figures.shape_rows(np.full((3, 2, 3), np.nan), np.array([0, 1])) == []
    full = np.ones((5, 2, 3))
    assert figures.shape_rows(full, np.array([0, 2, 4])) == [0, 2, 4]


def test_the_shape_period_is_no_gap(bags):
    """
    Check that the analysis expects the shape on the multiples of shape_period only.

    The sparse bag gets no note; a shape lost on one of them is a gap.
    """
    from continuum_control.analysis import bagio

    _, full, sparse = bags
    # (a live bag has the first J and K at least: this one has none, on purpose)
    assert sparse.notes == ['missing topics: jacobian, stiffness'] + full.notes
    assert not [n for n in sparse.notes if 'gaps' in n]
    bag = bagio.load(sparse.source)
    every = {'backbone_shape': PERIOD}
    assert 'backbone_shape' not in runs.coverage_gaps(bag, 100.0, 0, every=every)
    assert 'backbone_shape' in runs.coverage_gaps(bag, 100.0, 0)
    lost = sparse.log
    lost.backbone[2 * PERIOD] = np.nan
    d = sparse.source.parent / 'lost'
    bag = bagio.load(runs.write_run_bag(d, lost))
    np.testing.assert_array_equal(
        runs.coverage_gaps(bag, 100.0, 0, every=every)['backbone_shape'], [2 * PERIOD])
