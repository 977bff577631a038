"""A node's main: init, build, spin until Ctrl-C / SIGTERM / shutdown, clean up once,
exit code 2 for a bad configuration."""
from __future__ import annotations

import contextlib
import signal
import sys
import threading
from typing import Any, Callable, Sequence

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


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """Jazzy-style main: init, create the node, spin until Ctrl-C / SIGTERM / shutdown.

    ``node_factory()`` builds the node (a Node subclass is fine). ``destroy_node()`` runs on
    every exit path (the recorder finalises its bag there), with SIGINT/SIGTERM held back
    from then on (a third one exits at once), then ``rclpy.try_shutdown()``. A signal that
    arrives while the node is still being built ends the program quietly too (the
    factory's rclpy calls fail on the shut-down context; a factory that holds resources
    should release them when its constructor raises). A :class:`ConfigError` from the
    factory prints its message to stderr (unless the node logged it already) and exits
    with code 2, without a traceback.
    """
    rclpy.init(args=args)
    stopper = _Stopper()
    code = 0
    try:
        try:
            stopper.node = node_factory()
            rclpy.spin(stopper.node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except ConfigError as e:
            if not getattr(e, 'logged', False):
                print(str(e), file=sys.stderr, flush=True)
            code = 2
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
