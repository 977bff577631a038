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
A node's main: init, build, spin until Ctrl-C / SIGTERM / shutdown, clean up once.

It exits with code 2 for a bad configuration, :class:`FatalNodeError`'s code for a fatal error.

A node started by a supervisor (the bringup) does not outlive it: the supervisor names
itself in the environment (:data:`SUPERVISOR_ENV` = its PID, ``PID:START`` with its start
time from ``/proc``, so a reused PID is not taken for it), and :class:`SupervisorWatch`
stops the node (SIGTERM to itself, the normal clean-up) once that process is gone, also
when the node runs under a wrapper (``ros2 run``) that the supervisor's death left
behind. A node started alone (``ros2 run``, no variable) behaves as before.
"""
from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Sequence

from continuum_control.cli import config as cli_config
from continuum_control.core.params import ConfigError
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future


@contextlib.contextmanager
def deferred_signals(signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)):
    """
    Hold SIGINT/SIGTERM back while the block runs (closing a bag, destroying a node).

    A second Ctrl-C then cannot cut it in the middle. Signals that arrived are noted in the yielded
    list and otherwise dropped (the program is stopping anyway). Outside the main thread this does
    nothing (Python only sets handlers there).
    """
    got: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return
    old = {}
    try:
        for sig in signals:
            old[sig] = signal.signal(sig, lambda signum, _frame: got.append(signum))
        yield got
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)


def _hold_signals_for_exit() -> None:
    """
    Ignore SIGINT/SIGTERM from here on, as the program stops, but exit at once on the third.

    From here on the program stops. rclpy hands the signal that stopped the node on to Python late
    (from its signal thread), so a KeyboardInterrupt could otherwise land in the middle of the
    clean-up or after it: SIGINT/SIGTERM are ignored now, but the third one exits at once (someone
    insisting on a hung clean-up).
    """
    if threading.current_thread() is not threading.main_thread():
        return
    seen = [0]

    def handler(signum: int, _frame: Any) -> None:
        seen[0] += 1
        if seen[0] >= 3:
            raise SystemExit(128 + signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)


#: a node with nothing to finalise (plant, trajectory, controller, estimator) is gone this
#: long [s] after the first SIGINT/SIGTERM when it has not begun its clean-up by then (a
#: callback that swallows the interrupt or does not return): ``run_node(exit_within=)``.
#: Counted load-aware: time the main thread spends waiting for a CPU does not count
FAST_EXIT = 0.8
#: once its clean-up has begun, a node gets this long [s, counted the same way] from the
#: stop signal to finish it before the guard ends the process: a slow clean-up is a
#: normal shutdown, only one that hangs this long is cut (with exit code 0)
CLEANUP_BUDGET = 10.0
#: the last resort [s of wall time after the stop signal]: SIGALRM with its default
#: action, for a main thread that holds the GIL so that not even the guard's thread runs;
#: cancelled as soon as the clean-up is done (the interpreter's own exit is never cut)
ALARM_AFTER = 60.0
#: a clean-up still running this long [s of wall time] after the stop signal has every
#: thread's stack written to stderr (``faulthandler``: a C thread, it needs no GIL), once,
#: so that a hang says where it is; nothing else changes
HANG_DUMP_AFTER = 25.0


def runqueue_wait(tid: int | None = None) -> float | None:
    """
    Return the seconds thread ``tid`` has spent runnable but waiting for a CPU.

    ``tid`` defaults to the main thread. The time is field 2 of ``/proc/self/task/TID/schedstat``;
    None where there is no such file.
    """
    tid = threading.main_thread().native_id if tid is None else tid
    try:
        with open(f'/proc/self/task/{tid}/schedstat', 'rb') as f:
            return int(f.read().split()[1]) / 1e9
    except (OSError, ValueError, IndexError):
        return None


#: the stop signals this process received (SIGINT, SIGTERM), in order
STOP_SIGNALS: list[int] = []


class _Uninterrupted:
    """
    State of :func:`uninterrupted` (main thread only).

    It holds the nesting depth and the stop signal that arrived inside (raised when the outermost
    block ends).
    """

    depth = 0
    pending: int | None = None


@contextlib.contextmanager
def uninterrupted():
    """
    Guard a block that a stop signal must not cut in the middle.

    Such a block is one message into the bag: an interrupted MCAP record leaves a chunk whose
    record lengths no longer match its bytes. The KeyboardInterrupt of a SIGINT/SIGTERM that
    arrives inside is raised when the block ends. No system call: a counter the handler reads
    (cheap per message). Outside the main thread it only runs the block (signals are handled
    there).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _Uninterrupted.depth += 1
    try:
        yield
    except BaseException:
        # the block ends with an exception of its own (a shutdown, an error): that is what
        # goes on; a stop signal noted inside is not raised later, elsewhere (the clean-up's
        # own guarded blocks, the recorder's last writes, would end with it)
        if _Uninterrupted.depth == 1:
            _Uninterrupted.pending = None
        raise
    finally:
        _Uninterrupted.depth -= 1
    if _Uninterrupted.depth == 0 and _Uninterrupted.pending is not None:
        signum, _Uninterrupted.pending = _Uninterrupted.pending, None
        raise KeyboardInterrupt(f'signal {signum}')


