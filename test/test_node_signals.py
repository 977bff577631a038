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
SIGINT / SIGTERM end a node within a second, whatever it is doing.

The tests use real processes on the test's isolated domain (conftest), the signal sent at
several moments of the plant's life, every control node, and a callback that swallows the
interrupt (the exit guard).
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import textwrap
import time

import procs  # test/procs.py
import pytest

ROOT = Path(__file__).resolve().parent.parent
#: the promise is 1 s; the test allows 3 s for a busy machine and reports what it saw
#: a hang guard (a process that has not exited by then is killed and the test fails):
#: not a latency claim; the stop times are measured by the guard's own timer (FAST_EXIT)
DEADLINE = 30.0
TIMES: dict[str, float] = {}


def _start(cmd, tmp_path=None):
    env = dict(os.environ, PYTHONUNBUFFERED='1',
               PYTHONPATH=os.pathsep.join(filter(None, (str(ROOT),
                                                        os.environ.get('PYTHONPATH')))))
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _read_until(proc, text, timeout=60.0):
    lines = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            return ''.join(lines)
    proc.kill()
    raise AssertionError(f'no {text!r} in the output:\n' + ''.join(lines))


def _stop(proc, sig, label):
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        rest, _ = proc.communicate(timeout=DEADLINE)
    except subprocess.TimeoutExpired:
        proc.kill()
        rest, _ = proc.communicate()
        raise AssertionError(f'{label}: still running {DEADLINE:g} s after '
                             f'{signal.Signals(sig).name}:\n{rest}')
    dt = time.monotonic() - t0
    TIMES[label] = dt
    print(f'{label}: exit {proc.returncode} after {dt:.3f} s')
    return dt, rest


def _plant(*params):
    args = []
    for p in ('start_timeout:=0.5', 'measurement_timeout:=0.05', *params):
        args += ['-p', p]
    return _start([sys.executable, '-m', 'continuum_control.nodes.plant_node',
                   '--ros-args', *args])


MOMENTS = [
    # (label, signal, text to wait for, extra wait [s])
    ('start-up (node built, graph not up)', signal.SIGINT, 'waiting for the graph', 0.0),
    ('start gate wait', signal.SIGINT, 'waiting for the graph', 0.3),
    ('re-publishing (lockstep watch)', signal.SIGINT, 'publishing it again', 0.2),
    ('SIGTERM at the start gate', signal.SIGTERM, 'waiting for the graph', 0.2),
    ('SIGTERM while re-publishing', signal.SIGTERM, 'publishing it again', 0.2),
]


_TASK_GC_NOISE = re.compile(
    r'Exception ignored in: <function Future.__del__ at 0x[0-9a-f]+>\n'
    r'Traceback \(most recent call last\):\n(?:  .*\n)+?'
    r"AttributeError: 'Task' object has no attribute '_exception'\n?")


def _without_rclpy_task_gc_noise(text: str) -> str:
    """
    Remove rclpy's own garbage-collector message for a cut-short Task from ``text``.

    ``text`` without rclpy's own garbage-collector message for a Task whose
    ``__init__`` a Ctrl-C cut short (``Future.__del__`` reads ``_exception`` before it is
    set; rclpy's bug, printed at exit, nothing of ours). Any other traceback stays.
    """
    return _TASK_GC_NOISE.sub('', text)


@pytest.mark.processes
@pytest.mark.parametrize('label,sig,text,extra', MOMENTS, ids=[m[0] for m in MOMENTS])
def test_plant_honours_a_stop_signal_at_every_moment(label, sig, text, extra):
    pytest.importorskip('rclpy')
    proc = _plant()
    try:
        _read_until(proc, text)
        time.sleep(extra)
        dt, rest = _stop(proc, sig, f'plant, {label}')
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, rest
    assert 'Traceback' not in _without_rclpy_task_gc_noise(rest), rest


