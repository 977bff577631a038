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
Issue 12: the recorded configuration is what the nodes report they run with.

Also, the plant's start gate holds step 0 until every subscription of the table is matched.
"""
import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')

from continuum_control import topics as topic_table  # noqa: E402, I100
from continuum_control.analysis.runs import load_run  # noqa: E402
from continuum_control.bag import load  # noqa: E402
from continuum_control.core import params  # noqa: E402
from continuum_control.core.loop import run_closed_loop  # noqa: E402
from continuum_control.core.scoring import score_log  # noqa: E402
from continuum_control.nodes.config import parse_report  # noqa: E402
from continuum_control.nodes.graph import InProcessGraph  # noqa: E402
from continuum_control.nodes.recorder_node import RecorderNode  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402


def test_matched_pairs_cover_the_table():
    pairs = topic_table.matched_pairs()
    assert ('controller', 'command', 'recorder') in pairs
    assert ('plant', 'tip', 'jacobian_estimator') in pairs
    for pub, topic, sub in pairs:
        assert topic_table.BY_NAME[topic].publisher == pub
    # every table topic and the run state are recorded; the nodes' reports are not part of
    # the gate
    assert set(topic_table.SUBSCRIPTIONS['recorder']) == {
        t.name for t in topic_table.TOPICS + topic_table.RUN_STATE if t.publisher != 'recorder'}
    assert {t.name for t in topic_table.NODE_CONFIGS} == {
        f'{n}/config' for n in params.NODES}


def test_recorded_config_is_what_the_nodes_run_with(ros_context, tmp_path):
    """
    Check that the recorded configuration is what the nodes run with.

    The parameters path_size 0.05 and tau_max 2.5 go to the nodes only (the recorder gets none of
    the table); the plant is started with the recorder in its gate and nothing else waits: the bag
    has step 0 on every per-step topic, run_config says 0.05 / 2.5 and names the nodes that gave
    them, and the run is scored against them.
    """
    cfg = params.validate({'path': 'circle', 'path_size': 0.05, 'tau_max': 2.5, 'max_steps': 120})
    g = InProcessGraph(cfg, ros_context,
                       sections=(params.TRAJECTORY, params.ESTIMATOR, params.CONTROLLER))
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('output_dir', value=str(tmp_path)), Parameter('run_name', value='pf'),
        Parameter('flush_period', value=0.2)])
    g.executor.add_node(rec)
    try:
        plant = g.start(params.PLANT, extra=[
            Parameter('wait_for_nodes', value=['recorder', 'trajectory', 'controller',
                                               'jacobian_estimator']),
            Parameter('start_timeout', value=30.0)])
        assert g.run(90), f'graph did not finish: last step {g.monitor.last_step}'
        assert not plant.missing()
        n_steps = g.monitor.last_step + 1
        assert g.spin_until(lambda: rec.stats.get('/tip', 0) >= n_steps, timeout=10)
    finally:
        g.executor.remove_node(rec)
        rec.destroy_node()
        g.close()

    bag = load(tmp_path / 'pf')
    for name in ('controller/config', 'trajectory/config', 'jacobian_estimator/config',
                 'plant/config'):
        rep = parse_report(bag.get(name).text('data', -1))
        assert rep['node'] == name.split('/')[0]
    ctrl = parse_report(bag.get('controller/config').text('data', -1))
    assert ctrl['params']['tau_max'] == 2.5 and ctrl['params']['path_size'] == 0.05
    assert ctrl['matched']['command'] >= 3  # plant, estimator, recorder (and the monitor)

    run = load_run(tmp_path / 'pf', warn=False)
    assert run.cfg['path_size'] == 0.05 and run.cfg['tau_max'] == 2.5
    sources = run.meta['run']['config_sources']
    assert 'path_size' in sources['trajectory'] and 'tau_max' in sources['controller']
    assert 'plant_stiffness' in sources['plant']
    assert not run.meta['run'].get('not_reported')
    # scored against 0.05 m / 2.5 N: the reference path is the 0.05 m circle
    assert not [n for n in run.notes if 'off' in n and 'run_config' in n], run.notes
    radius = np.linalg.norm(run.path.polyline - run.path.polyline.mean(axis=0), axis=1)
    np.testing.assert_allclose(radius, 0.05, rtol=1e-3)
    # the same numbers as the in-process loop with that configuration
    mem = score_log(run_closed_loop(cfg))
    np.testing.assert_allclose(run.score.deviation.mean, mem.deviation.mean, rtol=1e-9)
    assert run.score.tension_violations == mem.tension_violations
    assert run.score.path == 'circle' and run.log.cfg['tau_max'] == 2.5
    # the gate: every per-step topic starts at step 0, no gaps noted
    assert not [n for n in run.notes if 'late' in n or 'missing steps' in n], run.notes
    first = yaml.safe_load(bag.get('run_config').text('data', 0))
    assert first['run']['config_sources'] == {}  # the recorder's hint, before the reports


class _Series:

    def __init__(self, steps, rate=100.0):
        self.stamp = np.rint(np.asarray(steps, dtype=np.float64) * 1e9 / rate).astype(np.int64)

    def __len__(self):
        return len(self.stamp)


class _Bag:

    def __init__(self, series):
        self.series = series

    def get(self, name):
        return self.series.get(name)


def test_analysis_notes_late_starts_and_gaps():
    from continuum_control.analysis import runs

    full = list(range(0, 600))
    bag = _Bag({'tip': _Series(full), 'joint_states': _Series(full + [5, 6]),  # repeats
                'command': _Series(list(range(503, 600))),                      # late start
                'controller/status': _Series(list(range(1, 600))),              # step 0 lost
                'jacobian_estimator/status': _Series([k for k in full if not 33 <= k <= 470]),
                'reference': _Series(list(range(91, 600)))})                    # from track_start
    gaps = runs.coverage_gaps(bag, 100.0, track_start=91)
    assert set(gaps) == {'command', 'controller/status', 'jacobian_estimator/status'}
    note = runs.coverage_note(gaps)
    assert note == ('recorded data starts late or has gaps (missing steps): command 0-502; '
                    'controller/status 0; jacobian_estimator/status 33-470')
    assert runs.coverage_note(runs.coverage_gaps(bag, 100.0, track_start=95)) == note
    assert 'reference' in runs.coverage_gaps(bag, 100.0, track_start=80)
    assert runs.coverage_note({}) is None


def test_start_gate_waits_for_the_recorder_then_records_step_0(ros_context, tmp_path):
    """
    Check that the start gate waits for the recorder, then records step 0.

    The plant holds measurement 0 while the recorder (in wait_for_nodes) is absent, names it, and
    starts once the recorder's subscriptions are matched; a live parameter change reaches
    run_config.
    """
    cfg = params.validate({'path': 'square', 'max_steps': 30})
    g = InProcessGraph(cfg, ros_context,
                       sections=(params.TRAJECTORY, params.ESTIMATOR, params.CONTROLLER))
    rec = None
    try:
        plant = g.start(params.PLANT, extra=[Parameter('wait_for_nodes', value=[
            'recorder', 'trajectory', 'controller', 'jacobian_estimator'])])
        g.spin_until(lambda: False, timeout=1.5)
        assert not plant.started
        missing = plant.missing()
        assert ('controller', 'command', 'recorder') in missing
        assert all(sub == 'recorder' for _, _, sub in missing), missing
        assert plant.missing_nodes() == ['recorder']
        assert 'recorder (not in the graph)' in plant._missing_text()
        rec = RecorderNode(context=ros_context, parameter_overrides=[
            Parameter('output_dir', value=str(tmp_path)), Parameter('run_name', value='gate'),
            Parameter('flush_period', value=0.2)])
        g.executor.add_node(rec)
        assert g.spin_until(lambda: plant.started, timeout=20), plant._missing_text()
        # a live change on one of the two nodes that declare it: a conflict, noted
        g.nodes[params.CONTROLLER].set_parameters([Parameter('measurement_timeout', value=0.7)])
        assert g.spin_until(lambda: 'config_conflicts' in rec.run_config_yaml, timeout=10)
        assert yaml.safe_load(rec.run_config_yaml)['run']['config_conflicts'] == {
            'measurement_timeout': {'plant': 0.5, 'controller': 0.7}}
        plant.set_parameters([Parameter('measurement_timeout', value=0.7)])
        assert g.run(60)
        n_steps = g.monitor.last_step + 1
        assert g.spin_until(lambda: rec.stats.get('/tip', 0) >= n_steps
                            and 'measurement_timeout: 0.7' in rec.run_config_yaml
                            and 'config_conflicts' not in rec.run_config_yaml, timeout=10)
    finally:
        if rec is not None:
            g.executor.remove_node(rec)
            rec.destroy_node()
        g.close()
    run = load_run(tmp_path / 'gate', warn=False)
    assert run.log.k[0] == 0 and run.log.meta['missing_steps'] == {}
    assert not [n for n in run.notes if 'missing steps' in n], run.notes
    # the run's configuration is the one it started with; the live change is in
    # /parameter_events, at the step it took effect
    assert run.cfg['measurement_timeout'] == 0.5, run.meta['run']
    assert 'measurement_timeout' in run.meta['run']['config_sources']['plant'], run.meta['run']
    live = {(c.node, c.name, c.new) for c in run.param_changes}
    assert {('controller', 'measurement_timeout', 0.7),
            ('plant', 'measurement_timeout', 0.7)} <= live


def test_start_gate_starts_after_start_timeout_without_the_recorder(ros_context):
    cfg = params.validate({'path': 'square', 'max_steps': 10})
    with InProcessGraph(cfg, ros_context, sections=(params.TRAJECTORY, params.ESTIMATOR,
                                                    params.CONTROLLER)) as g:
        plant = g.start(params.PLANT, extra=[
            Parameter('wait_for_nodes', value=['recorder', 'controller']),
            Parameter('start_timeout', value=0.5)])
        assert g.spin_until(lambda: plant.started, timeout=10)
        assert plant.missing_nodes() == ['recorder']
        assert g.run(60)


def test_start_gate_names_a_subscription_with_incompatible_qos(ros_context):
    """
    Check that the start gate names a subscription with an incompatible QoS.

    No endpoint of ours installs rclpy's default QoS event handlers (they would log an
    incompatible QoS), so the start gate is what says it: a subscriber of ``tip`` asking for
    transient local (the plant's ``tip`` is volatile) is in the graph but not matched, and the
    gate names that pair; its compatible ``joint_states`` is matched.
    """
    from conftest import spin_until
    from continuum_control.nodes.common import qos_for_topic
    from continuum_control.nodes.graph import make_node
    from continuum_control.nodes.protocol import JointState, PointStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy

    cfg = params.validate({'path': 'square', 'max_steps': 10})
    ex = SingleThreadedExecutor(context=ros_context)
    other = Node('controller', context=ros_context)
    bad = qos_for_topic('tip')
    bad.durability = DurabilityPolicy.TRANSIENT_LOCAL
    other.create_subscription(PointStamped, 'tip', lambda m: None, bad)
    other.create_subscription(JointState, 'joint_states', lambda m: None,
                              qos_for_topic('joint_states'))
    plant = make_node(params.PLANT, cfg, ros_context,
                      extra=[Parameter('wait_for_nodes', value=['controller'])])
    for node in (other, plant):
        ex.add_node(node)
    try:
        def seen():
            subs = plant.get_subscriptions_info_by_topic(plant.resolve_topic_name('tip'))
            return plant.pubs['joint_states'].get_subscription_count() == 1 and any(
                i.node_name == 'controller' for i in subs)

        assert spin_until(ex, seen, timeout=10), plant.missing()
        spin_until(ex, lambda: False, timeout=0.3)
        missing = plant.missing()
        assert ('plant', 'tip', 'controller') in missing
        assert ('plant', 'joint_states', 'controller') not in missing
        assert plant.pubs['tip'].get_subscription_count() == 0
        assert 'tip plant -> controller' in plant._missing_text()
        assert 'controller (not in the graph)' not in plant._missing_text()
        assert not plant.started
    finally:
        for node in (other, plant):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()