def _raise_interrupt(signum: int, _frame: Any) -> None:
    """
    Handle SIGINT and SIGTERM alike: the Python side of a stop request.

    Without it a SIGTERM would only wake rclpy, or kill the process outright before ``rclpy.init``.
    Noted in :data:`STOP_SIGNALS`: raised inside a pybind11 call (rclpy's ``take_message``
    converting its arguments), the KeyboardInterrupt reaches us as a RuntimeError ("Unable to
    convert call argument"), which is then a shutdown, not a crash. Inside an :func:`uninterrupted`
    block it is raised when the block ends. Inside a finaliser (``__del__``, run by the garbage
    collector anywhere) an exception is printed as "Exception ignored" and lost: the signal is sent
    again a moment later instead.
    """
    STOP_SIGNALS.append(signum)
    if _Uninterrupted.depth:
        _Uninterrupted.pending = signum
        return
    if _in_finaliser(_frame):
        STOP_SIGNALS.pop()
        again = threading.Timer(REDELIVER_AFTER, os.kill, (os.getpid(), signum))
        again.daemon = True
        again.start()
        return
    raise KeyboardInterrupt(f'signal {signum}')


#: [s] after which a stop signal that came during a finaliser is sent again
REDELIVER_AFTER = 0.02


def _in_finaliser(frame: Any) -> bool:
    """``frame`` (or one it was called from) is a ``__del__``."""
    depth = 0
    while frame is not None and depth < 64:
        if frame.f_code.co_name == '__del__':
            return True
        frame, depth = frame.f_back, depth + 1
    return False


