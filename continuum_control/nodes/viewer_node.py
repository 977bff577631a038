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
Node ``viewer``: the run as RViz and Foxglove show it (issue #23, item 5).

With nothing else running: ``visualization_msgs/MarkerArray`` on ``visualization_marker_array``, in
frame ``base`` (RViz: fixed frame ``base``), at ``view_rate`` [Hz] (wall clock).

- ``backbone``: the backbone centre line (LINE_STRIP) of the newest ``backbone_shape``;
- ``tip``: the measured tip (SPHERE, blue);
- ``reference_path``: the reference path (LINE_STRIP, grey), latched from the trajectory;
- ``target``: the reference of the newest step (SPHERE, orange);
- ``tensions``: one text per tendon at its anchor on the base (``tau_j = x.xx N``), green
  inside ``[tau_min, tau_max]``, red outside.

The task frame's origin is the home tip, ``backbone_length`` along z from the base
(``topics.py``): a task point ``(x_lat, x_ax)`` (planar) is ``(x_lat, 0, L + x_ax)`` in
frame base, a spatial ``(x, y, z)`` is ``(x, y, L + z)``. The frames ``base`` -> ``task``
(static) go out on ``/tf_static`` and ``base`` -> ``tip`` (the measured tip) on ``/tf`` at
``view_rate`` where ``tf2_msgs`` is installed (a ROS 2 install; there is no wheel of it
here: then it says so once and sends markers only).

Optional, off by default: ``foxglove_port`` > 0 also serves the same scene over a Foxglove
WebSocket server (the ``foxglove-sdk`` package, pinned in requirements.lock; not a ROS
package) on ``foxglove_host:foxglove_port``: Foxglove's "Open connection" to
``ws://host:port`` shows :data:`FOXGLOVE_SCENE` (``foxglove.SceneUpdate``: backbone, path,
tip, target, in frame base) and :data:`FOXGLOVE_TENSIONS` (JSON: the tensions and their
bounds) at ``view_rate``, without a ROS bridge. Without the package it says so once and
sends the markers only.

