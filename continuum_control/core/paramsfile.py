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
The rcl params-file engine: a ``node: ros__parameters:`` file read as rcl reads it.

The file is read with limits (:data:`MAX_FILE_BYTES`, :data:`MAX_DEPTH`, :data:`MAX_NODES`)
and a bounded safe YAML loader; its sections apply to a node as rcl applies them (``/**``,
``/**/node``, ``/ns/node``), two sections giving one node one parameter differently are
refused, and the values of every node merge into one configuration validated by the
parameter table (:mod:`continuum_control.core.params`). :func:`to_yaml_sections` writes
the other way: a configuration as a params file's sections.

This module imports the table; the table imports nothing of it.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import re
from typing import Any, Iterable, Mapping

from .params import (
    Config,
    ConfigError,
    cut,
    cut_path,
    node_params,
    NODES,
    PARAMS,
    short,
    TABLE,
    validate,
)

#: a params file larger than this is refused before it is parsed [bytes]
MAX_FILE_BYTES = 1_000_000
#: deepest nesting of mappings / lists a params file or a ``--set`` value may have
MAX_DEPTH = 20
#: most YAML nodes a document may expand to, an alias counting its anchor's whole size
#: at every use (a "billion laughs" document is refused while it is composed)
MAX_NODES = 200_000
#: the nodes a params file of the graph may address (the table's four and the recorder)
RUN_NODES = (*NODES, 'recorder')

_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*$')


def _loader_class():
    import yaml  # start-up cost: yaml only when a params file is read

    class BoundedLoader(yaml.SafeLoader):
        """The safe loader with a depth limit and a bound on the expanded node count."""

        def __init__(self, stream):
            super().__init__(stream)
            self._depth = 0
            self._count = 0
            self._sizes: dict[int, int] = {}

        def _add(self, n: int) -> None:
            self._count += n
            if self._count > MAX_NODES:
                raise ConfigError(f'expands to more than {MAX_NODES} YAML nodes '
                                  '(aliases counted at every use): refused')

        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                anchor = self.peek_event().anchor
                node = self.anchors.get(anchor)
                if node is not None:
                    size = self._sizes.get(id(node))
                    if size is None:
                        raise ConfigError(f'alias *{short(anchor, 40)} refers to a node '
                                          'that contains it: refused')
                    self._add(size)
                return super().compose_node(parent, index)
            self._depth += 1
            if self._depth > MAX_DEPTH:
                raise ConfigError(f'nested deeper than {MAX_DEPTH} levels: refused')
            before = self._count
            self._add(1)
            try:
                node = super().compose_node(parent, index)
            finally:
                self._depth -= 1
            self._sizes[id(node)] = self._count - before
            return node

        def construct_mapping(self, node, deep=False):
            # a key given twice would silently keep the later value
            seen: dict = {}
            for key, _ in node.value:
                if isinstance(key, yaml.ScalarNode) and key.tag != 'tag:yaml.org,2002:merge':
                    if (key.tag, key.value) in seen:
                        raise ConfigError(
                            f'key {short(key.value, 40)} given twice (lines '
                            f'{seen[key.tag, key.value]} and {key.start_mark.line + 1})')
                    seen[key.tag, key.value] = key.start_mark.line + 1
            return super().construct_mapping(node, deep=deep)

    # launch_ros writes a node's dict parameters to its own params file with ``yaml.dump``
    # of the evaluated values, where every list is a tuple: ``!!python/tuple [a, b]``.
    # rcl's parser ignores the tag and reads a sequence; so does this loader (and nothing
    # else of the python/ tags, which would build objects)
    BoundedLoader.add_constructor('tag:yaml.org,2002:python/tuple',
                                  BoundedLoader.construct_sequence)
    return BoundedLoader


