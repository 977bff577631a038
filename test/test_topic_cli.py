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

"""The ``topic`` command against a live publisher on the test's isolated domain."""
from __future__ import annotations

import array
import threading

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

from continuum_control.cli import topic  # noqa: E402, I100


@pytest.fixture
def live_graph(ros_context):
    """
    Yield a ``plant`` node publishing ``tip`` at about 100 Hz, spun in a thread.

    It also publishes a latched ``run_config``, once, before anything else starts.
    """
    from continuum_control.nodes.common import stamp_from_step, table_publisher
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import String

    node = Node('plant', context=ros_context)
    tip = table_publisher(node, 'tip')
    cfg = table_publisher(node, 'run_config')
    cfg.publish(String(data='run:\n  name: cli\n'))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    stop = threading.Event()

    def publish():
        k = 0
        while not stop.is_set():
            m = PointStamped()
            m.header.stamp, m.header.frame_id = stamp_from_step(k, 100.0), 'task'
            m.point.x = 0.5 * k
            tip.publish(m)
            k += 1
            ex.spin_once(timeout_sec=0.01)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        yield node
    finally:
        stop.set()
        th.join(timeout=5)
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()


def test_list_shows_live_topics_with_types_and_table_notes(live_graph, capsys):
    assert topic.main(['list']) == 0
    out = capsys.readouterr().out
    assert '/tip [geometry_msgs/msg/PointStamped]  (state, from plant)' in out
    assert '/run_config [std_msgs/msg/String]  (latched, from recorder)' in out
    assert '/reference_path' not in out
    assert topic.main(['list', '--all', '--names-only']) == 0
    names = capsys.readouterr().out.split()
    assert '/reference_path' in names and '/tip' in names


def test_echo_once_prints_one_yaml_document(live_graph, capsys):
    assert topic.main(['echo', 'tip', '--once', '--timeout', '20']) == 0
    out = capsys.readouterr().out
    assert out.endswith('---\n') and out.count('---\n') == 1
    doc = yaml.safe_load(out.split('---\n')[0])
    assert doc['header']['frame_id'] == 'task'
    assert set(doc['point']) == {'x', 'y', 'z'}
    assert set(doc['header']['stamp']) == {'sec', 'nanosec'}


def test_echo_latched_count_and_field(live_graph, capsys):
    # transient local: the configuration published before the command started still shows
    assert topic.main(['echo', '/run_config', '--once', '--timeout', '20']) == 0
    doc = yaml.safe_load(capsys.readouterr().out.split('---\n')[0])
    assert yaml.safe_load(doc['data']) == {'run': {'name': 'cli'}}
    assert topic.main(['echo', 'tip', '--count', '3', '--field', 'point.x',
                       '--timeout', '20']) == 0
    docs = [d for d in capsys.readouterr().out.split('---\n') if d.strip()]
    values = [float(d) for d in docs]
    assert len(values) == 3 and all(v % 0.5 == 0 for v in values)


def test_echo_times_out_on_a_topic_nobody_publishes(live_graph, capsys):
    assert topic.main(['echo', '/nobody/publishes/this', '--timeout', '0.3']) == 1
    assert 'not on the graph' in capsys.readouterr().err


def test_message_to_yaml_converts_arrays_and_cuts_long_ones():
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    js = JointState(name=['a', 'b'], position=[0.1, float('nan')])
    doc = yaml.safe_load(topic.message_to_yaml(js))
    assert doc['name'] == ['a', 'b'] and doc['position'][0] == 0.1
    assert np.isnan(doc['position'][1])
    arr = Float64MultiArray(data=array.array('d', range(200)))
    doc = yaml.safe_load(topic.message_to_yaml(arr, truncate_length=5))
    assert doc['data'] == [0.0, 1.0, 2.0, 3.0, 4.0, '...']
    assert len(yaml.safe_load(topic.message_to_yaml(arr, truncate_length=None))['data']) == 200
    assert topic.message_to_yaml(arr, no_arr=True).startswith('layout:')
    with pytest.raises(ValueError, match='no field'):
        topic.get_field(js, 'header.nope')


def test_echo_from_another_process(live_graph):
    """As from another terminal: a separate process on the same domain sees the run."""
    import os
    from pathlib import Path
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, '-m', 'continuum_control.cli.topic', 'echo', 'tip', '--once',
         '--timeout', '30'], cwd=Path(__file__).resolve().parents[1], env=dict(os.environ),
        capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert yaml.safe_load(proc.stdout.split('---\n')[0])['header']['frame_id'] == 'task'
