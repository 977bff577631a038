"""Recorded runs: bags to scores, figures, reports, the paper's comparison.

The commands ``analyze`` and ``report`` have nothing to finalise: in their own process a
Ctrl-C (SIGINT) or SIGTERM, from the first import on, ends them with one line on stderr
(``analyze: interrupted``) and exit code 130 (SIGINT) or 143 (SIGTERM), never a
traceback (:func:`quiet_stop`). Importing the package anywhere else changes no handler.
"""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

#: the commands whose process this package quiets: console script -> module
COMMANDS = {'analyze': 'continuum_control.analysis.cli',
            'report': 'continuum_control.analysis.report'}


def started_as_command(argv0: str | None = None, orig_argv: list[str] | None = None
                       ) -> str | None:
    """The command (``analyze``, ``report``) this process runs: its console script
    (``argv0``, default ``sys.argv[0]``) or ``python -m MODULE`` (``orig_argv``, default
    ``sys.orig_argv``); None for any other process."""
    argv0 = sys.argv[0] if argv0 is None else argv0
    orig = list(getattr(sys, 'orig_argv', []) if orig_argv is None else orig_argv)
    name = os.path.basename(argv0 or '')
    if name in COMMANDS:
        return name
    for a, b in zip(orig, orig[1:]):
        if a == '-m':
            for cmd, mod in COMMANDS.items():
                if b == mod:
                    return cmd
    return None


def _stop(signum, _frame):
    name = started_as_command() or 'analyze'
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    with contextlib.suppress(Exception):
        os.write(2, f'{name}: {"interrupted" if signum == signal.SIGINT else "terminated"}\n'
                 .encode())
    os._exit(128 + int(signum))


def quiet_stop() -> bool:
    """In an ``analyze`` / ``report`` process's main thread whose handlers are still
    Python's defaults (or ignored, inherited): SIGINT / SIGTERM end it at once with one
    line and 128 + the signal. Returns whether it installed them."""
    if threading.current_thread() is not threading.main_thread() or \
            started_as_command() is None:
        return False
    if signal.getsignal(signal.SIGINT) not in (signal.default_int_handler, signal.SIG_IGN) \
            or signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, signal.SIG_IGN, None):
        return False
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
    return True


quiet_stop()
