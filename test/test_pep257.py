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
The tree passes ament_pep257 with its own convention (ROS 2's docstring lint).

Run by ament_pep257 where it is installed (a ROS 2 install), else by pydocstyle (pinned in
requirements.lock) with what ament_pep257 passes it: its "ament" convention (every check but
:data:`AMENT_IGNORE`) and its file matching.
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATHS = ['continuum_control', 'test', 'benchmarks', 'tools', 'launch', 'setup.py', 'dev.py']
#: ament_pep257's "ament" convention: pydocstyle --ignore of these (ament_lint, jazzy)
AMENT_IGNORE = ('D100', 'D101', 'D102', 'D103', 'D104', 'D105', 'D106', 'D107', 'D203', 'D212',
                'D404')


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    """Check that ament_pep257 (or pydocstyle as it runs it) finds nothing."""
    try:
        from ament_pep257.main import main
    except ImportError:
        main = None
    if main is not None:
        rc = main(argv=[str(ROOT / p) for p in PATHS])
        assert rc == 0, 'ament_pep257 found problems (printed above)'
        return
    pytest.importorskip('pydocstyle')
    out = subprocess.run([sys.executable, '-m', 'pydocstyle', '--ignore=' + ','.join(AMENT_IGNORE),
                          '--match', r'.*\.py', '--match-dir', r'[^\._].*', *PATHS], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, f'pydocstyle (ament convention) found:\n{out.stdout}{out.stderr}'