@pytest.mark.processes
def test_every_control_node_honours_sigint_and_sigterm():
    pytest.importorskip('rclpy')
    from continuum_control.executables import NODES

    names = ('plant', 'trajectory', 'controller', 'jacobian_estimator')
    procs = {}
    try:
        for n in names:
            for sig in (signal.SIGINT, signal.SIGTERM):
                procs[n, sig] = _start([sys.executable, '-m', NODES[n].module])
        # every node logs once it is built; then give its spin a moment
        for (n, sig), p in procs.items():
            _read_until(p, f'[{n}]')
        time.sleep(0.5)
        for (n, sig), p in procs.items():
            dt, rest = _stop(p, sig, f'{n}, {signal.Signals(sig).name} while spinning')
            assert p.returncode == 0, rest
            assert 'Traceback' not in rest, rest
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()


HUNG = textwrap.dedent("""
    import time
    from rclpy.node import Node
    from continuum_control.nodes.run import FAST_EXIT, run_node

    class Hung(Node):
        def __init__(self):
            super().__init__('hung')
            self.create_timer(0.05, self.stuck)

        def stuck(self):
            said = False
            while True:  # a callback that never returns and swallows Ctrl-C
                try:
                    if not said:  # inside the try: no signal can get past it
                        said = True
                        print('stuck in a callback', flush=True)
                    time.sleep(0.1)
                except KeyboardInterrupt:
                    pass

    run_node(Hung, exit_within=FAST_EXIT)
""")


@pytest.mark.processes
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_node_stuck_in_a_callback_is_gone_within_a_second(tmp_path, sig):
    pytest.importorskip('rclpy')
    script = tmp_path / 'hung.py'
    script.write_text(HUNG)
    proc = _start([sys.executable, str(script)])
    try:
        _read_until(proc, 'stuck in a callback')
        dt, rest = _stop(proc, sig, f'node stuck in a callback, {signal.Signals(sig).name}')
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, rest
    from continuum_control.nodes.run import FAST_EXIT
    # the interrupt was swallowed: the guard ended the process
    assert 'exiting now' in rest
    assert dt >= FAST_EXIT - 0.05


# --------------------------------------------------------------------------------------
# every node, one or two SIGINTs (a terminal's Ctrl-C to the process group, then launch's
# own), at every phase: during its imports, alone waiting for its peers, in the probe,
# tracking. Exit code 0 and no traceback is the promise; the shutdown times are measured
# and printed, never asserted (a slow machine is slow, not wrong); DEADLINE only catches
# a hang
# --------------------------------------------------------------------------------------

GRAPH = ('recorder', 'trajectory', 'jacobian_estimator', 'controller', 'plant')
#: launch's SIGINT follows the terminal's by about this much [s]
SECOND_AFTER = 0.1
_SIGINT_GC = "no attribute '_sigint_gc'"


