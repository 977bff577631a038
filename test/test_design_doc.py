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
docs/DESIGN.md stays true to the code (issue 20, item 7).

Every file it names exists, every module of the package is in its layout, and every ``module.name``
and class name it quotes is defined where it says. Read with ``ast``, nothing imported:
milliseconds.
"""
from __future__ import annotations

import ast
from functools import lru_cache
from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / 'continuum_control'
DESIGN = ROOT / 'docs' / 'DESIGN.md'

#: a backticked span of the page
_TICK = re.compile(r'`([^`\n]+)`')
#: a file name (with an optional directory part)
_FILE = re.compile(r'^[\w./-]*\w\.(?:py|yaml|md|xml|cfg|lock)$')
#: ``module.name`` / ``module.name(...)`` / ``module.Class.attr`` (a call's arguments and
#: a return annotation cut off)
_DOTTED = re.compile(r'^([a-z_][\w]*(?:\.[A-Za-z_]\w*)+)(?:\(.*)?(?:\s*->.*)?$')
#: a bare class name (CamelCase), or one called, or one of its attributes
_CLASS = re.compile(r'^([A-Z][a-z0-9]+[A-Z]\w*)(?:\.(\w+))?(?:\(.*\))?$')
#: class names the page quotes from other projects (launch, rclpy, Python)
THIRD_PARTY = {'OnProcessExit', 'OnProcessIO', 'OnProcessStart', 'OpaqueFunction',
               'LaunchService', 'LaunchDescription', 'SingleThreadedExecutor',
               'MultiThreadedExecutor', 'EventsExecutor', 'ExternalShutdownException',
               'KeyboardInterrupt', 'SystemExit', 'RuntimeError', 'ValueError',
               'PoseStamped', 'PointStamped', 'JointState', 'DiagnosticArray',
               'MarkerArray', 'Float64MultiArray', 'AnyReader'}


def _layout_block(text: str) -> list[str]:
    """Return the lines of the code block under ``## Layers``."""
    part = text.split('## Layers', 1)[1]
    return part.split('```', 2)[1].splitlines()


def _modules() -> dict[str, list[Path]]:
    """
    Return every module file of the package by its dotted name and by its last component.

    The dotted name is the one below ``continuum_control`` (``core.session``), the last
    component e.g. ``session``.
    """
    out: dict[str, list[Path]] = {}
    for f in PKG.rglob('*.py'):
        rel = f.relative_to(PKG).with_suffix('')
        parts = [p for p in rel.parts if p != '__init__']
        if not parts:
            continue
        for key in ('.'.join(parts), '.'.join(parts[-2:]), parts[-1]):
            out.setdefault(key, [])
            if f not in out[key]:
                out[key].append(f)
    return out


