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

"""The tree passes flake8 (as the ROS 2 Python package templates lint with ament_flake8)."""
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATHS = ['continuum_control', 'test', 'benchmarks', 'tools', 'launch', 'setup.py', 'dev.py']


def test_flake8_is_clean():
    pytest.importorskip('flake8')
    out = subprocess.run([sys.executable, '-m', 'flake8', '--config', str(ROOT / '.flake8'),
                          *PATHS], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, f'flake8 found:\n{out.stdout}{out.stderr}'
