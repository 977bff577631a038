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
``plant: hardware`` against the simulated lab robot (issue #23).

The graph drives a robot that speaks only its standard topics (Float64MultiArray position commands,
a driver's /joint_states in its own joint order, a PoseStamped tracker in a rotated and shifted
frame, 5 ms late), tracks, and holds while the tracker is gone.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from continuum_control.core import params  # noqa: E402, I100

NS = '/continuum'
QZ = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))


def _cfg(**kw):
    return params.validate(dict({
        'plant': 'hardware', 'timing': 'realtime', 'rate': 50.0, 'path': 'circle',
        'max_steps': 300, 'jacobian_init': 'surrogate', 'tracker_rotation': QZ,
        'tracker_translation': (0.1, 0.2, 0.0),
        'tracker_frame': 'mocap', 'hw_joint_names': 'stage_joint,left_joint,right_joint',
        'max_age': 0.1}, **kw))


def _run(ros_context, cfg, during=None, timeout=120.0):
    from continuum_control.nodes.graph import InProcessGraph, overrides
    from continuum_control.nodes.robot_sim_node import RobotSimNode
    from rclpy.parameter import Parameter

    sim = RobotSimNode(context=ros_context, parameter_overrides=overrides(params.PLANT, cfg)
                       + [Parameter('sim_plant', value='surrogate')])
    others = [s for s in params.NODES if s != params.PLANT]
    try:
        with InProcessGraph(cfg, ros_context, sections=others, namespace=NS) as g:
            g.executor.add_node(sim)
            g.start(params.PLANT)
            if during is not None:
                during(g, sim)
            done = g.run(timeout)
            m = g.monitor
            hw = g.nodes[params.PLANT].hw
            facts = {'done': done, 'tips': dict(m.tips), 'refs': dict(m.refs),
                     'joints': dict(m.joints), 'sent': hw.sent, 'stale': hw.stale_ticks,
                     'commands': sim.commands, 'statuses': list(m.status_log),
                     'diagnosis': g.nodes[params.PLANT]._diagnose()}
            g.executor.remove_node(sim)
    finally:
        sim.destroy_node()
    return facts


def test_the_graph_drives_a_robot_behind_its_standard_topics(ros_context):
    """
    What this test holds on any machine.

    The run completes on the robot's own topics, the commands reached its servo, measurement 0 is
    the robot at home seen through the tracker's transform (the task frame) with the tensions by
    joint name. How well it tracks in realtime depends on the machine's load:
    benchmarks/bench_hardware.py.
    """
    from continuum_control.core.quasistatic import SurrogatePlant

    cfg = _cfg()
    f = _run(ros_context, cfg)
    assert f['done'], 'the run did not complete'
    # the servo took commands (how many of them arrive before the end is a rate of the
    # machine: the robot's path below shows they drove it)
    assert f['sent'] > 250 and f['commands'] > 0
    home = SurrogatePlant(cfg).reset()
    np.testing.assert_allclose(f['tips'][0], home.x, atol=1e-9)
    np.testing.assert_allclose(f['joints'][0].tau, cfg.arr('tau0'), atol=1e-9)
    np.testing.assert_allclose(f['joints'][0].y, cfg.y0, atol=1e-12)
    # it moved: the tip left home (how far along the path it gets in realtime is the
    # machine's: 8 mm beside two busy processes, more on a quiet one; bench_hardware.py)
    last = max(f['tips'])
    assert np.linalg.norm(f['tips'][last] - home.x) > 0.002
    # /diagnostics says how old each sensor's newest sample is
    values = f['diagnosis'][2]
    for sensor in ('tracker', 'joint_states', 'tensions'):
        assert 0.0 <= float(values[f'{sensor} age [s]']) < 10.0, values


