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
dev.py, the README's entry point.

One line and a code for a wrong argument (never a traceback), every command in its --help, a signal
passed to the command it runs.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEV = [sys.executable, str(ROOT / 'dev.py')]


def _dev(*args: str, timeout: float = 600.0) -> subprocess.CompletedProcess:
    return subprocess.run([*DEV, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_help_lists_every_command():
    out = _dev('--help').stdout
    for cmd in ('dev.py run', 'dev.py test', 'dev.py loop', 'dev.py exec'):
        assert cmd in out, out


@pytest.mark.parametrize('args, code, says', [
    (('exec',), 2, 'dev.py exec CMD'),
    (('exec', '--help'), 0, 'dev.py exec CMD'),
    (('exec', 'no_such_command_here'), 127, "no command 'no_such_command_here'"),
    (('tset',), 2, "unknown command 'tset': one of run, test, loop, exec"),
])
def test_a_wrong_argument_is_one_line_and_a_code(args, code, says):
    r = _dev(*args)
    assert r.returncode == code, (r.stdout, r.stderr)
    assert says in r.stdout + r.stderr
    assert 'Traceback' not in r.stdout + r.stderr


def test_sigterm_to_dev_py_ends_the_command_it_runs():
    """
    SIGTERM to ``dev.py exec CMD`` reaches CMD (it left a replay running before).

    CMD ends, dev.py exits with CMD's code (128 + 15).
    """
    script = ('import os, signal, sys, time\n'
              'print(os.getpid(), flush=True)\n'
              'time.sleep(120)\n')
    proc = subprocess.Popen([*DEV, 'exec', 'python', '-c', script], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        child = int(proc.stdout.readline())   # the venv's set-up check comes first
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 128 + signal.SIGTERM
        end = time.monotonic() + 30
        while time.monotonic() < end:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            pytest.fail(f'the command (pid {child}) still runs after dev.py ended')
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def _readme_commands() -> list[list[str]]:
    """
    Return the commands of the README's entry-point table.

    Each cut to the command itself (before its first placeholder or option) with ``--help``.
    """
    text = (ROOT / 'README.md').read_text()
    table = text.split('Other entry points', 1)[1].split('\n\n', 2)[1]
    out = []
    for row in table.splitlines():
        if not row.startswith('| `python3 dev.py'):
            continue
        words = []
        for w in row.split('`')[1].split():
            if w.startswith(('[', '--', '(')) or w.isupper() or w.endswith('...'):
                break
            words.append(w)
        out.append(words[2:] + ['--help'])
    return out


def test_every_entry_point_of_the_readme_runs_as_written():
    cmds = _readme_commands()
    assert len(cmds) >= 14 and ['exec', 'python', 'benchmarks/bench_hardware.py',
                                '--help'] in cmds, cmds
    for cmd in cmds:
        r = _dev(*cmd, timeout=300)
        said = r.stdout + r.stderr
        assert r.returncode == 0 and 'Traceback' not in said, (cmd, said[-2000:])
        assert 'usage' in said.lower() or 'dev.py' in said, (cmd, said[-500:])
