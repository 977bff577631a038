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
Recorded runs: bags to scores, figures, reports, the paper's comparison.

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
