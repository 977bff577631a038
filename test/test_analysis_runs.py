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

"""Bag -> RunLog + score: exact round trips of in-process runs, scores, degraded bags."""
from __future__ import annotations

import dataclasses
import math
import warnings

from continuum_control.analysis import bagio, runs
from continuum_control.analysis.bagio import BagWarning
from continuum_control.core import params, scoring
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.paths import path_for
from continuum_control.core.probe import probe_step_count
import numpy as np
import pytest
import yaml

pytest.importorskip('rosbags')
from rosbags.rosbag2 import Reader, StoragePlugin, Writer  # noqa: E402, I100

FIELDS = ('k', 'phase', 'x', 'x_true', 'x_d', 'y', 'tau', 't_bb', 'dy', 'dx_cmd', 'qp_code',
          'qp_time', 'step_time', 'tau_pred', 'J', 'K', 'est_code', 'tau_true', 'backbone')


@pytest.fixture(scope='module', params=['circle', 'pentagon', 'square'])
def recorded(request, tmp_path_factory):
    log = run_closed_loop({'path': request.param, 'laps': 0.6}, record_backbone=True)
    bag = runs.write_run_bag(tmp_path_factory.mktemp(request.param) / f'run_{request.param}', log)
    return log, bag


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == 'f')


def _scores_equal(a: scoring.Score, b: scoring.Score) -> None:
    da, db = a.as_dict(), b.as_dict()

    def eq(x, y, where):
        if isinstance(x, dict):
            assert x.keys() == y.keys(), where
            for k in x:
                eq(x[k], y[k], f'{where}.{k}')
        elif isinstance(x, (list, tuple)):
            assert len(x) == len(y), where
            for i, (u, v) in enumerate(zip(x, y)):
                eq(u, v, f'{where}[{i}]')
        elif isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), where
        else:
            assert x == y, (where, x, y)
    eq(da, db, 'score')


def test_bag_gives_back_the_runlog_exactly(recorded):
    log, bag = recorded
    run = runs.load_run(bag)
    assert run.notes == [] and run.missing == []
    for f in FIELDS:
        assert _same(getattr(run.log, f), getattr(log, f)), f
    np.testing.assert_allclose(run.log.t, log.t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run.stamps, np.rint(log.k * 1e9 / 100.0).astype(np.int64))
    assert run.log.probe_steps == log.probe_steps == probe_step_count(log.cfg)
    assert dict(run.cfg) == dict(log.cfg)
    np.testing.assert_array_equal(run.path.points, log.path.points)
    np.testing.assert_array_equal(run.recorded_path, log.path.polyline)


def test_score_from_the_bag_is_core_scoring_of_the_same_arrays(recorded):
    log, bag = recorded
    run = runs.load_run(bag)
    m = log.tracking
    cfg = log.cfg
    expected = scoring.score_run(log.x[m], log.x_d[m], path_for(cfg), log.tau[m],
                                 cfg['tau_min'], cfg['tau_max'], log.qp_code[m], log.qp_time[m],
                                 100.0, x_true=log.x_true[m], tau_true=log.tau_true[m],
                                 dy=log.dy[m])
    assert expected.tip_source == expected.tension_source == 'true'
    _scores_equal(run.score, expected)
    assert run.score.steps == int(m.sum()) > 0
    # the in-process run scores the same (it has no recording clock: no step rate)
    inproc = runs.run_from_log(log, rate=100.0)
    _scores_equal(inproc.score, expected)


def test_step_rate_comes_from_the_recording_clock(tmp_path):
    log = run_closed_loop({'path': 'square', 'laps': 0.2})
    stamps = np.rint(log.k * 1e9 / 100.0).astype(np.int64)
    bag = runs.write_run_bag(tmp_path / 'slow', log, log_time_ns=5 * 10**9 + 2 * stamps)
    run = runs.load_run(bag)
    assert run.score.step_rate_hz == pytest.approx(50.0)
    assert run.log.wall_time == pytest.approx(2 * (len(log) - 1) / 100.0)


def _rewrite(src, dst, mutate):
    """Copy a bag message by message through ``mutate(topic, t, raw) -> [(t, raw)...]``."""
    store = bagio.typestore()
    with Reader(src) as r, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.topic: w.add_connection(c.topic, c.msgtype, typestore=store)
                 for c in r.connections}
        for c, t, raw in r.messages():
            for t2, raw2 in mutate(c.topic, t, bytes(raw)):
                w.write(conns[c.topic], t2, raw2)
    return dst


