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
Fault probes of the ``bags`` area (issue #9 item 4, the reader side): honest bags and scores.

A stray message on a stamp is not scored in place of the one the nodes used, and the duplicates are
reported; a value that cannot be scored is counted, not dropped; the bounds are those in force at
each step; a bag cut short, damaged or split over files says what was recovered; a file that is no
bag is refused in one line, without hanging; figures are drawn from the finite data.
"""
from __future__ import annotations

import contextlib
import functools
import io
import json
import os
from pathlib import Path
import shutil
import struct
import threading
import warnings

from faults import check, Outcome, probe
import numpy as np

ROOT = Path(__file__).resolve().parent.parent.parent
SAMPLE = ROOT / 'bags' / 'sample'
SAMPLE_MCAP = next(SAMPLE.glob('*.mcap'))


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=2)
def _log(timing: str = 'lockstep'):
    """
    One short in-process run (square, surrogate J, 300 steps), shared by the probes.

    ``timing``: what its bag says (realtime: the plant steps whether answered or not, so a measured
    step without a status is one the controller did not answer).
    """
    from continuum_control.core import params
    from continuum_control.core.loop import run_closed_loop

    return run_closed_loop(params.validate({'path': 'square', 'max_steps': 300,
                                            'jacobian_init': 'surrogate', 'timing': timing}))


def _bag(tmp: Path, name: str = 'src', log=None) -> Path:
    from continuum_control.analysis import runs

    return runs.write_run_bag(tmp / name, _log() if log is None else log)


def _rewrite(src: Path, dst: Path, mutate) -> Path:
    """Copy a bag message by message; ``mutate(topic, t, raw)`` -> [(t, raw), ...]."""
    from continuum_control.analysis import bagio
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    store = bagio.typestore()
    with Reader(src) as r, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.topic: w.add_connection(c.topic, c.msgtype, typestore=store)
                 for c in r.connections}
        extra = getattr(mutate, 'topics', {})
        for topic, msgtype in extra.items():
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
        for c, t, raw in r.messages():
            for item in mutate(c.topic, t, bytes(raw)):
                topic = c.topic if len(item) == 2 else item[2]
                w.write(conns[topic], item[0], item[1])
    return dst


def _point(raw: bytes, fn) -> bytes:
    from continuum_control.analysis import bagio

    store = bagio.typestore()
    msg = store.deserialize_cdr(raw, 'geometry_msgs/msg/PointStamped')
    msg.point.x, msg.point.z = fn(msg.point.x, msg.point.z)
    return store.serialize_cdr(msg, 'geometry_msgs/msg/PointStamped')


def _joints(raw: bytes, fn) -> bytes:
    from continuum_control.analysis import bagio

    store = bagio.typestore()
    msg = store.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
    msg.effort = np.asarray(fn(np.array(msg.effort, dtype=float)), dtype=float)
    return store.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


def _step(t: int) -> int:
    return round(t / 1e7)   # the run's rate is 100 Hz and write_run_bag logs at the stamps


def _load(path):
    from continuum_control.analysis import runs

    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        return runs.load_run(path, warn=False)


def _same_score(a, b) -> bool:
    return json.dumps(a.as_dict(), default=str) == json.dumps(b.as_dict(), default=str)


def _main(fn, argv) -> tuple[int, str, str]:
    """Run a console entry point in this process: (status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings():
        warnings.simplefilter('ignore')
        try:
            status = fn(argv)
        except SystemExit as e:
            status = e.code if isinstance(e.code, int) else 1
        except Exception as e:  # noqa: BLE001 - a traceback is what the probe looks for
            import traceback

            status = 'traceback'
            err.write(''.join(traceback.format_exception(e)))
    return status, out.getvalue(), err.getvalue()


def _analyze(argv):
    from continuum_control.analysis import cli

    return _main(cli.main, argv)


def _report(argv):
    from continuum_control.analysis import report

    return _main(report.main, argv)


# --------------------------------------------------------------------------------------
# 1. scoring what the nodes used
# --------------------------------------------------------------------------------------

STRAY_EVERY = 10


@probe('bags', 'duplicate-stamps',
       'a stray tip / joint_states on a stamp (before or after the real one) is not scored: '
       'the score is the clean one and the duplicates are reported per topic')
def duplicate_stamps(tmp_path: Path) -> Outcome:
    src = _bag(tmp_path)
    clean = _load(src)

    def stray(topic, t, raw):
        k = _step(t)
        if topic == '/tip' and k % STRAY_EVERY == 5 and k > 60:
            bad = _point(raw, lambda x, z: (x + 0.02, z - 0.01))
            # half of the strays arrive before the real message, half after it
            return [(t - 1, bad), (t, raw)] if k % 20 == 5 else [(t, raw), (t + 1, bad)]
        if topic == '/joint_states' and k % STRAY_EVERY == 5 and k > 60:
            return [(t, raw), (t + 1, _joints(raw, lambda e: e + 0.7))]
        return [(t, raw)]
    run = _load(_rewrite(src, tmp_path / 'dup', stray))
    n = len([k for k in range(61, 300) if k % STRAY_EVERY == 5])
    note = next((x for x in run.notes if 'duplicate stamps' in x), '')
    same = _same_score(run.score, clean.score)
    reported = f'tip {n} stamp(s)' in note and f'joint_states {n} stamp(s)' in note
    return check(same and reported,
                 f'score {"unchanged" if same else "changed"} (measured error mean '
                 f'{run.score.measured_error.mean:.3f} vs {clean.score.measured_error.mean:.3f}'
                 f' mm, tension max {max(run.score.measured_tension_max):.3f} vs '
                 f'{max(clean.score.measured_tension_max):.3f} N); note: {note or "none"}')


@probe('bags', 'duplicate-stamps-older-bag',
       'without x_used in the status (an older bag) the first message of a stamp is scored, '
       'not the last one, and the duplicates are reported')
def duplicate_stamps_older(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import bagio

    src = _bag(tmp_path)
    clean = _load(src)
    store = bagio.typestore()

    def stray(topic, t, raw):
        k = _step(t)
        if topic == '/controller/status':   # an older controller: no x_used / tau_used
            msg = store.deserialize_cdr(raw, 'diagnostic_msgs/msg/DiagnosticArray')
            for st in msg.status:
                st.values = [v for v in st.values if v.key not in ('x_used', 'tau_used')]
            return [(t, store.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray'))]
        if topic == '/tip' and k % STRAY_EVERY == 5 and k > 60:
            return [(t, raw), (t + 1, _point(raw, lambda x, z: (x + 0.02, z)))]
        return [(t, raw)]
    run = _load(_rewrite(src, tmp_path / 'dup', stray))
    note = next((x for x in run.notes if 'duplicate stamps' in x), '')
    same = _same_score(run.score, clean.score)
    return check(same and 'first received' in note,
                 f'score {"unchanged" if same else "changed"} (measured error mean '
                 f'{run.score.measured_error.mean:.3f} vs {clean.score.measured_error.mean:.3f}'
                 f' mm); note: {note or "none"}')


# --------------------------------------------------------------------------------------
# 2. rows that cannot be scored
# --------------------------------------------------------------------------------------

@probe('bags', 'overflow-tip-counted',
       'a tip of 1e300 and an inf true tip are counted ("N rows of tip not scored"), the '
       'others scored as before, and no 300-digit number is printed')
def overflow_tip(tmp_path: Path) -> Outcome:
    src = _bag(tmp_path)
    clean = _load(src)

    def huge(topic, t, raw):
        k = _step(t)
        if topic == '/tip' and k == 150:
            return [(t, _point(raw, lambda x, z: (1e300, z)))]
        if topic == '/ground_truth/tip' and k == 160:
            return [(t, _point(raw, lambda x, z: (float('inf'), z)))]
        return [(t, raw)]
    dst = _rewrite(src, tmp_path / 'huge', huge)
    run = _load(dst)
    notes = [x for x in run.notes if 'not scored' in x]
    counted = any(x.startswith('1 row(s) of tip not scored') for x in notes) and \
        any(x.startswith('1 row(s) of ground_truth/tip not scored') for x in notes)
    status, out, err = _analyze([str(dst)])
    import re

    longest = max((len(w) for w in re.findall(r'\d[\d.]*', out)), default=0)
    err_ok = abs(run.score.measured_error.mean - clean.score.measured_error.mean) < 0.05
    return check(counted and status == 0 and longest < 40 and err_ok,
                 f'analyze exit {status}; longest printed number {longest} digits; '
                 f'measured error mean {run.score.measured_error.mean:.4g} mm (clean '
                 f'{clean.score.measured_error.mean:.3f}); notes: '
                 f'{" / ".join(x.split(":")[0] for x in notes) or "none"}')


# --------------------------------------------------------------------------------------
# 3. bounds in force
# --------------------------------------------------------------------------------------

def _parameter_event(store, node: str, name: str, value: float, t: int) -> bytes:
    T = store.types
    Time = T['builtin_interfaces/msg/Time']
    pv = T['rcl_interfaces/msg/ParameterValue'](
        type=3, bool_value=False, integer_value=0, double_value=float(value), string_value='',
        byte_array_value=np.zeros(0, dtype=np.uint8), bool_array_value=np.zeros(0, dtype=bool),
        integer_array_value=np.zeros(0, dtype=np.int64),
        double_array_value=np.zeros(0, dtype=np.float64), string_array_value=[])
    ev = T['rcl_interfaces/msg/ParameterEvent'](
        stamp=Time(sec=int(t // 10**9), nanosec=int(t % 10**9)), node=node,
        new_parameters=[], changed_parameters=[T['rcl_interfaces/msg/Parameter'](
            name=name, value=pv)], deleted_parameters=[])
    return store.serialize_cdr(ev, 'rcl_interfaces/msg/ParameterEvent')


@probe('bags', 'live-tau-max',
       'a live tau_max change (recorded on /parameter_events) is scored against the bound in '
       'force at each step: the violations are the steps after it above the new bound')
def live_tau_max(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import bagio

    log = _log()
    src = _bag(tmp_path)
    store = bagio.typestore()
    tendons = log.tau[:, 1:]
    change_k = 150
    new_max = float(np.percentile(tendons[change_k:].max(axis=1), 50))
    want = int(np.sum(log.tracking[change_k + 1:]
                      & np.any(tendons[change_k + 1:] > new_max + 1e-4, axis=1)))

    def change(topic, t, raw):
        out = [(t, raw)]
        if topic == '/controller/status' and _step(t) == change_k:
            out.append((t + 1, _parameter_event(store, '/controller', 'tau_max', new_max,
                                                t + 1), '/parameter_events'))
        return out
    change.topics = {'/parameter_events': 'rcl_interfaces/msg/ParameterEvent'}
    run = _load(_rewrite(src, tmp_path / 'live', change))
    got = run.score.measured_tension_violations
    steps = [c.step for c in run.param_changes]
    return check(got == want and want > 0 and steps == [change_k + 1],
                 f'change at step(s) {steps}; violations {got} (expected {want} against '
                 f'tau_max {new_max:.3f} N from step {change_k + 1}; 0 against the start '
                 'bound)')


# --------------------------------------------------------------------------------------
# 4. partial bags
# --------------------------------------------------------------------------------------

def _killed_recorder_bag(tmp_path: Path):
    """
    Return a bag as a killed recorder leaves it.

    Flushed (provisional end: footer, no summary) and never closed. Returns (bag dir, sink) (close
    the sink when done).
    """
    from continuum_control.bag import BagSink
    from rosbags.rosbag2 import Reader

    src = _bag(tmp_path)
    dst = tmp_path / 'killed'
    sink = BagSink(dst, fsync=False, chunk_size=64 * 1024)
    with Reader(src) as r:
        for c in r.connections:
            sink.add_topic(c.topic, c.msgtype)
        for c, t, raw in r.messages():
            if _step(t) < 220:
                sink.write(c.topic, raw, t)
    sink.flush()
    return dst, sink


@probe('bags', 'killed-recorder-partial',
       'a bag whose recorder was killed (no summary) is reported partial by analyze and '
       'report, naming the file and what was recovered', ros=False)
def killed_recorder(tmp_path: Path) -> Outcome:
    dst, sink = _killed_recorder_bag(tmp_path)
    try:
        status, out, err = _analyze([str(dst)])
        rstatus, rout, rerr = _report([str(dst), '-o', str(tmp_path / 'r.html')])
        page = (tmp_path / 'r.html').read_text() if (tmp_path / 'r.html').exists() else ''
    finally:
        sink.close()
    name = next(dst.glob('*.mcap')).name
    a_ok = status == 0 and 'partial bag' in out and name in out and 'recovered' in out
    r_ok = rstatus == 0 and 'partial bag' in page and name in page
    line = next((x for x in out.splitlines() if 'partial bag' in x), out.strip()[:120])
    return check(a_ok and r_ok, f'analyze exit {status}: {line}; report exit {rstatus}, '
                 f'{"says partial" if r_ok else "no partial note"}')


@probe('bags', 'replay-beside-a-live-run',
       'the sample bag replayed (default options, twice its speed) while a lockstep run '
       'goes on in the same domain: the run equals the in-process loop to 1e-9 m, none '
       'of the replayed messages reaches it, and replay --live is refused while it runs',
       ros=True)
def replay_beside_a_live_run(tmp_path: Path) -> Outcome:
    from continuum_control.core import params
    from continuum_control.core.loop import run_closed_loop
    from continuum_control.nodes.graph import InProcessGraph
    from continuum_control.nodes.replay_node import ReplayNode
    import numpy as np
    import rclpy

    cfg = params.validate({'path': 'square', 'max_steps': 150, 'jacobian_init': 'surrogate'})
    log = run_closed_loop(cfg)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    replays = []
    try:
        with InProcessGraph(cfg, ctx) as g:
            replays = [ReplayNode(SAMPLE, rate=2.0, delay=0.2, context=ctx),
                       ReplayNode(SAMPLE, rate=0.0, delay=0.5, prefix='', context=ctx)]
            for r in replays:
                g.executor.add_node(r)
            done = g.run(120)
            mon = g.monitor
        N = len(log)
        x, _ = mon.series(N)
        diff = float(np.nanmax(np.abs(x - log.x))) if done else float('nan')
        quiet, live = replays
        refused = live.refused or ''
        sent = sum(quiet.published.values())
    finally:
        for r in replays:
            r.destroy_node()
        rclpy.try_shutdown(context=ctx)
    ok = done and diff <= 1e-9 and sent > 0 and '/tip' in refused and \
        sum(live.published.values()) == 0
    return check(ok, f'run {"done" if done else "not done"}, largest difference from the '
                 f'loop {diff:.1e} m with {sent} replayed messages under /replay; --live: '
                 f'{("refused: " + refused[:60]) if refused else "not refused"}')


@probe('bags', 'killed-recorder-replay',
       'replay of a bag whose recorder was killed says it is partial (file, messages '
       'recovered) and replays what was recovered', ros=True)
def killed_recorder_replay(tmp_path: Path) -> Outcome:
    from continuum_control.nodes.replay_node import ReplayNode
    import rclpy

    dst, sink = _killed_recorder_bag(tmp_path)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = None
    try:
        node = ReplayNode(dst, rate=0.0, delay=0.0, context=ctx)
        said = getattr(node, 'partial_note', None) or ''
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        sink.close()
    name = next(dst.glob('*.mcap')).name
    return check(name in said and 'recovered' in said, f'replay says: {said or "nothing"}')


@probe('bags', 'cut-file-partial',
       'a .mcap cut mid-chunk (no footer) is analysed as partial, with what was recovered')
def cut_file(tmp_path: Path) -> Outcome:
    cut = tmp_path / 'cut.mcap'
    data = SAMPLE_MCAP.read_bytes()
    cut.write_bytes(data[:int(len(data) * 0.6)])
    status, out, err = _analyze([str(cut)])
    line = next((x for x in out.splitlines() if 'partial bag' in x), '')
    return check(status == 0 and 'cut.mcap' in line and 'recovered' in line,
                 f'exit {status}: {line or (err.strip() or out.strip())[:150]}')


@probe('bags', 'split-bag-gap',
       'a bag continued in a next file (<run>_1.mcap in metadata.yaml) is read whole, in '
       'order, and the gap between the files is reported (steps missing, time)')
def split_bag(tmp_path: Path) -> Outcome:
    import yaml

    src = _bag(tmp_path)
    a = _rewrite(src, tmp_path / 'a', lambda topic, t, raw: [(t, raw)] if _step(t) < 150
                 else [])
    b = _rewrite(src, tmp_path / 'b', lambda topic, t, raw: [(t, raw)] if _step(t) >= 170
                 and topic not in ('/run_config', '/reference_path') else [])
    run_dir = tmp_path / 'run'
    run_dir.mkdir()
    shutil.copy(next(a.glob('*.mcap')), run_dir / 'run_0.mcap')
    shutil.copy(next(b.glob('*.mcap')), run_dir / 'run_1.mcap')
    meta = yaml.safe_load((a / 'metadata.yaml').read_text())
    meta['rosbag2_bagfile_information']['relative_file_paths'] = ['run_0.mcap', 'run_1.mcap']
    (run_dir / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    run = _load(run_dir)
    note = next((x for x in run.notes if 'next file' in x), '')
    rows = len(run.log)
    return check(rows == 280 and '20 step(s) missing (150-169)' in note,
                 f'{rows} rows (280 recorded); note: {note or "none"}')


# --------------------------------------------------------------------------------------
# 5. damaged files
# --------------------------------------------------------------------------------------

def _decompress(comp: str, data: bytes) -> bytes:
    if comp == 'zstd':
        try:
            from compression import zstd  # type: ignore[import-not-found]
        except ImportError:
            from backports import zstd  # type: ignore[import-not-found,no-redef]
        return zstd.decompress(data)
    if comp == 'lz4':
        import lz4.frame

        return lz4.frame.decompress(data)
    return data


def _chunk_spans(data: bytes) -> list[tuple[int, int, int]]:
    """(start, end, messages) of every chunk of an intact MCAP file, in file order."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, ln = struct.unpack_from('<BQ', data, pos)
        if op == 0x06:
            (clen,) = struct.unpack_from('<I', data, pos + 9 + 28)
            comp = data[pos + 9 + 32:pos + 9 + 32 + clen].decode()
            (rlen,) = struct.unpack_from('<Q', data, pos + 9 + 32 + clen)
            rs = pos + 9 + 40 + clen
            content = _decompress(comp, data[rs:rs + rlen])
            n, p = 0, 0
            while p < len(content):
                o, ll = struct.unpack_from('<BQ', content, p)
                n += o == 0x05
                p += 9 + ll
            out.append((pos, pos + 9 + ln, n))
        if op == 0x0F:
            break
        pos += 9 + ln
    return out


@probe('bags', 'damaged-chunk',
       'a bit flip in one chunk (with and without the summary) costs that chunk only: the '
       'other chunks are read and the messages lost are counted in a note')
def damaged_chunk(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import bagio

    data = SAMPLE_MCAP.read_bytes()
    spans = _chunk_spans(data)
    whole = sum(bagio.load(SAMPLE_MCAP, warn=False).counts.values())
    # a chunk in the middle: without the summary, a chunk that holds channel records (the
    # first messages of a topic) takes those channels' later messages with it
    start, end, n = spans[len(spans) // 2]
    seen = []
    ok = True
    for variant in ('summary', 'no summary'):
        d = bytearray(data)
        d[(start + end) // 2] ^= 0x10
        if variant == 'no summary':   # a killed recorder's file: footer without summary
            data_end = spans[-1][1]
            while d[data_end] == 0x07:   # the message indexes after the last chunk
                data_end += 9 + struct.unpack_from('<Q', d, data_end + 1)[0]
            tail = bytes([0x0F]) + struct.pack('<QI', 4, 0) + bytes([0x02]) + \
                struct.pack('<QQQI', 20, 0, 0, 0) + b'\x89MCAP0\r\n'
            d = d[:data_end] + tail
        f = tmp_path / f'flip_{variant.replace(" ", "_")}.mcap'
        f.write_bytes(bytes(d))
        bag = bagio.load(f, warn=False)
        got = sum(bag.counts.values())
        note = next((w for w in bag.warnings if ' is damaged' in w), '')
        run_ok = True
        try:
            run = _load(f)
            run_ok = run.score.steps > 0
        except Exception as e:  # noqa: BLE001
            run_ok = False
            note += f' (load_run: {e})'
        good = got == whole - n and f'{n} message(s) lost' in note and bag.partial and run_ok
        ok &= good
        seen.append(f'{variant}: {got} of {whole} messages read ({n} in the chunk); '
                    + ('noted' if note else 'no note') + ('' if run_ok else ' (no run)'))
    return check(ok, '; '.join(seen) + f'; {note[:80]}')


# --------------------------------------------------------------------------------------
# 6. files that are no bag, figures of non-finite data
# --------------------------------------------------------------------------------------

def _unblock(fifo: Path) -> None:
    """Open the FIFO for writing and close it: a reader blocked on it gets EOF."""
    try:
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        os.close(fd)
    except OSError:
        pass


@probe('bags', 'fifo-does-not-hang',
       'a FIFO given as the .mcap (bare, or listed in metadata.yaml) is refused in one line '
       'with exit 2, without opening it')
def fifo(tmp_path: Path) -> Outcome:
    bare = tmp_path / 'run.mcap'
    os.mkfifo(bare)
    bag = tmp_path / 'bag'
    bag.mkdir()
    shutil.copy(SAMPLE / 'metadata.yaml', bag / 'metadata.yaml')
    os.mkfifo(bag / SAMPLE_MCAP.name)
    seen, ok = [], True
    for target, fifo_path in ((bare, bare), (bag, bag / SAMPLE_MCAP.name)):
        result = {}
        th = threading.Thread(target=lambda: result.update(r=_analyze([str(target)])),
                              daemon=True)
        th.start()
        th.join(10.0)
        hung = th.is_alive()
        if hung:
            _unblock(fifo_path)
            th.join(5.0)
        status, out, err = result.get('r', (None, '', ''))
        lines = err.strip().splitlines()
        good = not hung and status == 2 and len(lines) == 1 and 'FIFO' in lines[0]
        ok &= good
        seen.append(f'{target.name}: ' + ('hung' if hung else
                                          f'exit {status}: {lines[0] if lines else "-"}'))
    return check(ok, '; '.join(seen))


@probe('bags', 'not-a-file',
       'a device, a directory named .mcap, an empty and a huge (sparse) file: one line each, '
       'exit 2')
def special_files(tmp_path: Path) -> Outcome:
    from continuum_control.bag import locate

    (tmp_path / 'dir.mcap').mkdir()
    (tmp_path / 'empty.mcap').write_bytes(b'')
    huge = tmp_path / 'huge.mcap'
    with open(huge, 'wb') as f:
        f.write(b'\x89MCAP0\r\n')
        f.truncate(getattr(locate, 'MAX_FILE_BYTES', 16 << 30) + 1)   # sparse: no disk used
    seen, ok = [], True
    for target in ('/dev/null', tmp_path / 'dir.mcap', tmp_path / 'empty.mcap', huge):
        status, out, err = _analyze([str(target)])
        lines = err.strip().splitlines()
        good = status == 2 and len(lines) == 1 and 'Traceback' not in err
        ok &= good
        seen.append(f'{Path(target).name}: exit {status}: '
                    f'{lines[0].split(": ", 2)[-1] if lines else "-"}')
    return check(ok, '; '.join(seen))


@probe('bags', 'inf-in-figures',
       'analyze --figures and report on a bag with inf and 1e307 values draw every figure '
       'from the finite data, with a note, and no traceback')
def inf_figures(tmp_path: Path) -> Outcome:
    import copy

    log = copy.deepcopy(_log())
    for i, name in enumerate(('x', 'x_true', 'tau', 'dy', 'J', 't_bb', 'qp_time', 'x_d')):
        getattr(log, name)[100 + 10 * i] = np.inf if i % 2 else 1e307
    with np.errstate(all='ignore'):
        src = _bag(tmp_path, 'inf', log)
    status, out, err = _analyze([str(src), '--figures', str(tmp_path / 'figs'),
                                 '--formats', 'png'])
    rstatus, rout, rerr = _report([str(src), '-o', str(tmp_path / 'r.html')])
    figs = len(list((tmp_path / 'figs').glob('*.png')))
    note = next((x for x in out.splitlines() if 'figures: drawn from the finite' in x), '')
    ok = status == 0 and rstatus == 0 and 'Traceback' not in err + rerr and figs >= 7 \
        and note
    why = (err + rerr).strip().splitlines()[-1:] if not ok else []
    return check(ok, f'analyze exit {status}, {figs} figures, report exit {rstatus}; '
                 f'{note or "no note"} {" ".join(why)}')


@probe('bags', 'stray-tip-live',
       'a stray node publishing a second tip on some stamps of a live graph run (after the '
       'controller answered): every row scores the tip the controller used (x_used), not '
       'the last one, and the duplicates are reported',
       ros=True)
def stray_tip_live(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import runs
    from continuum_control.core import params
    from continuum_control.nodes import protocol
    from continuum_control.nodes.graph import InProcessGraph
    from continuum_control.nodes.recorder_node import RecorderNode
    from geometry_msgs.msg import PointStamped
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    cfg = params.validate({'path': 'square', 'max_steps': 160, 'jacobian_init': 'surrogate'})
    overrides = [Parameter('output_dir', value=str(tmp_path)),
                 Parameter('run_name', value='stray'), Parameter('flush_period', value=0.2)]
    for name, v in cfg.items():
        overrides.append(Parameter(name, value=[float(e) for e in v] if isinstance(v, tuple)
                                   else v))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    strays = []
    try:
        g = InProcessGraph(cfg, ctx, sections=(params.TRAJECTORY, params.ESTIMATOR,
                                               params.CONTROLLER))
        rec = RecorderNode(context=ctx, parameter_overrides=overrides)
        stray = Node('stray', context=ctx)
        pub = protocol.publisher(stray, 'tip')

        seen = {}

        def stamp_step(h) -> int:
            return round((h.stamp.sec * 10**9 + h.stamp.nanosec) / 1e7)

        def keep(msg):
            seen[stamp_step(msg.header)] = msg

        def after_answer(msg):   # the controller answered step k: a second tip for k
            k = stamp_step(msg.header)
            if k % 10 == 5 and k > 30 and k not in strays and k in seen:
                strays.append(k)
                out = PointStamped()
                out.header = seen[k].header
                out.point.x, out.point.z = seen[k].point.x + 0.03, seen[k].point.z
                pub.publish(out)
        stray.create_subscription(PointStamped, '/tip', keep, 100)
        stray.create_subscription(JointState, '/command', after_answer, 100)
        for node in (rec, stray):
            g.executor.add_node(node)

        def spin_until(cond, timeout):
            import time

            end = time.monotonic() + timeout
            while time.monotonic() < end and not cond():
                g.executor.spin_once(timeout_sec=0.02)
            return cond()
        try:
            spin_until(lambda: all(rec.count_publishers(rec.resolve_topic_name(t)) > 0
                                   for t in ('command', 'controller/status')), 20)
            g.start(params.PLANT)
            spin_until(lambda: g.nodes[params.PLANT].count_subscribers(
                g.nodes[params.PLANT].resolve_topic_name('tip')) >= 3, 20)
            finished = g.run(60)
            n = g.monitor.last_step + 1
            spin_until(lambda: rec.stats.get('/tip', 0) >= n + len(strays), 10)
        finally:
            for node in (rec, stray):
                g.executor.remove_node(node)
                node.destroy_node()
            g.close()
    finally:
        rclpy.try_shutdown(context=ctx)
    run = _load(tmp_path / 'stray')
    from continuum_control.analysis import bagio

    bag = bagio.load(tmp_path / 'stray', topics=['controller/status', 'tip'], warn=False)
    ctrl, tip = bag.get('controller/status'), bag.get('tip')
    last = runs._take(tip.vec('point', ('x', 'z')),
                      runs._index_by_stamp(tip.stamp, run.stamps))
    used = runs._take(ctrl.value_vector('x_used', 2),
                      runs._index_by_stamp(ctrl.stamp, run.stamps))
    has = np.isfinite(used).all(axis=1)
    agree = int(np.sum(np.all(run.log.x[has] == used[has], axis=1)))
    note = next((x for x in run.notes if 'duplicate stamps' in x), '')
    import re

    # (a measurement the plant re-published under load is a duplicate too, an identical one)
    m = re.search(r'(?<![/\w])tip (\d+) stamp\(s\) \((\d+) with differing', note)
    differing = int(m.group(2)) if m else 0
    ok = finished and strays and has.sum() > 100 and agree == has.sum() and \
        differing == len(strays)
    not_last = int(np.sum(np.any(last[has] != used[has], axis=1)))
    return check(ok, f'run {"finished" if finished else "did not finish"}; {len(strays)} '
                 f'stray tips, {differing} reported ({not_last} rows where the controller used '
                 f'not the last one received); rows scoring the tip the controller used: '
                 f'{agree} of {int(has.sum())} with x_used; note: {note[:100] or "none"}')


# --------------------------------------------------------------------------------------
# 7. stamps, clocks and bags that must not falsify or freeze a run (issue 22)
# --------------------------------------------------------------------------------------

def _stamped(raw: bytes, msgtype: str, sec: int) -> bytes:
    from continuum_control.analysis import bagio

    store = bagio.typestore()
    msg = store.deserialize_cdr(raw, msgtype)
    (msg.header.stamp if hasattr(msg, 'header') else msg.clock).sec = sec
    return store.serialize_cdr(msg, msgtype)


def _with_extra(src: Path, dst: Path, extra: list[tuple[str, int]]) -> Path:
    """
    Copy ``src`` to ``dst`` with re-stamped messages added; return the copy.

    ``src`` copied, with after its 200th message one copy of its first message of each
    ``(topic, sec)`` of ``extra`` stamped at ``sec`` [s].
    """
    types = {'/tip': 'geometry_msgs/msg/PointStamped', '/clock': 'rosgraph_msgs/msg/Clock'}
    first: dict[str, bytes] = {}
    count = [0]

    def mutate(topic, t, raw):
        first.setdefault(topic, raw)
        count[0] += 1
        out = [(t, raw)]
        if count[0] == 200:
            out += [(t, _stamped(first[tp], types[tp], sec), tp) for tp, sec in extra]
        return out

    return _rewrite(src, dst, mutate)


@probe('bags', 'end-of-time-stamps',
       'one tip stamped at the end of time (sec 2^31 - 1) and a foreign /clock jumping to '
       '2e9 s and 1e6 s: analyze scores the run as recorded, in bounded memory, and names '
       'the stray messages')
def end_of_time_stamps(tmp_path: Path) -> Outcome:
    import resource

    src = _bag(tmp_path)
    bad = _with_extra(src, tmp_path / 'strays', [('/tip', 2**31 - 1), ('/clock', 2_000_000_000),
                                                 ('/clock', 1_000_000), ('/clock', 0)])
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    status, out, err = _analyze([str(bad)])
    grew = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    same = _same_score(_load(src).score, _load(bad).score)
    named = 'outside the run' in out + err and '/tip 1' in out + err
    return check(status == 0 and same and named and grew < 500,
                 f'analyze exit {status}; score {"as recorded" if same else "CHANGED"}; '
                 f'stray messages {"named" if named else "not named"}; memory +{grew:.0f} MB')


@probe('bags', 'joints-by-name',
       'a driver that lists its joints in another order (reversed): the tensions and '
       'positions are read by joint name, the score is the one of the ordered bag')
def joints_by_name(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import bagio

    store = bagio.typestore()
    src = _bag(tmp_path)

    def reverse(topic, t, raw):
        if not topic.endswith('joint_states'):
            return [(t, raw)]
        msg = store.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
        msg.name = list(msg.name)[::-1]
        for f in ('position', 'velocity', 'effort'):
            setattr(msg, f, np.asarray(getattr(msg, f), dtype=float)[::-1].copy())
        return [(t, store.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))]

    bad = _rewrite(src, tmp_path / 'reversed', reverse)
    a, b = _load(src), _load(bad)
    same = _same_score(a.score, b.score) and np.array_equal(a.log.tau, b.log.tau,
                                                            equal_nan=True)
    noted = any('mapped by name' in n for n in b.notes)
    return check(same and noted, f'score {"equal" if same else "DIFFERENT"}, tensions '
                 f'{"equal" if same else "swapped"}; {"noted" if noted else "no note"}')


@probe('bags', 'decompression-bomb',
       'a chunk whose header claims 64 GB uncompressed: not read (one damage note), no '
       'allocation of it, every other chunk read, the run still scored')
def decompression_bomb(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import bagio

    data = bytearray(SAMPLE_MCAP.read_bytes())
    spans = _chunk_spans(bytes(data))
    start, _end, n = spans[3]
    struct.pack_into('<Q', data, start + 9 + 16, 64 * 2**30)   # uncompressed_size
    f = tmp_path / 'bomb.mcap'
    f.write_bytes(bytes(data))
    whole = sum(bagio.load(SAMPLE_MCAP, warn=False).counts.values())
    bag = bagio.load(f, warn=False)
    got = sum(bag.counts.values())
    note = next((w for w in bag.warnings if 'above the limit' in w), '')
    run = _load(f)
    ok = got == whole - n and note and bag.partial and run.score.steps > 0
    return check(bool(ok), f'{got} of {whole} messages read ({n} in the chunk); '
                 f'{"noted" if note else "no note"}; run scored: {run.score.steps} steps')


@probe('bags', 'duplicate-channel-id',
       'a file whose two channels (measured and true tip) share one id: refused in one '
       'line (analyze exit 1, no traceback), never scored with the topics swapped')
def duplicate_channel_id(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import bagio
    from mcap.writer import CompressionType, Writer

    store = bagio.typestore()
    from continuum_control.bag import message_definition

    msgdef, _ = message_definition('geometry_msgs/msg/PointStamped')
    f = tmp_path / 'dup.mcap'
    with open(f, 'wb') as out:   # unchunked: the channel records lie open in the file
        w = Writer(out, use_chunking=False, compression=CompressionType.NONE)
        w.start(profile='ros2')
        sid = w.register_schema('geometry_msgs/msg/PointStamped', 'ros2msg', msgdef.encode())
        a = w.register_channel('/tip', 'cdr', sid)
        b = w.register_channel('/ground_truth/tip', 'cdr', sid)
        tip = store.types['geometry_msgs/msg/PointStamped']
        hdr = store.types['std_msgs/msg/Header']
        tm = store.types['builtin_interfaces/msg/Time']
        pt = store.types['geometry_msgs/msg/Point']
        for k in range(3):
            for cid, x in ((a, 0.01), (b, 0.02)):
                msg = tip(hdr(tm(0, 10_000_000 * k), 'task'), pt(x, 0.0, 0.0))
                w.add_message(cid, log_time=k, publish_time=k,
                              data=bytes(store.serialize_cdr(msg, tip.__msgtype__)))
        w.finish()
    data = bytearray(f.read_bytes())
    name = b'/ground_truth/tip'
    changed = 0
    pos = data.find(struct.pack('<I', len(name)) + name)
    while pos > 0:   # every record of that channel (data section and summary): id of /tip
        if struct.unpack_from('<H', data, pos - 4)[0] == b:
            struct.pack_into('<H', data, pos - 4, a)
            changed += 1
        pos = data.find(struct.pack('<I', len(name)) + name, pos + 1)
    f.write_bytes(bytes(data))
    status, out, err = _analyze([str(f)])
    text = (out + err).strip()
    ok = changed and status == 1 and 'defined twice' in text and 'Traceback' not in text
    return check(bool(ok), f'{changed} channel record(s) given the id of /tip; analyze exit '
                 f'{status}: {text.splitlines()[-1][:110] if text else ""}')


@probe('bags', 'metadata-paths-inside',
       "metadata.yaml listing another run's file (absolute and ../) and 10^4 + 1 entries: "
       'only files inside the bag directory are read (the others named once), too many '
       'entries are refused in one line')
def metadata_paths_inside(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import bagio
    from continuum_control.bag import locate as loc
    import yaml

    other, bag = tmp_path / 'other', tmp_path / 'bag'
    shutil.copytree(SAMPLE, other)
    shutil.copytree(SAMPLE, bag)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    mine = info['relative_file_paths'][0]
    info['relative_file_paths'] = [str(other / mine), f'../other/{mine}', mine]
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    b = bagio.load(bag, warn=False)
    read = [f.name for f in b.files]
    outside = [w for w in b.warnings if 'outside the bag directory' in w]
    info['relative_file_paths'] = [mine] * (loc.MAX_LISTED_FILES + 1)
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    status, out, err = _analyze([str(bag)])
    refused = status == 1 and 'at most' in out + err and 'Traceback' not in out + err
    ok = [f for f in b.files if f.parent == bag] == b.files and len(outside) == 2 and refused
    return check(ok, f'read {read}; {len(outside)} outside named; 10001 entries: exit '
                 f'{status}{" (one line)" if refused else ""}')


@probe('bags', 'unanswered-steps-held',
       'a realtime controller that answered nothing for 100 steps (stopped, SIGSTOP) and '
       'steps held '
       'on a bad reference (no reference, phase hold): every such step counts as held, in '
       'the frozen stretch, and the run fails on it')
def unanswered_steps_held(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import bagio

    store = bagio.typestore()
    src = _bag(tmp_path, log=_log('realtime'))
    base = _load(src).score
    quiet = range(150, 250)
    bad_ref = range(260, 290)

    def silence(topic, t, raw):
        k = _step(t)
        if topic in ('/controller/status', '/command') and k in quiet:
            return []
        if topic == '/reference' and k in bad_ref:
            return []
        if topic == '/controller/status' and k in bad_ref:
            msg = store.deserialize_cdr(raw, 'diagnostic_msgs/msg/DiagnosticArray')
            for kv in msg.status[0].values:
                if kv.key == 'code':
                    kv.value = str(int(3))   # HELD_BAD_INPUT
                elif kv.key == 'phase':
                    kv.value = 'hold'
            return [(t, store.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray'))]
        return [(t, raw)]

    run = _load(_rewrite(src, tmp_path / 'silent', silence))
    s = run.score
    want = len(quiet) + len(bad_ref)
    noted = any('without a controller status' in n for n in run.notes)
    ok = (s.held_steps >= base.held_steps + want and s.longest_frozen >= len(quiet)
          and s.verdict == 'failed' and noted)
    return check(ok, f'held {s.held_steps} (clean run {base.held_steps}; {len(quiet)} '
                 f'unanswered + {len(bad_ref)} held on a bad reference), longest frozen '
                 f'{s.longest_frozen}, verdict {s.verdict}; {"noted" if noted else "no note"}')


@probe('bags', 'answered-but-not-recorded-lockstep',
       'a lockstep run whose recorder missed 60 steps of controller statuses and commands '
       '(a restarted controller matched the plant before the recorder): the plant went on, '
       'so they were answered: not counted held, noted, the verdict as without the gap')
def answered_not_recorded(tmp_path: Path) -> Outcome:
    src = _bag(tmp_path)
    base = _load(src).score
    gap = range(150, 210)

    def drop(topic, t, raw):
        if topic in ('/controller/status', '/command') and _step(t) in gap:
            return []
        return [(t, raw)]

    run = _load(_rewrite(src, tmp_path / 'gap', drop))
    s = run.score
    noted = any('were answered' in n for n in run.notes)
    ok = s.held_steps == base.held_steps and s.verdict == base.verdict and noted
    return check(ok, f'held {s.held_steps} (without the gap {base.held_steps}), verdict '
                 f'{s.verdict} ({base.verdict}); {"noted" if noted else "no note"}')


@probe('bags', 'restarted-recorder-late-status',
       'a recorder restarted into a second file that records the tips 40 steps before its '
       'first controller status (it subscribes topic by topic): those steps are not counted '
       'held (the controller did answer them); 40 steps unanswered inside that file are')
def restarted_recorder_late_status(tmp_path: Path) -> Outcome:
    import yaml

    src = _bag(tmp_path, log=_log('realtime'))
    base = _load(src).score
    cut, late, quiet = 120, range(120, 160), range(200, 240)
    gap = range(cut - 10, cut)   # the recorder was down: nothing of these steps
    ctrl = ('/controller/status', '/command')

    def first(topic, t, raw):
        return [(t, raw)] if _step(t) < gap[0] else []

    def second(topic, t, raw):
        k = _step(t)
        if k < cut or (topic in ctrl and (k in late or k in quiet)):
            return []
        return [(t, raw)]

    a = _rewrite(src, tmp_path / 'a', first)
    b = _rewrite(src, tmp_path / 'b', second)
    name = 'run'
    bag = tmp_path / name
    bag.mkdir()
    (next(a.glob('*.mcap'))).rename(bag / f'{name}_0.mcap')
    (next(b.glob('*.mcap'))).rename(bag / f'{name}_1.mcap')
    meta = yaml.safe_load((a / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    info['relative_file_paths'] = [f'{name}_0.mcap', f'{name}_1.mcap']
    info['files'] = []
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    run = _load(bag)
    s = run.score
    extra = s.held_steps - base.held_steps
    ok = extra == len(quiet) and s.verdict == 'failed'
    return check(ok, f'held {s.held_steps} (the one-file run {base.held_steps}: '
                 f'{extra} more; {len(quiet)} unanswered inside the second file, '
                 f'{len(late)} tips before its first status), verdict {s.verdict}')


@probe('bags', 'bringup-verdict-kept',
       'a run the bringup ended FAILED (a controller fault at step 275 of 1096) whose data '
       "look fine: analyze reads the bringup's result from the bag, says FAILED with its "
       'reason and exits 1; a bag the bringup passed stays as it scores')
def bringup_verdict_kept(tmp_path: Path) -> Outcome:
    from continuum_control.bag.supervisor import read_result, record_result

    good = _bag(tmp_path, 'good')
    record_result(good, True, 'path complete after 300 tracking steps', 390, 390)
    bad = _bag(tmp_path, 'bad')
    record_result(bad, False, 'controller fault: every measurement refused', 275, 1096)
    s_good, out_good, _ = _analyze([str(good)])
    s_bad, out_bad, err_bad = _analyze([str(bad)])
    import yaml

    meta = yaml.safe_load((bad / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    kept = read_result(meta) == {'ok': False, 'reason': 'controller fault: every measurement '
                                 'refused', 'steps': 275, 'total': 1096}
    said = 'the bringup ended the run FAILED: controller fault' in out_bad + err_bad
    ok = s_good == 0 and s_bad == 1 and said and kept
    return check(ok, f'passed run: analyze exit {s_good}; failed run: exit {s_bad}, '
                 f'{"reason shown" if said else "reason NOT shown"}; metadata '
                 f'{"kept" if kept else "not kept"}')
