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

"""The bag loader: exact round trips, every reader, cut files, the recorder's format."""
from __future__ import annotations

from pathlib import Path
import shutil
import subprocess
import sys
import warnings

from continuum_control.analysis import bagio
from continuum_control.analysis.bagio import BagError, BagWarning
import numpy as np
import pytest

rosbags = pytest.importorskip('rosbags')
from rosbags.rosbag2 import Reader, StoragePlugin, Writer  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NS = 1_000_000_000


@pytest.fixture(scope='module')
def store():
    return bagio.typestore()


def _stamp(store, ns):
    return store.types['builtin_interfaces/msg/Time'](sec=ns // NS, nanosec=ns % NS)


def _header(store, ns, frame):
    return store.types['std_msgs/msg/Header'](stamp=_stamp(store, ns), frame_id=frame)


def build_messages(store, n=40, seed=0):
    """
    Build messages of every kind the graph records, with random values, and the expected arrays.

    Each message is (topic, msgtype, log_time, message).
    """
    T = store.types
    rng = np.random.default_rng(seed)
    msgs, exp = [], {}
    tip = rng.normal(size=(n, 3))
    pos = rng.normal(size=(n, 3))
    vel = rng.normal(size=(n, 3))
    eff = rng.normal(size=(n, 3))
    bb = rng.normal(size=(n, 5, 3))
    load = rng.normal(size=n)
    J = rng.normal(size=(n, 6))
    stamps = np.array([round(k * 1e9 / 100.0) for k in range(n)], dtype=np.int64)
    for k in range(n):
        ns = int(stamps[k])
        lt = ns + 1000 + k  # recording time differs from the stamp
        h = _header(store, ns, 'task')
        msgs.append(('/clock', 'rosgraph_msgs/msg/Clock', lt,
                     T['rosgraph_msgs/msg/Clock'](clock=_stamp(store, ns))))
        msgs.append(('/tip', 'geometry_msgs/msg/PointStamped', lt,
                     T['geometry_msgs/msg/PointStamped'](
                         header=h, point=T['geometry_msgs/msg/Point'](*map(float, tip[k])))))
        msgs.append(('/joint_states', 'sensor_msgs/msg/JointState', lt,
                     T['sensor_msgs/msg/JointState'](
                         header=_header(store, ns, ''),
                         name=['insertion', 'tendon_left', 'tendon_right'],
                         position=pos[k].copy(), velocity=vel[k].copy(), effort=eff[k].copy())))
        msgs.append(('/backbone_load', 'std_msgs/msg/Float64', lt,
                     T['std_msgs/msg/Float64'](data=float(load[k]))))
        poses = [T['geometry_msgs/msg/PoseStamped'](
            header=_header(store, ns, 'base'),
            pose=T['geometry_msgs/msg/Pose'](
                position=T['geometry_msgs/msg/Point'](*map(float, bb[k, i])),
                orientation=T['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 1.0)))
            for i in range(5)]
        msgs.append(('/backbone_shape', 'nav_msgs/msg/Path', lt,
                     T['nav_msgs/msg/Path'](header=_header(store, ns, 'base'), poses=poses)))
        Dim = T['std_msgs/msg/MultiArrayDimension']
        msgs.append(('/jacobian', 'std_msgs/msg/Float64MultiArray', lt,
                     T['std_msgs/msg/Float64MultiArray'](
                         layout=T['std_msgs/msg/MultiArrayLayout'](
                             dim=[Dim('x_lat,x_ax', 2, 6),
                                  Dim('insertion,tendon_left,tendon_right', 3, 3)],
                             data_offset=0), data=J[k].copy())))
        KV = T['diagnostic_msgs/msg/KeyValue']
        values = [KV('code', str(k % 3)), KV('reason', 'solved' if k % 2 else 'held'),
                  KV('J', ','.join(repr(float(v)) for v in J[k]))]
        if k % 4 == 0:
            values.append(KV('only_some', repr(float(k))))
        msgs.append(('/controller/status', 'diagnostic_msgs/msg/DiagnosticArray', lt,
                     T['diagnostic_msgs/msg/DiagnosticArray'](
                         header=_header(store, ns, ''),
                         status=[T['diagnostic_msgs/msg/DiagnosticStatus'](
                             level=k % 3, name='controller', message=f'step {k}',
                             hardware_id='hw', values=values)])))
    msgs.insert(0, ('/run_config', 'std_msgs/msg/String', int(stamps[0]),
                    T['std_msgs/msg/String'](data='rate: 100.0\npath: square\n')))
    exp.update(tip=tip, pos=pos, vel=vel, eff=eff, bb=bb, load=load, J=J, stamps=stamps,
               log_time=stamps + 1000 + np.arange(n))
    return msgs, exp


def write_bag(path, store, msgs, **kw):
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP, **kw) as w:
        conns = {}
        for topic, msgtype, lt, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], lt, store.serialize_cdr(msg, msgtype))
    return path


def check_expected(bag, exp):
    n = len(exp['stamps'])
    tip = bag.topics['/tip']
    assert len(tip) == n
    np.testing.assert_array_equal(tip.stamp, exp['stamps'])
    np.testing.assert_array_equal(tip.log_time, exp['log_time'])
    np.testing.assert_array_equal(tip.vec('point'), exp['tip'])
    assert list(tip.strings['header.frame_id']) == ['task'] * n
    js = bag.topics['/joint_states']
    np.testing.assert_array_equal(js.column('position'), exp['pos'])
    np.testing.assert_array_equal(js.column('velocity'), exp['vel'])
    np.testing.assert_array_equal(js.column('effort'), exp['eff'])
    assert js.text('name', 0) == ('insertion', 'tendon_left', 'tendon_right')
    np.testing.assert_array_equal(bag.topics['/backbone_load'].column('data'), exp['load'])
    bb = bag.topics['/backbone_shape']
    np.testing.assert_array_equal(bb.vec('poses[].pose.position'), exp['bb'])
    np.testing.assert_array_equal(bb.column('poses[].pose.orientation.w'), np.ones((n, 5)))
    jac = bag.topics['/jacobian']
    np.testing.assert_array_equal(jac.column('data'), exp['J'])
    np.testing.assert_array_equal(jac.column('layout.dim[].size'), np.tile([2, 3], (n, 1)))
    labels = ('x_lat,x_ax', 'insertion,tendon_left,tendon_right')
    assert jac.text('layout.dim[].label', 0) == labels
    clock = bag.topics['/clock']
    np.testing.assert_array_equal(clock.stamp, exp['stamps'])
    st = bag.topics['/controller/status']
    np.testing.assert_array_equal(st.stamp, exp['stamps'])
    np.testing.assert_array_equal(st.value_float('code'), np.arange(n) % 3)
    np.testing.assert_array_equal(st.value_vector('J'), exp['J'])
    assert list(st.value_text('reason')) == ['solved' if k % 2 else 'held' for k in range(n)]
    some = st.value_float('only_some')
    np.testing.assert_array_equal(np.isfinite(some), np.arange(n) % 4 == 0)
    np.testing.assert_array_equal(some[::4], np.arange(0, n, 4))
    assert st.value_text('only_some')[1] is None
    np.testing.assert_array_equal(st.column('status.level'), np.arange(n) % 3)
    assert list(st.strings['status.message']) == [f'step {k}' for k in range(n)]
    assert bag.topics['/run_config'].text('data') == 'rate: 100.0\npath: square\n'


@pytest.mark.parametrize('reader', ['auto', 'fast', 'rosbags', 'mcap'])
def test_hand_built_bag_loads_exactly(tmp_path, store, reader):
    msgs, exp = build_messages(store)
    bag_dir = write_bag(tmp_path / 'bag', store, msgs)
    bag = bagio.load(bag_dir, reader=reader)
    assert bag.reader == ('fast' if reader == 'auto' else reader)
    assert not bag.truncated and bag.warnings == []
    check_expected(bag, exp)


def test_small_batches_give_the_same_arrays(tmp_path, store):
    msgs, exp = build_messages(store, n=37)
    bag_dir = write_bag(tmp_path / 'bag', store, msgs)
    check_expected(bagio.load(bag_dir, batch=5), exp)


def test_mixed_layouts_in_one_topic_match_rosbags(tmp_path, store):
    """Different sequence lengths, strings and keys inside one topic (and one batch)."""
    T = store.types
    msgs = []
    for k in range(30):
        n = 2 + k % 3
        names = [f'j{i}' * (1 + k % 2) for i in range(n)]
        js = T['sensor_msgs/msg/JointState'](
            header=_header(store, k, 'f' * (k % 5)), name=names,
            position=np.arange(n, dtype=float) + k, velocity=np.zeros(0), effort=np.ones(n))
        msgs.append(('/joint_states', 'sensor_msgs/msg/JointState', k, js))
        KV = T['diagnostic_msgs/msg/KeyValue']
        sts = [T['diagnostic_msgs/msg/DiagnosticStatus'](
            level=s, name=f's{s}', message='m' * k, hardware_id='',
            values=[KV(f'k{j}', 'v' * (k + j)) for j in range(k % 4)]) for s in range(1 + k % 2)]
        da = T['diagnostic_msgs/msg/DiagnosticArray'](header=_header(store, k, ''), status=sts)
        msgs.append(('/controller/status', 'diagnostic_msgs/msg/DiagnosticArray', k, da))
    bag = bagio.load(write_bag(tmp_path / 'bag', store, msgs), batch=64)
    js = bag.topics['/joint_states']
    pos = js.column('position')
    assert pos.shape == (30, 4)
    for k, (_, _, _, m) in enumerate(msgs[0::2]):
        n = len(m.position)
        np.testing.assert_array_equal(pos[k, :n], m.position)
        assert np.isnan(pos[k, n:]).all()
        assert js.strings['name'][k] == tuple(m.name)
        assert js.strings['header.frame_id'][k] == m.header.frame_id
    st = bag.topics['/controller/status']
    for k, (_, _, _, m) in enumerate(msgs[1::2]):
        for s, status in enumerate(m.status):
            for kv in status.values:
                key = kv.key if s == 0 else f'{status.name}/{kv.key}'
                assert st.value_text(key)[k] == kv.value
        assert st.strings['status.message'][k] == m.status[0].message
    assert st.value_text('k2')[0] is None  # message 0 has no values


def test_encoders_are_byte_identical_to_rosbags(store):
    T = store.types
    da = T['diagnostic_msgs/msg/DiagnosticArray'](
        header=_header(store, 12_345_678_901, 'x'),
        status=[T['diagnostic_msgs/msg/DiagnosticStatus'](
            level=2, name='controller', message='held: qp infeasible', hardware_id='h',
            values=[T['diagnostic_msgs/msg/KeyValue']('J', '0.1,-2.5e-07'),
                    T['diagnostic_msgs/msg/KeyValue']('empty', '')])])
    row = (2, 'controller', 'held: qp infeasible', 'h', [('J', '0.1,-2.5e-07'), ('empty', '')])
    mine = bagio.encode_diagnostics(12_345_678_901, [row], frame_id='x')
    assert mine == bagio.serialize(store, da)
    tmpl = T['geometry_msgs/msg/PointStamped'](header=_header(store, 0, 'task'),
                                               point=T['geometry_msgs/msg/Point'](0., 0., 0.))
    cols = {'header.stamp.sec': np.array([1, 2]), 'header.stamp.nanosec': np.array([5, 6]),
            'point.x': np.array([0.5, -1.0]), 'point.z': np.array([3.0, 4.0])}
    out = bagio.encode_fixed(store, 'geometry_msgs/msg/PointStamped', tmpl, cols, 2)
    for i in range(2):
        ref = T['geometry_msgs/msg/PointStamped'](
            header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
                int(cols['header.stamp.sec'][i]), int(cols['header.stamp.nanosec'][i])),
                frame_id='task'),
            point=T['geometry_msgs/msg/Point'](float(cols['point.x'][i]), 0.0,
                                               float(cols['point.z'][i])))
        assert out[i] == bagio.serialize(store, ref)
    with pytest.raises(ValueError, match='no numeric field'):
        bagio.encode_fixed(store, 'geometry_msgs/msg/PointStamped', tmpl, {'point.w': [1]}, 1)


