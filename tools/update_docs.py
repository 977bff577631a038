#!/usr/bin/env python3
"""Regenerate the parts of the docs that come from the tables:
the README parameter table and config/defaults.yaml. A test fails when they are stale.

    python3 dev.py exec python tools/update_docs.py
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml

from continuum_control import topics
from continuum_control.core import params

ROOT = Path(__file__).resolve().parents[1]
START, END = '<!-- params-table:start -->', '<!-- params-table:end -->'
T_START, T_END = '<!-- topics-table:start -->', '<!-- topics-table:end -->'
QOS = {topics.STATE: 'reliable, volatile, keep last 100',
       topics.LATCHED: 'reliable, transient local, keep last 1',
       topics.CLOCK: 'reliable, volatile, keep last 10'}


def topics_table() -> str:
    lines = ['| topic | type | QoS | from | meaning |', '|---|---|---|---|---|']
    for t in (*topics.TOPICS, *topics.RUN_STATE, *topics.RECORDED):
        lines.append(f'| `{t.name}` | `{t.type}` | {QOS[t.qos]} | {t.publisher} | '
                     f'{t.description} |')
    return '\n'.join(lines)


YAML_HEADER = ('# Defaults of every node, generated from continuum_control/core/params.py '
               '(the table).\n# Form: /**/node: ros__parameters: (the node in any namespace),\n'
               '# pass with --ros-args --params-file. A test checks it.\n')


def _fill(text: str, start: str, end: str, body: str) -> str:
    block = f'{start}\n{body}\n{end}'
    return re.sub(re.escape(start) + '.*?' + re.escape(end), lambda _: block, text, flags=re.S)


def readme_text(text: str) -> str:
    text = _fill(text, START, END, params.markdown_table())
    return _fill(text, T_START, T_END, topics_table())


def defaults_yaml() -> str:
    sections = params.to_yaml_sections(params.validate())
    return YAML_HEADER + yaml.safe_dump({f'/**/{n}': s for n, s in sections.items()},
                                        sort_keys=False, default_flow_style=None)


def main() -> None:
    readme = ROOT / 'README.md'
    readme.write_text(readme_text(readme.read_text()))
    (ROOT / 'config' / 'defaults.yaml').write_text(defaults_yaml())
    print('README.md parameter table and config/defaults.yaml regenerated')


if __name__ == '__main__':
    main()
