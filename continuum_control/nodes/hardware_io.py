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
The rclpy side of ``plant: hardware`` (:mod:`continuum_control.core.hardware`).

The robot's standard topics into the :class:`HardwarePlant`, its commands out.

In: the tracker's ``geometry_msgs/PoseStamped`` (``hw_tracker_topic``; its ``frame_id``
checked against ``tracker_frame`` when that is set), the driver's ``sensor_msgs/JointState``
(``hw_joint_states_topic``: position and, unless ``hw_tension_topic`` is set, effort, by
joint name), the load cells' ``std_msgs/Float64MultiArray`` (``hw_tension_topic``). Each
sample's time is its header stamp when that is on the wall clock (within
:data:`STAMP_WINDOW` of now, as trackers and ros2_control stamp), else when it came. The
subscriptions are best effort (they match reliable and best-effort publishers alike),
keep last :data:`DEPTH`.

Out: ``std_msgs/Float64MultiArray`` of absolute joint positions on ``hw_command_topic``
(reliable, keep last 1: a forward_command_controller takes the newest).

A message that cannot be used (wrong frame, a missing joint, not finite) is dropped and
counted by the plant node's guard, named per topic, and the sensor's last good sample
ages (``max_age``: the tick then publishes no measurement; see ``plant_node.py``).
"""
from __future__ import annotations

import time
from typing import Any

from continuum_control.core.hardware import HardwareError, HardwarePlant
from geometry_msgs.msg import PoseStamped
import numpy as np
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

#: a header stamp this close [s] to the wall clock is the sample's time
STAMP_WINDOW = 5.0
#: sensor messages kept per subscription (only the newest is used)
DEPTH = 10


class HardwareIO:
    """
    The hardware plant of ``node`` (a plant node), its subscriptions and its command publisher.

    ``guard``: the node's ``BadInputGuard`` (drops counted per topic).
    """

    def __init__(self, node: Any, cfg, guard: Any):
        self.node = node
        self.guard = guard
        self.cfg = cfg
        self.frame = str(cfg['tracker_frame'])
        sensor = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                            reliability=ReliabilityPolicy.BEST_EFFORT)
        command = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE)
        ours = {node.resolve_topic_name(t): t for t in ('joint_states', 'tip', 'command')}
        for key in ('hw_joint_states_topic', 'hw_tracker_topic', 'hw_command_topic',
                    'hw_tension_topic'):
            name = node.resolve_topic_name(cfg[key]) if cfg[key] else ''
            if name in ours:
                raise HardwareError(
                    f"{key} = {cfg[key]} is the graph's own {ours[name]} ({name}): run the "
                    'graph in a namespace of its own (bringup --namespace, ros2 launch ... '
                    'namespace:=, ros2 run ... --ros-args -r __ns:=/continuum) or give the '
                    "robot's topic another name")
        self.pub = node.create_publisher(Float64MultiArray, cfg['hw_command_topic'], command)
        self.plant = HardwarePlant(cfg, self._send, time.time)
        self.topics = {'tracker': node.resolve_topic_name(cfg['hw_tracker_topic']),
                       'joint_states': node.resolve_topic_name(cfg['hw_joint_states_topic'])}
        self.subs = [
            node.create_subscription(PoseStamped, cfg['hw_tracker_topic'], self._on_pose,
                                     sensor),
            node.create_subscription(JointState, cfg['hw_joint_states_topic'],
                                     self._on_joints, sensor)]
        if cfg['hw_tension_topic']:
            self.topics['tensions'] = node.resolve_topic_name(cfg['hw_tension_topic'])
            self.subs.append(node.create_subscription(
                Float64MultiArray, cfg['hw_tension_topic'], self._on_tensions, sensor))
        #: absolute joint positions sent so far
        self.sent = 0
        self.stale_ticks = 0

    # -- in --------------------------------------------------------------------------------
    @staticmethod
    def _time(msg: Any) -> float:
        now = time.time()
        st = msg.header.stamp
        t = st.sec + 1e-9 * st.nanosec
        return t if abs(t - now) <= STAMP_WINDOW else now

    def _drop(self, what: str, why: str) -> None:
        self.guard.drop(self.topics.get(what, what), why)

    def _on_pose(self, msg: PoseStamped) -> None:
        if self.frame and msg.header.frame_id != self.frame:
            self._drop('tracker', f'frame {str(msg.header.frame_id)[:40]!r}, not the '
                       f'tracker frame {self.frame!r} (tracker_frame)')
            return
        p, q = msg.pose.position, msg.pose.orientation
        try:
            self.plant.tracker(self._time(msg), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
        except HardwareError as e:
            self._drop('tracker', str(e))

    def _on_joints(self, msg: JointState) -> None:
        try:
            self.plant.joints(self._time(msg), list(msg.name), list(msg.position),
                              list(msg.effort))
        except HardwareError as e:
            self._drop('joint_states', str(e))

    def _on_tensions(self, msg: Float64MultiArray) -> None:
        try:
            self.plant.tensions(time.time(), list(msg.data))
        except HardwareError as e:
            self._drop('tensions', str(e))

    # -- out -------------------------------------------------------------------------------
    def _send(self, positions: np.ndarray) -> None:
        self.pub.publish(Float64MultiArray(data=[float(v) for v in positions]))
        self.sent += 1

    # -- the start and each tick -----------------------------------------------------------
    def missing(self) -> list[str]:
        """
        Return what the start still waits for.

        Those are sensors that never sent and a command topic nobody takes.
        """
        out = [f'{name} on {self.topics.get(name, name)} (never came)'
               for name, ok in self.plant.ready().items() if not ok]
        if not out:   # measurement 0 only of fresh samples
            stale = self.plant.staleness()[1]
            if stale:
                out.append(f'fresh samples ({stale})')
        if self.pub.get_subscription_count() < 1:
            out.append(f"a subscriber of {self.pub.topic_name} (the robot's command "
                       'controller)')
        return out

    def stale(self, k: int) -> bool:
        """
        Return True when the measurement of step ``k`` cannot go out (a sensor is too old).

        Too old: older than ``max_age``. Counted and said (rate-limited) by the guard. (Only the
        tracker stale: see :attr:`HardwarePlant.tracker_only`, the joint states go out alone.)
        """
        if not self.plant.stale:
            return False
        self.stale_ticks += 1
        self.guard.drop('measurement', f'step {k} not published: {self.plant.stale} '
                        f'(max_age {float(self.cfg["max_age"]):g} s)')
        return True
