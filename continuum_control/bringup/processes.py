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
The node processes: the command that starts a node as ``ros2 run`` would.

One node's process (its own process group and log; held, released, stopped), starting and stopping
every node of a run, and a run's processes started before it runs (:func:`prepare_run`).
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time
from typing import Any, Mapping, Sequence

from continuum_control.bringup.config import ESTIMATOR_STATE, write_run_dir
from continuum_control.bringup.graph import MODULES, PACKAGE, START_ORDER, STOP_ORDER
from continuum_control.core import identity
from continuum_control.core.params import Config
from continuum_control.executables import find_executable, package_prefix


class BringupError(RuntimeError):
    """A run that could not start or finish (the message says which node and why)."""


def node_command(name: str, params_file: Path, launcher: str = 'auto', namespace: str = ''
                 ) -> list[str]:
    """
    Return the command that starts executable ``name`` as ``ros2 run`` would.

    ``launcher``: auto (ros2 if on PATH, else the installed executable, else python -m),
    ros2, exe or module; ``namespace``: the node's namespace (``-r __ns:=NS``).
    """
    ros_args = ['--ros-args', '--params-file', str(params_file)]
    if namespace:
        ros_args += ['-r', f'__ns:={namespace}']
    if launcher in ('auto', 'ros2'):
        ros2 = shutil.which('ros2')
        if ros2:
            return [ros2, 'run', PACKAGE, name, *ros_args]
        if launcher == 'ros2':
            raise BringupError('--launcher ros2: no ros2 executable on PATH')
    if launcher in ('auto', 'exe'):
        exe = find_executable(name)
        if exe:
            return [exe, *ros_args]
        if launcher == 'exe':
            where = [p for p in (package_prefix(), sys.prefix) if p]
            raise BringupError(f'--launcher exe: no executable {name} in '
                               + ' or '.join(str(Path(p) / 'lib' / PACKAGE) for p in where))
    return [sys.executable, '-m', MODULES[name], *ros_args]


@dataclass
class NodeProcess:
    """One node's process (its own process group) and its log file."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    log_file: Any = None
    #: started held (``nodes.run.HOLD_ENV``): it waits for :meth:`release`
    held: bool = False
    #: monotonic time of the stop signal (:meth:`interrupt`), None before
    interrupted: float | None = None

    @property
    def alive(self) -> bool:
        return self.popen.poll() is None

    def release(self) -> None:
        """Let a held node go on (``go`` on its stdin): ``rclpy.init``, its node."""
        if not self.held:
            return
        self.held = False
        try:
            self.popen.stdin.write(b'go\n')
            self.popen.stdin.close()
        except (OSError, ValueError, AttributeError):
            pass   # it died meanwhile: the supervision sees it

    def interrupt(self) -> None:
        """Send the stop signal (SIGINT, and SIGCONT for a stopped node) without waiting."""
        if self.interrupted is None and self.alive:
            self.interrupted = time.monotonic()
            self._signal(signal.SIGINT)
            self._signal(signal.SIGCONT)  # a stopped (SIGSTOP) node must see it too

    def _signal(self, sig: int) -> None:
        try:
            os.killpg(self.popen.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def stop(self, grace: float = 10.0, term_grace: float = 3.0) -> int | None:
        """
        SIGINT, wait ``grace`` [s]; SIGTERM, wait ``term_grace``; SIGKILL.

        Returns the exit code. The whole process group is signalled (``ros2 run`` and its child). A
        node still held (never released: not in the graph, nothing to finalise) is killed.
        """
        if self.held and self.alive:
            self._signal(signal.SIGKILL)
            try:
                self.popen.wait(5.0)
            except subprocess.TimeoutExpired:
                pass
        if self.alive:
            self.interrupt()
            grace = max(0.0, grace - (time.monotonic() - (self.interrupted or 0.0))) \
                if self.interrupted is not None else grace
            try:
                self.popen.wait(grace)
            except subprocess.TimeoutExpired:
                self._signal(signal.SIGTERM)
                try:
                    self.popen.wait(term_grace)
                except subprocess.TimeoutExpired:
                    self._signal(signal.SIGKILL)
                    self.popen.wait(5.0)
        # whatever the leader did, nothing of its group may outlive it
        self._signal(signal.SIGKILL)
        if self.popen.stdin is not None:
            try:
                self.popen.stdin.close()
            except OSError:
                pass
        if self.log_file is not None:
            self.log_file.close()
            self.log_file = None
        return self.popen.returncode

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors='replace').splitlines()
        except OSError:
            return ''
        return '\n'.join(text[-lines:])


#: ``prctl`` option: the signal the kernel sends a process when its parent dies
PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int):
    """
    Return a ``preexec_fn``: the child gets SIGTERM when this (the parent) process dies.

    Even by SIGKILL (Linux ``PR_SET_PDEATHSIG``; elsewhere nothing: the node's own supervisor watch
    still stops it). A parent already gone before the call ends the child.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        libc = None

    def preexec() -> None:
        if libc is not None and sys.platform.startswith('linux'):
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)
    return preexec