def _big_bag(tmp_path, store, n=1500):
    msgs, exp = build_messages(store, n=n, seed=3)
    return write_bag(tmp_path / 'full', store, msgs), exp


def _cut(src_dir: Path, dst: Path, fraction: float, keep_metadata: bool) -> Path:
    dst.mkdir()
    mcap = next(src_dir.glob('*.mcap'))
    data = mcap.read_bytes()
    (dst / mcap.name).write_bytes(data[:int(len(data) * fraction)])
    if keep_metadata:
        shutil.copy(src_dir / 'metadata.yaml', dst / 'metadata.yaml')
    return dst


def _assert_prefix(part: bagio.Bag, full: bagio.Bag, min_fraction: float) -> None:
    total = sum(len(s) for s in full.topics.values())
    got = sum(len(s) for s in part.topics.values())
    assert min_fraction * total <= got < total
    for name, s in part.topics.items():
        f = full.topics[name]
        n = len(s)
        np.testing.assert_array_equal(s.log_time, f.log_time[:n])
        for k, col in s.fields.items():
            np.testing.assert_array_equal(col, f.fields[k][:n], err_msg=f'{name} {k}')
        for k, col in (s.values or {}).items():
            np.testing.assert_array_equal(col, f.values[k][:n])


@pytest.mark.parametrize('keep_metadata', [True, False])
def test_truncated_bag_loads_up_to_the_cut_with_a_warning(tmp_path, store, keep_metadata):
    full_dir, exp = _big_bag(tmp_path, store)
    full = bagio.load(full_dir)
    assert full.reader == 'fast' and not full.truncated
    cut = _cut(full_dir, tmp_path / 'cut', 0.6, keep_metadata)
    with pytest.warns(BagWarning, match='truncated'):
        part = bagio.load(cut)
    assert part.truncated
    # rosbags refuses the cut file; ours reads everything before the cut, including the
    # complete records of the chunk the cut went through
    with pytest.raises(Exception):
        with Reader(cut if keep_metadata else next(cut.glob('*.mcap'))) as r:
            list(r.messages())
    _assert_prefix(part, full, 0.55)
    # the mcap library's stream reader gives a prefix too (without the cut chunk: it
    # reads a record whole before handing it out)
    other = bagio.load(cut, reader='mcap', warn=False)
    assert other.truncated
    _assert_prefix(other, full, 0.4)
    assert sum(map(len, other.topics.values())) <= sum(map(len, part.topics.values()))


