"""Node ``robot_sim``: a simulated robot that speaks only a lab robot's standard interfaces,
to drive ``plant: hardware`` without a robot (issue #23, item 6).

It runs one of the simulated plants (``sim_plant``: surrogate, mechanics or mujoco) at its
own rate (``joint_rate``, wall clock) behind:

- a position servo: ``std_msgs/Float64MultiArray`` of absolute joint positions on
  ``hw_command_topic`` (a ros2_control forward_command_controller's ``commands``), in the
  order of ``hw_joint_names``; each tick the actuators move toward the newest target by
  at most ``actuator_step_max`` x (control rate / joint rate) (the servo's speed);
- ``sensor_msgs/JointState`` on ``hw_joint_states_topic`` every tick: position [joint
  units, / ``hw_position_scale``] and effort [/ ``hw_effort_scale``] by joint name, in the
  reverse of the actuators' order plus an unrelated joint (a driver lists joints its own
  way), stamped with the wall clock;
- a tracker: ``geometry_msgs/PoseStamped`` on ``hw_tracker_topic`` at ``tracker_rate``,
  in ``tracker_frame`` (default ``tracker``), the pose of a body whose tip (``tip_offset``)
  is the plant's measured tip, seen through the inverse of the configured tracker
  transform, each stamped when it was taken and sent ``tracker_latency`` +- up to
  ``tracker_jitter`` [s] later.

The simulated plant's own noise, delay and disturbances apply. Nothing of the graph's
protocol is used: no step stamps, no ``/clock``.
"""
from __future__ import annotations

import heapq
import time
from typing import Any

import numpy as np

from continuum_control.core import params
from continuum_control.core.hardware import TrackerTransform
from continuum_control.core.plants import make_plant
from continuum_control.nodes.common import declare_table_params, run_node

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

#: the unrelated joint the simulated driver lists too
OTHER_JOINT = 'gripper_joint'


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
        # the simulated plant steps once per servo tick: its time step is the tick's
        values = dict(self.cfg)
        values.update(plant=sim_plant, rate=self.joint_rate, timing='realtime')
        self.sim_cfg = params.validate(values)
        self.plant = make_plant(self.sim_cfg)
        self.meas = self.plant.reset()
        self.n = self.plant.n_act
        names = [n.strip() for n in str(self.cfg['hw_joint_names']).split(',') if n.strip()]
        self.names = names or list(self.cfg.actuator_names)
        self.pos_scale = float(self.cfg['hw_position_scale'])
        self.eff_scale = float(self.cfg['hw_effort_scale'])
        self.step_max = self.cfg.arr('actuator_step_max') * (float(self.cfg['rate'])
                                                             / self.joint_rate)
        self.transform = TrackerTransform.from_cfg(self.cfg)
        self.frame = str(self.cfg['tracker_frame']) or 'tracker'
        self.rng = np.random.default_rng(int(self.cfg['seed']) + 1)
        self.target: np.ndarray | None = None
        self.commands = 0
        #: True: the tracker sees nothing (occluded: no pose goes out)
        self.occluded = False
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
            f'robot_sim: {sim_plant} plant, joints {", ".join(self.names)} at '
            f'{self.joint_rate:g} Hz, tracker at {self.tracker_rate:g} Hz '
            f'({1e3 * self.latency:g} +- {1e3 * self.jitter:g} ms late) in frame '
            f'{self.frame!r}; commands on {self.cfg["hw_command_topic"]}')

    def _on_command(self, msg: Float64MultiArray) -> None:
        q = np.asarray(msg.data, dtype=float)
        if q.shape != (self.n,) or not np.isfinite(q).all():
            self.get_logger().warning(f'command of {len(q)} values ignored: needs {self.n} '
                                      'finite joint positions')
            return
        self.target = q * self.pos_scale
        self.commands += 1

    def _tick(self) -> None:
        dy = np.zeros(self.n)
        if self.target is not None:
            dy = np.clip(self.target - self.plant.y, -self.step_max, self.step_max)
        self.meas = self.plant.step(dy)
        now = time.time()
        msg = JointState()
        msg.header.stamp = _stamp(now)
        msg.name = [*reversed(self.names), OTHER_JOINT]
        msg.position = [*(float(v) / self.pos_scale for v in self.meas.y[::-1]), 0.0]
        msg.effort = [*(float(v) / self.eff_scale for v in self.meas.tau[::-1]), 0.0]
        self.pub_js.publish(msg)

    def _track(self) -> None:
        if self.occluded:
            return
        now = time.time()
        x = np.asarray(self.meas.x, dtype=float)
        x3 = x if len(x) == 3 else np.array([x[0], 0.0, x[1]])
        body = self.transform.inverse(x3)
        msg = PoseStamped()
        msg.header.stamp = _stamp(now)
        msg.header.frame_id = self.frame
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, body)
        msg.pose.orientation.w = 1.0
        late = self.latency + (self.rng.uniform(-self.jitter, self.jitter)
                               if self.jitter else 0.0)
        self._seq += 1
        heapq.heappush(self._queue, (time.monotonic() + max(0.0, late), self._seq, msg))

    def _send_due(self) -> None:
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            self.pub_pose.publish(heapq.heappop(self._queue)[2])


def main(args: list[str] | None = None) -> None:
    """Executable ``robot_sim``."""
    run_node(RobotSimNode, args)


if __name__ == '__main__':
    main()
