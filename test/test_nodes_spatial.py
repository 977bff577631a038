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
Issue 11 on the ROS side: the nodes take n actuators and m task coordinates from the configuration.

A spatial robot (4 tendons at 90 degrees, 3 at 120) runs through the real nodes in lockstep and
computes what ``core.loop.run_closed_loop`` computes; its bag holds the configuration's joint names
and 3-D tips. The planar messages are unchanged; a peer of another layout is named.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from conftest import spin_until  # noqa: E402, I100
from continuum_control.bag import load  # noqa: E402
from continuum_control.core import params, paramsfile  # noqa: E402
from continuum_control.core.loop import run_closed_loop  # noqa: E402
from continuum_control.core.status import StepCode  # noqa: E402
from continuum_control.nodes import common, protocol  # noqa: E402
from continuum_control.nodes.graph import InProcessGraph  # noqa: E402
from continuum_control.nodes.identity import layout_problem  # noqa: E402
from continuum_control.nodes.recorder_node import RecorderNode  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def spatial(angles=(0.0, 90.0, 180.0, 270.0), **values) -> dict:
    """
    Return a spatial surrogate robot with a tendon at each of ``angles`` [deg].

    The brief's 4-tendon configuration for four.
    """
    n = len(angles)
    na = n + 1
    out = {'task_space': 'spatial', 'tendon_angles': [float(a) for a in angles],
           'tau0': [1.65] * na, 'plant_stiffness': [90.0] + [400.0] * n,
           'stiffness': [90.0] + [400.0] * n, 'dy_max': [1e-3] * na, 'dy_min': [-1e-3] * na,
           'travel_min': [-0.1] + [-0.02] * n, 'travel_max': [0.1] + [0.02] * n,
           'probe_delta': [5e-4] + [2e-5] * n, 'probe_delta_max': [1e-2] + [2e-3] * n,
           'actuator_step_max': [1e-2] + [2e-3] * n, 'path': 'square',
           'path_center': [0.0, 0.0, -0.02]}
    out.update(values)
    return out


def _stamp(sec: int = 0, nanosec: int = 0):
    from builtin_interfaces.msg import Time
    return Time(sec=sec, nanosec=nanosec)


# --- messages ------------------------------------------------------------------------

def test_planar_messages_are_unchanged():
    """The planar robot's names, labels and fields, exactly as before issue 11."""
    js = protocol.joint_state_msg(_stamp(), [0.0, 0.28, 0.28], [0.0] * 3, [1.65] * 3)
    assert js.name == ['insertion', 'tendon_left', 'tendon_right']
    assert protocol.command_msg(_stamp(), [0.0, 1e-4, -1e-4]).name == js.name
    tip = protocol.point_msg(_stamp(), np.array([0.01, -0.002]))
    assert (tip.point.x, tip.point.y, tip.point.z) == (0.01, 0.0, -0.002)
    assert tip.header.frame_id == 'task'
    assert protocol.ROW_LABEL == 'x_lat,x_ax' == protocol.label(params.defaults().task_names)
    assert protocol.COL_LABEL == 'insertion,tendon_left,tendon_right' == protocol.label(
        params.defaults().actuator_names)
    M = protocol.matrix_msg(np.zeros((2, 3)))
    assert [(d.label, d.size, d.stride) for d in M.layout.dim] == [
        ('x_lat,x_ax', 2, 6), ('insertion,tendon_left,tendon_right', 3, 3)]
    lap = np.array([[0.01, 0.0], [0.0, 0.02]])
    assert np.array_equal(protocol.task_points_3d(lap), [[0.01, 0.0, 0.0], [0.0, 0.0, 0.02]])