def test_cut_in_the_file_header_or_an_empty_mcap(tmp_path, store):
    full_dir, _ = _big_bag(tmp_path, store, n=20)
    d = _cut(full_dir, tmp_path / 'tiny', 0.02, False)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagWarning)
        bag = bagio.load(d)
    assert bag.truncated
    assert any('no messages' in w or 'truncated' in w for w in bag.warnings)


def _recorder_copy(src: Path, dst: Path, compression: str, close: bool = True):
    from continuum_control.bag import BagSink

    sink = BagSink(dst, compression=compression, fsync=False, chunk_size=64 * 1024)
    with Reader(src) as r:
        for c in r.connections:
            sink.add_topic(c.topic, c.msgtype)
        for c, t, raw in r.messages():
            sink.write(c.topic, raw, t)
    if close:
        sink.close()
    else:
        sink.flush()
    return dst, sink


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_recorder_format_loads_the_same(tmp_path, store, compression):
    """
    Check that a bag the recorder wrote loads the same with either reader.

    The recorder writes with the mcap library: schemas and channels inside chunks, compressed
    chunks, CRCs, message indexes.
    """
    pytest.importorskip('continuum_control.nodes.recorder_node')
    full_dir, exp = _big_bag(tmp_path, store, n=400)
    dst, _ = _recorder_copy(full_dir, tmp_path / 'rec', compression)
    bag = bagio.load(dst)
    assert bag.reader == 'fast' and not bag.truncated
    check_expected(bag, exp)
    check_expected(bagio.load(dst, reader='mcap'), exp)