def parse_yaml(text: str, where: str) -> Any:
    """
    ``text`` as YAML with the safe loader, bounded (:data:`MAX_DEPTH`, :data:`MAX_NODES`).

    Any problem is one short :class:`ConfigError` naming ``where``.
    """
    import yaml  # start-up cost: yaml only when a params file is read

    loader = _loader_class()(text)
    try:
        return loader.get_single_data()
    except ConfigError as e:
        raise ConfigError(f'{where}: {e}') from None
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        at = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
        what = e.problem or e.context or 'not valid YAML'
        raise ConfigError(f'{where}: not valid YAML{at}: {cut(str(what))}') from None
    except yaml.YAMLError as e:
        raise ConfigError(f'{where}: not valid YAML: {cut(str(e))}') from None
    except RecursionError:
        raise ConfigError(f'{where}: nested too deeply: refused') from None
    finally:
        loader.dispose()


def read_text(path: str | Path, what: str = '--config') -> str:
    """
    Return the text of a params file, refused (one :class:`ConfigError`) when it is missing.

    Not a regular file, larger than :data:`MAX_FILE_BYTES`, empty, binary or not UTF-8.
    """
    import stat

    where = f'{what} {cut_path(path)}'
    try:
        st = Path(path).stat()
    except FileNotFoundError:
        raise ConfigError(f'{where}: no such file') from None
    except OSError as e:
        raise ConfigError(f'{where}: cannot read it ({e.strerror})') from None
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f'{where}: is a directory, expected a params file') from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f'{where}: not a regular file') from None
    if st.st_size > MAX_FILE_BYTES:
        raise ConfigError(f'{where}: {st.st_size} bytes, larger than the limit of '
                          f'{MAX_FILE_BYTES} bytes for a params file')
    try:
        with open(path, 'rb') as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise ConfigError(f'{where}: cannot read it ({e.strerror})') from None
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(f'{where}: larger than the limit of {MAX_FILE_BYTES} bytes for a '
                          'params file')
    if data[:2] in (b'\xff\xfe', b'\xfe\xff') or data[:4] in (b'\x00\x00\xfe\xff',
                                                              b'\xff\xfe\x00\x00'):
        raise ConfigError(f'{where}: UTF-16/UTF-32 text: save it as UTF-8')
    if b'\x00' in data:
        raise ConfigError(f'{where}: binary (NUL bytes), expected a YAML params file')
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as e:
        raise ConfigError(f'{where}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset '
                          f'{e.start})') from None
    if text.startswith('\ufeff'):
        text = text[1:]
    if not text.strip():
        raise ConfigError(f'{where}: empty, expected node: ros__parameters: sections')
    return text


@dataclass(frozen=True)
class Section:
    """
    One ``ros__parameters`` block of a params file.

    ``name`` as written (nested namespaces joined with ``/``), ``pattern`` the fully qualified node
    name it applies to as rcl reads it (``/controller``, ``/**``, ``/**/controller``,
    ``/ns/plant``), ``values`` its parameters (nested names joined with ``.``, as rcl does).
    """

    name: str
    pattern: str
    values: dict

    def applies_to(self, fqn: str) -> bool:
        """Whether rcl applies this section to the node ``fqn`` (``/ns/name``)."""
        return _match(self.pattern.strip('/').split('/'), fqn.strip('/').split('/'))


def _match(pat: list[str], name: list[str]) -> bool:
    if not pat:
        return not name
    head, rest = pat[0], pat[1:]
    if head == '**':
        return any(_match(rest, name[i:]) for i in range(len(name) + 1))
    if not name:
        return False
    return (head == '*' or head == name[0]) and _match(rest, name[1:])


def _key(k: Any, where: str) -> str:
    if not isinstance(k, str):
        raise ConfigError(f'{where}: key {short(k)} is not a name')
    return k


def _flatten(values: Mapping, prefix: str, where: str, out: dict) -> None:
    for k, v in values.items():
        name = prefix + _key(k, where)
        if isinstance(v, dict):
            _flatten(v, name + '.', where, out)
        else:
            out[name] = v


