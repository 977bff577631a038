"""The docs generated from the tables are current (run tools/update_docs.py to fix)."""
from pathlib import Path

from conftest import update_docs_tool

ROOT = Path(__file__).resolve().parents[1]


def test_readme_parameter_table_is_current():
    text = (ROOT / 'README.md').read_text()
    hint = 'run: python3 dev.py exec python tools/update_docs.py'
    assert update_docs_tool().readme_text(text) == text, hint
    assert '`tau_max` | 3 | N |' in text


def test_readme_commands_are_the_ci_ones():
    text = (ROOT / 'README.md').read_text()
    assert 'python3 dev.py run' in text and 'python3 dev.py test' in text
    assert 'python3 dev.py test' in (ROOT / '.ci' / 'run').read_text()
