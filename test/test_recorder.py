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

"""The recorder: BagSink round trips, what survives a kill, and the node in a live graph."""
from __future__ import annotations

import gc
import os
from pathlib import Path
import signal
import subprocess
import sys
import textwrap
import time

from continuum_control.bag import (
    BagError,
    BagSink,
    make_run_config,
    qos_dict,
    read_bag_stats,
    repair_bag,
    runconfig,
)
from continuum_control.core import params
import pytest
import yaml


def parse_run_config(text):
    """(run metadata, Config) of a complete run_config; BagError otherwise."""
    cfg, meta, _ = runconfig.parse_run_config(text, strict=True)
    return meta['run'], cfg


rosbags = pytest.importorskip('rosbags')
from rosbags.highlevel import AnyReader  # noqa: E402, I100

ROOT = Path(__file__).resolve().parents[1]
STRING_RIHS01 = 'RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18'


def _messages():
    """(topic, type, rclpy message) of several kinds, serialized by rclpy (real CDR)."""
    from continuum_control.nodes.common import stamp_from_step
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    out = []
    for k in range(20):
        st = stamp_from_step(k, 100.0)
        out.append(('/clock', 'rosgraph_msgs/msg/Clock', Clock(clock=st)))
        js = JointState(name=['insertion', 'tendon_left', 'tendon_right'],
                        position=[0.001 * k, 0.28, 0.28], velocity=[0.0] * 3,
                        effort=[1.65, 1.65 + 0.01 * k, 1.65])
        js.header.stamp = st
        out.append(('/joint_states', 'sensor_msgs/msg/JointState', js))
        tip = PointStamped()
        tip.header.stamp, tip.header.frame_id = st, 'task'
        tip.point.x, tip.point.z = 1e-3 * k, -2e-3 * k
        out.append(('/tip', 'geometry_msgs/msg/PointStamped', tip))
        diag = DiagnosticArray(status=[DiagnosticStatus(
            level=DiagnosticStatus.OK, name='controller', message='solved',
            values=[KeyValue(key='code', value='0'), KeyValue(key='k', value=str(k))])])
        diag.header.stamp = st
        out.append(('/controller/status', 'diagnostic_msgs/msg/DiagnosticArray', diag))
        out.append(('/jacobian', 'std_msgs/msg/Float64MultiArray',
                    Float64MultiArray(data=[float(k), 2.0, 3.0, 4.0, 5.0, 6.0])))
    path = PathMsg()
    path.header.frame_id = 'task'
    path.poses = [PoseStamped() for _ in range(5)]
    for i, p in enumerate(path.poses):
        p.pose.position.x = 0.01 * i
    out.append(('/reference_path', 'nav_msgs/msg/Path', path))
    out.append(('/run_config', 'std_msgs/msg/String', String(data='a: 1\n')))
    return out


def _write_all(sink, msgs, t0=1_700_000_000_000_000_000):
    from rclpy.serialization import serialize_message

    raw = []
    for i, (topic, msgtype, msg) in enumerate(msgs):
        kind = 'latched' if topic in ('/reference_path', '/run_config', '/jacobian') else 'state'
        sink.add_topic(topic, msgtype, [qos_dict(durability='transient_local', depth=1)
                                        if kind == 'latched' else qos_dict()])
        data = serialize_message(msg)
        sink.write(topic, data, t0 + 1000 * i, t0 + 1000 * i - 10, sequence=i)
        raw.append((topic, t0 + 1000 * i, data))
    return raw


def _read(bag):
    with AnyReader([Path(bag)]) as reader:
        conns = {c.topic: c for c in reader.connections}
        rows = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
        decoded = {}
        for c, _, d in reader.messages(connections=[conns['/tip']] if '/tip' in conns else []):
            decoded.setdefault('/tip', []).append(reader.deserialize(d, c.msgtype))
    return conns, rows, decoded