def _sections(node: Any, path: list[str], where: str, out: list[Section]) -> None:
    here = '/'.join(path)
    if not isinstance(node, dict):
        kind = 'a list' if isinstance(node, list) else f'the value {short(node)}'
        raise ConfigError(f'{where}: {here or "the top level"} is {kind}, expected a mapping '
                          + ('of node names' if not path else 'with ros__parameters'))
    if not node:
        raise ConfigError(f'{where}: {here or "the top level"} is empty, expected '
                          + ('node: ros__parameters: sections' if not path
                             else 'ros__parameters'))
    for k, v in node.items():
        k = _key(k, where)
        if k == 'ros__parameters':
            if not path:
                raise ConfigError(f'{where}: ros__parameters at the top level: put it under '
                                  'a node name (controller:, /**:)')
            if not isinstance(v, dict):
                kind = 'a list' if isinstance(v, list) else f'the value {short(v)}'
                raise ConfigError(f'{where}: {here}.ros__parameters is {kind}, expected a '
                                  'mapping of parameter names')
            values: dict = {}
            _flatten(v, '', where, values)
            tokens = [t for part in path for t in part.strip('/').split('/')]
            for t in tokens:
                if t not in ('*', '**') and not _TOKEN.match(t):
                    raise ConfigError(f'{where}: section {short(here)}: {short(t)} is not a '
                                      'node name or namespace (letters, digits, _; or * / **)')
            out.append(Section(here, '/' + '/'.join(tokens), values))
        else:
            _sections(v, [*path, k], where, out)


def read_sections(path: str | Path, what: str = '--config') -> list[Section]:
    """
    Every ``ros__parameters`` section of a params file, in file order, checked.

    The file (:func:`read_text`), the YAML (:func:`parse_yaml`), and the shape (a mapping of node
    names, each a mapping holding ``ros__parameters`` or nested namespaces, each
    ``ros__parameters`` a mapping); a problem is one :class:`ConfigError` with the path of the key.
    """
    where = f'{what} {cut_path(path)}'
    data = parse_yaml(read_text(path, what), where)
    out: list[Section] = []
    _sections(data, [], where, out)
    return out


def node_values(sections: Iterable[Section], fqn: str, where: str = 'params file'
                ) -> tuple[dict[str, Any], dict[str, str]]:
    """
    Return the values rcl gives the node ``fqn`` from ``sections``, with each one's section.

    Every section that applies to the node counts; per name, the section it comes from is returned
    too. Two sections that apply to the same node and give one parameter different values are
    refused (rcl would keep the later one in file order, whichever is more specific).
    """
    values: dict[str, Any] = {}
    source: dict[str, str] = {}
    for s in sections:
        if not s.applies_to(fqn):
            continue
        for k, v in s.values.items():
            if k in values and not same_value(values[k], v):
                raise ConfigError(
                    f'{where}: {cut(k, 40)} is {short(values[k], 30)} in section '
                    f'{short(source[k], 40)} but {short(v, 30)} in section '
                    f'{short(s.name, 40)}, both apply to node {fqn}: give it once')
            if k not in values:
                values[k], source[k] = v, s.name
    return values, source


def same_value(a: Any, b: Any) -> bool:
    """
    Whether two values of a parameter are the same as rcl would give them.

    ``1`` and ``1.0`` are; ``True`` and ``1`` are not.
    """
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def fqn(node: str, namespace: str | None = None) -> str:
    """``/ns/node`` (``namespace`` None or ``/``: ``/node``)."""
    ns = (namespace or '/').strip('/')
    return f'/{ns}/{node}' if ns else f'/{node}'


#: nodes that run beside the graph and may have a section in its params file (their
#: values are not the graph's): the simulated lab robot (``nodes/robot_sim_node.py``)
BESIDE_NODES = ('robot_sim',)


