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
One run, one graph: the identity checks (core/identity.py, no ROS).

Also the announced plant restart (new run from home / resumed run), and params files that apply
in a namespace.
"""
from __future__ import annotations

from continuum_control.core import identity as ident
from continuum_control.core import params
from continuum_control.core.status import StepCode
from continuum_control.wire import ControllerStatus, parse_controller_values
import numpy as np
import pytest
import yaml


def _same(a, b):
    return np.array_equal(a, b)


def test_stamp_order_drops_out_of_order_changed_duplicates_and_jumps():
    order = ident.StampOrder(lockstep=True)
    assert order.problem('tip', 0, np.zeros(2), _same) is None
    assert order.problem('tip', 1, np.ones(2), _same) is None
    assert order.problem('tip', 1, np.ones(2), _same) is None          # re-published
    assert 'other values' in order.problem('tip', 1, np.zeros(2), _same)
    assert 'out of order' in order.problem('tip', 0, np.zeros(2), _same)
    assert 'ahead' in order.problem('tip', 5, np.zeros(2), _same)
    # the newest over every topic counts (a dropped bad message leaves a gap)
    assert order.problem('joint_states', 2, np.zeros(3), _same) is None
    assert order.problem('tip', 2, np.zeros(2), _same) is None
    # a restart announced at step 0: what the old plant had in flight is dropped
    order.clear(0)
    assert 'announced its first step 0' in order.problem('tip', 3, np.zeros(2), _same)
    assert order.problem('tip', 0, np.zeros(2), _same) is None
    realtime = ident.StampOrder(lockstep=False)
    assert realtime.problem('tip', 0, 0, lambda a, b: a == b) is None
    assert realtime.problem('tip', 7, 0, lambda a, b: a == b) is None   # ticks skipped


def test_realtime_a_far_jump_is_taken_only_when_the_next_measurement_follows_it():
    """
    Check that in realtime a far jump is taken only when the next measurement follows it.

    Issue 22: realtime, one stray tip 500 steps ahead is dropped and the real steps go on (it used
    to become the newest and every real tip was then out of order); a real gap (a stall of the
    plant: 60 steps) is taken at its second measurement.
    """
    eq = lambda a, b: a == b   # noqa: E731
    order = ident.StampOrder(lockstep=False, jump=ident.REALTIME_JUMP)
    for k in range(100):
        assert order.problem('tip', k, k, eq) is None
    why = order.problem('tip', 600, 600, eq)
    assert isinstance(why, ident.AheadStamp) and 'taken once the next tip follows' in why
    for k in range(100, 110):                                  # the real ones go on
        assert order.problem('tip', k, k, eq) is None
    assert order.step == 109
    assert order.problem('tip', 170, 170, eq) is not None      # a stall: the first after it
    assert order.problem('tip', 171, 171, eq) is None          # continues: taken
    assert order.step == 171
    assert order.problem('tip', 150, 150, eq) is not None      # and the old ones are old
    assert order.problem('tip', 175, 175, eq) is None          # ticks skipped, as before


def test_stamp_order_ahead_is_marked_and_a_resync_moves_the_order_on():
    order = ident.StampOrder(lockstep=True)
    for k in range(3):
        assert order.problem('tip', k, k, _same) is None
        assert order.problem('joint_states', k, k, _same) is None
    why = order.problem('tip', 6, 6, _same)
    assert isinstance(why, ident.AheadStamp) and why.gap == 4 and '4 steps ahead' in why
    assert not isinstance(order.problem('tip', 1, 1, _same), ident.AheadStamp)
    assert order.step == 2                                # nothing taken
    order.resync(6, {'tip': 6, 'joint_states': 6})
    assert order.step == 6
    assert order.problem('tip', 6, 6, _same) is None      # the same again
    assert 'out of order' in order.problem('tip', 5, 5, _same)
    assert order.problem('tip', 7, 7, _same) is None      # one step at a time again
    with pytest.raises(ValueError, match='older than the newest'):
        order.resync(5, {'tip': 5})
    order.clear(40)                                       # a resumed plant: its step only
    with pytest.raises(ValueError, match='announced its first step 40'):
        order.resync(45, {'tip': 45})
    order.resync(40, {'tip': 40})
    assert order.step == 40 and order.expected is None


def test_plant_announcements_new_run_resume_and_other_runs():
    ids = ident.RunIdentity('controller', '')
    assert ids.on_report('plant', {'instance': 'p1', 'run_id': 'r1', 'start_step': 0}) is None
    assert ids.run_id == 'r1'                       # not configured: the plant's
    assert ids.on_report('plant', {'instance': 'p1', 'run_id': 'r1'}) is None  # again
    assert ids.on_report('plant', {'instance': 'p2', 'run_id': 'r1',
                                   'start_step': 40}) == ident.RESUMED
    assert ids.plant_start_step == 40
    assert ids.on_report('plant', {'instance': 'p3', 'run_id': 'r2',
                                   'start_step': 0}) == ident.NEW_RUN
    assert ids.run_id == 'r2'
    fixed = ident.RunIdentity('controller', 'mine')
    assert fixed.on_report('plant', {'instance': 'p1', 'run_id': 'mine'}) is None
    # a plant of another run is not ours: no restart, its instance is not taken
    assert fixed.on_report('plant', {'instance': 'x', 'run_id': 'theirs'}) is None
    assert fixed.owners['plant'] == 'p1'
    assert ident.RunIdentity('plant', '').run_id   # the plant makes one up


def test_statuses_trusted_only_from_the_owner_of_this_run():
    ids = ident.RunIdentity('jacobian_estimator', 'r1')
    assert ids.status_problem('controller', '', '') is None      # nobody announced yet
    assert 'run' in ids.status_problem('controller', 'r2', 'c1')
    ids.on_report('controller', {'instance': 'c1', 'run_id': 'r1',
                                 'params': {'path': 'circle', 'path_size': 0.08,
                                            'ref_spacing': 0.0005, 'laps': 1.0,
                                            'max_steps': 120}})
    assert ids.n_track == 120
    assert ids.status_problem('controller', 'r1', 'c1') is None
    assert 'not from the controller' in ids.status_problem('controller', 'r1', 'c9')
    assert 'not from the controller' in ids.status_problem('controller', '', '')
    assert ident.status_step_problem(900, newest=100, last=99) is not None
    assert ident.status_step_problem(10, newest=500, last=499) is not None
    assert ident.status_step_problem(101, newest=100, last=99) is None


def test_done_probe_failed_and_j0_must_make_sense():
    def st(code, phase, step, **kw):
        vals = dict(ControllerStatus(step, code, 'x', phase, np.zeros(3), **kw).texts())
        return parse_controller_values(vals)

    done = st(StepCode.DONE, 'done', 50, track_start=30)
    assert 'before the path' in ident.controller_status_problem(done, 30, 100)
    assert ident.controller_status_problem(st(StepCode.DONE, 'done', 130, track_start=30),
                                           30, 100) is None
    assert 'tracking start' in ident.controller_status_problem(
        st(StepCode.DONE, 'done', 130), None, 100)
    assert 'after tracking' in ident.controller_status_problem(
        st(StepCode.PROBE_FAILED, 'hold', 60), 30, 100)
    j0 = st(StepCode.PROBING, 'probe', 29, J0=np.ones((2, 3)), K0=np.eye(3), track_start=0)
    assert 'J0' in ident.controller_status_problem(j0, None, None)
    good = st(StepCode.PROBING, 'probe', 29, J0=np.ones((2, 3)), K0=np.eye(3),
              track_start=30)
    assert ident.controller_status_problem(good, None, None) is None
    assert ident.track_start_problem(30, 0) is not None
    assert ident.track_start_problem(None, 0) is None


def test_intruders_are_the_publishers_that_do_not_own_the_topic():
    pubs = [('plant', '/a'), ('stray', '/a'), ('plant', '/b'), ('plant', '/a')]
    got = ident.intruders('tip', pubs, 'plant', '/a')
    assert got == ['/a/stray@tip', '/b/plant@tip', '/a/plant@tip']
    assert ident.intruders('tip', [('plant', '/')], 'plant', '/') == []


def test_a_publisher_whose_node_is_not_discovered_yet_is_no_intruder():
    unknown = (ident.UNKNOWN_NODE_NAME, ident.UNKNOWN_NODE_NAMESPACE)
    assert ident.intruders('tip', [unknown, ('plant', '/')], 'plant', '/') == []
    assert ident.intruders('tip', [('plant', '/'), unknown], 'plant', '/') == []
    assert ident.intruders('tip', [(ident.UNKNOWN_NODE_NAME, '/')], 'plant', '/') == []
    # once known it is named (and a known stray beside an unknown one is named at once)
    assert ident.intruders('tip', [unknown, ('stray', '/')], 'plant', '/') == ['/stray@tip']


def test_the_watch_names_an_undiscovered_publisher_only_once_its_node_is_known(caplog):
    """
    Check that nodes/identity.py's watch names an undiscovered publisher once its node is known.

    No warning and no ``intruders`` entry for a publisher of
    ``_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_`` (discovery not done); the same publisher, once
    its node is known as a stray, is warned about once and listed.
    """
    from types import SimpleNamespace

    from continuum_control.nodes.identity import NodeIdentity

    warnings = []
    infos = [SimpleNamespace(node_name='plant', node_namespace='/'),
             SimpleNamespace(node_name=ident.UNKNOWN_NODE_NAME,
                             node_namespace=ident.UNKNOWN_NODE_NAMESPACE)]
    node = SimpleNamespace(
        get_namespace=lambda: '/', resolve_topic_name=lambda n: '/' + n,
        get_publishers_info_by_topic=lambda topic: list(infos),
        get_logger=lambda: SimpleNamespace(warning=warnings.append))
    watch = NodeIdentity.__new__(NodeIdentity)
    watch.node, watch.inputs = node, ('tip',)
    watch.seen_intruders, watch.current_intruders = set(), []
    watch.watch()
    assert warnings == [] and watch.current_intruders == [] and watch.intruder_text == ''
    infos[1] = SimpleNamespace(node_name='stray', node_namespace='/')
    watch.watch()
    watch.watch()
    assert len(warnings) == 1 and '/stray@tip' in warnings[0]
    assert watch.current_intruders == ['/stray@tip']


def test_topic_cli_resolves_relative_names_in_a_namespace():
    from continuum_control.cli import topic

    assert topic._resolve('tip') == '/tip'
    assert topic._resolve('tip', 'a') == '/a/tip'
    assert topic._resolve('/clock', '/a') == '/clock'
    assert topic._in_namespace('/a/tip', 'a') and not topic._in_namespace('/b/tip', 'a')
    assert topic._in_namespace('/clock', 'a')


@pytest.mark.ros
def test_the_bringup_params_file_applies_under_a_namespace(tmp_path):
    """
    Check that the bringup's params file applies under a namespace.

    With ``-r __ns:=/a --params-file F`` the node gets F's values and the run id (the sections are
    keyed ``/**/node``); the same file read back as ``--config`` works.
    """
    rclpy = pytest.importorskip('rclpy')
    from continuum_control import bringup
    from continuum_control.cli import config as cli_config
    from continuum_control.nodes.controller_node import ControllerNode

    cfg = params.validate({'path': 'pentagon', 'max_steps': 77, 'tau_max': 2.7})
    f = tmp_path / 'params.yaml'
    f.write_text(yaml.safe_dump(bringup.params_document(cfg, tmp_path, 'r', ['recorder'],
                                                        run_id='run-42')))
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, args=['x', '--ros-args', '-r', '__ns:=/a', '--params-file',
                                  str(f)])
    try:
        node = ControllerNode(context=ctx)
        try:
            assert node.get_fully_qualified_name() == '/a/controller'
            assert node.cfg['max_steps'] == 77 and node.cfg['tau_max'] == 2.7
            assert node.cfg['path'] == 'pentagon' and node.ident.run_id == 'run-42'
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    merged = cli_config.file_values(f)     # the run's file as --config
    assert merged['max_steps'] == 77 and merged['tau_max'] == 2.7 and 'run_id' not in merged


@pytest.mark.ros
def test_a_plant_that_resumes_is_the_same_run_one_from_home_a_new_one(ros_context):
    """
    Check the contract with the plant's supervisor.

    A new plant instance with start_step k > 0 carries the run on (no reset), with start_step 0
    starts a new run (reset).
    """
    from conftest import spin_until
    from continuum_control import topics as topic_table
    from continuum_control.nodes.common import qos_for_topic
    from continuum_control.nodes.config import report_text
    from continuum_control.nodes.graph import make_node
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import String

    cfg = params.validate({'jacobian_init': 'surrogate'})
    ctrl = make_node(params.CONTROLLER, cfg, context=ros_context)
    est = make_node(params.ESTIMATOR, cfg, context=ros_context)
    fake = Node('plant', context=ros_context)
    pub = fake.create_publisher(String, topic_table.config_topic('plant'),
                                qos_for_topic(topic_table.config_topic('plant')))
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (ctrl, est, fake):
        ex.add_node(n)
    resets = {'controller': 0, 'jacobian_estimator': 0}
    orig = {n.get_name(): (n, n._reset_run if hasattr(n, '_reset_run') else n._reset_state)
            for n in (ctrl, est)}

    def counting(name, fn):
        def wrapped():
            resets[name] += 1
            fn()
        return wrapped
    ctrl._reset_run = counting('controller', orig['controller'][1])
    est._reset_state = counting('jacobian_estimator', orig['jacobian_estimator'][1])

    def announce(instance, start):
        pub.publish(String(data=report_text('plant', 'plant', {}, {}, {
            'instance': instance, 'run_id': 'r', 'start_step': start})))

    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 2, 10.0)
        announce('p1', 0)
        assert spin_until(ex, lambda: ctrl.ident.ids.plant_instance == 'p1'
                          and est.ident.ids.plant_instance == 'p1', 5.0)
        announce('p2', 57)                                  # resumed: the same run
        assert spin_until(ex, lambda: ctrl.ident.ids.plant_instance == 'p2'
                          and est.ident.ids.plant_instance == 'p2', 5.0)
        assert resets == {'controller': 0, 'jacobian_estimator': 0}
        assert ctrl.ident.order.expected == 57
        announce('p3', 0)                                   # from home: a new run
        assert spin_until(ex, lambda: resets == {'controller': 1, 'jacobian_estimator': 1},
                          5.0), resets
        assert ctrl.ident.run_id == 'r'
    finally:
        for n in (ctrl, est, fake):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


def test_short_tells_two_runs_of_one_day_apart():
    """
    Check that ``short`` tells two runs of one day apart.

    Issue 22: log lines cut two bringup run ids (``<date>-<time>_..._<token>``) to the same date;
    a long id is shown by its random tail.
    """
    a = '20261224-030316_surrogate_lockstep_circle-1a2b3c4d'
    b = '20261224-031502_surrogate_lockstep_circle-9f8e7d6c'
    assert ident.short(a) != ident.short(b) and ident.short(a).endswith('1a2b3c4d')
    assert ident.short('af6f1af94e702760') == 'af6f1af9' and ident.short('') == '(none)'