def test_bagsink_round_trip(tmp_path):
    msgs = _messages()
    bag = tmp_path / 'run1'
    with BagSink(bag, custom_data={'run_name': 'run1'}) as sink:
        raw = _write_all(sink, msgs)
        sink.set_custom_data('run_config', 'a: 1\n')
        assert sink.stats['/tip'] == 20
    assert sorted(os.listdir(bag)) == ['metadata.yaml', 'run1_0.mcap']

    conns, rows, decoded = _read(bag)
    assert rows == raw  # every message, in order, byte for byte, with its log time
    assert conns['/tip'].msgtype == 'geometry_msgs/msg/PointStamped'
    assert conns['/tip'].msgcount == 20
    assert conns['/run_config'].digest == STRING_RIHS01
    assert conns['/reference_path'].ext.offered_qos_profiles[0].durability.name == \
        'TRANSIENT_LOCAL'
    want = [round(1e-3 * k, 6) for k in range(20)]
    assert [round(m.point.x, 6) for m in decoded['/tip']] == want
    assert decoded['/tip'][3].header.stamp.nanosec == 30_000_000

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['run1_0.mcap']
    assert meta['message_count'] == len(msgs)
    assert meta['custom_data'] == {'run_name': 'run1', 'run_config': 'a: 1\n'}
    assert read_bag_stats(bag)['/joint_states'] == 20
    tm = {t['topic_metadata']['name']: t['topic_metadata'] for t in
          meta['topics_with_message_count']}
    assert tm['/tip']['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert tm['/tip']['serialization_format'] == 'cdr'

    # the mcap library reads it too, with a full summary (indexes, statistics)
    from mcap.reader import make_reader
    with open(bag / 'run1_0.mcap', 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(msgs)
        assert summary.chunk_indexes
        assert reader.get_header().profile == 'ros2'
        ch = next(c for c in summary.channels.values() if c.topic == '/tip')
        assert ch.message_encoding == 'cdr' and 'offered_qos_profiles' in ch.metadata
        assert summary.schemas[ch.schema_id].encoding == 'ros2msg'
        names = [m.name for m in reader.iter_metadata()]
        assert 'rosbag2' in names


def test_bagsink_refuses_misuse(tmp_path):
    bag = tmp_path / 'b'
    sink = BagSink(bag)
    sink.add_topic('/a', 'std_msgs/msg/String')
    with pytest.raises(BagError, match='add_topic first'):
        sink.write('/b', b'\x00\x01\x00\x00')
    with pytest.raises(BagError, match='second type'):
        sink.add_topic('/a', 'std_msgs/msg/Float64')
    with pytest.raises(BagError, match='no message definition'):
        sink.add_topic('/c', 'no_pkg/msg/Nothing')
    sink.close()
    sink.close()  # idempotent
    with pytest.raises(BagError, match='closed'):
        sink.write('/a', b'')
    with pytest.raises(BagError, match='exists already'):
        BagSink(bag)
    with pytest.raises(BagError, match='flush_period'):
        BagSink(tmp_path / 'c', flush_period=5.0)


def test_flush_is_time_driven_and_keeps_log_times_ordered(tmp_path):
    now = [0.0]
    sink = BagSink(tmp_path / 'b', flush_period=0.5, clock=lambda: now[0])
    sink.add_topic('/a', 'std_msgs/msg/String')
    data = b'\x00\x01\x00\x00\x02\x00\x00\x00x\x00'
    sink.write('/a', data, 100)
    sink.write('/a', data, 50)  # a clock step back is clamped
    assert sink.stats_on_disk == {'/a': 0}
    now[0] = 0.6
    sink.write('/a', data, 200)
    assert sink.stats_on_disk == {'/a': 3}
    assert read_bag_stats(tmp_path / 'b') == {'/a': 3}
    _, rows, _ = _read(tmp_path / 'b')  # readable before close
    assert [t for _, t, _ in rows] == [100, 100, 200]
    sink.close()


def test_a_sink_dropped_without_close_keeps_what_was_flushed(tmp_path):
    msgs = _messages()
    bag = tmp_path / 'dropped'
    sink = BagSink(bag, clock=lambda: 0.0)  # no time-driven flush: only ours
    raw = _write_all(sink, msgs[:40])
    sink.flush()
    _write_all(sink, msgs[40:60], t0=1_800_000_000_000_000_000)  # never flushed
    del sink
    gc.collect()
    _, rows, _ = _read(bag)
    assert rows == raw
    assert sum(read_bag_stats(bag).values()) == 40


def test_a_write_cut_in_the_middle_of_a_record_keeps_the_last_commit(tmp_path, monkeypatch):
    """
    Check that a write cut in the middle of a record keeps the last commit.

    A KeyboardInterrupt inside the MCAP writer's record (a Ctrl-C landing there) leaves the chunk
    in progress inconsistent: the sink says so, refuses more, and its close keeps the file as the
    last commit left it (readable, every committed message).
    """
    msgs = _messages()
    bag = tmp_path / 'cut'
    sink = BagSink(bag, clock=lambda: 0.0)
    raw = _write_all(sink, msgs[:40])
    sink.flush()
    _write_all(sink, msgs[40:45], t0=1_800_000_000_000_000_000)
    from mcap.records import Message, Opcode

    def half(self, stream):   # the record begun, then the Ctrl-C
        stream.start_record(Opcode.MESSAGE)
        stream.write2(self.channel_id)
        raise KeyboardInterrupt('signal 2')

    with monkeypatch.context() as m:
        m.setattr(Message, 'write', half)
        with pytest.raises(KeyboardInterrupt):
            sink.write('/tip', raw[0][2], 1_900_000_000_000_000_000)
    assert sink.failed is not None and 'interrupted' in str(sink.failed)
    with pytest.raises(BagError):
        sink.write('/tip', raw[0][2], 1_900_000_000_000_000_001)
    sink.close()
    _, rows, _ = _read(bag)
    assert rows == raw
    assert sum(read_bag_stats(bag).values()) == 40


def test_a_stop_signal_inside_an_uninterrupted_block_is_raised_after_it():
    """
    Check that a stop signal inside a ``run.uninterrupted`` block is raised after it.

    The KeyboardInterrupt of a SIGINT that arrives inside the block (one message into the bag)
    comes when the block ends, not in its middle.
    """
    pytest.importorskip('rclpy')
    from continuum_control.nodes import run

    old = signal.signal(signal.SIGINT, run._raise_interrupt)
    done = []
    try:
        with pytest.raises(KeyboardInterrupt):
            with run.uninterrupted():
                with run.uninterrupted():   # nested: raised after the outermost
                    os.kill(os.getpid(), signal.SIGINT)
                    for _ in range(1000):   # bytecodes: the handler has run meanwhile
                        pass
                    done.append('inner')
                done.append('outer')
        assert done == ['inner', 'outer']
        with run.uninterrupted():   # nothing pending afterwards
            done.append('again')
        assert done[-1] == 'again'
        with pytest.raises(KeyboardInterrupt):   # outside a block: at once
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):
                pass
            done.append('never')
        assert 'never' not in done
    finally:
        signal.signal(signal.SIGINT, old)
        run.STOP_SIGNALS.clear()


CRASH_SCRIPT = textwrap.dedent("""
    import sys, time
    from continuum_control.bag import BagSink, qos_dict
    sink = BagSink(sys.argv[1], clock=lambda: 0.0)
    sink.add_topic('/a', 'std_msgs/msg/String', [qos_dict()])
    data = bytes([0, 1, 0, 0, 2, 0, 0, 0, 120, 0])
    for i in range(300):
        sink.write('/a', data, 1000 + i)
    sink.flush()
    for i in range(300, 450):
        sink.write('/a', data, 1000 + i)
    print('READY', flush=True)
    time.sleep(60)
""")


def test_sigkill_keeps_everything_up_to_the_last_flush(tmp_path):
    bag = tmp_path / 'killed'
    proc = subprocess.Popen([sys.executable, '-c', CRASH_SCRIPT, str(bag)], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'READY'
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    _, rows, _ = _read(bag)  # rosbags opens it as it is
    assert [t for _, t, _ in rows] == list(range(1000, 1300))
    assert read_bag_stats(bag) == {'/a': 300}
    from mcap.reader import make_reader
    with open(next(bag.glob('*.mcap')), 'rb') as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == 300


def test_repair_a_file_cut_inside_a_chunk(tmp_path):
    bag = tmp_path / 'cut'
    sink = BagSink(bag, compression='none', clock=lambda: 0.0)
    sink.add_topic('/a', 'std_msgs/msg/String')
    data = bytes([0, 1, 0, 0, 2, 0, 0, 0, 120, 0])
    for i in range(100):
        sink.write('/a', data, 1000 + i)
    sink.flush()
    size_first = sink.mcap_path.stat().st_size
    for i in range(100, 200):
        sink.write('/a', data, 1000 + i)
    sink.flush()
    mcap_path = sink.mcap_path
    del sink
    gc.collect()
    with open(mcap_path, 'r+b') as f:  # as if killed inside the second commit's write
        f.truncate(size_first + 200)
    with pytest.raises(Exception):
        _read(bag)
    assert repair_bag(bag) == 100
    _, rows, _ = _read(bag)
    assert [t for _, t, _ in rows] == list(range(1000, 1100))
    assert read_bag_stats(bag) == {'/a': 100}
    assert repair_bag(bag) == 100  # a readable bag is left alone


def test_run_config_round_trip():
    cfg = params.validate({'tau_max': 4.0, 'path': 'square'})
    text = make_run_config(cfg, 'r1', 1_700_000_000_123_000_000)
    run, back = parse_run_config(text)
    assert back == cfg
    assert run['name'] == 'r1' and run['start_time'] == '2023-11-14T22:13:20.123Z'
    assert run['package_version']
    with pytest.raises(BagError):
        parse_run_config('just: text')


# --- the node in a live graph ------------------------------------------------------------

def test_recorder_node_records_a_live_graph(ros_context, tmp_path):
    from conftest import spin_until
    from continuum_control.nodes.common import stamp_from_step, table_publisher
    from continuum_control.nodes.recorder_node import RecorderNode
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64

    pub_node = Node('plant', context=ros_context)
    tip = table_publisher(pub_node, 'tip')
    ref_path = table_publisher(pub_node, 'reference_path')
    extra = pub_node.create_publisher(Float64, '/extra_topic', 10)
    path = PathMsg()
    path.header.frame_id = 'task'
    ref_path.publish(path)  # latched, before the recorder exists

    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('output_dir', value=str(tmp_path)), Parameter('run_name', value='live'),
        Parameter('tau_max', value=4.0), Parameter('flush_period', value=0.1),
        Parameter('topics', value=['tip', 'reference_path', 'joint_states', '/extra_topic'])])
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(pub_node)
    ex.add_node(rec)
    try:
        assert spin_until(ex, lambda: tip.get_subscription_count() > 0
                          and extra.get_subscription_count() > 0, timeout=10)
        n = 50
        for k in range(n):
            m = PointStamped()
            m.header.stamp, m.header.frame_id = stamp_from_step(k, 100.0), 'task'
            m.point.x = 1e-3 * k
            tip.publish(m)
            extra.publish(Float64(data=float(k)))
        assert spin_until(ex, lambda: rec.stats.get('/tip', 0) == n
                          and rec.stats.get('/extra_topic', 0) == n
                          and rec.stats.get('/reference_path', 0) == 1, timeout=10), rec.stats
        assert 'bag ' in rec.summary()
    finally:
        ex.shutdown(timeout_sec=1.0)
        rec.destroy_node()
        pub_node.destroy_node()

    bag = tmp_path / 'live'
    assert read_bag_stats(bag) == {'/run_config': 1, '/tip': n, '/reference_path': 1,
                                   '/extra_topic': n}
    with AnyReader([bag]) as reader:
        conns = {c.topic: c for c in reader.connections}
        first = next(iter(reader.messages()))
        assert first[0].topic == '/run_config'  # written first
        run, cfg = parse_run_config(reader.deserialize(first[2], 'std_msgs/msg/String').data)
        assert cfg.tau_max == 4.0 and run['name'] == 'live'
        xs = [reader.deserialize(d, c.msgtype).point.x
              for c, _, d in reader.messages(connections=[conns['/tip']])]
        assert xs == pytest.approx([1e-3 * k for k in range(n)])
        # offered QoS recorded from the publishers: the path is latched
        assert conns['/reference_path'].ext.offered_qos_profiles[0].durability.name == \
            'TRANSIENT_LOCAL'
        assert conns['/extra_topic'].msgtype == 'std_msgs/msg/Float64'
    custom = yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']
    assert parse_run_config(custom['run_config'])[1] == cfg and custom['run_name'] == 'live'


