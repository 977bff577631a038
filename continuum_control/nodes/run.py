"""A node's main: init, build, spin until Ctrl-C / SIGTERM / shutdown, clean up once,
exit code 2 for a bad configuration, :class:`FatalNodeError`'s code for a fatal error.

A node started by a supervisor (the bringup) does not outlive it: the supervisor names
itself in the environment (:data:`SUPERVISOR_ENV` = its PID, ``PID:START`` with its start
time from ``/proc``, so a reused PID is not taken for it), and :class:`SupervisorWatch`
stops the node (SIGTERM to itself, the normal clean-up) once that process is gone, also
when the node runs under a wrapper (``ros2 run``) that the supervisor's death left
behind. A node started alone (``ros2 run``, no variable) behaves as before."""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Sequence

from continuum_control.cli import config as cli_config
from continuum_control.core.params import ConfigError

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


@contextlib.contextmanager
def deferred_signals(signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)):
    """Hold SIGINT/SIGTERM back while the block runs (closing a bag, destroying a node):
    a second Ctrl-C then cannot cut it in the middle. Signals that arrived are noted in the
    yielded list and otherwise dropped (the program is stopping anyway). Outside the main
    thread this does nothing (Python only sets handlers there)."""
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
    """From here on the program stops. rclpy hands the signal that stopped the node on to
    Python late (from its signal thread), so a KeyboardInterrupt could otherwise land in the
    middle of the clean-up or after it: ignore SIGINT/SIGTERM now, but exit at once on the
    third one (someone insisting on a hung clean-up)."""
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
#: long [s] after the first SIGINT/SIGTERM, whatever it is doing (``run_node(exit_within=)``)
FAST_EXIT = 0.8


def _raise_interrupt(signum: int, _frame: Any) -> None:
    """SIGINT and SIGTERM alike: the Python side of a stop request (a SIGTERM would
    otherwise only wake rclpy, or kill the process outright before ``rclpy.init``)."""
    raise KeyboardInterrupt(f'signal {signum}')


class ExitGuard:
    """Honour SIGINT/SIGTERM within ``exit_within`` [s], whatever the main thread does.

    ``install()`` (main thread, before ``rclpy.init``: rclpy chains to these handlers)
    makes both signals raise KeyboardInterrupt in the main thread, and routes every
    signal's number to a pipe (``signal.set_wakeup_fd``: written by the C-level handler at
    once, even while the main thread is blocked in C). A watchdog thread waiting on that
    pipe starts the clock on the first SIGINT/SIGTERM: when the process is still there
    ``exit_within`` later (a callback that does not return, a wait set nobody wakes, a
    clean-up that hangs) it says so on stderr and exits with ``os._exit(0)``. Should even
    the watchdog not get to run (the main thread holding the GIL in C), SIGALRM with its
    default action, armed 0.5 s later, ends the process. ``exit_within=None``: only the
    handlers (a node that must finalise files, the recorder, gets the time it needs).
    """

    def __init__(self, exit_within: float | None = None) -> None:
        self.exit_within = exit_within
        self.signalled: float | None = None  # monotonic time of the first stop signal
        self._fds: tuple[int, int] | None = None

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

    def _watch(self) -> None:
        r = self._fds[0]
        while True:
            try:
                data = os.read(r, 64)
            except OSError:
                return
            if not data:
                return
            if any(b in (signal.SIGINT, signal.SIGTERM) for b in data):
                break
        self.signalled = time.monotonic()
        limit = float(self.exit_within)
        with contextlib.suppress(Exception):
            signal.setitimer(signal.ITIMER_REAL, limit + 0.5)  # SIGALRM: default action
        time.sleep(limit)
        with contextlib.suppress(Exception):
            os.write(2, f'[{os.getpid()}] still running {limit:g} s after the stop signal: '
                        'exiting now\n'.encode())
        os._exit(0)


#: environment variable naming the supervising process: ``PID`` or ``PID:START``
SUPERVISOR_ENV = 'CONTINUUM_SUPERVISOR'
#: wall period [s] of the supervisor check
SUPERVISOR_POLL = 0.2
#: a node still there this long [s] after its supervisor died and it was told to stop is
#: ended with ``os._exit`` (a hung clean-up must not keep it alive)
ORPHAN_EXIT = 15.0


def process_start_time(pid: int) -> str | None:
    """The start time of process ``pid`` (clock ticks since boot, field 22 of
    ``/proc/PID/stat``), None when there is no such process (or no ``/proc``)."""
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
    """The value of :data:`SUPERVISOR_ENV` naming process ``pid`` (default: this one)."""
    pid = os.getpid() if pid is None else int(pid)
    start = process_start_time(pid)
    return f'{pid}:{start}' if start else str(pid)