class ExitGuard:
    """
    Honour SIGINT/SIGTERM, whatever the main thread does and whatever the load.

    A normal shutdown is never cut.

    ``install()`` (main thread, before ``rclpy.init``: rclpy chains to these handlers)
    makes both signals raise KeyboardInterrupt in the main thread. With ``exit_within``
    [s] it also routes every signal's number to a pipe (``signal.set_wakeup_fd``: written
    by the C-level handler at once, even while the main thread is blocked in C), and a
    watchdog thread waiting on that pipe starts the clock on the first SIGINT/SIGTERM:

    * the main thread has not begun its clean-up (:meth:`cleaning`) ``exit_within`` later
      (a callback that swallows the interrupt or does not return, a wait set nobody
      wakes): it is stuck, not slow (a running main thread takes the interrupt in
      microseconds); the guard says so on stderr and ends it with ``os._exit(0)``;
    * the clean-up has begun: it gets ``cleanup_budget`` s (:data:`CLEANUP_BUDGET`) from
      the signal, then the same exit;
    * both counted load-aware: the time the main thread waits for a CPU (``runqueue_wait``,
      the kernel's schedstat) is left out, so a loaded machine makes the node slow, never
      "stuck";
    * :meth:`finished` (the clean-up is done) disarms everything, so the interpreter's own
      exit (finalisation, the DDS teardown), however slow, is never cut.

    SIGALRM with its default action, ``alarm_after`` s of wall time after the signal
    (:data:`ALARM_AFTER`), ends a process whose guard thread cannot run at all (the main
    thread holding the GIL); :meth:`finished` cancels it too. ``exit_within=None``: only
    the handlers (a node that must finalise files, the recorder, gets the time it needs).
    A clean-up still running ``hang_dump_after`` s after the signal (:data:`HANG_DUMP_AFTER`)
    has every thread's stack written to stderr by ``faulthandler`` (no GIL needed), once.
    """

    def __init__(self, exit_within: float | None = None,
                 cleanup_budget: float = CLEANUP_BUDGET, alarm_after: float = ALARM_AFTER,
                 runqueue_wait: Callable[[], float | None] = runqueue_wait,
                 poll: float = 0.05, hang_dump_after: float = HANG_DUMP_AFTER) -> None:
        self.exit_within = exit_within
        self.cleanup_budget = max(float(cleanup_budget), float(exit_within or 0.0))
        self.alarm_after = max(float(alarm_after), self.cleanup_budget + 1.0)
        self.runqueue_wait = runqueue_wait
        self.poll = float(poll)
        self.hang_dump_after = float(hang_dump_after)
        self.signalled: float | None = None  # monotonic time of the first stop signal
        self._fds: tuple[int, int] | None = None
        self._cleaning = threading.Event()
        self._finished = threading.Event()
        self._armed = False

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _raise_interrupt)
        if self.exit_within is None:
            return
        r, w = os.pipe()
        os.set_blocking(w, False)
        try:
            signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        except ValueError:  # pragma: no cover - main thread checked above
            os.close(r)
            os.close(w)
            return
        self._fds = (r, w)
        threading.Thread(target=self._watch, name='exit-guard', daemon=True).start()

    def cleaning(self) -> None:
        """Mark the main thread's clean-up begun (it is not stuck)."""
        self._cleaning.set()

    def finished(self) -> None:
        """Mark the clean-up done: no exit timer from now on (main thread)."""
        self._cleaning.set()
        self._finished.set()
        if self._armed:
            with contextlib.suppress(Exception):
                signal.setitimer(signal.ITIMER_REAL, 0)
            with contextlib.suppress(Exception):
                faulthandler.cancel_dump_traceback_later()
        if self._fds is not None and threading.current_thread() is threading.main_thread():
            with contextlib.suppress(Exception):
                signal.set_wakeup_fd(-1)

    def _exit_now(self, what: str) -> None:
        if self._finished.is_set():
            return
        with contextlib.suppress(Exception):
            os.write(2, f'[{os.getpid()}] {what}: exiting now\n'.encode())
        os._exit(0)

    def wait_effective(self, event: threading.Event, limit: float, start: float,
                       wait0: float | None) -> bool:
        """
        Wait until ``event`` is set (True) or ``limit`` s have passed since ``start`` (False).

        ``start`` is monotonic; the main thread's wait for a CPU since then is not counted.
        """
        while not event.wait(self.poll):
            elapsed = time.monotonic() - start
            w = self.runqueue_wait()
            starved = w - wait0 if w is not None and wait0 is not None else 0.0
            if elapsed - max(starved, 0.0) >= limit:
                return event.is_set()
        return True

    def _watch(self) -> None:
        r = self._fds[0]
        while not self._finished.is_set():
            try:
                data = os.read(r, 64)
            except OSError:
                return
            if not data:
                return
            if any(b in (signal.SIGINT, signal.SIGTERM) for b in data):
                break
        if self._finished.is_set():
            return
        self.signalled = t0 = time.monotonic()
        wait0 = self.runqueue_wait()
        with contextlib.suppress(Exception):
            signal.setitimer(signal.ITIMER_REAL, self.alarm_after)  # default action
            self._armed = True
        with contextlib.suppress(Exception):
            faulthandler.dump_traceback_later(self.hang_dump_after, repeat=False,
                                              file=sys.__stderr__, exit=False)
        if self._finished.is_set():   # finished() ran meanwhile: undo
            with contextlib.suppress(Exception):
                signal.setitimer(signal.ITIMER_REAL, 0)
            with contextlib.suppress(Exception):
                faulthandler.cancel_dump_traceback_later()
            return
        limit = float(self.exit_within)
        if not self.wait_effective(self._cleaning, limit, t0, wait0):
            self._exit_now(f'still running {limit:g} s after the stop signal')
        if not self.wait_effective(self._finished, self.cleanup_budget, t0, wait0):
            self._exit_now(f'clean-up still running {self.cleanup_budget:g} s after the '
                           'stop signal')


