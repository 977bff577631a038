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
Fault probes of the ``processes`` area (issue #9 item 3, and the recorder's share of item 4).

A bringup killed outright leaves no node behind; a node killed under the bringup is restarted
and rejoins; a restarted recorder continues the same bag; a flood on one topic costs the bag no
other message (or the recorder counts what it lost); a bag that cannot be written fails the run,
and what was written stays readable.
"""
from __future__ import annotations

import errno
import os
from pathlib import Path
import re
import signal
import stat
import subprocess
import sys
import threading
import time
import warnings

from continuum_control.executables import EXECUTABLES
from faults import check, Outcome, probe
import procs  # test/procs.py
import yaml

ROOT = Path(__file__).resolve().parent.parent.parent
NODES = ('recorder', 'trajectory', 'jacobian_estimator', 'controller', 'plant')


# --------------------------------------------------------------------------------------
# helpers: processes
# --------------------------------------------------------------------------------------

def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = os.pathsep.join(
        [str(ROOT)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    env.update(extra)
    return env


_start_time = procs.start_time
_processes_using = procs.processes_using
_alive = procs.alive


def _wait(cond, timeout: float, step: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return bool(cond())


class Bringup:
    """``python -m continuum_control.bringup ARGS`` with its output collected by a thread."""

    def __init__(self, out: Path, args: list[str], env: dict[str, str] | None = None):
        self.out = out
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'continuum_control.bringup', '--out', str(out), *args],
            cwd=ROOT, env=env or _env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def text(self) -> str:
        return ''.join(self.lines)

    def wait_for(self, what: str, timeout: float) -> bool:
        return _wait(lambda: what in self.text or self.proc.poll() is not None and
                     what in self.text, timeout)

    def finish(self, timeout: float) -> int | None:
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
            return None
        finally:
            self._t.join(5)
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.finish(10)

    def node_pids(self) -> dict[str, int]:
        """
        Return node name -> PID of the process running it.

        That process is the deepest one whose command line names the run's params file and ends
        the node's command.
        """
        out: dict[str, int] = {}
        for pid in _processes_using(str(self.out)):
            words = procs.cmdline(pid)
            if words is None:
                continue
            for n in NODES:
                # the installed executable (any prefix), ``ros2 run ... n`` or python -m
                if any(w.endswith('/' + n) or w == n or w == EXECUTABLES[n].module
                       for w in words):
                    if n not in out or pid > out[n]:
                        out[n] = pid
        return out


def _bag_counts(bag: Path) -> dict[str, int]:
    try:
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return {}
    return {t['topic_metadata']['name']: int(t['message_count'])
            for t in info.get('topics_with_message_count') or []}


def _run_dir(out: Path) -> Path | None:
    dirs = [d for d in out.iterdir() if d.is_dir()] if out.exists() else []
    return dirs[0] if dirs else None


def _last_step(out: Path, rate: float = 100.0) -> int:
    """
    Return the highest step the controller commanded, as far as the run's bag has it (-1: none).

    A stalled graph re-publishes measurements, so counts alone do not show progress.
    """
    import struct

    from continuum_control.bag import BagError, iter_raw

    d = _run_dir(out)
    if d is None:
        return -1
    last = -1
    try:
        for m in iter_raw(d, ['command']):
            sec, nsec = struct.unpack_from('<iI', m.data, 4)
            last = max(last, round((sec * 1_000_000_000 + nsec) * rate / 1e9))
    except (BagError, OSError, struct.error, ValueError):
        pass
    return last


#: per node: the topic of its per-step output and the message type (rejoin evidence)
OUTPUT = {'trajectory': 'reference', 'jacobian_estimator': 'jacobian_estimator/status',
          'controller': 'command', 'plant': 'tip', 'recorder': 'command'}


def _rejoined(out: Path, name: str, after: int, more: int = 40) -> bool:
    """
    ``name``, restarted at step ``after``, does its work again.

    Its per-step output reaches step ``after + more`` (the estimator's status with a Jacobian
    update, not 'waiting'; the recorder's new file holds the commands).
    """
    import struct

    from continuum_control.bag import BagError, iter_raw

    d = _run_dir(out)
    if d is None:
        return False
    target = after + more
    try:
        if name == 'recorder':
            # its next file (or a later one: a recorder that heard nothing is restarted
            # again by the bringup, into the file after)
            files = [f for f in d.glob('*.mcap') if not f.stem.endswith('_0')]
            if not files:
                return False
            msgs = (m for f in sorted(files) for m in iter_raw(f, ['command']))
        else:
            msgs = iter_raw(d, [OUTPUT[name]])
        for m in msgs:
            sec, nsec = struct.unpack_from('<iI', m.data, 4)
            k = round((sec * 1_000_000_000 + nsec) * 100.0 / 1e9)
            if k < target:
                continue
            if name != 'jacobian_estimator':
                return True
            from diagnostic_msgs.msg import DiagnosticArray
            from rclpy.serialization import deserialize_message
            st = deserialize_message(m.data, DiagnosticArray).status[0]
            code = {v.key: v.value for v in st.values}.get('code')
            if code in ('0', '1'):   # UPDATED / SKIPPED: it estimates again
                return True
    except (BagError, OSError, struct.error, ValueError, IndexError):
        return False
    return False


def _wait_step(out: Path, step: int, timeout: float) -> bool:
    return _wait(lambda: _last_step(out) >= step, timeout, 0.3)


def _wait_tip(out: Path, count: int, timeout: float) -> bool:
    def enough() -> bool:
        d = _run_dir(out)
        return d is not None and _bag_counts(d).get('/tip', 0) >= count
    return _wait(enough, timeout)


# --------------------------------------------------------------------------------------
# SIGKILL of the bringup
# --------------------------------------------------------------------------------------

#: a stand-in for ``ros2 run`` (a wrapper process between the bringup and the node):
#: runs the installed executable as its child and dies of any signal without passing it
#: on, the worst wrapper there is. ``exec`` for the plant and the recorder, so one run
#: covers nodes that are the bringup's children and nodes under a wrapper. It finds the
#: executable as ``ros2 run`` does, whatever the install (``executables.command``: the
#: package's prefix on AMENT_PREFIX_PATH, a colcon install; the venv's
#: lib/continuum_control; else ``python -m`` of the executables table).
FAKE_ROS2 = """#!{python}
import os, subprocess, sys
from continuum_control.executables import command
pkg, name, args = sys.argv[2], sys.argv[3], sys.argv[4:]
assert pkg == 'continuum_control', pkg
cmd = command(name, args)
if name in ('plant', 'recorder'):
    os.execv(cmd[0], cmd)
sys.exit(subprocess.call(cmd))
"""


@probe('processes', 'sigkill-bringup-leaves-no-node',
       'SIGKILL of the bringup mid-run: every node process (direct child or under a '
       'ros2-run-like wrapper) is gone within 20 s', processes=True)
def sigkill_bringup(tmp_path: Path) -> Outcome:
    bindir = tmp_path / 'bin'
    bindir.mkdir()
    fake = bindir / 'ros2'
    fake.write_text(FAKE_ROS2.format(python=sys.executable))
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    env = _env(PATH=f'{bindir}{os.pathsep}{os.environ.get("PATH", "")}')
    out = tmp_path / 'out'
    b = Bringup(out, ['--path', 'circle', '--max-steps', '100000', '--launcher', 'ros2'], env)
    try:
        if not b.wait_for('running', 120) or not _wait_tip(out, 20, 60):
            return check(False, 'the graph did not come up: ' + b.text[-300:])
        nodes = b.node_pids()
        procs = _processes_using(str(out))
        if set(nodes) != set(NODES):
            return check(False, f'found only {sorted(nodes)} running')
        b.proc.send_signal(signal.SIGKILL)
        b.finish(10)
        t0 = time.monotonic()
        gone = _wait(lambda: not _alive(procs), 20.0)
        left = _alive(procs)
        names = sorted(n for n, p in nodes.items() if p in left)
        return check(gone, f'{len(procs)} processes ({len(nodes)} nodes, 3 under a wrapper) '
                     + (f'all gone {time.monotonic() - t0:.1f} s after the SIGKILL' if gone
                        else f'{len(left)} still running 20 s later (nodes {names})'))
    finally:
        b.kill()
        for p in _alive(_processes_using(str(out))):
            try:
                os.kill(p, signal.SIGKILL)
            except OSError:
                pass


# --------------------------------------------------------------------------------------
# a node killed under the bringup: restarted, and the run completes (one run, shared)
# --------------------------------------------------------------------------------------

#: the order the nodes are killed in (one after the other, in one run)
KILL_ORDER = ('controller', 'trajectory', 'plant', 'jacobian_estimator', 'recorder')
#: how the bringup ends a run that completed its path but whose bag lost messages
LOST_DONE = 'circle: FAILED (path complete, but the bag lost messages'
_SHARED: dict[str, object] = {}


#: tracking steps of the kill-each run: long enough for six restarts on a busy machine
KILL_EACH_STEPS = 5000


def _kill_each_node_run(tmp_path: Path) -> dict:
    """
    Kill each node of one bringup run in turn; return what happened.

    One bringup run (circle, lockstep) in which each node in turn is SIGKILLed once tracking
    is under way, after the previous one rejoined (the run made 40 steps more). Returns what
    happened; computed once per test session and shared by the probes.
    """
    if 'kill-each' in _SHARED:
        return _SHARED['kill-each']
    out = tmp_path / 'out'
    # the graph does not wait for a restarting recorder: the run goes on meanwhile, so the
    # recorder is killed last and the run is long enough for its restart on a busy machine
    # (the estimator and the recorder each cost about 1000 steps of restart at a load of 9)
    b = Bringup(out, ['--path', 'circle', '--max-steps', str(KILL_EACH_STEPS)])
    res: dict = {'killed': {}, 'error': None}
    try:
        if not b.wait_for('running', 120):
            res['error'] = 'the graph did not come up: ' + b.text[-300:]
            return res
        from continuum_control.core import params
        from continuum_control.core.probe import probe_step_count
        probe = probe_step_count(params.validate({'path': 'circle',
                                                  'max_steps': KILL_EACH_STEPS}))
        mark = probe + 20
        #: then the trajectory once more, asked to stop (SIGINT): a node that exits 0 early
        order = [*((n, signal.SIGKILL) for n in KILL_ORDER if n != 'recorder'),
                 ('trajectory', signal.SIGINT), ('recorder', signal.SIGKILL)]
        for name, sig in order:
            if not _wait_step(out, mark, 90):
                res['error'] = (f'no progress to step {mark} before killing {name}: '
                                + b.text[-400:])
                return res
            pids = b.node_pids()
            if name not in pids:
                res['error'] = f'{name} not found running: ' + b.text[-600:]
                return res
            seen = b.text.count(f'{name} exited with code')
            os.kill(pids[name], sig)
            res['killed'][name] = pids[name]
            restarted = _wait(lambda: b.text.count(f'{name} exited with code') > seen
                              and b.node_pids().get(name, pids[name]) != pids[name], 90)
            if not restarted:
                res['error'] = f'{name} was not restarted: ' + b.text[-300:]
                return res
            at = _last_step(out)
            if not _wait(lambda: _rejoined(out, name, at), 120, 0.3):
                res['error'] = f'{name} did not rejoin after its restart at step {at}'
                return res
            mark = _last_step(out) + 20
        res['code'] = b.finish(300)
        res['text'] = b.text
        # the recorder was down for its restart: the bag lost those steps, and the bringup
        # fails the run for it (a gap is a defect) once the path is complete
        res['completed'] = ((res['code'] == 0 and 'circle: done' in b.text)
                            or (res['code'] == 1 and LOST_DONE in b.text))
        bag = _run_dir(out)
        res['logs'] = {n: (bag / 'logs' / f'{n}.log').read_text(errors='replace')
                       for n in NODES if bag and (bag / 'logs' / f'{n}.log').exists()}
        res['bagcheck'] = _check_continued_bag(bag) if bag else 'no bag'
        return res
    finally:
        b.kill()
        _SHARED['kill-each'] = res


@probe('processes', 'node-exiting-0-early-restarted',
       'a node that exits with code 0 mid-run (the trajectory, stopped by SIGINT after a '
       'first restart) is restarted too (its 2nd restart) and the run completes its path (in '
       'the kill-each run: exit 1 for the steps the bag lost while the recorder restarted)',
       processes=True, shares='kill-each')
def exit_0_early(tmp_path: Path) -> Outcome:
    res = _kill_each_node_run(tmp_path)
    if res['error']:
        return check(False, res['error'])
    text = res.get('text', '')
    line = next((ln for ln in text.splitlines()
                 if 'trajectory exited with code 0' in ln and 'restarted (2 of' in ln), '')
    code = res.get('code')
    logged = '[bringup] restart 2 of trajectory' in res.get('logs', {}).get('trajectory', '')
    ok = bool(line) and logged and res.get('completed')
    return check(ok, f'"{line.strip()[:100] or "no restart after exit 0"}"; in its log: '
                 f'{logged}; run ended with code {code}')


def _restart_outcome(tmp_path: Path, name: str) -> Outcome:
    res = _kill_each_node_run(tmp_path)
    if res['error']:
        return check(False, res['error'])
    text = res.get('text', '')
    line = next((ln for ln in text.splitlines() if f'{name} exited with code' in ln), '')
    code = res.get('code')
    done = bool(res.get('completed'))
    logged = f'[bringup] restart 1 of {name}' in res.get('logs', {}).get(name, '')
    noted = any(ln.startswith(f'[bringup] circle: {name} exited with code')
                for ln in text.splitlines())
    scored = 'scores (read back from the bags):' in text
    resumed = ''
    if name == 'plant':  # from its saved state, not from home
        log = res.get('logs', {}).get('plant', '')
        resumed = 'resumed at its step' if 'resuming the run at step' in log else 'from home'
        logged = logged and resumed != 'from home'
    ok = bool(line) and 'restarted (1 of' in line and done and logged and noted and scored
    verdict = next((ln for ln in text.splitlines()
                    if ln.startswith(('FAILED: ', 'DEGRADED: '))), '')
    return check(ok, f'killed {name}: "{line.strip()[:90]}"; {resumed + ", " if resumed else ""}'
                 f'in its log: {logged}, in the '
                 f'notes: {noted}; run ended with code {code}, '
                 + ('done' if done else 'not done') + (', scored' if scored else '')
                 + (f'; {verdict[:160]}' if verdict and code != 0 else ''))


def _restart_probe(name: str):
    def run(tmp_path: Path) -> Outcome:
        return _restart_outcome(tmp_path, name)
    run.__name__ = f'restart_{name}'
    return run


for _name in KILL_ORDER:
    probe('processes', f'sigkill-{_name}-restarted',
          f'{_name} SIGKILLed mid-run under the bringup is restarted (printed, in its log '
          'and the notes) and the run completes its path (exit 1 only for the steps the bag '
          'lost while the recorder restarted: a gap fails the run)', processes=True,
          shares='kill-each')(
              _restart_probe(_name))


@probe('processes', 'sigkill-controller-and-estimator-together',
       'the controller and the estimator SIGKILLed at once mid-run under the bringup '
       '(the latched J goes with its writer): both restarted, the estimator takes its '
       'saved model back, no step holds for want of a Jacobian, the run completes with 0',
       processes=True)
def kill_controller_and_estimator(tmp_path: Path) -> Outcome:
    from continuum_control.analysis import runs

    out = tmp_path / 'out'
    b = Bringup(out, ['--path', 'circle', '--max-steps', '1500'])
    try:
        if not b.wait_for('running', 120):
            return check(False, 'the graph did not come up: ' + b.text[-300:])
        if not _wait_step(out, 300, 120):
            return check(False, 'no progress to step 300: ' + b.text[-300:])
        pids = b.node_pids()
        both = ('controller', 'jacobian_estimator')
        if not all(n in pids for n in both):
            return check(False, f'not found running: {sorted(pids)}')
        for n in both:
            os.kill(pids[n], signal.SIGKILL)
        code = b.finish(400)
        text = b.text
    finally:
        b.kill()
    bag = _run_dir(out)
    logs = bag / 'logs' / 'jacobian_estimator.log' if bag else None
    resumed = bool(logs and logs.exists() and 'resuming with the model of step'
                   in logs.read_text(errors='replace'))
    counts: dict = {}
    if bag is not None:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            counts = runs.load_run(bag, warn=False).score.status_counts
    no_j = int(counts.get('HELD_NO_JACOBIAN', 0))
    restarted = all(f'{n} exited with code -9' in text for n in both)
    ok = code == 0 and restarted and resumed and no_j == 0 and 'circle: done' in text
    return check(ok, f'both restarted: {restarted}; estimator resumed its model: {resumed}; '
                 f'HELD_NO_JACOBIAN steps {no_j}; run ended with code {code}')


def _check_continued_bag(bag: Path) -> str:
    """
    Check the bag of a run whose recorder was restarted once.

    Return '' when it is one bag of two valid MCAP files (three when the bringup restarted a
    silent recorder again) that its metadata lists with their counts; else what is wrong.
    """
    from continuum_control.bag import reader
    from mcap.reader import make_reader

    files = sorted((f.name for f in bag.glob('*.mcap')),
                   key=lambda n: int(n.rsplit('_', 1)[-1].split('.')[0]) if
                   n.rsplit('_', 1)[-1].split('.')[0].isdigit() else -1)
    # two files; a third when the bringup restarted a recorder that heard nothing again
    want = [f'{bag.name}_{i}.mcap' for i in range(max(2, min(len(files), 3)))]
    if files != want:
        return f'files {files}, expected {want}'
    counts = []
    for name in files:
        with open(bag / name, 'rb') as f:
            data = f.read()
        if data[:8] != b'\x89MCAP0\r\n' or data[-8:] != b'\x89MCAP0\r\n':
            return f'{name} is not a complete MCAP file'
        with open(bag / name, 'rb') as f:
            counts.append(sum(1 for _ in make_reader(f).iter_messages()))
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    listed = [f['path'] for f in info['files']]
    if info['relative_file_paths'] != want or listed != want:
        return f'metadata lists {info["relative_file_paths"]} / {listed}'
    per_file = [f['message_count'] for f in info['files']]
    if per_file != counts or info['message_count'] != sum(counts):
        return f'metadata counts {per_file} (total {info["message_count"]}), files hold {counts}'
    summed = sum(t['message_count'] for t in info['topics_with_message_count'])
    if summed != sum(counts):
        return f'topic counts sum to {summed}, files hold {sum(counts)}'
    loaded = reader.load(bag, warn=False)
    if sum(loaded.counts.values()) != sum(counts):
        return f'the reader loads {sum(loaded.counts.values())} of {sum(counts)} messages'
    return ''


@probe('processes', 'recorder-restart-continues-the-bag',
       'a recorder restarted mid-run writes <run>_1.mcap beside <run>_0.mcap: both valid '
       'MCAP, metadata.yaml lists both with counts summed, read back as one bag',
       processes=True, shares='kill-each')
def recorder_restart_bag(tmp_path: Path) -> Outcome:
    res = _kill_each_node_run(tmp_path)
    if res['error']:
        return check(False, res['error'])
    problem = res.get('bagcheck', 'no bag')
    return check(not problem, problem or 'two files, one bag: metadata lists both, counts '
                 'summed, the reader loads every message')


@probe('processes', 'no-traceback-through-kills-and-restarts',
       'the kill-each run (every node SIGKILLed once, one SIGINTed, all restarted, then the '
       'end): no traceback and no "Exception ignored" in the bringup\'s output or any '
       "node's log (a take interrupted at shutdown is a shutdown, not a crash)",
       processes=True, shares='kill-each')
def no_traceback_through_kills(tmp_path: Path) -> Outcome:
    res = _kill_each_node_run(tmp_path)
    if res['error']:
        return check(False, res['error'])
    found = []
    for name, text in [('bringup', res.get('text', '')), *sorted(res.get('logs', {}).items())]:
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if 'Traceback (most recent call last)' in line or 'Exception ignored' in line:
                tail = next((ln for ln in lines[i + 1:i + 40]
                             if ln and not ln.startswith((' ', '\t'))), '')
                found.append(f'{name}: {line.strip()[:40]} ... {tail.strip()[:120]}')
    return check(not found and bool(res.get('logs')),
                 f'{len(found)} in {len(res.get("logs", {}))} logs and the bringup\'s output'
                 + (': ' + '; '.join(found[:3]) if found else ''))


def _stop_recorder_mid_run(b: 'Bringup', out: Path) -> tuple[int, int] | str:
    """
    SIGSTOP the recorder of ``b``'s run once the graph made 200 steps.

    Returns (its pid, the last step the bag had then), or what went wrong.
    """
    if not b.wait_for('running', 120) or not _wait_step(out, 200, 90):
        return 'the graph did not come up: ' + b.text[-300:]
    pid = b.node_pids().get('recorder')
    if pid is None:
        return 'no recorder found running'
    at = _last_step(out)
    os.kill(pid, signal.SIGSTOP)
    return pid, at


@probe('processes', 'deaf-recorder-restarted',
       'a recorder that records nothing while the graph goes on (here: SIGSTOPped '
       'mid-run) is noticed by the bringup (its newest file stops growing for 15 s while '
       'the steps advance), stopped and restarted into its next file; the new file holds '
       'the steps after it, and the run completes its path and fails with exit 1 naming the '
       'steps the bag lost', processes=True)
def deaf_recorder_restarted(tmp_path: Path) -> Outcome:
    out = tmp_path / 'out'
    b = Bringup(out, ['--path', 'circle', '--max-steps', '6000'])
    try:
        stopped = _stop_recorder_mid_run(b, out)
        if isinstance(stopped, str):
            return check(False, stopped)
        pid, at = stopped
        noticed = _wait(lambda: 'wrote nothing' in b.text, 120)
        code = b.finish(300)
    finally:
        b.kill()
    text = b.text
    line = next((ln for ln in text.splitlines() if 'wrote nothing' in ln), '')
    restarted = 'recorder exited with code' in text and 'restarted (1 of' in text
    bag = _run_dir(out)
    rejoined = bag is not None and _rejoined(out, 'recorder', at)
    # the steps it did not record are lost: the run completes, and fails for that
    lost = code == 1 and LOST_DONE in text
    ok = noticed and restarted and lost and rejoined
    return check(ok, f'"{line.strip()[:110] or "not noticed"}"; restarted: {restarted}; '
                 f'its next file has the later steps: {rejoined}; run ended with code {code}')


# --------------------------------------------------------------------------------------
# a bag that cannot be written: a full disk (simulated: no small file system here)
# --------------------------------------------------------------------------------------

class FakeDisk:
    """
    ``os.pwrite`` of a disk with ``capacity`` bytes per file.

    A write past it writes what fits and raises ENOSPC (as a full file system does). Patch it in
    with :meth:`install`; :meth:`remove` puts the real one back.
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.real = os.pwrite
        self.failures = 0

    def pwrite(self, fd, data, offset):
        room = self.capacity - offset
        if len(data) > room:
            if room > 0:
                self.real(fd, bytes(data[:room]), offset)
            self.failures += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self.real(fd, data, offset)

    def install(self) -> 'FakeDisk':
        os.pwrite = self.pwrite
        return self

    def remove(self) -> None:
        os.pwrite = self.real


def _string_messages(n: int):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    return [serialize_message(String(data=f'message {i} ' + 'x' * 200)) for i in range(n)]


@probe('processes', 'stalled-recorder-fails-the-run',
       'a recorder stopped for a few seconds mid-run (SIGSTOP, shorter than the deaf-recorder '
       "watch) falls behind its publishers' queues: the bag lost those steps, and the run "
       'completes its path and fails with exit 1 naming the steps the bag is missing',
       processes=True)
def stalled_recorder_fails_the_run(tmp_path: Path) -> Outcome:
    out = tmp_path / 'out'
    b = Bringup(out, ['--path', 'circle', '--max-steps', '3000'])
    try:
        stopped = _stop_recorder_mid_run(b, out)
        if isinstance(stopped, str):
            return check(False, stopped)
        pid, at = stopped
        # the graph goes on without it: wait (however slow the machine) until it made more
        # steps than the publishers keep for a late reader (keep last 100), then let it go
        moved = _wait(lambda: _graph_step(b) > at + 400, 60, 0.2)
        os.kill(pid, signal.SIGCONT)
        code = b.finish(300)
    finally:
        b.kill()
    text = b.text
    line = next((ln for ln in text.splitlines() if LOST_DONE in ln), '')
    missing = 'missing steps the plant published' in line or 'DDS reported lost' in line
    ok = moved and code == 1 and bool(line) and missing and 'wrote nothing' not in text
    return check(ok, f'the graph went on while the recorder was stopped: {moved}; '
                 f'"{line.strip()[:160] or "not failed for lost messages"}"; '
                 f'run ended with code {code}')


def _graph_step(b: 'Bringup') -> int:
    """Return the newest step the bringup's progress line shows (-1: none yet)."""
    steps = re.findall(r'step (\d+)/\d+', b.text)
    return int(steps[-1]) if steps else -1


@probe('processes', 'enospc-fails-the-sink-keeps-the-bag',
       'the bag writer on a disk that fills up (ENOSPC mid-write) raises a write error '
       'naming the file and the errno, refuses further writes, and the bag reads back '
       'every message committed before')
def enospc_sink(tmp_path: Path) -> Outcome:
    from continuum_control.bag import BagError, BagSink, reader
    from continuum_control.bag.writer import BagWriteError

    disk = FakeDisk(40_000)
    msgs = _string_messages(2000)
    sink = BagSink(tmp_path / 'bag', compression='none', flush_period=1.0, fsync=False)
    sink.add_topic('/a', 'std_msgs/msg/String', [])
    committed, error = 0, None
    disk.install()
    try:
        for i, m in enumerate(msgs):
            try:
                sink.write('/a', m, 1_000 + i)
                if i % 20 == 19:
                    sink.flush()
                    committed = i + 1
            except BagError as e:
                error = e
                break
        try:
            sink.write('/a', msgs[0], 10**6)
            refused = False
        except BagWriteError:
            refused = True
        sink.close()
    finally:
        disk.remove()
    if error is None:
        return check(False, 'the writer never reported the full disk')
    bag = reader.load(tmp_path / 'bag', warn=False)
    got = bag.counts.get('/a', 0)
    ok = (isinstance(error, BagWriteError) and 'No space left' in str(error)
          and refused and got == committed and committed > 0)
    return check(ok, f'{type(error).__name__}: {str(error)[-60:]}; later writes refused: '
                 f'{refused}; bag reads {got} messages, {committed} were committed')


SITECUSTOMIZE = """
import os, sys
cap = int(os.environ.get('CC_FAKE_DISK_BYTES') or 0)
if cap and os.path.basename(sys.argv[0] or '') == 'recorder':
    import errno
    real = os.pwrite
    def pwrite(fd, data, offset, _real=real):
        room = cap - offset
        if len(data) > room:
            if room > 0:
                _real(fd, bytes(data[:room]), offset)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return _real(fd, data, offset)
    os.pwrite = pwrite
"""


@probe('processes', 'enospc-fails-the-run',
       "the recorder's disk fills up mid-run: the recorder exits 3 with the reason, the "
       'bringup stops the run, prints it and exits 1; the bag reads back up to the '
       'failure', processes=True)
def enospc_run(tmp_path: Path) -> Outcome:
    from continuum_control.bag import reader

    inject = tmp_path / 'inject'
    inject.mkdir()
    (inject / 'sitecustomize.py').write_text(SITECUSTOMIZE)
    env = _env(CC_FAKE_DISK_BYTES='150000')
    env['PYTHONPATH'] = f'{inject}{os.pathsep}{env["PYTHONPATH"]}'
    out = tmp_path / 'out'
    b = Bringup(out, ['--path', 'circle', '--max-steps', '5000'], env)
    try:
        code = b.finish(180)
    finally:
        b.kill()
    text = b.text
    why = next((ln for ln in text.splitlines() if 'recorder exited with code' in ln), '')
    bag = _run_dir(out)
    try:
        got = sum(reader.load(bag, warn=False).counts.values()) if bag else 0
    except Exception as e:  # noqa: BLE001 - an unreadable bag is what this probe looks for
        got, why = 0, why + f' (bag unreadable: {e})'
    ok = (code == 1 and 'recorder exited with code 3' in why and 'No space left' in text
          and got > 0 and 'FAILED' not in why and 'circle: done' not in text)
    return check(ok, f'bringup exit {code}; "{why.strip()[:110]}"; '
                 f'"No space left" printed: {"No space left" in text}; bag reads {got} msgs')


# --------------------------------------------------------------------------------------
# a flood on one topic from another process
# --------------------------------------------------------------------------------------

FLOODER = """
import sys, time
import rclpy
from geometry_msgs.msg import PointStamped
from continuum_control.nodes.common import table_publisher
rate, seconds = float(sys.argv[1]), float(sys.argv[2])
rclpy.init()
node = rclpy.create_node('flooder')
pub = table_publisher(node, 'tip')
deadline = time.monotonic() + 30
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    time.sleep(0.01)
print('matched', flush=True)
msg = PointStamped()
msg.header.frame_id = 'flood'
sent, t0 = 0, time.monotonic()
while time.monotonic() - t0 < seconds:
    due = int((time.monotonic() - t0) * rate)
    while sent < due:
        msg.point.x = float(sent)
        pub.publish(msg)
        sent += 1
    time.sleep(0.0005)
time.sleep(0.5)
print('sent', sent, flush=True)
"""


@probe('processes', 'flood-on-tip-loses-no-other-message',
       'another process floods tip at 5000 msgs/s while tip and joint_states carry real '
       'messages: the bag has every real message of both, or the recorder counts exactly '
       'what it lost (metadata custom_data recorder_lost)', processes=True, ros=True)
def flood_tip(tmp_path: Path) -> Outcome:
    from continuum_control.bag import iter_raw
    from continuum_control.nodes.common import stamp_from_step, table_publisher
    from continuum_control.nodes.protocol import joint_state_msg
    from continuum_control.nodes.recorder_node import RecorderNode
    from geometry_msgs.msg import PointStamped
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message

    LOST_KEY = 'recorder_lost'  # noqa: N806 - the key of nodes/recorder_node.py

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    flood = None
    n_real = 600
    try:
        pub_node = Node('plant', context=ctx)
        tip = table_publisher(pub_node, 'tip')
        js = table_publisher(pub_node, 'joint_states')
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter('output_dir', value=str(tmp_path)), Parameter('run_name', value='fl'),
            Parameter('flush_period', value=0.2), Parameter('fsync', value=False),
            Parameter('topics', value=['tip', 'joint_states'])])
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(pub_node)
        ex.add_node(rec)

        def spin_until(cond, timeout):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and not cond():
                ex.spin_once(timeout_sec=0.01)
            return cond()

        flood = subprocess.Popen([sys.executable, '-c', FLOODER, '5000', '4'], cwd=ROOT,
                                 env=_env(), stdout=subprocess.PIPE, text=True)
        if not spin_until(lambda: tip.get_subscription_count() >= 1
                          and js.get_subscription_count() >= 1, 20):
            return check(False, 'the recorder did not match the publishers')
        if flood.stdout.readline().strip() != 'matched':
            return check(False, 'the flooder did not start')
        # the real messages, at about 150 steps/s, while the flood runs
        t0 = time.monotonic()
        for k in range(n_real):
            st = stamp_from_step(k, 100.0)
            m = PointStamped()
            m.header.stamp, m.header.frame_id = st, 'task'
            tip.publish(m)
            js.publish(joint_state_msg(st, [0.0] * 3, [0.0] * 3, [1.0] * 3))
            spin_until(lambda: time.monotonic() - t0 >= (k + 1) / 150.0, 1.0)
        flood_out, _ = flood.communicate(timeout=60)
        n_flood = int(flood_out.split()[-1])
        spin_until(lambda: rec.stats.get('/tip', 0) >= n_real + n_flood, 10.0)
        lost = dict(getattr(rec, 'lost', {}))
        ex.shutdown(timeout_sec=1.0)
        rec.destroy_node()
        pub_node.destroy_node()
    finally:
        if flood is not None and flood.poll() is None:
            flood.kill()
        rclpy.try_shutdown(context=ctx)
    real = flooded = n_js = 0
    for m in iter_raw(tmp_path / 'fl', ['tip', 'joint_states']):
        if m.topic == '/joint_states':
            n_js += 1
        elif deserialize_message(m.data, PointStamped).header.frame_id == 'task':
            real += 1
        else:
            flooded += 1
    info = yaml.safe_load((tmp_path / 'fl' / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    noted = yaml.safe_load((info.get('custom_data') or {}).get(LOST_KEY) or '{}') or {}
    missing_tip = n_real + n_flood - real - flooded
    counted = int(noted.get('/tip', 0))
    exact = missing_tip == counted == int(lost.get('/tip', 0))
    # every real message kept: the count of what was lost may fall short of the flood's
    # missing ones (under load the flooding writer drops some itself, which no reader
    # can see), never above it, and the bag's metadata says what the recorder counted
    kept = real == n_real and counted == int(lost.get('/tip', 0)) and counted <= missing_tip
    ok = n_js == n_real and (kept or exact)
    return check(ok, f'{n_flood} flood + {n_real} real on tip: bag has {real} real, '
                 f'{flooded} flood, {n_js}/{n_real} joint_states; recorder counts '
                 f'{noted.get("/tip", 0)} lost on tip (missing {missing_tip})')