def test_spatial_tips_names_and_labels():
    cfg = params.validate(spatial())
    assert cfg.actuator_names == ('insertion', 'tendon_1', 'tendon_2', 'tendon_3', 'tendon_4')
    x = np.array([0.01, -0.02, -0.003])
    msg = protocol.point_msg(_stamp(), x)
    assert (msg.point.x, msg.point.y, msg.point.z) == tuple(x)
    assert np.array_equal(protocol.parse_point(msg, 'tip', cfg.m), x)
    y = np.arange(5) * 1e-3
    js = protocol.joint_state_msg(_stamp(), y, y, y + 1.0, cfg.actuator_names)
    assert js.name == list(cfg.actuator_names)
    jm = protocol.parse_joint_states(js, cfg.n_act)
    assert np.array_equal(jm.y, y) and np.array_equal(jm.tau, y + 1.0)
    # names in another order are put in order; the default names follow the count
    js.name = list(reversed(js.name))
    assert np.array_equal(protocol.parse_joint_states(js, 5).y, y[::-1])
    assert protocol.command_msg(_stamp(), y).name == list(cfg.actuator_names)
    M = protocol.matrix_msg(np.ones((3, 5)), protocol.label(cfg.task_names),
                            protocol.label(cfg.actuator_names))
    assert [d.label for d in M.layout.dim] == [
        'x,y,z', 'insertion,tendon_1,tendon_2,tendon_3,tendon_4']
    assert protocol.parse_matrix(M, (3, 5), 'jacobian').shape == (3, 5)
    with pytest.raises(protocol.ProtocolError, match='layout 3x5, needs 2x3'):
        protocol.parse_matrix(M, (2, 3), 'jacobian')
    pts = np.array([[0.01, 0.02, -0.02]])
    assert np.array_equal(protocol.task_points_3d(pts, 'spatial'), pts)


def test_a_command_with_the_wrong_joints_is_refused():
    dy = [0.0, 1e-5, 0.0, -1e-5, 0.0]
    planar = protocol.command_msg(_stamp(), [0.0, 1e-5, -1e-5])
    with pytest.raises(protocol.ProtocolError, match="needs exactly .'insertion', 'tendon_1'"):
        protocol.parse_command(planar, 5)              # a planar controller's command
    spatial_cmd = protocol.command_msg(_stamp(), dy)
    with pytest.raises(protocol.ProtocolError, match='tendon_left'):
        protocol.parse_command(spatial_cmd, 3)         # a spatial command, planar plant
    spatial_cmd.name = []                              # positional, but 5 values for 3
    with pytest.raises(common.BadInput, match='command.position'):
        protocol.parse_command(spatial_cmd, 3)
    spatial_cmd.name = ['insertion', 'tendon_1', 'tendon_2', 'tendon_2', 'tendon_4']
    with pytest.raises(protocol.ProtocolError, match='needs exactly'):
        protocol.parse_command(spatial_cmd, 5)


def test_a_planar_reader_drops_the_tips_y_as_before():
    """
    The planar robot never leaves its bending plane.

    A planar reader takes (x, z) and drops y (checked finite), as it always did; a spatial reader
    keeps it.
    """
    msg = protocol.point_msg(_stamp(), np.array([0.01, 0.005, -0.002]))
    assert np.array_equal(protocol.parse_point(msg, 'tip'), [0.01, -0.002])
    assert np.array_equal(protocol.parse_point(msg, 'tip', 3), [0.01, 0.005, -0.002])
    msg.point.y = float('nan')
    for m in (2, 3):
        with pytest.raises(common.BadInput, match='tip.point = .*non-finite'):
            protocol.parse_point(msg, 'tip', m)


def test_statuses_of_a_spatial_robot_round_trip():
    m, n = 3, 5
    J = np.arange(15, dtype=float).reshape(3, 5) / 7.0
    K = np.diag(np.arange(1.0, 6.0))
    st = protocol.ControllerStatus(12, StepCode.SOLVED, '', protocol.PHASE_TRACK,
                                   np.full(n, 1e-4), dx_cmd=np.ones(m) * 1e-3,
                                   tau_pred=np.ones(n), J=J, K=K, x_used=np.ones(m),
                                   tau_used=np.ones(n), tension_margin=0.0)
    got = protocol.parse_controller_status(st.to_msg(_stamp(), m, n), m, n)
    assert np.array_equal(got.J, J) and np.array_equal(got.K, K) and got.step == 12
    with pytest.raises(protocol.ProtocolError, match='15 values, needs 2x3'):
        protocol.parse_controller_status(st.to_msg(_stamp(), m, n))   # read as planar
    est = protocol.estimator_status_msg(_stamp(), 3, 0, '', 1, J, K, 0.1, m, n)
    e = protocol.parse_estimator_status(est, m, n)
    assert np.array_equal(e.J, J) and np.array_equal(e.K, K)