def _node_table(path: str | Path, namespace: str | None, nodes: Iterable[str], what: str
                ) -> tuple[str, dict[str, tuple[dict[str, Any], dict[str, str]]]]:
    where = f'{what} {cut_path(path)}'
    sections = read_sections(path, what)
    names = {n: fqn(n, namespace) for n in nodes}
    # a section of a node beside the graph (the simulated lab robot) is not a misspelt one
    beside = [fqn(n, namespace) for n in BESIDE_NODES] + [fqn(n, None) for n in BESIDE_NODES]
    for s in sections:
        if not any(s.applies_to(f) for f in [*names.values(), *beside]):
            raise ConfigError(f'{where}: section {short(s.name)} applies to no node of the '
                              f'graph ({", ".join(names.values())})')
    return where, {n: node_values(sections, f, where) for n, f in names.items()
                   if any(s.applies_to(f) for s in sections)}


def load_yaml(path: str | Path, namespace: str | None = None,
              nodes: Iterable[str] = RUN_NODES, what: str = 'params file'
              ) -> dict[str, dict[str, Any]]:
    """
    Read a ``node: ros__parameters:`` file into ``{node: {name: value}}``.

    For each of ``nodes`` (in ``namespace``) that a section applies to, the values rcl would give
    it (``/**``, ``/**/node``, ``/ns/node`` ... apply as rcl applies them; conflicting sections
    refused, see :func:`node_values`). A section that applies to none of ``nodes`` is refused (a
    misspelt node name must not pass silently).
    """
    return {n: v for n, (v, _) in _node_table(path, namespace, nodes, what)[1].items()}


def file_values(path: str | Path, namespace: str | None = None, what: str = '--config',
                skip: Mapping[str, Iterable[str]] | None = None) -> dict[str, Any]:
    """
    Return one set of values from every node's section of a params file.

    A graph runs with one configuration: this is what :func:`load_yaml` gives each node, merged. A
    parameter that two nodes would get with different values is refused, naming both sections and
    values (the measured trap: ``controller: tau_max: 2.0`` beside ``recorder: tau_max: 3.5`` ran
    the controller with 3.5). ``skip``: per node, names outside the table that are left out (the
    recorder's own ``output_dir`` ... are always left out).
    """
    where, table = _node_table(path, namespace, RUN_NODES, what)
    merged: dict[str, Any] = {}
    origin: dict[str, str] = {}
    for node, (values, source) in table.items():
        for k, v in values.items():
            if k not in PARAMS and (node == 'recorder' or k in (skip or {}).get(node, ())):
                continue
            if k in merged and not same_value(merged[k], v):
                raise ConfigError(
                    f'{where}: {cut(k, 40)} is {short(merged[k], 30)} in section '
                    f'{short(origin[k], 40)} but {short(v, 30)} in section '
                    f'{short(source[k], 40)}: the graph runs with one value, give it once '
                    '(or the same in both)')
            if k not in merged:
                merged[k], origin[k] = v, source[k]
    return merged


def config_from_yaml(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Config:
    """One validated :class:`Config` from every section of a params file plus overrides."""
    merged = file_values(path, what='params file')
    merged.update(overrides or {})
    return validate(merged)


def to_yaml_sections(cfg: Mapping[str, Any], recorder: bool = False
                     ) -> dict[str, dict[str, Any]]:
    """
    Return ``{node: {'ros__parameters': {...}}}`` for writing a params file from a config.

    Each node of the table gets the parameters it declares; ``recorder``: also the recorder's
    section, the whole table (the recorder validates and records the run's configuration; without
    its section it would check the table's defaults).
    """
    def plain(v: Any) -> Any:
        return list(v) if isinstance(v, tuple) else v

    out = {node: {'ros__parameters': {p.name: plain(cfg[p.name]) for p in node_params(node)}}
           for node in NODES}
    if recorder:
        out['recorder'] = {'ros__parameters': {p.name: plain(cfg[p.name]) for p in TABLE}}
    return out