def test_recorder_process_killed_loses_at_most_the_flush_period(ros_context, tmp_path):
    """A recorder process under SIGKILL keeps every message older than its last flush."""
    from conftest import spin_until
    from continuum_control.nodes.common import stamp_from_step, table_publisher
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    flush_period = 0.25
    proc = subprocess.Popen(
        [sys.executable, '-m', 'continuum_control.nodes.recorder_node', '--ros-args',
         '-p', f'output_dir:={tmp_path}', '-p', 'run_name:=k', '-p', 'topics:=[tip]',
         '-p', f'flush_period:={flush_period}', '-p', 'fsync:=false'],
        cwd=ROOT, env=dict(os.environ), stderr=subprocess.DEVNULL)
    node = Node('plant', context=ros_context)
    tip = table_publisher(node, 'tip')
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    sent_at = {}
    try:
        assert spin_until(ex, lambda: tip.get_subscription_count() > 0, timeout=30)
        k = 0
        t_end = time.monotonic() + 1.2
        while time.monotonic() < t_end:
            m = PointStamped()
            m.header.stamp = stamp_from_step(k, 100.0)
            tip.publish(m)
            sent_at[k] = time.monotonic()
            k += 1
            ex.spin_once(timeout_sec=0.01)
        killed_at = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
    bag = tmp_path / 'k'
    with AnyReader([bag]) as reader:
        steps = [round(reader.deserialize(d, c.msgtype).header.stamp.nanosec / 1e7)
                 + 100 * reader.deserialize(d, c.msgtype).header.stamp.sec
                 for c, _, d in reader.messages() if c.topic == '/tip']
    assert steps == list(range(len(steps))), 'a prefix of what was sent, in order'
    assert steps, 'something was flushed before the kill'
    lost_s = killed_at - sent_at[steps[-1]]
    # a flush every flush_period, plus the timer's granularity and a loaded 2-core machine
    assert lost_s <= flush_period + 0.35, f'lost {lost_s:.3f} s of data'


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_recorder_process_finalises_the_bag_on_sigint_and_sigterm(ros_context, tmp_path, sig):
    from conftest import spin_until
    from continuum_control.nodes.common import stamp_from_step, table_publisher
    from geometry_msgs.msg import PointStamped
    from mcap.reader import make_reader
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    proc = subprocess.Popen(
        [sys.executable, '-m', 'continuum_control.nodes.recorder_node', '--ros-args',
         '-p', f'output_dir:={tmp_path}', '-p', 'run_name:=s', '-p', 'topics:=[tip]',
         '-p', 'flush_period:=0.1'],
        cwd=ROOT, env=dict(os.environ), stderr=subprocess.PIPE, text=True)
    node = Node('plant', context=ros_context)
    tip = table_publisher(node, 'tip')
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    bag = tmp_path / 's'
    n = 30
    try:
        assert spin_until(ex, lambda: tip.get_subscription_count() > 0, timeout=30)
        for k in range(n):
            m = PointStamped()
            m.header.stamp = stamp_from_step(k, 100.0)
            tip.publish(m)

        def recorded() -> int:
            try:
                return read_bag_stats(bag).get('/tip', 0)
            except BagError:  # between the rename and the read: try again
                return 0

        assert spin_until(ex, lambda: recorded() == n, timeout=20)
        proc.send_signal(sig)
        rc = proc.wait(timeout=20)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
    assert rc == 0, err
    assert 'Traceback' not in err
    with open(bag / 's_0.mcap', 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.chunk_indexes, 'closed with a full summary'
    assert summary.statistics.message_count == n + 1  # and the run configuration
    assert read_bag_stats(bag) == {'/run_config': 1, '/tip': n}


NO_ROS_SCRIPT = textwrap.dedent("""
    import sys, importlib.abc
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name.split('.')[0] in ('rclpy', 'rcl_interfaces', 'std_msgs',
                                      'builtin_interfaces'):
                raise ImportError('blocked ' + name)
    sys.meta_path.insert(0, Block())
    from continuum_control.nodes import recorder_node
    assert not recorder_node.HAVE_RCLPY
    import continuum_control.bag as r
    with r.BagSink(sys.argv[1]) as s:
        s.add_topic('/a', 'std_msgs/msg/String', [r.qos_dict()])
        s.write('/a', bytes([0, 1, 0, 0, 2, 0, 0, 0, 120, 0]), 5)
    print(r.read_bag_stats(sys.argv[1]))
""")


def test_bagsink_works_without_rclpy(tmp_path):
    proc = subprocess.run([sys.executable, '-c', NO_ROS_SCRIPT, str(tmp_path / 'b')], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "{'/a': 1}"


def test_dds_lost_on_a_latched_topic_is_a_superseded_sample_not_a_loss():
    """
    Check that a message_lost on a latched topic is a superseded sample, not a loss.

    DDS's message_lost on a latched (transient local, keep last 1) subscription is a
    sample its publisher replaced before it came (a late join, two reports in quick
    succession): logged once as harmless, not counted in recorder_lost; on any other
    topic a loss is counted and warned about as before.
    """
    pytest.importorskip('rclpy')
    from types import SimpleNamespace

    from continuum_control.nodes.recorder_node import LOST_KEY, RecorderNode
    from rclpy.qos import DurabilityPolicy, QoSProfile

    infos, warnings, custom = [], [], {}
    rec = RecorderNode.__new__(RecorderNode)
    rec.lost, rec.superseded, rec._error_times = {}, {}, {}
    rec.sink = SimpleNamespace(set_custom_data=custom.__setitem__)
    rec._subs = {
        '/plant/config': SimpleNamespace(qos_profile=QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)),
        '/tip': SimpleNamespace(qos_profile=QoSProfile(
            depth=100, durability=DurabilityPolicy.VOLATILE))}
    logger = SimpleNamespace(info=infos.append, warning=warnings.append)
    rec.get_logger = lambda: logger
    for _ in range(3):
        rec._on_lost('/plant/config', SimpleNamespace(total_count_change=1))
    assert rec.superseded == {'/plant/config': 3} and rec.lost == {} and custom == {}
    assert warnings == [] and len(infos) == 1 and 'harmless' in infos[0]
    rec._on_lost('/tip', SimpleNamespace(total_count_change=2))
    assert rec.lost == {'/tip': 2} and yaml.safe_load(custom[LOST_KEY]) == {'/tip': 2}
    assert len(warnings) == 1 and 'DDS lost 2 messages' in warnings[0]


def test_recorder_keeps_only_the_runs_own_clock(ros_context, tmp_path):
    """
    Check that the recorder keeps only the run's own clock.

    Issue #22, item 2: another process's ``/clock`` (a replay from 0, a clock at 2e9 s, a jump of
    1e6 s) beside a run at 100 s is not recorded; it is counted, with its publisher named, in
    ``custom_data``; the run's own ticks are all there.
    """
    from builtin_interfaces.msg import Time
    from conftest import spin_until
    from continuum_control.bag.clockgate import FOREIGN_CLOCK_KEY
    from continuum_control.nodes import protocol
    from continuum_control.nodes.common import stamp_from_step, table_publisher
    from continuum_control.nodes.recorder_node import RecorderNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    plant = Node('plant', context=ros_context)
    tip = table_publisher(plant, 'tip')
    clock = table_publisher(plant, '/clock')
    other = Node('simulator', namespace='/lab', context=ros_context)
    foreign = table_publisher(other, '/clock')
    rec = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter('output_dir', value=str(tmp_path)), Parameter('run_name', value='clk'),
        Parameter('flush_period', value=0.1), Parameter('topics', value=['tip', '/clock'])])
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (plant, other, rec):
        ex.add_node(n)
    n, k0 = 60, 10_000
    try:
        assert spin_until(ex, lambda: tip.get_subscription_count() > 0
                          and clock.get_subscription_count() > 0
                          and foreign.get_subscription_count() > 0, timeout=10)
        for k in range(k0, k0 + n):
            stamp = stamp_from_step(k, 100.0)
            tip.publish(protocol.point_msg(stamp, (1e-3 * k, 0.0), 'task'))
            clock.publish(Clock(clock=stamp))
            for sec in (0, 2_000_000_000, 100 + 1_000_000):
                foreign.publish(Clock(clock=Time(sec=sec)))
        assert spin_until(ex, lambda: rec.stats.get('/tip', 0) == n
                          and rec.stats.get('/clock', 0) == n
                          and rec._clock_publishers, timeout=10), rec.stats
    finally:
        ex.shutdown(timeout_sec=1.0)
        rec.destroy_node()      # the foreign ticks still waiting are refused at the close
        other.destroy_node()
        plant.destroy_node()
    assert rec._clock_gate.refused == 3 * n
    bag = tmp_path / 'clk'
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == '/clock']
        ticks = [reader.deserialize(d, c.msgtype).clock
                 for c, _, d in reader.messages(connections=conns)]
    assert [t.sec * 10**9 + t.nanosec for t in ticks] == [
        round(k * 1e9 / 100.0) for k in range(k0, k0 + n)]
    custom = yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']
    said = yaml.safe_load(custom[FOREIGN_CLOCK_KEY])
    assert said['count'] == 3 * n and said['publishers'] == ['/lab/simulator']
    assert said['first_ns'] == 0            # the first refused: the replay from 0
    assert round(k0 * 1e9 / 100.0) <= said['run_ns'] < round((k0 + n) * 1e9 / 100.0)
