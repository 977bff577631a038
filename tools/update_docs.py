#!/usr/bin/env python3
"""Regenerate the parts of the docs that come from the tables:
the README parameter table and config/defaults.yaml. A test fails when they are stale.

    python3 dev.py exec python tools/update_docs.py
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml

from continuum_control.core import params

ROOT = Path(__file__).resolve().parents[1]
START, END = '<!-- params-table:start -->', '<!-- params-table:end -->'
YAML_HEADER = ('# Defaults of every node, generated from continuum_control/core/params.py '
               '(the table).\n# Form: node: ros__parameters: (pass with --ros-args '
               '--params-file). A test checks it.\n')


def readme_text(text: str) -> str:
    block = f'{START}\n{params.markdown_table()}\n{END}'
    return re.sub(re.escape(START) + '.*?' + re.escape(END), lambda _: block, text, flags=re.S)


def defaults_yaml() -> str:
    return YAML_HEADER + yaml.safe_dump(params.to_yaml_sections(params.validate()),
                                        sort_keys=False, default_flow_style=None)


def main() -> None:
    readme = ROOT / 'README.md'
    readme.write_text(readme_text(readme.read_text()))
    (ROOT / 'config' / 'defaults.yaml').write_text(defaults_yaml())
    print('README.md parameter table and config/defaults.yaml regenerated')


if __name__ == '__main__':
    main()