def test_a_lost_tracker_holds_the_robot_and_it_goes_on_when_it_is_back(ros_context):
    import time

    def blind(g, sim):   # the tracker gone for 40 plant ticks once tracking is under way
        g.spin_until(lambda: g.monitor.last_step >= 60, 60.0)
        hw = g.nodes[params.PLANT].hw
        sim.occluded = True
        # (counted in ticks, not seconds: a busy machine only takes longer)
        t0, n0 = time.monotonic(), hw.stale_ticks
        g.spin_until(lambda: hw.stale_ticks >= n0 + 40 and time.monotonic() - t0 > 0.5,
                     120.0)
        # the controller's hold names the sensor the plant says is stale
        named.append(g.spin_until(lambda: any(
            st.code.name == 'HELD_STALE' and 'the plant: tracker older than max_age' in
            st.reason for st in g.monitor.status_log), 120.0))
        sim.occluded = False

    named = []
    f = _run(ros_context, _cfg(measurement_timeout=0.3), during=blind)
    assert named == [True]
    assert f['done'] and f['stale'] >= 40, f['stale']
    missing = sorted(set(range(60, max(f['tips']))) - set(f['tips']))
    assert len(missing) >= 20                                # no measurement meanwhile
    # and none was commanded for them: the robot held
    assert not any(s.step in missing and s.code.name == 'SOLVED' for s in f['statuses'])


def test_a_jumping_tracker_is_refused_by_the_tip_gate_and_the_run_goes_on(ros_context):
    """
    Item 7: the tracker jumps 50 mm (another marker taken for the tip) for a while.

    Its tips are refused by the controller's tip-jump gate (counted per gate, the steps held,
    nothing commanded from them; a jump that stays is taken once tip_jump_max times the steps since
    covers it, here after 5) and the run goes on to its end.
    """
    import time

    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node

    cfg = _cfg(tip_jump_max=0.01)
    seen = {}

    def jump(g, sim):
        g.spin_until(lambda: g.monitor.last_step >= 60, 60.0)
        gate = g.nodes[params.CONTROLLER].guard.rejections
        other = Node('another_tracker', context=g.monitor.context)
        pub = other.create_publisher(PoseStamped, cfg['hw_tracker_topic'], 10)
        g.executor.add_node(other)
        try:
            body = sim.robot.pose()
            sim.occluded = True          # only the jumped poses now
            t0 = time.monotonic()
            while gate.counts.get('tip_jump', 0) < 3 and time.monotonic() - t0 < 120.0:
                m = PoseStamped()
                m.header.frame_id = cfg['tracker_frame']
                now = time.time()
                m.header.stamp.sec, m.header.stamp.nanosec = int(now), int(now % 1 * 1e9)
                m.pose.position.x, m.pose.position.y, m.pose.position.z = map(
                    float, body + np.array([0.0, 0.0, 0.05]))   # along z: axial in the task
                m.pose.orientation.w = 1.0
                pub.publish(m)
                g.spin_until(lambda: False, 0.01)
            seen['refused'] = gate.counts.get('tip_jump', 0)
            sim.occluded = False
        finally:
            g.executor.remove_node(other)
            other.destroy_node()

    f = _run(ros_context, cfg, during=jump)
    assert seen['refused'] >= 3, seen
    assert f['done'], 'the run did not go on to its end'
    held = [s for s in f['statuses'] if s.code.name == 'HELD_BAD_INPUT']
    assert held and not any(s.code.name == 'FAULT_REFUSED' for s in f['statuses'])


def test_the_graph_in_the_drivers_namespace_is_refused(ros_context):
    from continuum_control.nodes.common import NodeConfigError
    from continuum_control.nodes.graph import overrides
    from continuum_control.nodes.plant_node import PlantNode

    with pytest.raises(NodeConfigError, match='namespace of its own'):
        PlantNode(context=ros_context, parameter_overrides=overrides(params.PLANT, _cfg()))