#: the DDS teardown (``destroy_node``, ``rclpy.try_shutdown``), begun once the node's own
#: work is final, still running this long [s of wall time] ends the process with exit code
#: 0 (:class:`TeardownExit`): Fast DDS 2.14 can livelock destroying its participant while a
#: peer's participant leaves at the same moment (every node of a graph stopped at once),
#: holding the GIL, so that no Python thread can act any more
TEARDOWN_EXIT = 15.0


class _SigEvent(ctypes.Structure):
    """glibc's ``struct sigevent`` (64 bytes) for ``SIGEV_THREAD``."""

    _fields_ = [('sigev_value', ctypes.c_void_p), ('sigev_signo', ctypes.c_int),
                ('sigev_notify', ctypes.c_int), ('sigev_notify_function', ctypes.c_void_p),
                ('sigev_notify_attributes', ctypes.c_void_p),
                ('_pad', ctypes.c_int * 8)]


class _TimeSpec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [('it_interval', _TimeSpec), ('it_value', _TimeSpec)]


class TeardownExit:
    """
    A wall-clock timer whose expiry ends the process with exit code 0, without the GIL.

    The expiry ends it from a thread of the C library (POSIX ``timer_create`` with ``SIGEV_THREAD``
    calling ``_exit(0)``; one second before, ``perror`` writes ``message`` to stderr the same way):
    for a clean-up stuck in a C call that holds the GIL, where neither the exit guard's thread nor
    a Python signal handler can run. :meth:`cancel` disarms it. Where the C library has no such
    timers it does nothing (:attr:`armed` stays False).
    """

    SIGEV_THREAD = 2
    CLOCK_MONOTONIC = 1

    def __init__(self, after: float, message: str) -> None:
        self.armed = False
        self._timers: list[ctypes.c_void_p] = []
        # perror appends ": <strerror(errno)>"; kept alive as long as the timer
        self._message = ctypes.create_string_buffer(message.encode(errors='replace'))
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            self._create, self._settime = libc.timer_create, libc.timer_settime
            self._delete = libc.timer_delete
            exit_fn = ctypes.cast(libc._exit, ctypes.c_void_p).value
            say_fn = ctypes.cast(libc.perror, ctypes.c_void_p).value
        except (OSError, AttributeError):
            return
        ok = self._arm(max(after - 1.0, 0.01), say_fn, ctypes.addressof(self._message))
        ok = ok and self._arm(max(after, 0.02), exit_fn, None)   # _exit(0)
        if not ok:
            self.cancel()
            return
        self.armed = True

    def _arm(self, after: float, fn: int, arg: int | None) -> bool:
        ev = _SigEvent()
        ev.sigev_value = arg
        ev.sigev_notify = self.SIGEV_THREAD
        ev.sigev_notify_function = fn
        tid = ctypes.c_void_p()
        if self._create(self.CLOCK_MONOTONIC, ctypes.byref(ev), ctypes.byref(tid)) != 0:
            return False
        self._timers.append(tid)
        spec = _ITimerSpec()
        spec.it_value.tv_sec = int(after)
        spec.it_value.tv_nsec = int((after - int(after)) * 1e9)
        return self._settime(tid, 0, ctypes.byref(spec), None) == 0

    def cancel(self) -> None:
        for tid in self._timers:
            with contextlib.suppress(Exception):
                self._delete(tid)
        self._timers.clear()
        self.armed = False


#: environment variable naming the supervising process: ``PID`` or ``PID:START``
SUPERVISOR_ENV = 'CONTINUUM_SUPERVISOR'
#: wall period [s] of the supervisor check
SUPERVISOR_POLL = 0.2
#: a node still there this long [s] after its supervisor died and it was told to stop is
#: ended with ``os._exit`` (a hung clean-up must not keep it alive)
ORPHAN_EXIT = 15.0


