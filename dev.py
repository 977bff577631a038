#!/usr/bin/env python3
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
One entry point that sets itself up: ``python3 dev.py run`` and ``python3 dev.py test``.

On first use it creates ``.venv`` next to this file, installs the pinned dependencies
from ``requirements.lock`` and this package (editable). Later calls check a stamp (a hash
of the lock file, ``setup.py`` and the executables table) and do nothing extra while it matches.

    python3 dev.py run [bringup options]   the main job: the node graph on the paper's
                                           three paths, recorded to bags/, scored
    python3 dev.py test [pytest options]   the test suite, on every core (pytest-xdist:
                                           -n auto --dist loadgroup; -n 0 or
                                           CC_TEST_WORKERS=1: in one process)
    python3 dev.py loop [options]          the closed loop in one process (quick look)
    python3 dev.py exec CMD [ARGS]         any command of the venv: the package's
                                           executables (bringup, analyze, report, replay,
                                           topic, viewer, robot_sim, the nodes), python
                                           (e.g. python benchmarks/bench_qp.py), pytest

A signal to dev.py (SIGTERM, SIGHUP; Ctrl-C reaches the command by the terminal) is passed
to the command it runs, and dev.py exits with the command's code.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time
import venv

ROOT = Path(__file__).resolve().parent
VENV = Path(os.environ.get('CC_VENV', ROOT / '.venv'))
STAMP = VENV / '.continuum_control-stamp'
BIN = VENV / ('Scripts' if os.name == 'nt' else 'bin')
PY = BIN / 'python'


def _want_stamp() -> str:
    h = hashlib.sha256()
    for name in ('requirements.lock', 'setup.py', 'setup.cfg',
                 'continuum_control/executables.py'):
        h.update((ROOT / name).read_bytes())
    return h.hexdigest()


def ensure_env() -> None:
    """Create the venv and install pinned dependencies unless the stamp says it is current."""
    want = _want_stamp()
    if STAMP.exists() and STAMP.read_text().strip() == want and PY.exists():
        return
    if not (3, 11) <= sys.version_info[:2] <= (3, 12):
        sys.exit(f'continuum_control needs Python 3.11 or 3.12 (the versions the ros-jazzy '
                 f'wheels of rclpy are built for, and numpy 2.4 needs 3.11+); this is '
                 f'{sys.version.split()[0]}. Run dev.py with python3.11 or python3.12.')
    if not PY.exists():
        print(f'[dev] creating virtual environment {VENV}', flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    pip = [str(PY), '-m', 'pip', '--disable-pip-version-check', 'install', '-q']
    print('[dev] installing pinned dependencies (requirements.lock); first time only', flush=True)
    subprocess.run(pip + ['-r', str(ROOT / 'requirements.lock')], check=True)
    subprocess.run(pip + ['--no-deps', '--no-build-isolation', '-e', str(ROOT)], check=True)
    STAMP.write_text(want + '\n')
    print('[dev] environment ready', flush=True)


def _run(argv: list[str]) -> int:
    env = dict(os.environ)
    # the package's executables live where `ros2 run` looks: <prefix>/lib/continuum_control
    libexec = VENV / 'lib' / 'continuum_control'
    env['PATH'] = os.pathsep.join([str(libexec), str(BIN), env.get('PATH', '')])
    # this checkout's package first, whatever checkout the venv's editable install names
    # (several clones or worktrees may share one venv through CC_VENV): every process
    # started from here, the nodes included, imports the code beside this file
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), *filter(None, [env.get('PYTHONPATH')])])
    env.setdefault('PYTHONUNBUFFERED', '1')
    if shutil.which(argv[0], path=env['PATH']) is None and not Path(argv[0]).is_file():
        print(f'dev.py exec: no command {argv[0]!r} in the venv or on PATH (see python3 '
              'dev.py --help)', file=sys.stderr)
        return 127
    child = subprocess.Popen(argv, cwd=ROOT, env=env)

    def forward(signum, _frame):   # the command ends as it would on its own signal
        if child.poll() is None:
            child.send_signal(signum)

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, forward)
    while True:
        try:
            code = child.wait()
            break
        except KeyboardInterrupt:   # the terminal's Ctrl-C went to the command too
            continue
    return 128 - code if code < 0 else code


def _parallel(args: list[str]) -> list[str]:
    """
    Return the pytest-xdist options ``dev.py test`` adds: every core, shared runs kept together.

    None when the arguments choose the workers themselves (``-n``, ``--numprocesses``,
    ``-p no:xdist``), ask for a debugger, or ``CC_TEST_WORKERS`` says how many (1: none).
    """
    joined = ' '.join(args)
    if any(a in ('-n', '--pdb', '--trace') or a.startswith(('-n', '--numprocesses'))
           for a in args) or 'no:xdist' in joined:
        return []
    workers = os.environ.get('CC_TEST_WORKERS', '').strip() or 'auto'
    if workers == '1':
        return []
    return ['-n', workers, '--dist', 'loadgroup']


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ('-h', '--help', 'help'):
        print(__doc__.strip())
        return 0
    cmd, rest = argv[0], argv[1:]
    ensure_env()
    if cmd == 'run':
        t0 = time.monotonic()
        code = _run([str(PY), '-m', 'continuum_control.bringup', *rest])
        if not any(a in ('-h', '--help') for a in rest):
            print(f'[dev] run took {time.monotonic() - t0:.1f} s (exit {code})', flush=True)
        return code
    if cmd == 'test':
        return _run([str(PY), '-m', 'pytest', *_parallel(rest), *rest])
    if cmd == 'loop':
        return _run([str(PY), '-m', 'continuum_control.cli.loop', *rest])
    if cmd == 'exec':
        if not rest or rest[0] in ('-h', '--help'):
            print(__doc__.strip())
            return 0 if rest else 2
        return _run(rest)
    print(f'unknown command {cmd!r}: one of run, test, loop, exec (python3 dev.py --help)',
          file=sys.stderr)
    return 2


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
