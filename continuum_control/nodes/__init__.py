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
The rclpy nodes of the package (one module per executable, see ``executables.py``).

A node executable imports this package first (the console script ``lib/continuum_control/
NAME`` or ``python -m continuum_control.nodes.X_node``). Until the node's main
(:func:`continuum_control.nodes.run.run_node`) takes SIGINT/SIGTERM over, a stop signal
lands in the imports (numpy, rclpy, the node's module: a second or more on a busy machine)
and would print a KeyboardInterrupt traceback: :func:`quiet_start_up` makes it end the
process quietly with exit code 0 instead (nothing has started yet: nothing to clean up).
Only in a node executable's own process; importing the package anywhere else (tests, the
bringup, the analysis) changes no signal handler.
"""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

from continuum_control.executables import NODES, PACKAGE


def _stop_quietly(signum, _frame):
    # nothing has started yet, nothing to clean up: end the process here and now. Not
    # SystemExit: raised inside a C extension's initialisation (rclpy's pybind11 module
    # while it imports) it comes out as "ImportError: initialization failed", exit 1
    with contextlib.suppress(Exception):
        sys.stdout.flush()
        sys.stderr.flush()
    os._exit(0)


def started_as_node(argv0: str | None = None, orig_argv: list[str] | None = None) -> bool:
    """
    Return True when this process is one of the package's node executables.

    ``argv0`` (default ``sys.argv[0]``) is ``.../continuum_control/NAME`` of a node (the installed
    script, as ``ros2 run`` starts it), or the command line (default ``sys.orig_argv``) is ``python
    ... -m MODULE`` of a node's module.
    """
    argv0 = sys.argv[0] if argv0 is None else argv0
    orig = list(getattr(sys, 'orig_argv', []) if orig_argv is None else orig_argv)
    if argv0:
        head, name = os.path.split(argv0)
        if name in NODES and os.path.basename(head) == PACKAGE:
            return True
    modules = {e.module for e in NODES.values()}
    return any(a == '-m' and b in modules for a, b in zip(orig, orig[1:]))


def quiet_start_up() -> bool:
    """
    In a node executable's main thread, whose SIGINT/SIGTERM are still Python's defaults.

    A stop signal now ends the process with exit code 0 (``os._exit``; ``run_node`` replaces this
    with its own handlers before ``rclpy.init``). Returns whether it did so.
    """
    if threading.current_thread() is not threading.main_thread() or not started_as_node():
        return False
    # Python's defaults, or ignored from the start (a background job of a non-interactive
    # shell inherits SIGINT ignored; run_node's handlers take it later anyway, so a Ctrl-C
    # in the imports must not be the one signal that is lost)
    if signal.getsignal(signal.SIGINT) not in (signal.default_int_handler, signal.SIG_IGN) \
            or signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, signal.SIG_IGN, None):
        return False   # someone (a test, an embedding program) set its own: leave them
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop_quietly)
    return True


quiet_start_up()
