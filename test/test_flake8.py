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
The tree passes ament_flake8 with its own configuration (ROS 2's Python lint).

Run by ament_flake8 where it is installed (a ROS 2 install: ``colcon test``), else by flake8
with ament_flake8's options (``.flake8``, a copy of its ``ament_flake8.ini``) and the plugins
ament_flake8 depends on, pinned in requirements.lock: the same findings either way.
"""
from __future__ import annotations

import configparser
import importlib.metadata
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: what is linted: the package, its tests, launch files, benchmarks, tools, the entry scripts
PATHS = ['continuum_control', 'test', 'benchmarks', 'tools', 'launch', 'setup.py', 'dev.py']
#: ament_flake8's configuration (ament_lint, jazzy: ament_flake8/configuration/ament_flake8.ini)
AMENT_FLAKE8_INI = {
    'extend-ignore': 'B902,C816,D100,D101,D102,D103,D104,D105,D106,D107,D203,D212,D404,I202',
    'import-order-style': 'google',
    'max-line-length': '99',
    'show-source': 'true',
    'statistics': 'true',
}
#: the flake8 plugins ament_flake8 depends on (its package.xml exec_depends)
AMENT_FLAKE8_PLUGINS = ('flake8-blind-except', 'flake8-builtins', 'flake8-class-newline',
                        'flake8-comprehensions', 'flake8-deprecated', 'flake8-docstrings',
                        'flake8-import-order', 'flake8-quotes')


def _ament_flake8():
    try:
        from ament_flake8.main import main_with_errors
    except ImportError:
        return None
    return main_with_errors


def test_the_flake8_config_is_ament_flake8s():
    """Check that ``.flake8`` has ament_flake8's options (and only adds what is not linted)."""
    cp = configparser.ConfigParser()
    cp.read(ROOT / '.flake8')
    ours = dict(cp['flake8'])
    assert {k: v for k, v in ours.items() if k != 'exclude'} == AMENT_FLAKE8_INI
    main = _ament_flake8()
    if main is not None:   # the installed ament_flake8's own file, where there is one
        import ament_flake8

        ini = Path(ament_flake8.__file__).parent / 'configuration' / 'ament_flake8.ini'
        theirs = configparser.ConfigParser()
        theirs.read(ini)
        assert dict(theirs['flake8']) == AMENT_FLAKE8_INI


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    """Check that ament_flake8 (or flake8 with its options and plugins) finds nothing."""
    main = _ament_flake8()
    if main is not None:
        rc, errors = main(argv=[str(ROOT / p) for p in PATHS])
        assert rc == 0, f'ament_flake8 found {len(errors)} problem(s):\n' + '\n'.join(errors)
        return
    pytest.importorskip('flake8')
    missing = []
    for dist in AMENT_FLAKE8_PLUGINS:
        try:
            importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            missing.append(dist)
    assert not missing, (f'flake8 plugins missing (requirements.lock pins them): {missing}; '
                         'without them the lint would pass what ament_flake8 refuses')
    out = subprocess.run([sys.executable, '-m', 'flake8', '--config', str(ROOT / '.flake8'),
                          *PATHS], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, f'flake8 (ament_flake8 options) found:\n{out.stdout}{out.stderr}'