# --- parameters ----------------------------------------------------------------------

def test_a_spatial_start_declares_the_3d_defaults_it_uses(ros_context):
    """
    A per-task array left at its planar default is declared with its 3-D lift.

    So ``ros2 param get`` shows what the node uses.
    """
    given = [Parameter(k, value=v) for k, v in spatial().items()
             if k in ('task_space', 'tendon_angles', 'tau0', 'plant_stiffness',
                      'actuator_step_max', 'travel_min', 'travel_max')]
    plant = Node('plant', context=ros_context, parameter_overrides=given)
    traj = Node('trajectory', context=ros_context,
                parameter_overrides=[Parameter('task_space', value='spatial')])
    try:
        cfg = common.declare_table_params(plant, params.PLANT)
        assert cfg.wall_point == (0.06, 0.0, 0.0) and cfg.wall_normal == (-1.0, 0.0, 0.0)
        assert list(plant.get_parameter('wall_point').value) == [0.06, 0.0, 0.0]
        assert list(plant.get_parameter('wall_normal').value) == [-1.0, 0.0, 0.0]
        assert 'one value per task coordinate' in plant.describe_parameter(
            'wall_point').additional_constraints
        assert 'one value per tendon' in plant.describe_parameter(
            'tendon_angles').additional_constraints
        common.declare_table_params(traj, params.TRAJECTORY)
        assert list(traj.get_parameter('path_center').value) == [0.0, 0.0, 0.0]
    finally:
        plant.destroy_node()
        traj.destroy_node()


def test_five_actuators_with_a_three_value_default_name_the_param(ros_context):
    node = Node('plant', context=ros_context, parameter_overrides=[
        Parameter('task_space', value='spatial'),
        Parameter('tendon_angles', value=[0.0, 90.0, 180.0, 270.0]),
        Parameter('tau0', value=[1.65] * 5)])
    try:
        with pytest.raises(common.NodeConfigError) as e:
            common.declare_table_params(node, params.PLANT)
        lines = str(e.value).splitlines()
        assert lines[0] == "node 'plant': invalid configuration:"
        for name in ('plant_stiffness', 'actuator_step_max', 'travel_min', 'travel_max'):
            assert f'  {name} has 3 values: needs 5 (one per actuator, as tau0)' in lines
    finally:
        node.destroy_node()


# --- another layout --------------------------------------------------------------------

def test_layout_problem_names_what_differs():
    s, p = params.validate(spatial()), params.defaults()
    assert layout_problem(s, s) is None and layout_problem(p, p) is None
    assert layout_problem(s, p) == 'task_space'
    three = params.validate(spatial((90.0, 210.0, 330.0)))
    assert layout_problem(s, three) == 'tendon_angles'
    turned = params.validate(spatial((45.0, 135.0, 225.0, 315.0)))
    assert layout_problem(s, turned) == 'tendon_angles'
    # what a peer does not report is not compared (the trajectory has no tau0)
    assert layout_problem(s, {'task_space': 'spatial'}) is None


