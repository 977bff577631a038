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

"""The replay node: recorded bytes back on their topics, latched topics, step mode."""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys
import time

from continuum_control.analysis import bagio, runs
from continuum_control.core.loop import run_closed_loop
import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip('rclpy')
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    log = run_closed_loop({'path': 'square', 'laps': 0.1})
    return runs.write_run_bag(tmp_path_factory.mktemp('bags') / 'replay_me', log)


def _subscriber(ctx, topics, prefix='/replay'):
    """
    Return a node taking ``topics`` (recorded name -> type) under ``prefix`` as raw bytes.

    Also return what it takes, by recorded name.
    """
    from continuum_control.nodes.common import message_class, qos_for_topic
    from rclpy.node import Node

    node = Node('replay_test_sub', context=ctx)
    got = {t: [] for t in topics}
    for topic, msgtype in topics.items():
        node.create_subscription(message_class(msgtype), prefix + topic,
                                 lambda m, t=topic: got[t].append(m), qos_for_topic(topic),
                                 raw=True)
    return node, got


def test_replay_publishes_the_recorded_bytes(ros_context, spin, bag):
    from continuum_control.nodes.replay_node import ReplayNode
    from rclpy.executors import SingleThreadedExecutor

    recorded = {}
    for m in bagio.iter_raw(bag):
        recorded.setdefault(m.topic, []).append(m.data)
    sub, got = _subscriber(ros_context, {'/tip': 'geometry_msgs/msg/PointStamped',
                                         '/controller/status':
                                             'diagnostic_msgs/msg/DiagnosticArray'})
    node = ReplayNode(bag, rate=5.0, delay=1.0, context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sub)
    ex.add_node(node)
    try:
        n = len(recorded['/tip'])
        assert spin(ex, lambda: node.finished and len(got['/tip']) >= n, timeout=30.0)
        assert got['/tip'] == recorded['/tip']
        assert spin(ex, lambda: len(got['/controller/status']) >= n, timeout=5.0)
        assert got['/controller/status'] == recorded['/controller/status']
        assert node.published['/clock'] == len(recorded['/clock'])
        # latched: a subscriber that comes after the replay still gets the run config
        late, got_late = _subscriber(ros_context, {'/run_config': 'std_msgs/msg/String',
                                                   '/reference_path': 'nav_msgs/msg/Path'})
        ex.add_node(late)
        assert spin(ex, lambda: got_late['/run_config'] and got_late['/reference_path'],
                    timeout=10.0)
        assert got_late['/run_config'] == recorded['/run_config']
        late.destroy_node()
    finally:
        node.destroy_node()
        sub.destroy_node()


def test_step_mode_publishes_one_step_per_service_call(ros_context, spin, bag):
    from continuum_control.nodes.replay_node import ReplayNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    sub, got = _subscriber(ros_context, {'/tip': 'geometry_msgs/msg/PointStamped',
                                         '/clock': 'rosgraph_msgs/msg/Clock'})
    node = ReplayNode(bag, step=True, delay=0.0, stdin=False, context=ros_context)
    client_node = Node('replay_test_client', context=ros_context)
    client = client_node.create_client(Trigger, '/replay/step')
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (sub, node, client_node):
        ex.add_node(n)
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        time.sleep(0.5)  # let the subscriptions match
        spin(ex, lambda: False, timeout=0.5)
        assert got['/tip'] == []  # nothing steps by itself
        for k in range(3):
            fut = client.call_async(Trigger.Request())
            assert spin(ex, fut.done, timeout=10.0)
            assert fut.result().success, fut.result().message
            assert spin(ex, lambda: len(got['/tip']) == k + 1, timeout=5.0)
        spin(ex, lambda: False, timeout=0.3)
        assert len(got['/tip']) == 3 and len(got['/clock']) == 3
        tips = [m.data for m in bagio.iter_raw(bag, ['tip'])]
        assert got['/tip'] == tips[:3]
        node.request_steps(2)  # the stdin path: the timer publishes them
        assert spin(ex, lambda: len(got['/tip']) == 5, timeout=5.0)
        assert got['/tip'] == tips[:5]
    finally:
        for n in (client_node, node, sub):
            n.destroy_node()