def test_recorder_bag_before_close_and_cut(tmp_path, store):
    """
    Check that a recorder's bag loads before its close and when cut mid-write.

    A recorder killed after a flush (provisional end: footer, no summary) and a file cut
    mid-write (zstd chunk cut short: its decompressible part is salvaged).
    """
    pytest.importorskip('continuum_control.nodes.recorder_node')
    full_dir, exp = _big_bag(tmp_path, store, n=1200)
    full = bagio.load(full_dir)
    dst, sink = _recorder_copy(full_dir, tmp_path / 'rec', 'zstd', close=False)
    try:
        bag = bagio.load(dst)
        assert not bag.truncated
        check_expected(bag, exp)
        cut = _cut(dst, tmp_path / 'cut', 0.6, keep_metadata=True)
        with pytest.warns(BagWarning, match='truncated'):
            part = bagio.load(cut)
        _assert_prefix(part, full, 0.5)
    finally:
        sink.close()


def test_rclpy_serialized_messages_decode(tmp_path):
    """Real Fast-CDR bytes (rclpy), not rosbags': padding bytes are not trusted."""
    pytest.importorskip('rclpy')
    from continuum_control.bag import BagSink
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    sink = BagSink(tmp_path / 'r', fsync=False)
    sink.add_topic('/tip', 'geometry_msgs/msg/PointStamped')
    sink.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    sink.add_topic('/backbone_shape', 'nav_msgs/msg/Path')
    rng = np.random.default_rng(5)
    vals = rng.normal(size=(25, 3))
    for k in range(25):
        p = PointStamped()
        p.header.stamp.sec, p.header.stamp.nanosec, p.header.frame_id = k, 7, 'task'
        p.point.x, p.point.y, p.point.z = map(float, vals[k])
        sink.write('/tip', serialize_message(p), 100 + k)
        js = JointState(name=['insertion', 'tendon_left', 'tendon_right'],
                        position=list(map(float, vals[k])), effort=[1.0, 2.0, float(k)])
        js.header.stamp.sec = k
        sink.write('/joint_states', serialize_message(js), 100 + k)
        path = PathMsg()
        path.header.frame_id = 'base'
        for i in range(3):
            ps = PoseStamped()
            ps.pose.position.x = float(k + i)
            path.poses.append(ps)
        sink.write('/backbone_shape', serialize_message(path), 100 + k)
    sink.close()
    bag = bagio.load(tmp_path / 'r')
    np.testing.assert_array_equal(bag.topics['/tip'].vec('point'), vals)
    np.testing.assert_array_equal(bag.topics['/tip'].stamp, np.arange(25) * NS + 7)
    js = bag.topics['/joint_states']
    np.testing.assert_array_equal(js.column('position'), vals)
    assert js.column('velocity').shape == (25, 0)
    np.testing.assert_array_equal(js.column('effort')[:, 2], np.arange(25))
    np.testing.assert_array_equal(bag.topics['/backbone_shape'].column('poses[].pose.position.x'),
                                  np.arange(25)[:, None] + np.arange(3)[None, :])