def test_a_spatial_plant_does_not_start_with_a_planar_graph(ros_context):
    """
    Planar trajectory, estimator and controller.

    A spatial plant waiting for them: the plant names the mismatch and holds measurement 0 (its
    messages would be dropped by every peer); the controller names the plant.
    """
    planar = params.validate({'path': 'square', 'max_steps': 20})
    g = InProcessGraph(planar, ros_context,
                       sections=(params.TRAJECTORY, params.ESTIMATOR, params.CONTROLLER))
    try:
        plant = g.start(params.PLANT, cfg=params.validate(spatial(max_steps=20)), extra=[
            Parameter('wait_for_nodes', value=['trajectory', 'jacobian_estimator',
                                               'controller']),
            Parameter('start_timeout', value=60.0)])
        ctrl = g.nodes[params.CONTROLLER]
        assert g.spin_until(lambda: {'trajectory', 'jacobian_estimator', 'controller'}
                            <= set(plant.ident.mismatched) and 'plant' in ctrl.ident.mismatched,
                            20.0)
        text = plant._missing_text()
        assert ('controller runs another robot: task_space = planar, 3 actuators, '
                'tendon_angles (180, 0); this plant: task_space = spatial, 5 actuators, '
                'tendon_angles (0, 90, 180, 270) (task_space differs)') in text, text
        assert 'trajectory runs another robot: task_space = planar;' in text
        assert not plant.started and not g.monitor.tips
    finally:
        g.close()


# --- the graph -------------------------------------------------------------------------

def _last_by_stamp(series, values):
    """
    {step: value of the last message of that stamp}.

    A re-published measurement repeats its stamp.
    """
    ks = np.round(series.stamp / 1e7).astype(int)   # 100 Hz: 1e7 ns a step
    return {int(k): v for k, v in zip(ks, values)}


@pytest.mark.parametrize('values', [
    spatial(max_steps=80),
    spatial((90.0, 210.0, 330.0), path='helix', path_size=0.04, path_center=[0.0, 0.0, 0.0],
            max_steps=80),
    'config/spatial_4tendon.yaml', 'config/spatial_3tendon.yaml',
], ids=['4-tendons-square', '3-tendons-helix', 'file-4-tendons-mechanics',
        'file-3-tendons-mechanics'])