def process_start_time(pid: int) -> str | None:
    """
    Return the start time of process ``pid``, None when there is no such process.

    The time is in clock ticks since boot, field 22 of ``/proc/PID/stat``; None also without
    ``/proc``.
    """
    try:
        with open(f'/proc/{int(pid)}/stat', 'rb') as f:
            data = f.read()
    except (OSError, ValueError):
        return None
    # the command name (field 2) is in parentheses and may hold spaces: split after it
    rest = data[data.rfind(b')') + 2:].split()
    if len(rest) < 20 or rest[0] == b'Z':  # a zombie is gone, only not reaped
        return None
    return rest[19].decode()


def supervisor_token(pid: int | None = None) -> str:
    """Return the value of :data:`SUPERVISOR_ENV` naming process ``pid`` (default: this one)."""
    pid = os.getpid() if pid is None else int(pid)
    start = process_start_time(pid)
    return f'{pid}:{start}' if start else str(pid)


def supervisor_alive(token: str) -> bool:
    """Return True while the process ``token`` names (see :func:`supervisor_token`) runs."""
    pid_text, _, start = token.partition(':')
    try:
        pid = int(pid_text)
    except ValueError:
        return True  # not ours to judge: never stop on a malformed value
    if pid <= 1:
        return True
    now = process_start_time(pid)
    if now is None:
        if os.path.isdir('/proc/self'):
            return False  # /proc works and has no such (live) process
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass
        return True
    return not start or now == start


class SupervisorWatch:
    """
    Stops this process when its supervisor (:data:`SUPERVISOR_ENV`) is gone.

    A daemon thread checks every :data:`SUPERVISOR_POLL` s; when the supervisor is gone it
    says so on stderr and sends SIGTERM to this process (the node's normal stop: the
    recorder finalises its bag), and ends it with ``os._exit(1)`` should it still be
    there :data:`ORPHAN_EXIT` s later. ``start()`` does nothing without the variable.
    """

    def __init__(self, token: str | None = None, poll: float = SUPERVISOR_POLL,
                 grace: float = ORPHAN_EXIT) -> None:
        self.token = os.environ.get(SUPERVISOR_ENV, '') if token is None else token
        self.poll = float(poll)
        self.grace = float(grace)
        self.thread: threading.Thread | None = None

    def start(self) -> 'SupervisorWatch':
        if self.token and self.thread is None:
            self.thread = threading.Thread(target=self._watch, name='supervisor-watch',
                                           daemon=True)
            self.thread.start()
        return self

    def _watch(self) -> None:
        while supervisor_alive(self.token):
            time.sleep(self.poll)
        with contextlib.suppress(Exception):
            os.write(2, f'[{os.getpid()}] supervisor {self.token} is gone: '
                        'stopping\n'.encode())
        with contextlib.suppress(Exception):
            os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(self.grace)
        with contextlib.suppress(Exception):
            os.write(2, f'[{os.getpid()}] still running {self.grace:g} s after the '
                        'supervisor died: exiting now\n'.encode())
        os._exit(1)


#: environment variable choosing the executor of :func:`run_node`: ``events`` (default,
#: ``rclpy.experimental.EventsExecutor``: the C++ events queue, about a third of the CPU per
#: received message of the SingleThreadedExecutor) or ``single`` (``rclpy.spin``'s
#: SingleThreadedExecutor, the fallback)
EXECUTOR_ENV = 'CONTINUUM_EXECUTOR'
EXECUTORS = ('events', 'single')
#: the executor when :data:`EXECUTOR_ENV` is unset or empty
DEFAULT_EXECUTOR = 'events'


def executor_kind(env: dict | None = None) -> str:
    """
    Return the executor :data:`EXECUTOR_ENV` names (:data:`DEFAULT_EXECUTOR` when unset or empty).

    A ConfigError for anything else.
    """
    kind = (os.environ if env is None else env).get(EXECUTOR_ENV, '').strip().lower()
    if not kind:
        return DEFAULT_EXECUTOR
    if kind not in EXECUTORS:
        raise ConfigError(f'{EXECUTOR_ENV}={kind!r}: expected one of {", ".join(EXECUTORS)}')
    return kind