def test_republished_messages_count_once(tmp_path):
    """
    Check that re-published messages count once.

    The plant re-publishes a measurement and the controller answers it again from cache (same
    stamp): one row, no shifted series.
    """
    log = run_closed_loop({'path': 'pentagon', 'laps': 0.2})
    src = runs.write_run_bag(tmp_path / 'src', log)
    dup_every = 7

    def twice(topic, t, raw):
        k = round(t / 1e7)
        if topic != '/run_config' and topic != '/reference_path' and k % dup_every == 3:
            return [(t, raw), (t + 1, raw)]
        return [(t, raw)]
    dst = _rewrite(src, tmp_path / 'dup', twice)
    assert bagio.inspect(dst).counts['/tip'] > len(log)
    run = runs.load_run(dst)
    assert len(run.log) == len(log)
    for f in FIELDS[:-1]:
        assert _same(getattr(run.log, f), getattr(log, f)), f


def test_older_bag_with_missing_topics_degrades(tmp_path):
    log = run_closed_loop({'path': 'square', 'laps': 0.4})
    bag = runs.write_run_bag(tmp_path / 'old', log, topics=['tip', 'joint_states', 'reference',
                                                            'run_config', '/clock'])
    with pytest.warns(BagWarning, match='missing topics'):
        run = runs.load_run(bag)
    assert set(run.missing) == {'ground_truth/tip', 'ground_truth/joint_states',
                                'backbone_load', 'backbone_shape',
                                'reference_path', 'command', 'controller/status', 'jacobian',
                                'stiffness', 'jacobian_estimator/status'}
    assert any('no controller/status' in n for n in run.notes)
    assert any('T_bb computed' in n for n in run.notes)
    np.testing.assert_array_equal(run.log.phase, log.phase)  # probe = first P steps
    assert (run.log.qp_code == -1).all() and (run.log.est_code == -1).all()
    assert np.isnan(run.log.dy).all() and np.isnan(run.log.J).all()
    np.testing.assert_array_equal(run.log.t_bb, 0.5 * (log.tau[:, 1] + log.tau[:, 2]))
    m = log.tracking
    ref = scoring.score_run(log.x[m], log.x_d[m], path_for(log.cfg), log.tau[m],
                            log.cfg['tau_min'], log.cfg['tau_max'], None, None, 100.0)
    assert run.score.error == ref.error and run.score.deviation == ref.deviation
    assert run.score.edge_deviation == ref.edge_deviation
    assert run.score.status_counts == {'-1': int(m.sum())}


def test_no_run_config_uses_the_recorded_path(tmp_path):
    log = run_closed_loop({'path': 'square', 'laps': 0.3, 'path_size': 0.05})
    bag = runs.write_run_bag(tmp_path / 'nocfg', log,
                             topics=[t.name for t in runs.topic_table.TOPICS
                                     if t.name != 'run_config'])
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagWarning)
        run = runs.load_run(bag)
    assert any('no run_config' in n for n in run.notes)
    assert any('reference_path topic' in n for n in run.notes)
    assert run.path.shape == 'recorded'
    np.testing.assert_allclose(np.sort(run.path.vertices, axis=0),
                               np.sort(log.path.vertices, axis=0), atol=1e-12)
    x = log.x[log.tracking]
    np.testing.assert_allclose(run.path.deviation(x), log.path.deviation(x), atol=1e-12)


def test_nothing_to_analyse_is_a_run_error(tmp_path):
    log = run_closed_loop({'path': 'square', 'laps': 0.1})
    bag = runs.write_run_bag(tmp_path / 'clock_only', log, topics=['/clock', 'run_config'])
    with pytest.raises(runs.RunError, match='nothing to analyse'):
        runs.load_run(bag, warn=False)


def test_parse_run_config_variants():
    from continuum_control.bag import make_run_config

    cfg = params.validate({'path': 'pentagon', 'rate': 50.0, 'tau_min': 0.4})
    text = make_run_config(cfg, 'run_x', start_ns=1_700_000_000_000_000_000)
    got, meta, notes = runs.parse_run_config(text)
    assert dict(got) == dict(cfg) and notes == []
    assert meta['run']['name'] == 'run_x'
    # the table of an older version: an unknown parameter, a missing one, a refused value
    doc = {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()}
    doc['old_gain'] = 3.0
    del doc['s_max']
    doc['tau_max'] = -1.0
    got, meta, notes = runs.parse_run_config(yaml.safe_dump({'config': doc, 'run': {}}))
    assert got['path'] == 'pentagon' and got['rate'] == 50.0
    assert got['s_max'] == params.PARAMS['s_max'].default
    assert got['tau_max'] == params.PARAMS['tau_max'].default
    assert meta['unknown_params'] == {'old_gain': 3.0}
    text = ' | '.join(notes)
    assert 'old_gain' in text and 's_max' in text and 'tau_max' in text
    for bad in (None, '', ': not yaml: [', '- a list'):
        got, _, notes = runs.parse_run_config(bad)
        assert dict(got) == dict(params.validate({})) and notes


