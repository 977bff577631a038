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
The live view and the diagnostics (issue #23, item 5).

The viewer's markers are checked against the plant's own shape, tip and path, and every node's
/diagnostics at a real level.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from continuum_control.core import params  # noqa: E402, I100


def test_the_markers_are_the_plants_shape_tip_and_the_reference_path(ros_context):
    from continuum_control.nodes.graph import InProcessGraph, overrides
    from continuum_control.nodes.viewer_node import MARKER_TOPIC, task_to_base, ViewerNode
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from visualization_msgs.msg import MarkerArray

    cfg = params.validate({'jacobian_init': 'surrogate', 'path': 'circle', 'max_steps': 300,
                           'shape_period': 1})
    got: dict = {'markers': [], 'diag': {}}
    with InProcessGraph(cfg, ros_context) as g:
        viewer = ViewerNode(context=ros_context, parameter_overrides=overrides(
            params.CONTROLLER, cfg))
        watcher = Node('watcher', context=ros_context)
        watcher.create_subscription(MarkerArray, MARKER_TOPIC,
                                    lambda m: got['markers'].append(m), 10)
        watcher.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: got['diag'].update({s.name: s for s in m.status}), 50)
        for n in (viewer, watcher):
            g.executor.add_node(n)
        assert g.run(120), 'the run did not end'
        # the plant stands still now: what the viewer drew last is its final shape
        assert g.spin_until(lambda: got['markers']
                            and {'/controller', '/plant', '/viewer', '/trajectory',
                                 '/jacobian_estimator'} <= set(got['diag']),
                            30.0)
        g.spin_until(lambda: False, 0.5)
        plant = g.nodes['plant']
        shape = plant.plant.backbone(21)
        tip = np.asarray(plant.meas.x)
        arr = viewer.markers()
        by = {mk.ns: mk for mk in arr.markers}
        for n in (viewer, watcher):
            g.executor.remove_node(n)
            n.destroy_node()
    assert {'backbone', 'tip', 'reference_path', 'target', 'tensions'} <= set(by)
    assert all(mk.header.frame_id == 'base' for mk in arr.markers)
    drawn = np.array([[p.x, p.y, p.z] for p in by['backbone'].points])
    assert drawn.shape == (21, 3) and np.abs(drawn - shape).max() < 1e-9
    p = by['tip'].pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], task_to_base(tip, cfg['backbone_length']),
                               atol=1e-9)
    # the tip of the backbone is the tip marker's point (both in frame base)
    np.testing.assert_allclose(drawn[-1], [p.x, p.y, p.z], atol=1e-6)
    path = np.array([[q.x, q.y, q.z] for q in by['reference_path'].points])
    assert len(path) > 20 and np.allclose(path[:, 1], 0.0)
    assert len([mk for mk in arr.markers if mk.ns == 'tensions']) == cfg.n_tendons
    d = got['diag']
    assert d['/controller'].level in (b'\x00', b'\x01') and d['/controller'].message
    assert d['/plant'].level == b'\x00' and d['/plant'].hardware_id == 'continuum_control'
    assert {kv.key for kv in d['/controller'].values} >= {'step', 'code', 'phase'}
    assert d['/trajectory'].level == b'\x00' and d['/jacobian_estimator'].message


def _ws_frames(sock, want: int, timeout: float = 30.0) -> list[tuple[int, bytes]]:
    """
    Read ``want`` WebSocket frames (opcode, payload) from a connected socket.

    Server frames are not masked. Fewer frames are returned when the time is up.
    """
    import time as _time

    out, buf, end = [], b'', _time.monotonic() + timeout
    sock.settimeout(0.5)
    while len(out) < want and _time.monotonic() < end:
        try:
            chunk = sock.recv(65536)
        except OSError:
            continue
        if not chunk:
            break
        buf += chunk
        while len(buf) >= 2:
            op, n, head = buf[0] & 0x0F, buf[1] & 0x7F, 2
            if n == 126:
                if len(buf) < 4:
                    break
                n, head = int.from_bytes(buf[2:4], 'big'), 4
            elif n == 127:
                if len(buf) < 10:
                    break
                n, head = int.from_bytes(buf[2:10], 'big'), 10
            if len(buf) < head + n:
                break
            out.append((op, buf[head:head + n]))
            buf = buf[head + n:]
    return out