def test_unknown_type_is_registered_from_the_bag(tmp_path):
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores

    custom = get_typestore(Stores.ROS2_JAZZY)
    text = 'string label\nint32 count\nfloat64[] data\n'
    custom.register(get_types_from_msg(text, 'my_pkg/msg/Sample'))
    Sample = custom.types['my_pkg/msg/Sample']
    with Writer(tmp_path / 'b', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection('/sample', 'my_pkg/msg/Sample', typestore=custom)
        for k in range(6):
            w.write(c, k, custom.serialize_cdr(
                Sample(label='abc', count=k, data=np.arange(3, dtype=float) * k),
                'my_pkg/msg/Sample'))
    s = bagio.load(tmp_path / 'b').topics['/sample']
    np.testing.assert_array_equal(s.column('count'), np.arange(6))
    np.testing.assert_array_equal(s.column('data'), np.arange(6)[:, None] * np.arange(3))
    assert s.text('label') == 'abc'


def test_bare_mcap_and_directory_without_metadata(tmp_path, store):
    msgs, exp = build_messages(store, n=12)
    bag_dir = write_bag(tmp_path / 'bag', store, msgs)
    mcap = next(bag_dir.glob('*.mcap'))
    check_expected(bagio.load(mcap), exp)
    (bag_dir / 'metadata.yaml').unlink()
    with pytest.warns(BagWarning, match='no metadata.yaml'):
        bag = bagio.load(bag_dir)
    check_expected(bag, exp)


def test_topic_filter_and_missing_topics(tmp_path, store):
    msgs, exp = build_messages(store, n=10)
    bag_dir = write_bag(tmp_path / 'bag', store, msgs)
    bag = bagio.load(bag_dir, topics=['tip', 'joint_states'])
    assert set(bag.topics) == {'/tip', '/joint_states'}
    assert bag.counts['/clock'] == 10  # counted, not decoded
    missing = bagio.load(bag_dir).missing()
    assert set(missing) == {'ground_truth/tip', 'ground_truth/joint_states', 'reference',
                            'reference_path', 'command', 'stiffness',
                            'jacobian_estimator/status'}
    info = bagio.inspect(bag_dir)
    assert set(info.missing) == set(missing)
    assert info.counts['/tip'] == 10 and info.types['/tip'] == 'geometry_msgs/msg/PointStamped'
    text = info.format()
    assert '/backbone_shape' in text and 'missing: ' in text and 'reference_path' in text


def test_namespaced_topics_resolve(tmp_path, store):
    msgs, exp = build_messages(store, n=8)
    ns_msgs = [('/robot1' + t if t != '/clock' else t, ty, lt, m) for t, ty, lt, m in msgs]
    T = store.types
    ns_msgs.append(('/robot1/ground_truth/tip', 'geometry_msgs/msg/PointStamped', 5,
                    T['geometry_msgs/msg/PointStamped'](
                        header=_header(store, 0, 'task'),
                        point=T['geometry_msgs/msg/Point'](9.0, 9.0, 9.0))))
    bag = bagio.load(write_bag(tmp_path / 'bag', store, ns_msgs))
    assert bag.namespace == '/robot1'
    assert bag.resolve('tip') == '/robot1/tip'
    assert bag.resolve('reference') is None and bag.resolve('/clock') == '/clock'
    np.testing.assert_array_equal(bag.get('tip').vec('point'), exp['tip'])
    assert bag.get('ground_truth/tip').vec('point')[0, 0] == 9.0
    only_tip = bagio.load(tmp_path / 'bag', topics=['tip'])
    assert set(only_tip.topics) == {'/robot1/tip'}  # not /robot1/ground_truth/tip


@pytest.mark.parametrize('kind', ['empty_dir', 'other_files', 'fake_mcap', 'missing'])
def test_not_a_bag_is_one_line_error(tmp_path, kind):
    p = tmp_path / 'thing'
    if kind == 'empty_dir':
        p.mkdir()
    elif kind == 'other_files':
        p.mkdir()
        (p / 'notes.txt').write_text('hello')
    elif kind == 'fake_mcap':
        p = tmp_path / 'x.mcap'
        p.write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError) as ei:
        bagio.load(p)
    msg = str(ei.value)
    assert '\n' not in msg and str(p) in msg
    with pytest.raises(BagError):
        bagio.inspect(p)
    res = subprocess.run([sys.executable, '-m', 'continuum_control.analysis.cli', str(p)],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 1
    assert res.stderr.strip().splitlines() == [f'analyze: {msg}']
    res = subprocess.run([sys.executable, '-m', 'continuum_control.analysis.cli', 'info', str(p)],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 1 and len(res.stderr.strip().splitlines()) == 1


def test_iter_raw_yields_the_recorded_bytes_in_order(tmp_path, store):
    msgs, _ = build_messages(store, n=15)
    bag_dir = write_bag(tmp_path / 'bag', store, msgs)
    got = list(bagio.iter_raw(bag_dir))
    with Reader(bag_dir) as r:
        ref = [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in r.messages()]
    assert sorted((m.log_time, m.topic, m.data) for m in got) == \
        sorted((t, topic, raw) for topic, _, t, raw in ref)
    assert [m.log_time for m in got] == sorted(m.log_time for m in got)
    assert {m.topic: m.msgtype for m in got} == {t: ty for t, ty, _, _ in ref}
    assert [m.topic for m in bagio.iter_raw(bag_dir, ['tip'])] == ['/tip'] * 15


def test_the_analysis_needs_no_ros(tmp_path, store):
    """bagio, runs, figures, report and cli load and score a bag with rclpy blocked."""
    msgs, _ = build_messages(store, n=5)
    bag_dir = write_bag(tmp_path / 'bag', store, msgs)
    code = f"""
import sys
for name in ('rclpy', 'rosidl_runtime_py', 'builtin_interfaces', 'std_msgs'):
    sys.modules[name] = None  # importing any of them now fails
from continuum_control.analysis import bagio, runs, figures, report, cli
b = bagio.load({str(bag_dir)!r}, warn=False)
assert len(b.topics['/tip']) == 5
assert cli.main(['info', {str(bag_dir)!r}]) == 0
print('ok')
"""
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().endswith('ok')


def test_iter_raw_reads_up_to_a_cut(tmp_path, store):
    """
    Check that iter_raw reads a file cut mid-chunk up to the cut.

    The replay's source, iter_raw, on a file cut mid-chunk gives a prefix of the messages, the
    complete records of the cut chunk included.
    """
    full_dir, _ = _big_bag(tmp_path, store, n=1500)
    full = [(m.topic, m.log_time, m.data) for m in bagio.iter_raw(full_dir)]
    cut = _cut(full_dir, tmp_path / 'cut', 0.6, keep_metadata=False)
    part = [(m.topic, m.log_time, m.data) for m in bagio.iter_raw(cut)]
    assert 0.55 * len(full) <= len(part) < len(full)
    assert part == full[:len(part)]
    assert len(part) == sum(bagio.inspect(cut).counts.values())