def test_writer_status_follows_the_protocol(recorded):
    """Every key on every step, floats exact (repr), NaN written as nan."""
    log, bag = recorded
    b = bagio.load(bag, topics=['controller/status', 'jacobian_estimator/status'])
    st = b.get('controller/status')
    for key in ('code', 'reason', 'phase', 'solve_time', 'wall_time', 'dy', 'dx_cmd',
                'tau_pred', 'J', 'K', 'step'):
        assert st.present[key].all(), key
    np.testing.assert_array_equal(st.value_vector('J', 6).reshape(-1, 2, 3), log.J)
    assert set(st.value_text('phase')) == {'probe', 'track'}
    ts = st.value_float('track_start')
    assert np.all(np.isnan(ts[:log.probe_steps - 1]))
    assert np.all(ts[log.probe_steps - 1:] == log.probe_steps)
    est = b.get('jacobian_estimator/status')
    np.testing.assert_array_equal(est.value_float('code'), log.est_code)


def test_true_tensions_round_trip_and_a_bag_without_them_scores_the_measured(tmp_path):
    log = run_closed_loop({'path': 'square', 'laps': 0.3, 'tension_noise': 0.05, 'seed': 4})
    run = runs.load_run(runs.write_run_bag(tmp_path / 'truth', log), warn=False)
    assert _same(run.log.tau_true, log.tau_true) and not _same(run.log.tau, run.log.tau_true)
    assert run.score.tension_source == 'true' and run.missing == ['backbone_shape']
    # an older bag (or a real robot): no ground_truth/joint_states
    older = dataclasses.replace(log, tau_true=None)
    bag = runs.write_run_bag(tmp_path / 'older', older)
    assert '/ground_truth/joint_states' not in bagio.inspect(bag).counts
    run = runs.load_run(bag, warn=False)
    assert run.log.tau_true is None and 'ground_truth/joint_states' in run.missing
    s = run.score
    assert s.tension_source == 'measured' and s.tip_source == 'true'
    assert s.tension_min == s.measured_tension_min
    assert 'tensions measured (no ground truth)' in scoring.format_table({'older': s})


def _lost_of(plant='surrogate', missing=None, custom=None):
    from types import SimpleNamespace

    info = SimpleNamespace(metadata={'custom_data': custom} if custom is not None else {})
    log = SimpleNamespace(cfg={'plant': plant}, meta={'missing_steps': missing or {}})
    return runs.lost_messages(SimpleNamespace(info=info, log=log))


def test_lost_messages_names_what_the_bag_lost_and_nothing_else():
    """Check that a bag's losses are the recorder's DDS count and the plant's every-step gaps."""
    assert _lost_of() == []
    # a simulated plant publishes /clock, joint_states and the tip on every step
    lines = _lost_of(missing={'/clock': [469, 470, 471, 494], 'controller/status': [7]})
    assert lines == ['the bag is missing steps the plant published: /clock 469-471, 494']
    # the controller's own gaps (a realtime skip, a restart) are not the bag's loss
    assert _lost_of(missing={'controller/status': [7], 'command': [7]}) == []
    # a hardware plant leaves steps out itself (a stale sensor, the tracker lost)
    assert _lost_of('hardware', missing={'tip': [3, 4], 'joint_states': [3]}) == []
    # what DDS reported lost is lost, on any table topic, in any namespace
    lines = _lost_of('hardware', custom={'recorder_lost': '{/ns/tip: 3, /clock: 2}'})
    assert lines == ['the recorder lost 5 message(s) DDS reported lost: /clock 2, /ns/tip 3']
    # a foreign topic's losses are not the run's; zero counts and garbage are nothing
    assert _lost_of(custom={'recorder_lost': '{/other/thing: 4, /tip: 0}'}) == []
    assert _lost_of(custom={'recorder_lost': '[not, a, mapping'}) == []
