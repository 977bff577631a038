"""Fault probes of the ``processes`` area (issue #9 item 3, and the recorder's share of
item 4): a bringup killed outright leaves no node behind; a node killed under the bringup
is restarted and rejoins; a restarted recorder continues the same bag; a flood on one
topic costs the bag no other message (or the recorder counts what it lost); a bag that
cannot be written fails the run, and what was written stays readable."""
from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml

from faults import Outcome, check, probe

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


def _start_time(pid: int) -> str | None:
    try:
        data = Path(f'/proc/{pid}/stat').read_bytes()
    except OSError:
        return None
    rest = data[data.rfind(b')') + 2:].split()
    if rest[0] == b'Z':
        return None
    return rest[19].decode()


def _processes_using(text: str) -> dict[int, str]:
    """Live processes whose command line mentions ``text``: PID -> start time."""
    out = {}
    for d in Path('/proc').iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / 'cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if text in cmd:
            start = _start_time(int(d.name))
            if start is not None:
                out[int(d.name)] = start
    return out


def _alive(pids: dict[int, str]) -> dict[int, str]:
    """The processes of ``pids`` (PID -> start time) still running (same start time)."""
    return {p: s for p, s in pids.items() if _start_time(p) == s}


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
        """Node name -> PID of the process running it (the deepest process whose command
        line names the run's params file and ends the node's command)."""
        out: dict[str, int] = {}
        for pid in _processes_using(str(self.out)):
            try:
                argv = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
            except OSError:
                continue
            words = [a.decode(errors='replace') for a in argv if a]
            for n in NODES:
                if any(w.endswith('/' + n) or w == n or w.endswith(f'.{n}_node')
                       or w.endswith('.recorder_node') and n == 'recorder' for w in words):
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
#: covers nodes that are the bringup's children and nodes under a wrapper.
FAKE_ROS2 = '''#!{python}
import os, subprocess, sys
pkg, name, args = sys.argv[2], sys.argv[3], sys.argv[4:]
exe = os.path.join(sys.prefix, 'lib', pkg, name)
cmd = [exe, *args] if os.access(exe, os.X_OK) else [sys.executable, '-m',
       'continuum_control.nodes.' + (name if name.endswith('_node') else name + '_node'),
       *args]
if name in ('plant', 'recorder'):
    os.execv(cmd[0], cmd)
sys.exit(subprocess.call(cmd))
'''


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