@lru_cache(maxsize=None)
def _defined(path: Path) -> dict[str, set[str]]:
    """
    Return the top-level names a module defines or re-exports -> their class attributes.

    The attributes are the methods and class-level names; they are empty for a function or a
    variable.
    """
    tree = ast.parse(path.read_text(encoding='utf-8'))
    names: dict[str, set[str]] = {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            attrs = set()
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    attrs.add(item.name)
                elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                    attrs.add(item.target.id)
                elif isinstance(item, ast.Assign):
                    attrs.update(t.id for t in item.targets if isinstance(t, ast.Name))
            names[node.name] = attrs
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            names[node.name] = set()
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                for n in ast.walk(t):
                    if isinstance(n, ast.Name):
                        names[n.id] = set()
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names[node.target.id] = set()
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            for a in node.names:
                names[(a.asname or a.name).split('.')[0]] = set()
    return names


def _all_classes() -> dict[str, set[str]]:
    """
    Return every class of the package -> its attributes.

    Several classes of one name get all their attributes.
    """
    out: dict[str, set[str]] = {}
    for f in PKG.rglob('*.py'):
        for n, attrs in _defined(f).items():
            if n[:1].isupper():
                out.setdefault(n, set()).update(attrs)
    return out


def _resolves(ref: str, modules: dict[str, list[Path]]) -> bool:
    """
    Tell whether the dotted name ``ref`` names something a package module defines.

    ``a.b.c``: some split ``module . name [. attr]`` with the module a package module
    that defines ``name`` (and, for a class, ``attr``).
    """
    parts = ref.split('.')
    for cut in range(len(parts) - 1, 0, -1):
        mod, rest = '.'.join(parts[:cut]), parts[cut:]
        for path in modules.get(mod, []):
            names = _defined(path)
            if rest[0] not in names:
                continue
            if len(rest) == 1 or rest[1] in names[rest[0]]:
                return True
        # a subpackage named as such: the next part is one of its modules
        if len(rest) >= 1 and f'{mod}.{rest[0]}' in modules and len(rest) == 1:
            return True
    return False


def _ticks(text: str) -> list[str]:
    return [t.strip() for t in _TICK.findall(text)]


def test_every_file_the_layout_names_exists_and_every_module_is_in_it():
    lines = _layout_block(DESIGN.read_text(encoding='utf-8'))
    assert lines and lines[1].strip() == 'continuum_control/', lines[:2]
    missing, unlisted = [], []
    # the layout's sections: a directory line (``  core/ ...``) holds what is indented
    # below it; the package root holds the rest
    sections: dict[Path, list[str]] = {PKG: []}
    current = PKG
    for line in lines[2:]:
        if not line.strip():
            continue
        ind = len(line) - len(line.lstrip())
        first = line.split()[0]
        if ind == 2:
            current = PKG
            if first.endswith('/'):
                current = PKG / first.rstrip('/')
                if not current.is_dir():
                    missing.append(first)
        sections.setdefault(current, []).append(line)
    for directory, body in sections.items():
        text = '\n'.join(body)
        for name in re.findall(r'(?<![\w./])([\w/][\w/.]*\.py)\b', text):
            if not any((d / name).is_file() for d in (directory, PKG, ROOT)):
                missing.append(f'{directory.relative_to(ROOT)}/{name}')
        for f in sorted(directory.glob('*.py')):
            if f.name == '__init__.py':
                continue
            if directory == PKG and f.parent == PKG:
                listed = re.search(rf'(^|\s){re.escape(f.name)}\b', text, re.M)
            else:
                listed = re.search(rf'\b{re.escape(f.name)}\b', text)
            if not listed:
                unlisted.append(str(f.relative_to(ROOT)))
    for d in sorted(p for p in PKG.iterdir() if p.is_dir() and (p / '__init__.py').exists()):
        if d not in sections:
            unlisted.append(str(d.relative_to(ROOT)) + '/')
    assert not missing, f'DESIGN.md names files that do not exist: {missing}'
    assert not unlisted, f'modules missing from the DESIGN.md layout: {unlisted}'


def test_every_file_the_page_quotes_exists():
    text = DESIGN.read_text(encoding='utf-8')
    bad = []
    for t in _ticks(text):
        if not _FILE.match(t) or t.startswith('../'):
            continue
        if t.startswith('<') or '*' in t:
            continue
        hits = [p for base in (ROOT, PKG, ROOT / 'test', ROOT / 'docs', ROOT / 'config')
                if (p := base / t).exists()]
        if not hits and not list(ROOT.glob(f'**/{t}')):
            bad.append(t)
    assert not bad, f'DESIGN.md quotes files that do not exist: {bad}'


def test_every_name_the_page_quotes_is_defined_where_it_says():
    text = DESIGN.read_text(encoding='utf-8')
    modules = _modules()
    classes = _all_classes()
    bad = []
    for t in _ticks(text):
        if _FILE.match(t):
            continue
        m = _DOTTED.match(t)
        if m and not t[:1].isupper():
            ref = m.group(1)
            head = ref.split('.')[0]
            if head in ('rclpy', 'np', 'numpy', 'osqp', 'mujoco', 'runpy', 'launch',
                        'launch_ros', 'sys', 'os', 'time'):
                continue   # third-party or the standard library
            if head not in modules and head != 'continuum_control':
                continue   # not a module reference (a topic, a parameter path)
            ref = ref.removeprefix('continuum_control.')
            if not _resolves(ref, modules):
                bad.append(t)
            continue
        m = _CLASS.match(t)
        if m is None or m.group(1) in THIRD_PARTY:
            continue
        if m.group(1) not in classes or (m.group(2) and m.group(2) not in classes[m.group(1)]):
            bad.append(t)
    assert not bad, f'DESIGN.md quotes names the code does not define: {bad}'


def test_the_checks_themselves():
    """The resolver on names that exist and on ones that do not (the test can fail)."""
    modules = _modules()
    assert _resolves('core.session.ControllerSession', modules)
    assert _resolves('session.ControllerSession', modules)
    assert _resolves('wire.step_of', modules)
    assert _resolves('scoring.score_log', modules)
    assert not _resolves('session.NoSuchThing', modules)
    assert not _resolves('wire.ControllerStatus.no_such_method', modules)
    assert 'ControllerSession' in _all_classes()
    assert _DOTTED.match('scoring.format_table({name: Score}) -> str').group(1) == \
        'scoring.format_table'
    assert _CLASS.match('ControllerCore(cfg)').group(1) == 'ControllerCore'
    assert _CLASS.match('ControllerSession.gate_estimate').group(2) == 'gate_estimate'
    assert 'gate_estimate' in _all_classes()['ControllerSession']
    with pytest.raises(IndexError):
        _layout_block('no layers here')
