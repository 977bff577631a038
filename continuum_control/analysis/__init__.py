"""Recorded runs: bags to scores, figures, reports, the paper's comparison.

The commands ``analyze`` and ``report`` have nothing to finalise: in their own process a
Ctrl-C (SIGINT) or SIGTERM, from the first import on, ends them with one line on stderr
(``analyze: interrupted``) and exit code 130 (SIGINT) or 143 (SIGTERM), never a
traceback (:func:`continuum_control.quiet.quiet_stop`). Importing the package anywhere
else changes no handler.
"""
from __future__ import annotations

from continuum_control import quiet  # noqa: F401 - first of all: see continuum_control.quiet