def supervisor_alive(token: str) -> bool:
    """True while the process ``token`` names (see :func:`supervisor_token`) runs."""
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
    """Stops this process when its supervisor (:data:`SUPERVISOR_ENV`) is gone.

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


#: environment variable choosing the executor of :func:`run_node`: ``single`` (default,
#: ``rclpy.spin``: the SingleThreadedExecutor) or ``events`` (``rclpy.experimental.
#: EventsExecutor``: the C++ events queue, about a third of the CPU per received message)
EXECUTOR_ENV = 'CONTINUUM_EXECUTOR'
EXECUTORS = ('single', 'events')


def executor_kind(env: dict | None = None) -> str:
    """The executor :data:`EXECUTOR_ENV` names (``single`` when unset or empty); a
    ConfigError for anything else."""
    kind = (os.environ if env is None else env).get(EXECUTOR_ENV, '').strip().lower()
    if not kind:
        return 'single'
    if kind not in EXECUTORS:
        raise ConfigError(f'{EXECUTOR_ENV}={kind!r}: expected one of {", ".join(EXECUTORS)}')
    return kind


def spin_node(node: Node, kind: str = 'single') -> None:
    """Spin ``node`` until shutdown. ``events``: ``EventsExecutor.spin_once`` in a loop, as
    its ``spin()`` in this rclpy build busy-loops without running callbacks, and does not
    return after shutdown (nor on SIGTERM)."""
    if kind != 'events':
        rclpy.spin(node)
        return
    from rclpy.experimental import EventsExecutor

    ex = EventsExecutor(context=node.context)
    ex.add_node(node)
    try:
        while node.context.ok():
            ex.spin_once(timeout_sec=0.1)
    finally:
        with contextlib.suppress(Exception):
            ex.remove_node(node)


#: environment variable: ``1`` = the node waits (its modules imported) for a line ``go``
#: on its stdin before ``rclpy.init`` (the bringup starts the next run's processes while
#: the previous one ends); anything else on stdin (EOF) ends it quietly
HOLD_ENV = 'CONTINUUM_HOLD'


def wait_for_go() -> bool:
    """With :data:`HOLD_ENV` set: block until stdin says ``go`` (True) or closes (False).
    Without it: True at once."""
    if os.environ.get(HOLD_ENV) != '1':
        return True
    try:
        line = sys.stdin.buffer.readline()
    except (OSError, ValueError, AttributeError):
        return False
    return line.strip() == b'go'


class FatalNodeError(Exception):
    """Raised from a callback when the node cannot go on (e.g. its bag cannot be
    written): :func:`run_node` prints ``message`` on stderr, cleans up and exits with
    ``code`` (default 3)."""

    def __init__(self, message: str, code: int = 3) -> None:
        super().__init__(message)
        self.code = int(code)


class _Stopper:
    """Destroys the node and shuts rclpy down, once, whatever interrupts it."""

    def __init__(self) -> None:
        self.node: Node | None = None
        self.done = False

    def stop(self) -> None:
        if self.done:
            return
        _hold_signals_for_exit()
        node, self.node = self.node, None
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        self.done = True


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None,
             exit_within: float | None = None) -> None:
    """Jazzy-style main: init, create the node, spin until Ctrl-C / SIGTERM / shutdown.

    ``node_factory()`` builds the node (a Node subclass is fine). ``destroy_node()`` runs on
    every exit path (the recorder finalises its bag there), with SIGINT/SIGTERM held back
    from then on (a third one exits at once), then ``rclpy.try_shutdown()``. A signal that
    arrives while the node is still being built ends the program quietly too (the
    factory's rclpy calls fail on the shut-down context; a factory that holds resources
    should release them when its constructor raises). A :class:`ConfigError` from the
    factory prints its message to stderr (unless the node logged it already) and exits
    with code 2, without a traceback.

    SIGTERM stops the node as SIGINT does, also before ``rclpy.init`` and during it.
    ``exit_within`` [s]: the process is gone that long after the first SIGINT/SIGTERM,
    whatever it is doing (see :class:`ExitGuard`; :data:`FAST_EXIT` for the nodes that have
    nothing to finalise). A :class:`FatalNodeError` from the factory or a callback prints
    ``fatal: <reason>`` and exits with its code, after the clean-up. With
    :data:`SUPERVISOR_ENV` set the node stops when its supervisor is gone
    (:class:`SupervisorWatch`). The executor is :data:`EXECUTOR_ENV` (``single`` or
    ``events``, see :func:`spin_node`).
    """
    ExitGuard(exit_within).install()
    SupervisorWatch().start()
    stopper = _Stopper()
    code = 0
    try:
        try:
            if not wait_for_go():   # held by the bringup, then not wanted
                raise KeyboardInterrupt('not started')
            kind = executor_kind()
            # limits, shape and conflicts of --params-file, before rcl reads them
            cli_config.check_params_files(args, cli_config.node_of(node_factory))
            try:
                rclpy.init(args=args)
            except Exception as e:  # rcl refused the command line (--ros-args ...)
                raise ConfigError(cli_config.one_line(e)) from None
            stopper.node = node_factory()
            spin_node(stopper.node, kind)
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
            # the next rclpy call fails: that is a shutdown, not a crash
            if rclpy.ok():
                raise
        finally:
            stopper.stop()
    except KeyboardInterrupt:  # the Python side of the first Ctrl-C, before the hold
        stopper.stop()
    if code:
        sys.exit(code)
