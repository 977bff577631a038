"""Recorded runs: bags to scores, figures, reports, the paper's comparison.

The commands ``analyze`` and ``report`` have nothing to finalise: in their own process a
Ctrl-C (SIGINT) or SIGTERM, from the first import on, ends them with one line on stderr
(``analyze: interrupted``) and exit code 130 (SIGINT) or 143 (SIGTERM), never a
traceback (:func:`continuum_control.quiet.quiet_stop`). Importing the package anywhere
else changes no handler.
"""
from __future__ import annotations

from continuum_control import quiet  # noqa: F401 - first of all: see continuum_control.quiet

#: the data of a run in one call (imported when first used: the bag reader is not cheap)
_LAZY = {'load_run': 'runs', 'signals': 'tables', 'signal_columns': 'tables',
         'to_dataframe': 'tables', 'write_csv': 'tables', 'read_csv': 'tables'}


def __getattr__(name: str):
    """``from continuum_control.analysis import load_run`` (and the tables' functions)."""
    if name in _LAZY:
        import importlib  # start-up cost: the module only when its name is asked for
        return getattr(importlib.import_module(f'{__name__}.{_LAZY[name]}'), name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