It reads the graph's topics and changes nothing; its own ``/diagnostics`` (about 1 Hz)
say whether it sees the plant.
"""
from __future__ import annotations

import time
from typing import Any

from continuum_control.core import params
from continuum_control.nodes import protocol
from continuum_control.nodes.common import declare_table_params, run_node
from continuum_control.nodes.diagnostics import Diagnostics, Level
from geometry_msgs.msg import Point, TransformStamped
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

#: the topic RViz's MarkerArray display and Foxglove's 3D panel read
MARKER_TOPIC = 'visualization_marker_array'
#: the tendons' anchor radius on the base for the tension texts [m]
TEXT_RADIUS = 0.02
#: the measured tip's frame on ``/tf`` (where tf2_msgs is installed)
TIP_FRAME = 'tip'
#: the Foxglove server's channels (``foxglove_port``)
FOXGLOVE_SCENE = '/continuum/scene'
FOXGLOVE_TENSIONS = '/continuum/tensions'


def task_to_base(x: np.ndarray, L: float) -> np.ndarray:
    """Return a task point (2,) planar ``[x_lat, x_ax]`` or (3,) spatial [m] in frame base (3,)."""
    x = np.asarray(x, dtype=float)
    if len(x) == 2:
        return np.array([x[0], 0.0, L + x[1]])
    return np.array([x[0], x[1], L + x[2]])


def _color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


class ViewerNode(Node):
    """The viewer (see the module docstring)."""

    def __init__(self, **kwargs: Any):
        super().__init__('viewer', **kwargs)
        self.cfg = declare_table_params(self, params.CONTROLLER)
        self.declare_parameter('view_rate', 10.0, ParameterDescriptor(
            type=ParameterType.PARAMETER_DOUBLE, read_only=True,
            description='markers per second [Hz] (wall clock)',
            floating_point_range=[FloatingPointRange(from_value=0.1, to_value=100.0)]))
        self.declare_parameter('foxglove_port', 0, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            description='> 0: also serve the scene on a Foxglove WebSocket server at this '
            'port (foxglove-sdk); 0: off',
            integer_range=[IntegerRange(from_value=0, to_value=65535)]))
        self.declare_parameter('foxglove_host', '127.0.0.1', ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True,
            description="the Foxglove server's address (0.0.0.0: every interface)"))
        rate = float(self.get_parameter('view_rate').value)
        self.L = float(self.cfg['backbone_length'])
        self.m, self.n = self.cfg.m, self.cfg.n_act
        self.shape: np.ndarray | None = None
        self.tip: np.ndarray | None = None
        self.path: np.ndarray | None = None
        self.target: np.ndarray | None = None
        self.tau: np.ndarray | None = None
        self.last_seen = -1e9
        self.sent = 0
        self.subs = [
            protocol.subscription(self, 'backbone_shape', self._on_shape),
            protocol.subscription(self, 'tip', self._on_tip),
            protocol.subscription(self, 'reference_path', self._on_path),
            protocol.subscription(self, 'reference', self._on_reference),
            protocol.subscription(self, 'joint_states', self._on_joints)]
        self.pub = self.create_publisher(MarkerArray, MARKER_TOPIC, 10)
        self._static_tf()
        self.foxglove = self._foxglove_server()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / rate, self._publish, clock=steady)
        self.diagnostics = Diagnostics(self, self._diagnose)

    # -- in --------------------------------------------------------------------------------
    def _on_shape(self, msg) -> None:
        try:
            self.shape = protocol.parse_path(msg, 'backbone_shape')
        except protocol.ProtocolError:
            pass

    def _on_tip(self, msg) -> None:
        try:
            self.tip = protocol.parse_point(msg, 'tip', self.m)
            self.last_seen = time.monotonic()
        except Exception:  # noqa: BLE001 - a bad tip is not drawn
            pass

    def _on_path(self, msg) -> None:
        try:
            pts = protocol.parse_path(msg, 'reference_path')
        except protocol.ProtocolError:
            return
        # the path's poses are task points (x, y, z) with the planar y = 0
        self.path = np.array([task_to_base(p if self.m == 3 else p[[0, 2]], self.L)
                              for p in pts]).reshape(-1, 3)

    def _on_reference(self, msg) -> None:
        try:
            self.target = protocol.parse_point(msg, 'reference', self.m)
        except Exception:  # noqa: BLE001 - a bad reference is not drawn
            pass

    def _on_joints(self, msg) -> None:
        try:
            self.tau = protocol.parse_joint_states(msg, self.n).tau
        except Exception:  # noqa: BLE001 - another robot's joints are not drawn
            pass

    # -- out -------------------------------------------------------------------------------
    def _static_tf(self) -> None:
        try:
            from tf2_msgs.msg import TFMessage  # optional: no wheel here (a ROS 2 install)
        except ImportError:
            self.get_logger().info('tf2_msgs is not installed: no /tf_static (the markers '
                                   'are in frame base)')
            self.tf_pub = None
            return
        self.TFMessage = TFMessage
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.tf_pub = self.create_publisher(TFMessage, '/tf_static', qos)
        self.tf_tip_pub = self.create_publisher(TFMessage, '/tf', 10)
        t = TransformStamped()
        t.header.stamp = self.get_clock().now().to_msg()
        t.header.frame_id, t.child_frame_id = protocol.BASE_FRAME, protocol.TASK_FRAME
        t.transform.translation.z = self.L
        t.transform.rotation.w = 1.0
        self.tf_pub.publish(TFMessage(transforms=[t]))

    def tip_transform(self) -> TransformStamped | None:
        """Return ``base`` -> :data:`TIP_FRAME` at the measured tip (None: no tip yet)."""
        if self.tip is None:
            return None
        t = TransformStamped()
        t.header.stamp = self.get_clock().now().to_msg()
        t.header.frame_id, t.child_frame_id = protocol.BASE_FRAME, TIP_FRAME
        p = task_to_base(self.tip, self.L)
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (
            float(p[0]), float(p[1]), float(p[2]))
        t.transform.rotation.w = 1.0
        return t

    def _foxglove_server(self):
        """Return the Foxglove WebSocket server of ``foxglove_port`` (None: off, or no package)."""
        port = int(self.get_parameter('foxglove_port').value)
        if port <= 0:
            return None
        try:
            import foxglove  # optional: foxglove-sdk (requirements.lock), not a ROS package
        except ImportError:
            self.get_logger().warning(f'foxglove_port {port}: the foxglove-sdk package is not '
                                      'installed (pip install foxglove-sdk): no server')
            return None
        host = str(self.get_parameter('foxglove_host').value)
        try:
            server = foxglove.start_server(name='continuum_control', host=host, port=port)
        except Exception as e:  # noqa: BLE001 - a taken port must not stop the markers
            self.get_logger().error(f'Foxglove server on {host}:{port} not started: {e}')
            return None
        self.get_logger().info(f'Foxglove server on ws://{host}:{server.port}')
        return server

    def _foxglove_log(self) -> None:
        """Return the scene and the tensions on the Foxglove server's channels."""
        # optional: foxglove-sdk, only with a server (_foxglove_server imported it)
        import foxglove

        # optional: as above
        from foxglove.messages import (
            Color,
            LinePrimitive,
            LinePrimitiveLineType,
            Point3,
            Pose,
            SceneEntity,
            SceneUpdate,
            SpherePrimitive,
            Vector3,
        )

        def pts(a):
            return [Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in a]

        lines = [LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=t,
                               points=pts(a), color=Color(r=c, g=c, b=c, a=1.0))
                 for a, t, c in ((self.shape, 0.004, 0.1), (self.path, 0.001, 0.6))
                 if a is not None and len(a)]
        spheres = []
        for x, (r, g, b) in ((self.tip, (0.1, 0.3, 0.9)), (self.target, (1.0, 0.5, 0.0))):
            if x is not None:
                p = task_to_base(x, self.L)
                spheres.append(SpherePrimitive(
                    pose=Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))),
                    size=Vector3(x=0.006, y=0.006, z=0.006), color=Color(r=r, g=g, b=b, a=1.0)))
        foxglove.log(FOXGLOVE_SCENE, SceneUpdate(entities=[SceneEntity(
            frame_id=protocol.BASE_FRAME, id='continuum', lines=lines, spheres=spheres)]))
        if self.tau is not None:
            foxglove.log(FOXGLOVE_TENSIONS, {
                'tau': [float(t) for t in self.tau[1:]],
                'tau_min': float(self.cfg['tau_min']), 'tau_max': float(self.cfg['tau_max'])})

    def destroy_node(self) -> None:
        if self.foxglove is not None:
            self.foxglove.stop()
            self.foxglove = None
        super().destroy_node()

    def markers(self) -> MarkerArray:
        """Return the MarkerArray of what was received last (see the module docstring)."""
        out = MarkerArray()
        stamp = self.get_clock().now().to_msg()

        def marker(ns: str, kind: int, mid: int = 0) -> Marker:
            mk = Marker()
            mk.header.frame_id = protocol.BASE_FRAME
            mk.header.stamp = stamp
            mk.ns, mk.id, mk.type, mk.action = ns, mid, kind, Marker.ADD
            mk.pose.orientation.w = 1.0
            return mk

        def points(mk: Marker, pts: np.ndarray) -> None:
            mk.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in pts]

        if self.shape is not None and len(self.shape):
            mk = marker('backbone', Marker.LINE_STRIP)
            mk.scale.x = 0.004
            mk.color = _color(0.1, 0.1, 0.1)
            points(mk, self.shape)
            out.markers.append(mk)
        if self.path is not None and len(self.path):
            mk = marker('reference_path', Marker.LINE_STRIP)
            mk.scale.x = 0.001
            mk.color = _color(0.6, 0.6, 0.6, 0.8)
            points(mk, self.path)
            out.markers.append(mk)
        for ns, x, col in (('tip', self.tip, (0.1, 0.3, 0.9)),
                           ('target', self.target, (1.0, 0.5, 0.0))):
            if x is None:
                continue
            mk = marker(ns, Marker.SPHERE)
            p = task_to_base(x, self.L)
            mk.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            mk.scale.x = mk.scale.y = mk.scale.z = 0.006
            mk.color = _color(*col)
            out.markers.append(mk)
        if self.tau is not None:
            lo, hi = float(self.cfg['tau_min']), float(self.cfg['tau_max'])
            dirs = self.cfg.tendon_dirs
            for j, (t, d) in enumerate(zip(self.tau[1:], dirs)):
                mk = marker('tensions', Marker.TEXT_VIEW_FACING, j)
                mk.pose.position = Point(x=float(TEXT_RADIUS * d[0]),
                                         y=float(TEXT_RADIUS * d[1]), z=0.0)
                mk.scale.z = 0.008
                mk.text = f'tau_{j + 1} = {t:.2f} N'
                mk.color = _color(0.1, 0.7, 0.1) if lo <= t <= hi else _color(0.9, 0.1, 0.1)
                out.markers.append(mk)
        return out

    def _publish(self) -> None:
        arr = self.markers()
        if arr.markers:
            self.pub.publish(arr)
            self.sent += 1
            if self.foxglove is not None:
                self._foxglove_log()
        if self.tf_pub is not None and self.tip is not None:
            self.tf_tip_pub.publish(self.TFMessage(transforms=[self.tip_transform()]))

    def _diagnose(self) -> tuple[Level, str, dict]:
        age = time.monotonic() - self.last_seen
        if age > 5.0:
            return Level.STALE, 'no tip for 5 s (is a graph running here?)', {}
        return Level.OK, 'drawing the run', {'marker arrays sent': self.sent}


def main(args: list[str] | None = None) -> None:
    """Run the executable ``viewer``."""
    run_node(ViewerNode, args)


if __name__ == '__main__':
    main()