def test_bad_robot_input_is_dropped_named_and_the_node_stays_alive(ros_context):
    """
    Item 7: a pose in the wrong frame, a joint state without one of the joints.

    A non-finite pose: each dropped and counted on its topic with the reason; a robot whose command
    topic nobody takes does not start, saying so; the plant node stays alive.
    """
    from conftest import spin_until
    from continuum_control.nodes.graph import overrides
    from continuum_control.nodes.plant_node import PlantNode
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    cfg = _cfg()
    plant = PlantNode(context=ros_context, namespace=NS,
                      parameter_overrides=overrides(params.PLANT, cfg))
    other = Node('a_driver', context=ros_context)
    pose = other.create_publisher(PoseStamped, cfg['hw_tracker_topic'], 10)
    js = other.create_publisher(JointState, cfg['hw_joint_states_topic'], 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(plant)
    ex.add_node(other)
    try:
        assert spin_until(ex, lambda: pose.get_subscription_count() > 0
                          and js.get_subscription_count() > 0, timeout=10)
        g = plant.guard
        tracker = plant.hw.topics['tracker']
        joints = plant.hw.topics['joint_states']
        m = PoseStamped()
        m.header.frame_id = 'world'
        pose.publish(m)                                       # the wrong frame
        assert spin_until(ex, lambda: g.counts.get(tracker, 0) >= 1, timeout=10), g.counts
        assert "frame 'world', not the tracker frame 'mocap'" in g.last_reason[tracker]
        m2 = PoseStamped()
        m2.header.frame_id = 'mocap'
        m2.pose.position.x = float('nan')
        pose.publish(m2)                                      # not finite
        assert spin_until(ex, lambda: g.counts.get(tracker, 0) >= 2, timeout=10), g.counts
        assert 'not finite' in g.last_reason[tracker]
        j = JointState()
        j.name, j.position, j.effort = ['stage_joint', 'left_joint'], [0.0, 0.0], [1.0, 1.0]
        js.publish(j)                                         # right_joint missing
        assert spin_until(ex, lambda: g.counts.get(joints, 0) >= 1, timeout=10), g.counts
        assert 'lacks right_joint' in g.last_reason[joints]
        # nothing came that can be used, and nobody takes the commands: it waits, saying so
        missing = ', '.join(plant.hw.missing())
        assert 'tracker on' in missing and 'never came' in missing
        assert 'a subscriber of /forward_position_controller/commands' in missing
        assert not plant.started
    finally:
        ex.shutdown(timeout_sec=1.0)
        plant.destroy_node()
        other.destroy_node()


def test_a_short_loss_of_the_tracker_is_tracked_on_the_prediction(ros_context):
    """
    Check that the controller tracks on its prediction through a short loss of the tracker.

    Item 3 on the graph: with occlusion_max the joint states come alone while the
    tracker is lost; the controller tracks on its prediction, marks the steps predicted,
    holds after occlusion_max and goes on when the tracker is back.
    """

    def blind(g, sim, ticks):   # counted in plant ticks: a busy machine only takes longer
        g.spin_until(lambda: g.monitor.last_step >= 80, 60.0)
        hw = g.nodes[params.PLANT].hw
        sim.occluded = True
        n0 = hw.stale_ticks
        g.spin_until(lambda: hw.stale_ticks >= n0 + ticks, 120.0)
        sim.occluded = False

    # 0.3 s = 15 steps predicted, then held: 50 ticks without the tracker cover both; 600
    # steps leave room after it (a loaded machine's stale samples hold steps of their own)
    f = _run(ros_context, _cfg(occlusion_max=0.3, max_steps=600),
             during=lambda g, s: blind(g, s, 50))
    assert f['done']
    pred = [s for s in f['statuses'] if s.values.get('predicted', '0') not in ('', '0')]
    held = [s for s in f['statuses'] if 'more than occlusion_max' in s.reason]
    assert pred and all(s.reason.startswith('predicted tip') for s in pred)
    assert max(int(s.values['predicted']) for s in pred) <= 0.3 * 50 + 1
    assert held and all(s.code.name == 'HELD_STALE' for s in held)
    last_held = max(s.step for s in held)
    assert any(s.code.name == 'SOLVED' and s.step > last_held + 5 and
               s.values.get('predicted', '0') in ('', '0') for s in f['statuses'])