def test_the_foxglove_server_serves_the_scene_and_the_tensions(ros_context):
    """
    Check that the Foxglove server serves the scene and the tensions.

    With foxglove_port, a Foxglove client (the WebSocket protocol, spoken here by hand) connects
    and is offered the scene (foxglove.SceneUpdate) and the tensions (JSON).
    """
    pytest.importorskip('foxglove')
    import base64
    import json
    import os
    import socket

    from continuum_control.nodes.graph import overrides
    from continuum_control.nodes.viewer_node import FOXGLOVE_SCENE, FOXGLOVE_TENSIONS, ViewerNode
    from rclpy.parameter import Parameter

    with socket.socket() as s:   # a free port
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    cfg = params.validate({'path': 'circle'})
    viewer = ViewerNode(context=ros_context, parameter_overrides=overrides(
        params.CONTROLLER, cfg) + [Parameter('foxglove_port', value=port)])
    try:
        assert viewer.foxglove is not None and viewer.foxglove.port == port
        viewer.tip, viewer.target = np.array([0.01, 0.0]), np.array([0.02, 0.001])
        viewer.shape = np.linspace([0.0, 0.0, 0.0], [0.01, 0.0, 0.28], 21)
        viewer.tau = np.array([1.65, 1.0, 2.0])
        viewer._publish()
        with socket.create_connection(('127.0.0.1', port), timeout=10) as sock:
            key = base64.b64encode(os.urandom(16)).decode()
            sock.sendall((f'GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n'
                          f'Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n'
                          'Sec-WebSocket-Version: 13\r\n'
                          'Sec-WebSocket-Protocol: foxglove.sdk.v1, foxglove.websocket.v1\r\n'
                          '\r\n').encode())
            head = b''
            while b'\r\n\r\n' not in head:
                head += sock.recv(1)
            assert b' 101 ' in head.split(b'\r\n')[0], head
            text = [json.loads(p) for op, p in _ws_frames(sock, 2) if op == 1]
    finally:
        viewer.destroy_node()
    ops = {m.get('op'): m for m in text}
    assert 'serverInfo' in ops and 'advertise' in ops, text
    channels = {c['topic']: c for c in ops['advertise']['channels']}
    assert channels[FOXGLOVE_SCENE]['schemaName'] == 'foxglove.SceneUpdate', channels
    assert channels[FOXGLOVE_TENSIONS]['encoding'] == 'json', channels


def test_the_frames_go_on_tf_where_tf2_msgs_is_installed(ros_context):
    """
    Check that the frames go on tf where tf2_msgs is installed.

    With a ROS 2 install (tf2_msgs; no wheel of it here): base -> task on /tf_static, base -> tip
    at the measured tip on /tf; without it the viewer says so and draws markers only.
    """
    from continuum_control.nodes.graph import overrides
    from continuum_control.nodes.viewer_node import task_to_base, TIP_FRAME, ViewerNode

    cfg = params.validate({'path': 'circle'})
    viewer = ViewerNode(context=ros_context,
                        parameter_overrides=overrides(params.CONTROLLER, cfg))
    try:
        try:
            import tf2_msgs  # noqa: F401  optional: a ROS 2 install
        except ImportError:
            assert viewer.tf_pub is None
            pytest.skip('tf2_msgs is not installed (no wheel): markers only, checked above')
        assert viewer.tf_pub.topic_name == '/tf_static'
        assert viewer.tf_tip_pub.topic_name == '/tf'
        assert viewer.tip_transform() is None
        viewer.tip = np.array([0.01, -0.02])
        t = viewer.tip_transform()
        assert (t.header.frame_id, t.child_frame_id) == ('base', TIP_FRAME)
        v = t.transform.translation
        np.testing.assert_allclose([v.x, v.y, v.z],
                                   task_to_base(viewer.tip, cfg['backbone_length']))
    finally:
        viewer.destroy_node()