def make_executor(context, kind: str = DEFAULT_EXECUTOR):
    """
    Return the executor :func:`run_node` spins.

    ``single`` (a SingleThreadedExecutor, what ``rclpy.spin`` uses) or ``events``
    (``rclpy.experimental.EventsExecutor``), of a subclass whose ``__del__`` is quiet: a Ctrl-C
    inside rclpy's ``Executor.__init__`` (or a context that a signal shut down meanwhile) leaves an
    object without ``_sigint_gc``, and rclpy's ``__del__`` would print ``Exception ignored in ...
    no attribute '_sigint_gc'`` at exit. (No signal handler is touched here: after ``rclpy.init``
    that would unhook rclpy's own, which wakes the wait set.)
    """
    if kind == 'events':   # a C++ class (no Python __del__ of rclpy's, no subclass)
        # optional: rclpy.experimental (the events executor) only when it is chosen
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    base = SingleThreadedExecutor
    cls = _SAFE_EXECUTORS.get(base)
    if cls is None:
        cls = _SAFE_EXECUTORS[base] = type(f'Safe{base.__name__}', (base,), {
            # rclpy's __del__ reads it, also when __init__ did not get to set it
            '_sigint_gc': None,
            '__del__': _quiet_del,
        })
    return cls(context=context)


_SAFE_EXECUTORS: dict = {}


def _quiet_del(self) -> None:
    with contextlib.suppress(Exception):
        sigint_gc = getattr(self, '_sigint_gc', None)
        if sigint_gc is not None:
            sigint_gc.destroy()


def _quiet_interrupted_tasks() -> None:
    """
    Quiet the traceback of a task half-built by a Ctrl-C (an unraisable hook).

    A Ctrl-C's KeyboardInterrupt that lands inside rclpy's ``Task.__init__`` (the executor building
    a task for a callback) leaves a task without ``_exception``; when the collector takes it,
    ``Future.__del__`` fails and Python prints "Exception ignored in ... AttributeError: 'Task'
    object has no attribute '_exception'" with a traceback. That half-built task is debris of the
    interrupted call, nothing was lost: this drops exactly that message (an AttributeError out of
    ``rclpy.task.Future.__del__``) and passes every other unraisable exception on to the previous
    hook.
    """
    previous = sys.unraisablehook

    def hook(unraisable) -> None:
        if unraisable.object is Future.__del__ and isinstance(unraisable.exc_value,
                                                              AttributeError):
            return
        previous(unraisable)

    sys.unraisablehook = hook


def _shutdown_executor(ex) -> None:
    """
    Stop ``ex`` and release what it holds (its guard conditions), quietly.

    After this the garbage collector has nothing left to do with it at exit.
    """
    with contextlib.suppress(Exception):
        ex.shutdown(timeout_sec=0)
    with contextlib.suppress(Exception):
        sigint_gc = getattr(ex, '_sigint_gc', None)
        if sigint_gc is not None:
            ex._sigint_gc = None
            sigint_gc.destroy()


def spin_node(node: Node, kind: str = DEFAULT_EXECUTOR, executor=None) -> None:
    """
    Spin ``node`` until shutdown, on ``executor``.

    Without ``executor``, on one of :func:`make_executor`, shut down on return. ``events``:
    ``spin_once`` in a loop, as the EventsExecutor's ``spin()`` in this rclpy build busy-loops
    without running callbacks, and does not return after shutdown (nor on SIGTERM).
    """
    own = executor is None
    ex = make_executor(node.context, kind) if own else executor
    try:
        ex.add_node(node)
        if kind == 'events':
            while node.context.ok():
                # a stop signal's KeyboardInterrupt is raised here, after spin_once: raised
                # inside a callback the C++ executor runs, it crashed the process (a
                # segmentation fault at the next executor call, or a FATAL log line); a
                # callback that never returns is the ExitGuard's (exit_within)
                with uninterrupted():
                    ex.spin_once(timeout_sec=0.1)
        else:
            while node.context.ok():
                ex.spin_once(timeout_sec=None)
    finally:
        with contextlib.suppress(Exception):
            ex.remove_node(node)
        if own:
            _shutdown_executor(ex)


#: environment variable: ``1`` = the node waits (its modules imported) for a line ``go``
#: on its stdin before ``rclpy.init`` (the bringup starts the next run's processes while
#: the previous one ends); anything else on stdin (EOF) ends it quietly
HOLD_ENV = 'CONTINUUM_HOLD'


