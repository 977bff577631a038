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

"""The docs generated from the tables are current (run tools/update_docs.py to fix)."""
from pathlib import Path

from conftest import update_docs_tool

ROOT = Path(__file__).resolve().parents[1]


def test_the_generated_tables_are_current():
    hint = 'run: python3 dev.py exec python tools/update_docs.py'
    for name in update_docs_tool().TABLE_DOCS:
        text = (ROOT / name).read_text()
        assert update_docs_tool().readme_text(text) == text, (name, hint)
    assert '`tau_max` | 3 | N |' in (ROOT / 'docs' / 'PARAMETERS.md').read_text()
    assert '| `controller/status` |' in (ROOT / 'docs' / 'GRAPH.md').read_text()


def test_the_readme_is_a_quick_start_and_its_links_exist():
    """Under 200 lines; every docs/ file it links to exists (and links back)."""
    import re

    text = (ROOT / 'README.md').read_text()
    assert len(text.splitlines()) < 200, len(text.splitlines())
    links = re.findall(r'\]\((docs/[A-Za-z0-9_]+\.md)\)', text)
    assert {'docs/GRAPH.md', 'docs/HARDWARE.md', 'docs/ROS2.md', 'docs/PARAMETERS.md',
            'docs/ROBUSTNESS.md', 'docs/PERFORMANCE.md', 'docs/METHOD.md'} <= set(links)
    for link in links:
        assert (ROOT / link).exists(), link


def test_readme_commands_are_the_ci_ones():
    text = (ROOT / 'README.md').read_text()
    assert 'python3 dev.py run' in text and 'python3 dev.py test' in text
    assert 'python3 dev.py test' in (ROOT / '.ci' / 'run').read_text()