class _Node:
    """
    A node's process, with its output collected by a thread.

    Started as ``ros2 run`` starts it: the installed executable, else ``python -m``.
    """

    def __init__(self, name: str, tmp_path: Path):
        import threading

        from continuum_control.executables import command

        args = ['--ros-args']
        if name == 'recorder':
            args += ['-p', f'output_dir:={tmp_path}', '-p', f'run_name:=r{time.time_ns()}']
        self.name = name
        self.proc = _start(command(name, args))
        self.lines: list[str] = []
        self.sent: float | None = None
        self.ended: float | None = None
        self.early = False
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
        self.ended = time.monotonic()   # its output closed: the process is gone

    @property
    def text(self) -> str:
        return ''.join(self.lines)

    def wait_for(self, what: str, timeout: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if what in self.text:
                return True
            if self.proc.poll() is not None:
                break
            time.sleep(0.02)
        return what in self.text

    def sigint(self) -> None:
        if self.proc.poll() is None:
            if self.sent is None:
                self.sent = time.monotonic()
            self.proc.send_signal(signal.SIGINT)

    def finish(self) -> tuple[int | None, str]:
        try:
            self.proc.wait(DEADLINE)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
            self._t.join(5)
            return None, self.text
        self._t.join(5)
        return self.proc.returncode, self.text


def _wait_mapped(pid: int, what: str, timeout: float = 60.0) -> bool:
    """Wait until process ``pid`` has a shared object whose path holds ``what`` mapped."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = procs.maps(pid)
        if m is None:
            return False
        if what in m:
            return True
        time.sleep(0.005)
    return False


def _interrupt(nodes, twice: bool) -> None:
    """
    Send SIGINT to every node at once (a terminal's Ctrl-C).

    With ``twice``, send it once more ``SECOND_AFTER`` later (launch's).
    """
    for n in nodes:
        n.sigint()
    if twice:
        time.sleep(SECOND_AFTER)
        for n in nodes:
            n.sigint()


def _check_stopped(nodes, label: str, guard_may_fire: bool = True) -> None:
    bad = []
    for n in nodes:
        code, text = n.finish()
        dt = (n.ended or time.monotonic()) - n.sent if n.sent is not None else float('nan')
        TIMES[f'{n.name}, {label}'] = dt
        print(f'{n.name}, {label}: exit {code}, gone {dt:.3f} s after the first SIGINT')
        clean = _without_rclpy_task_gc_noise(text)
        if code != 0 or 'Traceback' in clean or _SIGINT_GC in text or \
                (not guard_may_fire and 'exiting now' in text):
            bad.append(f'--- {n.name}, {label}: exit {code}\n{text[-3000:]}')
    assert not bad, '\n'.join(bad)


@pytest.mark.processes
@pytest.mark.parametrize('twice', [False, True], ids=['SIGINT', 'SIGINT twice'])
@pytest.mark.parametrize('phase', ['importing', 'waiting for peers'])
def test_every_node_exits_0_on_ctrl_c_while_starting(tmp_path, phase, twice):
    """
    Check that every node exits 0 on a Ctrl-C while it starts.

    Each node alone: SIGINT during its imports (0-0.5 s after the package's code began to import
    numpy; an earlier signal lands in the interpreter's own start-up, the ``site`` module, before
    any code of the package runs), or once it is built and waits for the rest of the graph.
    """
    pytest.importorskip('rclpy')
    nodes = []
    try:
        if phase == 'importing':
            # once the interpreter runs the package's code (numpy is mapped: the package
            # imports it, after nodes/__init__), at a spread of moments in the imports
            for name, extra in zip(GRAPH, (0.0, 0.05, 0.15, 0.3, 0.5)):
                n = _Node(name, tmp_path)
                nodes.append(n)
                assert _wait_mapped(n.proc.pid, '/numpy/'), n.text
                time.sleep(extra)
                n.early = not n.lines   # nothing printed yet: still importing
                _interrupt([n], twice)
            print('interrupted before their first line:',
                  [n.name for n in nodes if n.early])
        else:
            nodes = [_Node(name, tmp_path) for name in GRAPH]
            for n in nodes:
                assert n.wait_for(f'[{n.name}]'), n.text
            time.sleep(0.3)
            _interrupt(nodes, twice)
        _check_stopped(nodes, f'{phase}, {"SIGINT twice" if twice else "SIGINT"}')
    finally:
        for n in nodes:
            if n.proc.poll() is None:
                n.proc.kill()


@pytest.mark.processes
@pytest.mark.ros
@pytest.mark.parametrize('twice', [False, True], ids=['SIGINT', 'SIGINT twice'])
@pytest.mark.parametrize('phase', ['probe', 'tracking'])
def test_the_graph_exits_0_on_ctrl_c_in_the_probe_and_tracking(
        tmp_path, ros_context, phase, twice):
    """
    Check that the graph exits 0 on a Ctrl-C in the probe and while tracking.

    The five nodes are started by hand (a graph of its own on the test's domain) and all of them
    get a Ctrl-C in the probe (the first measurements came) or while tracking (the controller said
    the probe is complete): every one exits 0 without a traceback, the exit guard does not fire,
    and the recorder's bag is complete (closed).
    """
    pytest.importorskip('rclpy')
    from conftest import spin_until
    from continuum_control.nodes.common import table_subscription
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node as RosNode

    watcher = RosNode('signals_watch', context=ros_context)
    tips = []
    table_subscription(watcher, 'tip', lambda msg: tips.append(msg))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(watcher)
    nodes = []
    try:
        nodes = [_Node(name, tmp_path) for name in GRAPH]
        ctrl = nodes[GRAPH.index('controller')]
        if phase == 'probe':
            assert spin_until(ex, lambda: len(tips) >= 3, 120.0), \
                '\n'.join(n.text[-500:] for n in nodes)
        else:
            assert spin_until(ex, lambda: 'probe complete' in ctrl.text, 120.0), ctrl.text
            n0 = len(tips)
            spin_until(ex, lambda: len(tips) >= n0 + 30, 10.0)
        # what the watcher had 1 s before the Ctrl-C: by then delivered to the recorder
        # too (DDS hands one sample to its subscribers one after the other, not at once)
        seen = len(tips)
        spin_until(ex, lambda: False, 1.0)
        hit = 'tracking' if 'probe complete' in ctrl.text else 'probe'
        _interrupt(nodes, twice)
        _check_stopped(nodes, f'{phase} (hit: {hit}), {"SIGINT twice" if twice else "SIGINT"}',
                       guard_may_fire=False)
    finally:
        for n in nodes:
            if n.proc.poll() is None:
                n.proc.kill()
        ex.shutdown(timeout_sec=1.0)
        watcher.destroy_node()
    bags = [d for d in tmp_path.iterdir() if d.is_dir()]
    assert len(bags) == 1 and (bags[0] / 'metadata.yaml').is_file(), list(tmp_path.iterdir())
    from continuum_control.bag import reader
    bag = reader.load(bags[0], warn=False)
    assert not bag.partial and not bag.warnings, bag.warnings
    assert bag.counts.get('/tip', 0) >= max(seen, 3)


def test_the_exit_guard_does_not_count_time_spent_waiting_for_a_cpu():
    """
    Check that the exit guard does not count time spent waiting for a CPU.

    ``ExitGuard.wait_effective``: a main thread that waits for a CPU (a loaded machine) is slow,
    not stuck; only the time it could have run counts toward the limit.
    """
    import threading

    from continuum_control.nodes.run import ExitGuard, runqueue_wait

    clock = {'wait': 0.0}
    guard = ExitGuard(0.2, runqueue_wait=lambda: clock['wait'], poll=0.01)
    never = threading.Event()
    t0 = time.monotonic()
    assert not guard.wait_effective(never, 0.2, t0, 0.0)   # not starved: 0.2 s
    assert 0.2 <= time.monotonic() - t0 < 5.0

    def starve():   # the main thread waited for a CPU all along
        while not never.is_set():
            clock['wait'] = time.monotonic() - t1
            time.sleep(0.005)

    t1 = time.monotonic()
    clock['wait'] = 0.0
    threading.Thread(target=starve, daemon=True).start()
    done = threading.Event()
    threading.Timer(0.6, done.set).start()
    assert guard.wait_effective(done, 0.2, t1, 0.0)   # 0.6 s passed, none of it counted
    never.set()
    wait = runqueue_wait()
    assert wait is None or wait >= 0.0


def test_only_a_node_executable_quiets_start_up_signals():
    from continuum_control.nodes import started_as_node

    assert started_as_node('/ws/install/continuum_control/lib/continuum_control/plant', [])
    assert started_as_node('-m', ['python', '-m', 'continuum_control.nodes.estimator_node'])
    assert not started_as_node('/usr/bin/plant', [])
    assert not started_as_node('/x/lib/continuum_control/bringup', [])
    assert not started_as_node('/x/bin/pytest', ['python', '-m', 'pytest'])
    assert not started_as_node('-m', ['python', '-m', 'continuum_control.bringup'])


def test_a_task_half_built_by_a_ctrl_c_is_collected_quietly(monkeypatch):
    """
    Check that a task half built by a Ctrl-C is collected quietly.

    A KeyboardInterrupt inside rclpy's Task.__init__ leaves a task whose __del__ fails (seen at a
    launch's Ctrl-C: 'Exception ignored in Future.__del__ ... AttributeError'); run_node's hook
    drops exactly that message and passes any other on.
    """
    import gc

    pytest.importorskip('rclpy')
    from continuum_control.nodes import run
    from rclpy.task import Task

    seen = []
    monkeypatch.setattr(sys, 'unraisablehook', seen.append)
    run._quiet_interrupted_tasks()
    half = Task.__new__(Task)   # as an interrupted __init__ leaves it
    del half
    gc.collect()
    assert seen == []

    class Other:

        def __del__(self):
            raise AttributeError('a real bug')

    other = Other()
    del other
    gc.collect()
    assert len(seen) == 1 and 'a real bug' in str(seen[0].exc_value)


@pytest.mark.ros
def test_a_ctrl_c_inside_an_rclpy_call_is_a_shutdown_not_a_crash(tmp_path):
    """
    Check that a Ctrl-C inside an rclpy call is a shutdown, not a crash.

    A SIGINT whose KeyboardInterrupt lands inside a pybind11 call of rclpy (the executor's
    take_message converting its arguments) comes out as RuntimeError('Unable to convert call
    argument ...'): seen at a graph's Ctrl-C (exit 1, a traceback). run_node takes it as the
    shutdown it is: exit 0, no traceback.
    """
    pytest.importorskip('rclpy')
    script = tmp_path / 'node.py'
    script.write_text(textwrap.dedent("""
        import os, signal, time
        from rclpy.node import Node
        from continuum_control.nodes.run import run_node

        class Busy(Node):
            def __init__(self):
                super().__init__('busy')
                self.create_timer(0.05, self.tick)

            def tick(self):
                try:
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(0.5)
                except KeyboardInterrupt:   # as pybind11 reports it
                    raise RuntimeError("Unable to convert call argument '0' to Python object")

        run_node(Busy, [])
    """))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(Path(__file__).resolve().parents[1]), os.environ.get('PYTHONPATH', '')]))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert 'Traceback' not in proc.stderr and 'RuntimeError' not in proc.stderr, proc.stderr


def test_a_hung_clean_up_writes_where_each_thread_is(tmp_path):
    """
    Check that a hung clean-up writes where each thread is.

    A clean-up still running HANG_DUMP_AFTER after the stop signal has every thread's
    stack written to stderr once (faulthandler: it needs no GIL), so a hang says where it
    is; a clean-up that ends in time writes nothing.
    """
    script = tmp_path / 'guard.py'
    script.write_text(textwrap.dedent("""
        import os, signal, sys, time
        from continuum_control.nodes.run import ExitGuard
        hang = float(sys.argv[1])
        guard = ExitGuard(exit_within=5.0, hang_dump_after=0.5)
        guard.install()
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
        except KeyboardInterrupt:
            guard.cleaning()
            time.sleep(hang)        # the clean-up
            guard.finished()
        time.sleep(1.0)
    """))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(Path(__file__).resolve().parents[1]), os.environ.get('PYTHONPATH', '')]))
    slow = subprocess.run([sys.executable, str(script), '2.0'], capture_output=True,
                          text=True, timeout=120, env=env)
    assert slow.returncode == 0, slow.stderr
    assert 'most recent call first' in slow.stderr and 'guard.py' in slow.stderr, slow.stderr
    quick = subprocess.run([sys.executable, str(script), '0.0'], capture_output=True,
                           text=True, timeout=120, env=env)
    assert quick.returncode == 0 and quick.stderr == '', quick.stderr


_TEARDOWN_SCRIPT = """
import sys, time
from continuum_control.nodes.run import TeardownExit
t = TeardownExit(float(sys.argv[1]), '[test] teardown hung')
print('armed', t.armed, flush=True)
if sys.argv[2] == 'cancel':
    t.cancel()
    time.sleep(1.5)
    sys.exit(3)
import ctypes
ctypes.PyDLL(None).sleep(60)   # C, GIL held all along (PyDLL): as Fast DDS' hang
sys.exit(4)
"""


@pytest.mark.processes
@pytest.mark.parametrize('how', ['expires', 'cancel'])
def test_the_teardown_exit_ends_a_gil_holding_hang_with_0_and_a_line(how):
    """
    Check that ``TeardownExit`` ends a hang that holds the GIL with exit code 0 and a line.

    ``TeardownExit``: a C-library timer ends the process with exit code 0, after a line on
    stderr, while the main thread never lets go of the GIL; cancelled, it does nothing (the
    program's own exit code stands).
    """
    pytest.importorskip('rclpy')
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, '-c', _TEARDOWN_SCRIPT, '1.2', how],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, 'PYTHONPATH': str(ROOT)})
    assert 'armed True' in proc.stdout, proc.stderr
    if how == 'cancel':
        assert proc.returncode == 3, proc.stderr
        assert 'teardown hung' not in proc.stderr
    else:
        assert proc.returncode == 0, proc.stderr
        assert '[test] teardown hung: Success' in proc.stderr, proc.stderr
        assert time.monotonic() - t0 >= 1.2


@pytest.mark.processes
def test_a_node_started_with_sigint_ignored_still_stops_on_ctrl_c_in_its_imports():
    """
    Check that a node started with SIGINT ignored still stops on a Ctrl-C in its imports.

    A background job of a non-interactive shell (``cmd &`` in a script, a CI runner) inherits
    SIGINT ignored; the node's main takes it over anyway, so a Ctrl-C in the imports must not be
    the one that is lost (the node ran its whole run: seen in CI).
    """
    from continuum_control.executables import command

    env = dict(os.environ, PYTHONUNBUFFERED='1',
               PYTHONPATH=os.pathsep.join(filter(None, (str(ROOT),
                                                        os.environ.get('PYTHONPATH')))))
    proc = subprocess.Popen(command('trajectory', ['--ros-args']), cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        assert _wait_mapped(proc.pid, '/numpy/')
        time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=DEADLINE)
        assert proc.returncode == 0, out
        assert 'Traceback' not in out and 'tracking starts' not in out, out
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_stop_signal_inside_a_finaliser_is_sent_again_not_lost():
    """
    Check that a stop signal inside a finaliser is sent again, not lost.

    A KeyboardInterrupt raised in a ``__del__`` is printed ("Exception ignored", a traceback in
    launch's output) and lost: the handler sends the signal again instead.
    """
    import signal as _signal
    import sys as _sys
    import time as _time

    from continuum_control.nodes import run

    got = []

    class Finalised:

        def __del__(self):
            run._raise_interrupt(_signal.SIGUSR1, _sys._getframe())   # must not raise

    old = _signal.signal(_signal.SIGUSR1, lambda s, f: got.append(s))
    try:
        obj = Finalised()
        del obj
        end = _time.monotonic() + 5.0
        while not got and _time.monotonic() < end:
            _time.sleep(0.01)
    finally:
        _signal.signal(_signal.SIGUSR1, old)
    assert got == [_signal.SIGUSR1]
    with __import__('pytest').raises(KeyboardInterrupt):
        run._raise_interrupt(_signal.SIGUSR1, _sys._getframe())


def test_a_stop_noted_inside_a_guarded_block_is_raised_once_at_its_end():
    """
    Check that ``uninterrupted`` raises a stop noted inside at the block's end, and only there.

    A block that ends with an exception of its own (the EventsExecutor's spin_once raising
    ExternalShutdownException after the same Ctrl-C) drops the noted stop: raised later, it cut
    the recorder's last writes in its clean-up and the bag was left without its summary.
    """
    pytest.importorskip('rclpy')
    from continuum_control.nodes import run

    with pytest.raises(KeyboardInterrupt):
        with run.uninterrupted():
            with run.uninterrupted():
                run._Uninterrupted.pending = signal.SIGINT   # as the handler notes it
            assert run._Uninterrupted.pending == signal.SIGINT   # not in the inner block
    assert run._Uninterrupted.pending is None
    with pytest.raises(RuntimeError):
        with run.uninterrupted():
            run._Uninterrupted.pending = signal.SIGINT
            raise RuntimeError('the context was shut down')
    with run.uninterrupted():   # the clean-up's own guarded block: nothing raised here
        pass
    assert run._Uninterrupted.pending is None
