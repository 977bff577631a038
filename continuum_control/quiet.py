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
A command's process stops quietly on a signal that comes before its main takes the signals over.

Or after it let them go: one line on stderr (``analyze: interrupted``), the exit code, no
traceback.

:func:`quiet_stop`, run when this module is first imported (``analysis`` and
``bringup`` import it first of all), installs it in the process of one of
:data:`COMMANDS` only (its
console script, or ``python -m`` of its module), in the main thread, when SIGINT and
SIGTERM are still Python's defaults (or ignored, inherited from a background job):
importing the package anywhere else (tests, an embedding program) changes no handler.
``analyze`` and ``report`` have nothing to finalise: the handler holds for their whole
run (exit 130 on SIGINT, 143 on SIGTERM). ``bringup`` replaces it with its own in its
main (the graph to stop, the bag to finalise) and gets it back after: exit 130 on
either, as its main's. Only the standard library here.
"""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

#: command -> (its module, its exit code on SIGTERM; SIGINT is 130)
COMMANDS = {'analyze': ('continuum_control.analysis.cli', 143),
            'report': ('continuum_control.analysis.report', 143),
            'bringup': ('continuum_control.bringup', 130)}


def started_as_command(argv0: str | None = None, orig_argv: list[str] | None = None
                       ) -> str | None:
    """
    Return the command of :data:`COMMANDS` this process runs.

    Its console script (``argv0``, default ``sys.argv[0]``) or ``python -m MODULE`` (``orig_argv``,
    default ``sys.orig_argv``); None for any other process.
    """
    argv0 = sys.argv[0] if argv0 is None else argv0
    orig = list(getattr(sys, 'orig_argv', []) if orig_argv is None else orig_argv)
    name = os.path.basename(argv0 or '')
    if name in COMMANDS:
        return name
    for a, b in zip(orig, orig[1:]):
        if a == '-m':
            for cmd, (mod, _) in COMMANDS.items():
                if b == mod:
                    return cmd
    return None


def _stop(signum, _frame):
    name = started_as_command() or 'command'
    code = 130 if signum == signal.SIGINT else COMMANDS.get(name, ('', 143))[1]
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    with contextlib.suppress(Exception):
        os.write(2, f'{name}: {"interrupted" if signum == signal.SIGINT else "terminated"}\n'
                 .encode())
    os._exit(code)


def quiet_stop() -> bool:
    """
    In the process of one of :data:`COMMANDS`.

    SIGINT / SIGTERM end it at once with one line and its exit code (see the module docstring).
    Returns whether it did so. Run once, when this module is first imported (the packages of those
    commands import it first of all).
    """
    if threading.current_thread() is not threading.main_thread() or \
            started_as_command() is None:
        return False
    if signal.getsignal(signal.SIGINT) not in (signal.default_int_handler, signal.SIG_IGN) \
            or signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, signal.SIG_IGN, None):
        return False   # someone (a test, an embedding program) set its own: leave them
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
    return True


quiet_stop()