def test_spatial_graph_recorded_equals_the_in_process_loop(ros_context, tmp_path, values):
    if isinstance(values, str):   # the shipped robot: mechanics plant, measured K
        cfg = paramsfile.config_from_yaml(ROOT / values, {'max_steps': 80})
        assert cfg.plant == 'mechanics' and cfg.estimate_stiffness
    else:
        cfg = params.validate(values)
    log = run_closed_loop(cfg)
    N = len(log)
    overrides = [Parameter('output_dir', value=str(tmp_path)),
                 Parameter('run_name', value='sp'), Parameter('flush_period', value=0.2)]
    for name, v in cfg.items():
        overrides.append(Parameter(name, value=[float(e) for e in v] if isinstance(v, tuple)
                                   else v))
    g = InProcessGraph(cfg, ros_context,
                       sections=(params.TRAJECTORY, params.ESTIMATOR, params.CONTROLLER))
    rec = RecorderNode(context=ros_context, parameter_overrides=overrides)
    g.executor.add_node(rec)
    try:
        assert spin_until(g.executor, lambda: all(
            rec.count_publishers(rec.resolve_topic_name(t)) > 0 for t in
            ('command', 'controller/status', 'jacobian_estimator/status', 'reference_path')),
            timeout=20)
        g.start(params.PLANT, extra=[Parameter('wait_for_nodes', value=[
            'recorder', 'trajectory', 'jacobian_estimator', 'controller'])])
        assert g.run(60), f'graph did not finish: last step {g.monitor.last_step}'
        mon = g.monitor
        assert spin_until(g.executor, lambda: rec.stats.get('/tip', 0) >= N + 1, timeout=10)
    finally:
        g.executor.remove_node(rec)
        rec.destroy_node()
        g.close()

    # the live graph: the loop's numbers
    x, dy = mon.series(N)
    assert x.shape == (N, 3) and dy.shape == (N, cfg.n_act)
    assert np.max(np.abs(x - log.x)) <= 1e-9
    assert np.max(np.abs(dy - log.dy)) <= 1e-12
    assert mon.status[N].code == StepCode.DONE
    err = np.linalg.norm(log.x[-20:] - log.x_d[-20:], axis=1)
    assert err.max() < 2e-3                          # it tracks (not two equal failures)
    assert np.ptp(log.x[:, 1]) > 1e-3                # in 3-D: the tip leaves the x-z plane

    # the bag: the configuration's joint names, 3-D tips (and the reference, the truth)
    bag = load(tmp_path / 'sp')
    js = bag.get('joint_states')
    names = set(js.strings['name'].tolist())
    assert names == {cfg.actuator_names}
    assert js.column('position').shape[1] == js.column('effort').shape[1] == cfg.n_act
    tips = _last_by_stamp(bag.get('tip'), bag.get('tip').vec('point'))
    assert sorted(tips) == list(range(N + 1))
    np.testing.assert_allclose(np.array([tips[k] for k in range(N)]), log.x, rtol=0,
                               atol=1e-9)
    truth = bag.get('ground_truth/tip')
    truth = _last_by_stamp(truth, truth.vec('point'))
    np.testing.assert_allclose(np.array([truth[k] for k in range(N)]), log.x_true, rtol=0,
                               atol=1e-9)
    ref = bag.get('reference')
    ref = _last_by_stamp(ref, ref.vec('point'))
    track = np.flatnonzero(log.tracking)
    np.testing.assert_allclose(np.array([ref[k] for k in track]), log.x_d[track], rtol=0,
                               atol=1e-12)
    lap = bag.get('reference_path')
    pts = np.column_stack([lap.column(f'poses[].pose.position.{a}')[-1] for a in 'xyz'])
    if cfg.path == 'square':        # in the cross-section plane 20 mm below the home tip
        assert np.allclose(pts[:, 2], cfg.path_center[2]) and np.ptp(pts[:, 1]) > 0.05
    else:                           # the helix rises
        assert np.ptp(pts[:, 2]) > 0.01
    J = bag.get('jacobian')
    assert tuple(J.text('layout.dim[].label')) == (
        protocol.label(cfg.task_names), protocol.label(cfg.actuator_names))
    shape = bag.get('backbone_shape')
    ys = shape.column('poses[].pose.position.y')
    assert np.max(np.abs(np.asarray(ys, dtype=float))) > 1e-4   # bent out of the x-z plane


@pytest.mark.processes
def test_bringup_runs_a_spatial_config_file_as_processes(tmp_path):
    """
    ``bringup --config <spatial params file> --path square``.

    Five processes, one bag with the 5 joint names and the 3-D tips of the in-process loop (to 1e-9
    m).
    """
    import os
    from pathlib import Path
    import subprocess
    import sys

    import yaml

    cfg = params.validate(spatial(max_steps=80))
    config = tmp_path / 'spatial_4tendon.yaml'
    config.write_text(yaml.safe_dump(paramsfile.to_yaml_sections(cfg), sort_keys=False))
    out = tmp_path / 'out'
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.run(
        [sys.executable, '-m', 'continuum_control.bringup', '--config', str(config),
         '--path', 'square', '--out', str(out)], cwd=root, capture_output=True, text=True,
        timeout=150, env=dict(os.environ, PYTHONUNBUFFERED='1'))
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text
    assert 'square: done (path complete)' in text, text
    (bag_dir,) = [d for d in out.iterdir() if d.is_dir()]
    sent = yaml.safe_load((bag_dir / 'params.yaml').read_text())
    angles = sent['/**/controller']['ros__parameters']['tendon_angles']
    assert angles == [0.0, 90.0, 180.0, 270.0]
    log = run_closed_loop(cfg)
    N = len(log)
    bag = load(bag_dir)
    js = bag.get('joint_states')
    assert set(js.strings['name'].tolist()) == {cfg.actuator_names}
    tip = bag.get('tip')
    tips = _last_by_stamp(tip, tip.vec('point'))
    assert sorted(tips) == list(range(N + 1))
    np.testing.assert_allclose(np.array([tips[k] for k in range(N)]), log.x, rtol=0,
                               atol=1e-9)
