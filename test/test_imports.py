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
The package's import graph: the layer rules hold, it has no cycle, no import hides.

The graph is built with ``ast`` from the source (nothing is imported): every ``import`` and
``from ... import`` of every module, at module level and inside functions alike, is an edge.
Relative imports are resolved; importing a package is importing its ``__init__``;
``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``.

An import inside a function hides an edge from a reader of the module's head, so one of a
package module or of a third-party module must say why on its line or the line above, with
one of the reasons of ``REASONS`` (an optional dependency, a cost at start-up). A cycle is
never a reason: break it by moving the shared piece to the lower module.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass
import io
from pathlib import Path
import sys
import tokenize

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = 'continuum_control'

# The layer rules: (modules, what they must not import, what of that is allowed anyway).
# A name covers the module and everything below it; rules about third-party modules
# (rclpy) follow the package's own edges, so a module may not reach rclpy through another.
LAYERS = [
    # modules                      must not import                 except
    ('continuum_control.core',     'continuum_control',            'continuum_control.core'),
    ('continuum_control.wire',     'rclpy',                        None),
    ('continuum_control.topics',   'rclpy',                        None),
    ('continuum_control.bag',      'rclpy',                        None),
    ('continuum_control',          'continuum_control.bringup',    'continuum_control.bringup'),
]

# The reasons an import may stay inside a function (the comment starts with one of them).
REASONS = ('optional:', 'start-up cost:')


@dataclass(frozen=True)
class Import:
    source: str      # the importing module
    target: str      # the imported module (a package module, or a top-level third-party name)
    line: int
    in_function: bool


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def package_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted((ROOT / PKG).rglob('*.py'))}


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + '.')


class _Collector(ast.NodeVisitor):

    def __init__(self, name: str, is_package: bool, modules: dict[str, Path]):
        self.name, self.is_package, self.modules = name, is_package, modules
        self.depth = 0
        self.found: list[Import] = []

    def _function(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def _add(self, target: str, line: int):
        if _within(target, PKG):
            while target not in self.modules:   # `import pkg.mod.Name` does not occur; be safe
                target = target.rpartition('.')[0]
        else:
            target = target.partition('.')[0]
        self.found.append(Import(self.name, target, line, self.depth > 0))

    def visit_Import(self, node: ast.Import):
        for alias in node.names:
            self._add(alias.name, node.lineno)

    def visit_ImportFrom(self, node: ast.ImportFrom):
        if node.level:
            base = self.name if self.is_package else self.name.rpartition('.')[0]
            for _ in range(node.level - 1):
                base = base.rpartition('.')[0]
            base = f'{base}.{node.module}' if node.module else base
        else:
            base = node.module or ''
        if base == '__future__':
            return
        names = [f'{base}.{a.name}' for a in node.names]
        submodules = [n for n in names if n in self.modules]
        for n in submodules:
            self._add(n, node.lineno)
        if len(submodules) < len(names):
            self._add(base, node.lineno)


def collect() -> tuple[list[Import], dict[str, Path]]:
    modules = package_modules()
    found: list[Import] = []
    for name, path in modules.items():
        c = _Collector(name, path.name == '__init__.py', modules)
        c.visit(ast.parse(path.read_text(), str(path)))
        found += c.found
    return found, modules


def package_graph(found: list[Import]) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for imp in found:
        graph.setdefault(imp.source, set())
        if _within(imp.target, PKG) and imp.target != imp.source:
            graph[imp.source].add(imp.target)
    return graph


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def cycle_path(graph: dict[str, set[str]], comp: list[str]) -> list[str]:
    """Return a shortest cycle through the component's first module (breadth-first)."""
    start, members = comp[0], set(comp)
    parent: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph.get(v, ()) & members):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(parent[path[-1]])
                    return list(reversed(path)) + [start]
                if w not in parent:
                    parent[w] = v
                    nxt.append(w)
        frontier = nxt
    return comp


def reaches(graph, found, source: str) -> dict[str, list[str]]:
    """Every module and third-party name reachable from `source`, with one path to it."""
    third = {}
    for imp in found:
        if not _within(imp.target, PKG):
            third.setdefault(imp.source, set()).add(imp.target)
    paths = {source: [source]}
    todo = [source]
    while todo:
        v = todo.pop()
        for w in sorted(graph.get(v, set()) | third.get(v, set())):
            if w not in paths:
                paths[w] = paths[v] + [w]
                if w in graph:
                    todo.append(w)
    return paths


