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
Every status, encoded live and by the bag exporter, reads back the same.

Each status is encoded live (nodes/protocol -> DiagnosticArray -> rclpy serialize) and by the bag
exporter (analysis/runs), and read back by the bag reader: the same keys, levels, codes and
values (continuum_control.wire is the one definition both use).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytest.importorskip('rosbags')

from continuum_control import wire  # noqa: E402, I100
from continuum_control.analysis import bagio, runs  # noqa: E402
from continuum_control.core.loop import run_closed_loop  # noqa: E402
from continuum_control.core.status import EstimatorCode, Phase, StepCode  # noqa: E402
from continuum_control.nodes import protocol  # noqa: E402
from continuum_control.nodes.common import stamp_from_step  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402

RATE = 100.0
TOPICS = ('controller/status', 'jacobian_estimator/status')


def _exported_log():
    """Return a short in-process run whose rows take every StepCode, EstimatorCode and phase."""
    log = run_closed_loop({'path': 'square', 'laps': 0.1})
    qp, ec, ph = log.qp_code.copy(), log.est_code.copy(), log.phase.copy()
    n0 = log.probe_steps + 2
    for j, code in enumerate(StepCode):
        qp[n0 + j] = code
    for j, code in enumerate(EstimatorCode):
        ec[n0 + j] = code
    for j, p in enumerate(Phase):
        ph[n0 + len(StepCode) + j] = p
    return dataclasses.replace(log, qp_code=qp, est_code=ec, phase=ph)


def _live_bag(path, log):
    """Return the statuses of ``log`` as the live nodes publish them, serialized by rclpy."""
    store = bagio.typestore()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {t: w.add_connection('/' + t, 'diagnostic_msgs/msg/DiagnosticArray',
                                     typestore=store) for t in TOPICS}
        for est, st in runs.run_statuses(log):
            stamp = stamp_from_step(st.step, RATE)
            ns = wire.step_ns(st.step, RATE)
            live_est = protocol.estimator_status_msg(
                stamp, est.step, est.code, est.reason, est.revision, est.J, est.K, est.norm_v,
                track_start=est.track_start, delay=est.delay)
            live_ctrl = protocol.ControllerStatus(**{
                f.name: getattr(st, f.name) for f in dataclasses.fields(st)}).to_msg(stamp)
            w.write(conns['jacobian_estimator/status'], ns, serialize_message(live_est))
            w.write(conns['controller/status'], ns, serialize_message(live_ctrl))
    return path


def test_every_status_round_trips_live_and_exported_alike(tmp_path):
    log = _exported_log()
    assert set(StepCode) <= set(log.qp_code.tolist())
    assert set(EstimatorCode) <= set(log.est_code.tolist())
    exported = bagio.load(runs.write_run_bag(tmp_path / 'exported', log), topics=TOPICS)
    live = bagio.load(_live_bag(tmp_path / 'live', log), topics=TOPICS)
    for topic, level_of, keys in (
            ('controller/status', wire.controller_level, wire.CONTROLLER_KEYS),
            ('jacobian_estimator/status', wire.estimator_level, wire.ESTIMATOR_KEYS)):
        a, b = exported.get(topic), live.get(topic)
        assert len(a) == len(b) == len(log), topic
        assert sorted(a.values) == sorted(b.values), topic
        assert set(a.values) <= set(keys), topic
        np.testing.assert_array_equal(a.stamp, b.stamp)
        np.testing.assert_array_equal(a.column('status.level'), b.column('status.level'))
        codes = a.value_float('code').astype(int)
        want = [level_of(c) for c in codes]
        np.testing.assert_array_equal(a.column('status.level'), want, err_msg=topic)
        for key in a.values:
            np.testing.assert_array_equal(a.present[key], b.present[key], err_msg=key)
            assert list(a.value_text(key)) == list(b.value_text(key)), (topic, key)
        assert list(a.strings['status.name']) == list(b.strings['status.name'])
        assert list(a.strings['status.message']) == list(b.strings['status.message'])
    # the levels the issue found apart are the live ones now
    st = exported.get('controller/status')
    bad = st.value_float('code') == StepCode.HELD_BAD_INPUT
    assert set(st.column('status.level')[bad]) == {wire.LEVEL_WARN}
    est = exported.get('jacobian_estimator/status')
    waiting = est.value_float('code') == EstimatorCode.WAITING
    assert set(est.column('status.level')[waiting]) == {wire.LEVEL_WARN}


def test_exported_statuses_parse_back_to_what_was_written(tmp_path):
    log = _exported_log()
    bag = bagio.load(runs.write_run_bag(tmp_path / 'exported', log), topics=TOPICS)
    st = bag.get('controller/status')
    texts = {k: st.value_text(k) for k in st.values}
    for i, (_, want) in enumerate(runs.run_statuses(log)):
        vals = {k: t[i] for k, t in texts.items() if t[i] is not None}
        assert vals == dict(want.texts())
        if want.phase not in wire.PHASES:
            continue
        back = wire.parse_controller_values(vals, level=int(st.column('status.level')[i]))
        assert back.code == want.code and back.step == want.step and back.phase == want.phase
        assert back.level == wire.controller_level(want.code)
        assert back.track_start == want.track_start
        if want.J0 is not None:
            assert np.array_equal(back.J0, want.J0) and back.delay == want.delay
    assert runs.load_run(tmp_path / 'exported', warn=False).log.probe_steps == log.probe_steps


def test_the_bag_reader_reads_only_wire_keys(tmp_path, monkeypatch):
    """Every status key run_from_bag looks up is a key of the wire protocol."""
    log = run_closed_loop({'path': 'square', 'laps': 0.1})
    bag = runs.write_run_bag(tmp_path / 'exported', log)
    asked: set[tuple[str, str]] = set()
    for meth in ('value_text', 'value_float', 'value_vector'):
        orig = getattr(bagio.TopicSeries, meth)

        def spy(self, key, *args, _orig=orig, **kw):
            asked.add((self.name.lstrip('/'), key))
            return _orig(self, key, *args, **kw)
        monkeypatch.setattr(bagio.TopicSeries, meth, spy)
    runs.load_run(bag, warn=False)
    keys = {'controller/status': wire.CONTROLLER_KEYS,
            'jacobian_estimator/status': wire.ESTIMATOR_KEYS}
    assert asked and all(key in keys[topic] for topic, key in asked), asked
