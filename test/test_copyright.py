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
The copyright notice and the Apache-2.0 header of every source file.

Every source file carries the copyright notice and the Apache-2.0 header that
``ament_copyright`` (a test dependency in package.xml) checks: run by it where it is
installed (a ROS 2 install), else checked here against the same header; the LICENSE file
is the licence package.xml names.
"""
from __future__ import annotations

from pathlib import Path
import re
import shutil
import subprocess

ROOT = Path(__file__).resolve().parents[1]
#: the notice and licence header every Python file starts with (after a shebang)
HEADER = (ROOT / 'test' / 'test_copyright.py').read_text().split('\n\n', 1)[0] + '\n'


def _sources() -> list[Path]:
    out = subprocess.run(['git', 'ls-files', '*.py'], cwd=ROOT, capture_output=True,
                         text=True)
    if out.returncode == 0 and out.stdout.strip():
        return [ROOT / f for f in out.stdout.split()]
    return [p for p in ROOT.rglob('*.py')          # not a git checkout (a source tarball)
            if not {'.venv', 'build', 'install', 'log'} & set(p.relative_to(ROOT).parts)]


def test_every_source_file_has_the_copyright_header():
    assert re.match(r'# Copyright \d{4} continuum_control maintainers\n#\n# Licensed under '
                    r'the Apache License, Version 2.0', HEADER), HEADER
    missing = []
    for p in _sources():
        text = p.read_text()
        if text.startswith('#!'):
            text = text.split('\n', 1)[1]
        if not text.startswith(HEADER):
            missing.append(str(p.relative_to(ROOT)))
    assert missing == [], ('files without the header (copy it from '
                           f'test/test_copyright.py): {missing}')


def test_the_license_is_the_one_package_xml_names():
    assert '<license>Apache-2.0</license>' in (ROOT / 'package.xml').read_text()
    text = (ROOT / 'LICENSE').read_text()
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text


def test_ament_copyright_where_it_is_installed():
    import pytest

    exe = shutil.which('ament_copyright')
    if exe is None:
        pytest.skip('ament_copyright is not installed (a ROS 2 install has it): the header '
                    'is checked above')
    r = subprocess.run([exe, str(ROOT / 'continuum_control'), str(ROOT / 'launch'),
                        str(ROOT / 'test'), str(ROOT / 'setup.py')], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