def start_process(name: str, params_file: Path, log_dir: Path, launcher: str,
                  env: Mapping[str, str], extra_args: Sequence[str] = (),
                  restart: int = 0, namespace: str = '', hold: bool = False
                  ) -> NodeProcess:
    """
    Start one node in its own session (process group), output to its log file.

    The node does not outlive this process: the kernel signals it when we die
    (``PR_SET_PDEATHSIG``), and the node itself watches us (``SUPERVISOR_ENV`` in its
    environment, see :class:`continuum_control.nodes.run.SupervisorWatch`), which also
    covers a node under a wrapper (``ros2 run``). ``extra_args``: more ``--ros-args``
    (e.g. ``-p name:=value``); ``restart`` > 0: a restart, appended to the same log;
    ``namespace``: the node's ROS namespace ('' = the root); ``hold``: the process
    imports its modules, then waits for :meth:`NodeProcess.release` before it joins the
    graph (``nodes.run.HOLD_ENV``).
    """
    # start-up cost: rclpy (nodes.run) only when nodes start
    from continuum_control.nodes.run import HOLD_ENV, SUPERVISOR_ENV, supervisor_token

    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f'{name}.log'
    log_file = open(log_path, 'a' if restart else 'w', encoding='utf-8')
    cmd = node_command(name, params_file, launcher, namespace) + list(extra_args)
    if restart:
        log_file.write(f'\n[bringup] restart {restart} of {name} at '
                       f'{time.strftime("%H:%M:%S")}\n')
    log_file.write('$ ' + ' '.join(cmd) + '\n')
    log_file.flush()
    child_env = dict(env)
    child_env[SUPERVISOR_ENV] = supervisor_token()
    child_env.pop(HOLD_ENV, None)
    if hold:
        child_env[HOLD_ENV] = '1'
    popen = subprocess.Popen(cmd, stdin=subprocess.PIPE if hold else subprocess.DEVNULL,
                             stdout=log_file, stderr=subprocess.STDOUT, env=child_env,
                             start_new_session=True,
                             preexec_fn=_die_with_parent(os.getpid()))
    return NodeProcess(name, popen, log_path, log_file, held=hold)


def stop_all(procs: Mapping[str, NodeProcess]) -> None:
    """
    Stop every process, the plant first (the others with it), the recorder last; never raises.

    Ctrl-C / SIGTERM are held back meanwhile (a second Ctrl-C must not leave processes behind).
    """
    held = {}
    for s in (signal.SIGINT, signal.SIGTERM):
        try:
            held[s] = signal.signal(s, signal.SIG_IGN)
        except ValueError:  # not the main thread
            pass
    try:
        # the nodes but the recorder at once (in STOP_ORDER), then the recorder (it records
        # to the end and finalises the bag); a held (not released) node the same way
        first = [n for n in STOP_ORDER if n != 'recorder' and n in procs]
        for name in first:
            try:
                procs[name].interrupt()
            except Exception:  # stop() below tries again
                pass
        for name in [*first, *(n for n in STOP_ORDER if n == 'recorder' and n in procs)]:
            try:
                procs[name].stop(grace=15.0 if name == 'recorder' else 8.0)
            except Exception as e:  # keep stopping the others
                print(f'[bringup] stopping {name}: {type(e).__name__}: {e}', file=sys.stderr)
    finally:
        for s, h in held.items():
            signal.signal(s, h)


@dataclass
class PreparedRun:
    """
    A run's directory, params file and processes.

    Started (held or not) but not yet in the graph (:func:`prepare_run`).
    """

    name: str
    run_id: str
    run_dir: Path
    params_file: Path
    log_dir: Path
    state_file: Path
    extra: dict[str, list[str]]
    procs: dict[str, NodeProcess]

    def release(self) -> None:
        for p in self.procs.values():
            p.release()

    def discard(self) -> None:
        """Stop its processes (a run that is not going to run)."""
        stop_all(self.procs)


def prepare_run(cfg: Config, out: Path, run_name: str, *, record: bool, launcher: str,
                env: Mapping[str, str], namespace: str = '', hold: bool = False
                ) -> PreparedRun:
    """
    Write the run's params file and start every process of the run at once.

    ``hold``: each imports its modules, then waits for :meth:`PreparedRun.release` (the bringup
    starts the next run this way while the previous one ends).
    """
    run_id = f'{run_name}-{identity.new_token()[:8]}'
    run_dir, params_file, log_dir, state_file = write_run_dir(cfg, out, run_name, run_id,
                                                              record=record)
    extra = {'plant': ['-p', f'state_file:={state_file}'],
             'jacobian_estimator': ['-p', 'state_file:='
                                    f'{state_file.with_name(ESTIMATOR_STATE)}']}
    prep = PreparedRun(run_name, run_id, run_dir, params_file, log_dir, state_file, extra, {})
    try:
        # every process at once: the plant's start gate holds measurement 0 until every
        # (publisher, topic, subscriber) pair is matched, so the recorder has step 0
        for name in START_ORDER:
            if name == 'recorder' and not record:
                continue
            prep.procs[name] = start_process(name, params_file, log_dir, launcher, env,
                                             extra.get(name, ()), namespace=namespace,
                                             hold=hold)
    except BaseException:
        prep.discard()
        raise
    return prep