def wait_for_go() -> bool:
    """
    With :data:`HOLD_ENV` set: block until stdin says ``go`` (True) or closes (False).

    Without it: True at once.
    """
    if os.environ.get(HOLD_ENV) != '1':
        return True
    try:
        line = sys.stdin.buffer.readline()
    except (OSError, ValueError, AttributeError):
        return False
    return line.strip() == b'go'


class FatalNodeError(Exception):
    """
    Raised from a callback when the node cannot go on (e.g. its bag cannot be written).

    :func:`run_node` prints ``message`` on stderr, cleans up and exits with ``code`` (default 3).
    """

    def __init__(self, message: str, code: int = 3) -> None:
        super().__init__(message)
        self.code = int(code)


class EndOfRun:
    """
    ``exit_when_done`` (a read-only parameter of ``node``; the launch file sets it).

    The node ends :attr:`grace` s after the run's end (the last status reaches the recorder first),
    by the context's shutdown (exit 0) or, for a failed run, a :class:`FatalNodeError` with the
    reason and ``failed_code``.
    """

    def __init__(self, node: Node, grace: float, failed_code: int) -> None:
        node.declare_parameter('exit_when_done', False, ParameterDescriptor(
            type=ParameterType.PARAMETER_BOOL, read_only=True,
            description='start-up only: end the node (exit code 0) once the path is done'))
        self.node, self.grace, self.failed_code = node, float(grace), int(failed_code)
        self.enabled = bool(node.get_parameter('exit_when_done').value)
        self.clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = None
        self.requested = False
        self.failure: str | None = None

    def schedule(self, failure: str | None = None) -> None:
        """
        Note that the run ended (``failure``: it failed for this reason).

        End the node in :attr:`grace` s, once (nothing without ``exit_when_done``).
        """
        if not self.enabled or self.timer is not None:
            return
        self.failure = failure
        self.timer = self.node.create_timer(self.grace, self._exit, clock=self.clock)

    def _exit(self) -> None:
        if self.requested:
            return
        self.requested = True
        self.timer.cancel()
        if self.failure is not None:
            raise FatalNodeError(f'the run failed: {self.failure}', self.failed_code)
        self.node.get_logger().info('path done: exiting (exit_when_done)')
        self.node.context.try_shutdown()


def _forget_caught_interrupt() -> None:
    """
    Forget a caught KeyboardInterrupt that CPython noted in an ``exec()``.

    CPython (3.11, 3.12) notes a KeyboardInterrupt that leaves any ``exec()`` of a string
    (dataclasses, namedtuples, rosbags' generated classes, ...) even when it is caught further up,
    and at exit then kills its own process with SIGINT (exit -2, launch's "process has died") after
    a clean shutdown. Every ``exec()`` of a string resets that note first: one of an empty string
    clears it.
    """
    exec('')  # noqa: S102 - a constant, see the docstring


