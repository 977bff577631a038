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
Node ``robot_sim``: a simulated robot that speaks only a lab robot's standard interfaces.

To drive ``plant: hardware`` without a robot (issue #23, item 6).

The robot is :class:`core.labrobot.LabRobot` (one of the simulated plants, ``sim_plant``,
behind a position servo, joint states and a tracker; its module docstring says how each
behaves); this node ticks it on wall-clock timers and speaks for it:

- ``std_msgs/Float64MultiArray`` of absolute joint positions on ``hw_command_topic`` (a
  ros2_control forward_command_controller's ``commands``), in the order of
  ``hw_joint_names``: the servo's target;
- ``sensor_msgs/JointState`` on ``hw_joint_states_topic`` every servo tick
  (``joint_rate``), by joint name in the driver's own order, stamped with the wall clock;
- ``geometry_msgs/PoseStamped`` on ``hw_tracker_topic`` at ``tracker_rate``, in
  ``tracker_frame`` (default ``tracker``), each stamped when it was taken and sent
  ``tracker_latency`` +- up to ``tracker_jitter`` [s] later.

The simulated plant's own noise, delay and disturbances apply. Nothing of the graph's
protocol is used: no step stamps, no ``/clock``. ``core.labrobot.SimulatedHardware`` is
the same chain in one process on a virtual clock (``benchmarks/bench_hardware.py``).
"""
from __future__ import annotations

import heapq
import time
from typing import Any

from builtin_interfaces.msg import Time
from continuum_control.core import params
from continuum_control.core.labrobot import LabRobot, LabRobotRates
from continuum_control.nodes.common import declare_table_params, run_node
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray


def _stamp(t: float) -> Time:
    sec = int(t)
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


class RobotSimNode(Node):
    """The simulated lab robot (see the module docstring)."""

    def __init__(self, **kwargs: Any):
        super().__init__('robot_sim', **kwargs)
        self.cfg = declare_table_params(self, params.PLANT)

        def num(name, default, lo, hi, text):
            self.declare_parameter(name, default, ParameterDescriptor(
                type=ParameterType.PARAMETER_DOUBLE, read_only=True, description=text,
                floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi)]))
            return float(self.get_parameter(name).value)

        self.declare_parameter('sim_plant', 'surrogate', ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True,
            description='the simulated plant behind the interfaces: surrogate, mechanics or '
            'mujoco'))
        sim_plant = str(self.get_parameter('sim_plant').value)
        self.joint_rate = num('joint_rate', 200.0, 1.0, 5000.0,
                              'servo, simulation and joint_states rate [Hz]')
        self.tracker_rate = num('tracker_rate', 120.0, 1.0, 5000.0, 'tracker rate [Hz]')
        self.latency = num('tracker_latency', 0.005, 0.0, 1.0, 'tracker latency [s]')
        self.jitter = num('tracker_jitter', 0.001, 0.0, 1.0,
                          'tracker latency jitter, uniform +- [s]')
        self.robot = LabRobot(self.cfg, sim_plant, LabRobotRates(
            self.joint_rate, self.tracker_rate, self.latency, self.jitter))
        self.frame = str(self.cfg['tracker_frame']) or 'tracker'
        sensor = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                            reliability=ReliabilityPolicy.RELIABLE)
        self.pub_js = self.create_publisher(JointState, self.cfg['hw_joint_states_topic'],
                                            sensor)
        self.pub_pose = self.create_publisher(PoseStamped, self.cfg['hw_tracker_topic'],
                                              sensor)
        self.create_subscription(Float64MultiArray, self.cfg['hw_command_topic'],
                                 self._on_command, 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._queue: list[tuple[float, int, PoseStamped]] = []
        self._seq = 0
        self.create_timer(1.0 / self.joint_rate, self._tick, clock=steady)
        self.create_timer(1.0 / self.tracker_rate, self._track, clock=steady)
        self.create_timer(0.002, self._send_due, clock=steady)
        self.get_logger().info(
            f'robot_sim: {sim_plant} plant, joints {", ".join(self.robot.names)} at '
            f'{self.joint_rate:g} Hz, tracker at {self.tracker_rate:g} Hz '
            f'({1e3 * self.latency:g} +- {1e3 * self.jitter:g} ms late) in frame '
            f'{self.frame!r}; commands on {self.cfg["hw_command_topic"]}')

    @property
    def occluded(self) -> bool:
        """True: the tracker sees nothing (no pose goes out)."""
        return self.robot.occluded

    @occluded.setter
    def occluded(self, value: bool) -> None:
        self.robot.occluded = bool(value)

    @property
    def commands(self) -> int:
        """Commands taken by the servo."""
        return self.robot.commands

    def _on_command(self, msg: Float64MultiArray) -> None:
        why = self.robot.command(msg.data)
        if why is not None:
            self.get_logger().warning(why)

    def _tick(self) -> None:
        names, position, effort = self.robot.tick()
        msg = JointState()
        msg.header.stamp = _stamp(time.time())
        msg.name, msg.position, msg.effort = names, position, effort
        self.pub_js.publish(msg)

    def _track(self) -> None:
        body = self.robot.pose()
        if body is None:
            return
        msg = PoseStamped()
        msg.header.stamp = _stamp(time.time())
        msg.header.frame_id = self.frame
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, body)
        msg.pose.orientation.w = 1.0
        self._seq += 1
        heapq.heappush(self._queue, (time.monotonic() + self.robot.late(), self._seq, msg))

    def _send_due(self) -> None:
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            self.pub_pose.publish(heapq.heappop(self._queue)[2])


def main(args: list[str] | None = None) -> None:
    """Run the executable ``robot_sim``."""
    run_node(RobotSimNode, args)


if __name__ == '__main__':
    main()