def comments(path: Path) -> dict[int, str]:
    out = {}
    for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
        if tok.type == tokenize.COMMENT:
            out[tok.start[0]] = tok.string.lstrip('#').strip()
    return out


@pytest.fixture(scope='module')
def imports():
    return collect()


def test_the_graph_sees_the_package(imports):
    found, modules = imports
    assert f'{PKG}.core.params' in modules and f'{PKG}.nodes.plant_node' in modules
    graph = package_graph(found)
    assert graph[f'{PKG}.nodes.plant_node'], 'the plant node imports package modules'
    # the resolver: a relative import names the module, `from pkg import mod` the module
    c = _Collector(f'{PKG}.core.x', False, modules)
    c.visit(ast.parse('from . import params\nfrom .plants import X\nfrom .. import wire\n'
                      'def f():\n    import numpy.linalg\n'))
    assert [(i.target, i.in_function) for i in c.found] == [
        (f'{PKG}.core.params', False), (f'{PKG}.core.plants', False), (f'{PKG}.wire', False),
        ('numpy', True)]


def test_no_import_cycle(imports):
    found, _ = imports
    graph = package_graph(found)
    where = {(i.source, i.target): i.line for i in found}
    cycles = []
    for comp in strongly_connected(graph):
        path = cycle_path(graph, comp)
        hops = ' -> '.join(f'{a} (line {where[a, b]})' for a, b in zip(path, path[1:]))
        cycles.append(f'{len(comp)} modules {comp}\n  e.g. {hops} -> {path[-1]}')
    assert not cycles, 'import cycles:\n' + '\n'.join(cycles)


def unit(name: str) -> str:
    """Return a module's layer: its first level below the package (core, nodes, ...)."""
    return '.'.join(name.split('.')[:2])


def test_no_cycle_between_layers(imports):
    found, _ = imports
    graph: dict[str, set[str]] = {}
    first: dict[tuple[str, str], Import] = {}
    for imp in found:
        a, b = unit(imp.source), unit(imp.target)
        graph.setdefault(a, set())
        if _within(imp.target, PKG) and imp.target != PKG and a != b:
            graph[a].add(b)
            first.setdefault((a, b), imp)
    cycles = []
    for comp in strongly_connected(graph):
        path = cycle_path(graph, comp)
        hops = [f'{a} -> {b} ({first[a, b].source} line {first[a, b].line} imports '
                f'{first[a, b].target})' for a, b in zip(path, path[1:])]
        cycles.append(f'{comp}:\n  ' + '\n  '.join(hops))
    assert not cycles, 'import cycles between layers:\n' + '\n'.join(cycles)


def test_layer_rules(imports):
    found, modules = imports
    graph = package_graph(found)
    broken = []
    for layer, forbidden, allowed in LAYERS:
        for name in sorted(m for m in modules if _within(m, layer)):
            if allowed and _within(name, allowed):
                continue
            if _within(forbidden, PKG):      # the package's own layers: direct edges
                for imp in found:
                    if imp.source == name and _within(imp.target, forbidden) \
                            and not (allowed and _within(imp.target, allowed)):
                        broken.append(f'{name} imports {imp.target} (line {imp.line})')
            else:                            # a third-party module: not even through another
                for target, path in reaches(graph, found, name).items():
                    if _within(target, forbidden):
                        broken.append(f'{name} reaches {forbidden}: {" -> ".join(path)}')
    assert not broken, 'layer rules broken:\n' + '\n'.join(broken)


def test_function_level_imports_say_why(imports):
    found, modules = imports
    stdlib = sys.stdlib_module_names
    hidden = []
    notes = {}
    for imp in found:
        if not imp.in_function or imp.target in stdlib:
            continue
        if imp.source not in notes:
            notes[imp.source] = comments(modules[imp.source])
        said = [notes[imp.source].get(n, '') for n in (imp.line, imp.line - 1)]
        if not any(s.startswith(REASONS) for s in said):
            hidden.append(f'{modules[imp.source].relative_to(ROOT)}:{imp.line}: {imp.target}')
    assert not hidden, (
        f'imports inside a function without a reason ({" / ".join(REASONS)}); '
        'hoist them, or say why on the line or the line above:\n' + '\n'.join(sorted(hidden)))