def _ignore_stop_signals() -> None:
    """
    Ignore further SIGINT/SIGTERM: the work is done and the interpreter exits.

    Those are the second of a terminal Ctrl-C and launch's own SIGINT. A Python handler would not
    do: the interpreter resets it to the default action late in its exit, and a signal then would
    kill the process (exit -2, "process has died") after a clean shutdown.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(Exception):
            signal.signal(sig, signal.SIG_IGN)


class _Stopper:
    """
    The clean-up, once, in Jazzy's order, whatever interrupts it.

    The executor shut down (its guard conditions released), the node destroyed (the recorder closes
    its bag there), ``rclpy.try_shutdown()``; then the exit guard is disarmed and later stop
    signals are ignored.
    """

    def __init__(self, guard: ExitGuard | None = None) -> None:
        self.guard = guard or ExitGuard()
        self.node: Node | None = None
        self.executor = None
        self.done = False

    def stop(self) -> None:
        if self.done:
            return
        _hold_signals_for_exit()
        _Uninterrupted.pending = None   # the stop is under way: nothing left to raise
        self.guard.cleaning()
        teardown = None
        try:
            ex, self.executor = self.executor, None
            if ex is not None:
                _shutdown_executor(ex)
            node, self.node = self.node, None
            if node is not None:
                finalise = getattr(node, 'finalise', None)
                if finalise is not None:
                    finalise()   # the node's own work (the recorder's bag) is final
                teardown = self._teardown_exit(node)
                node.destroy_node()
        finally:
            if teardown is None:
                teardown = self._teardown_exit(None)
            try:
                rclpy.try_shutdown()
            finally:
                teardown.cancel()
                self.done = True
                self.guard.finished()
                _ignore_stop_signals()
                _forget_caught_interrupt()

    @staticmethod
    def _teardown_exit(node: Node | None) -> TeardownExit:
        name = 'node'
        with contextlib.suppress(Exception):
            name = node.get_name() if node is not None else name
        sys.stdout.flush()
        sys.stderr.flush()
        return TeardownExit(TEARDOWN_EXIT, (
            f'[{name}] the DDS teardown is still running {TEARDOWN_EXIT - 1:g} s after it '
            "began (a middleware shutdown hang; the node's own work was finished): it ends "
            'with exit code 0 in 1 s. Last C error'))


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None,
             exit_within: float | None = None) -> None:
    """
    Jazzy-style main: init, create the node, spin until Ctrl-C / SIGTERM / shutdown.

    ``node_factory()`` builds the node (a Node subclass is fine); it spins on its own
    executor (:func:`make_executor`). On every exit path the executor is shut down, then
    ``destroy_node()`` runs (the recorder finalises its bag there), with SIGINT/SIGTERM
    held back from then on (a third one exits at once), then ``rclpy.try_shutdown()``;
    after that, stop signals are ignored (a late second Ctrl-C cannot kill the exiting
    interpreter). A signal that
    arrives while the node is still being built ends the program quietly too (the
    factory's rclpy calls fail on the shut-down context; a factory that holds resources
    should release them when its constructor raises). A :class:`ConfigError` from the
    factory prints its message to stderr (unless the node logged it already) and exits
    with code 2, without a traceback.

    SIGTERM stops the node as SIGINT does, also before ``rclpy.init`` and during it.
    ``exit_within`` [s]: a node that has not begun its clean-up that long after the first
    SIGINT/SIGTERM (stuck in a callback) is ended; one that has gets
    :data:`CLEANUP_BUDGET` (see :class:`ExitGuard`; :data:`FAST_EXIT` for the nodes that
    have nothing to finalise). A :class:`FatalNodeError` from the factory or a callback prints
    ``fatal: <reason>`` and exits with its code, after the clean-up. With
    :data:`SUPERVISOR_ENV` set the node stops when its supervisor is gone
    (:class:`SupervisorWatch`). The executor is :data:`EXECUTOR_ENV` (``single`` or
    ``events``, see :func:`spin_node`).
    """
    guard = ExitGuard(exit_within)
    stopper = _Stopper(guard)
    code = 0
    try:
        try:
            # inside the try: a Ctrl-C of the launch while the handlers and the guard's
            # thread are being set up is a stop like any other (it was a traceback)
            guard.install()
            _quiet_interrupted_tasks()
            SupervisorWatch().start()
            if not wait_for_go():   # held by the bringup, then not wanted
                raise KeyboardInterrupt('not started')
            kind = executor_kind()
            # limits, shape and conflicts of --params-file, before rcl reads them
            cli_config.check_params_files(args, cli_config.node_of(node_factory))
            try:
                rclpy.init(args=args)
            except Exception as e:  # rcl refused the command line (--ros-args ...)
                raise ConfigError(cli_config.one_line(e)) from None
            stopper.executor = make_executor(rclpy.get_default_context(), kind)
            stopper.node = node_factory()
            spin_node(stopper.node, kind, stopper.executor)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except ConfigError as e:
            if not getattr(e, 'logged', False):
                print(str(e), file=sys.stderr, flush=True)
            code = 2
        except FatalNodeError as e:
            print(f'fatal: {e}', file=sys.stderr, flush=True)
            code = e.code
        except Exception:
            # Ctrl-C / SIGTERM while the node was being built shuts the context down and
            # the next rclpy call fails; one that lands inside an rclpy C++ call comes out
            # as that call's error (a RuntimeError of pybind11): a shutdown, not a crash
            if rclpy.ok() and not STOP_SIGNALS:
                raise
        finally:
            stopper.stop()
    except KeyboardInterrupt:  # the Python side of the first Ctrl-C, before the hold
        stopper.stop()
    if code:
        sys.exit(code)