def test_replay_of_a_non_bag_exits_1_with_one_line(tmp_path):
    res = subprocess.run([sys.executable, '-m', 'continuum_control.nodes.replay_node',
                          str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert res.returncode == 1
    lines = [ln for ln in res.stderr.strip().splitlines() if ln]
    assert lines == [f'replay: {tmp_path}: not a bag (no metadata.yaml and no .mcap file in it)']


def test_a_replay_never_drives_a_live_graph(ros_context, spin, bag):
    """
    Check that a replay never drives a live graph.

    Issue 22 item 4: by default nothing is published on the live names (a graph's plant would
    take the commands, its recorder the data); ``--live`` onto topics someone else publishes on
    is refused; ``--force`` replays anyway.
    """
    from continuum_control.nodes.replay_node import ReplayNode
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    topics = {'/tip': 'geometry_msgs/msg/PointStamped', '/command':
              'sensor_msgs/msg/JointState'}
    live_sub, live = _subscriber(ros_context, topics, prefix='')
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(live_sub)
    node = ReplayNode(bag, rate=0.0, delay=0.5, context=ros_context)
    ex.add_node(node)
    try:
        assert spin(ex, lambda: node.finished, timeout=30.0)
        spin(ex, lambda: False, timeout=0.5)
        assert node.published['/tip'] > 0 and live == {'/tip': [], '/command': []}
        assert node.get_publishers_info_by_topic('/replay/tip')
    finally:
        ex.remove_node(node)
        node.destroy_node()
    graph = Node('a_live_plant', context=ros_context)   # someone publishes tips
    graph.create_publisher(PointStamped, '/tip', 10)
    ex.add_node(graph)
    try:
        node = ReplayNode(bag, rate=0.0, delay=0.5, prefix='', context=ros_context)
        ex.add_node(node)
        assert spin(ex, lambda: node.finished, timeout=30.0)
        assert node.refused and '/tip' in node.refused and sum(node.published.values()) == 0
        ex.remove_node(node)
        node.destroy_node()
        node = ReplayNode(bag, rate=0.0, delay=0.5, prefix='', force=True,
                          context=ros_context)
        ex.add_node(node)
        assert spin(ex, lambda: node.finished and live['/tip'], timeout=30.0)
        assert node.refused is None
        ex.remove_node(node)
        node.destroy_node()
    finally:
        graph.destroy_node()
        live_sub.destroy_node()


def test_a_live_replay_stops_when_a_graph_starts_beside_it(ros_context, spin, bag):
    """
    ``--live`` checks again every second while it replays.

    A graph started after the replay began is not driven either (it stops, refused, naming the
    topic).
    """
    import time

    from continuum_control.nodes.replay_node import ReplayNode
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    ex = SingleThreadedExecutor(context=ros_context)
    node = ReplayNode(bag, rate=0.05, delay=0.2, prefix='', context=ros_context)
    ex.add_node(node)
    graph = None
    try:
        assert spin(ex, lambda: sum(node.published.values()) > 0, timeout=30.0)
        assert node.refused is None
        graph = Node('a_late_plant', context=ros_context)
        graph.create_publisher(PointStamped, '/tip', 10)
        ex.add_node(graph)
        t0 = time.monotonic()
        assert spin(ex, lambda: node.refused is not None, timeout=30.0)
        assert 'published meanwhile (replay stopped)' in node.refused and '/tip' in node.refused
        assert node.finished and time.monotonic() - t0 < 30.0
    finally:
        ex.remove_node(node)
        node.destroy_node()
        if graph is not None:
            graph.destroy_node()
