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
The configuration of every command that takes parameters, and what every command line shares.

The commands are ``bringup``, ``loop`` and ``paper_compare``; their configuration comes from
``--config FILE``, the command's own options and ``--set NAME=VALUE``. Every command line shares a
parser whose errors are one line (exit code 2), the numeric option type (finite, in range) and the
check of an output directory.

The three sources merge in that order (a later one wins) over the parameter table's defaults and
are checked once with :func:`params.validate`, so a broken rule is one :class:`ConfigError` naming
the value and the rule, before anything runs. A params file is read with limits and its sections
apply as rcl applies them (``paramsfile.read_sections`` / ``paramsfile.file_values``: ``/**``,
``/**/node``, ``/ns/node``; two sections giving one parameter different values are refused).
ROS-free.
"""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import sys
import tempfile
from typing import Any, Callable, Iterable, Mapping, NoReturn, Sequence

from continuum_control.core import params, paramsfile
from continuum_control.core.params import Config, ConfigError, cut, cut_path, short
from continuum_control.executables import EXECUTABLES

#: start-up parameters outside the table that a params file may hold (a run's own file
#: does): not configuration of the method, so they are not merged
NODE_EXTRAS = {'plant': {'wait_for_nodes', 'start_timeout', 'run_id'},
               'trajectory': {'run_id'}, 'jacobian_estimator': {'run_id'},
               'controller': {'run_id'}}

#: longest ``--set`` value [characters]
MAX_SET_CHARS = 10_000

EXIT_USAGE = 2


# --------------------------------------------------------------------------------------
# one-line errors
# --------------------------------------------------------------------------------------

def one_line(message: Any, limit: int = 300) -> str:
    """
    Return ``message`` as one line.

    The lines of a multi-problem :class:`ConfigError` are joined with ``; ``
    (``invalid configuration: a; b``), and the text is cut to ``limit`` characters.
    """
    lines = [ln.strip() for ln in str(message).splitlines() if ln.strip()]
    if len(lines) > 1 and lines[0].endswith(':'):
        text = lines[0] + ' ' + '; '.join(lines[1:])
    else:
        text = '; '.join(lines)
    return cut(text, limit)


def error_line(prog: str, e: BaseException | str) -> str:
    """Return the one line a command prints for a bad configuration or option."""
    return f'{prog}: {one_line(e)}'


class Parser(argparse.ArgumentParser):
    """
    An ``ArgumentParser`` whose usage errors are one line on stderr, with exit code 2.

    The line reads ``prog: error: ...; see prog --help``. Subcommand parsers are of this class too.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f'{self.prog}: error: {one_line(message, 240)} '
                              f'(see {self.prog} --help)\n')


def number(low: float | None = None, high: float | None = None, *, integer: bool = False,
           low_open: bool = False, what: str = '') -> Callable[[str], float | int]:
    """
    Return the argparse ``type`` of a numeric option.

    It takes a finite number (an integer with ``integer``) in ``[low, high]`` (``low_open``:
    ``(low, high]``). NaN, inf, a number out of range or not a number is refused with the rule; the
    value is cut to 80 chars.
    """
    lo = '(-inf' if low is None else ('(' if low_open else '[') + f'{low:g}'
    hi = 'inf)' if high is None else f'{high:g}]'
    rng = f'{lo}, {hi}'
    kind = 'an integer' if integer else 'a finite number'

    def parse(text: str) -> float | int:
        shown = short(text)
        try:
            value = float(text) if not integer else int(text, 10)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f'{shown}: expected {kind} in {rng}') from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f'{shown}: must be finite (a number in {rng})')
        if (low is not None and (value < low or (low_open and value == low))) or \
                (high is not None and value > high):
            raise argparse.ArgumentTypeError(f'{shown}: must be in {rng}'
                                             + (f' ({what})' if what else ''))
        return value

    parse.__name__ = 'integer' if integer else 'number'  # argparse names it on errors
    return parse


def check_out_dir(path: str | Path, what: str = '--out') -> Path:
    """
    Refuse (:class:`ConfigError`) an output directory that cannot be used.

    It is refused when it is a regular file, lies under a regular file, or cannot be written
    (tried: a temporary file is made and removed in it, or in its nearest existing parent when it
    does not exist yet). Creates nothing.
    """
    p = Path(path)
    shown = cut_path(path)
    if p.is_symlink() and not p.exists():
        raise ConfigError(f'{what} {shown}: a symbolic link to {cut_path(os.readlink(p))}, '
                          'which does not exist')
    if p.exists() and not p.is_dir():
        raise ConfigError(f'{what} {shown}: exists and is not a directory')
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError(f'{what} {shown}: {cut_path(probe)} is not a directory')
    try:
        fd, name = tempfile.mkstemp(prefix='.write-check-', dir=probe)
    except OSError as e:
        raise ConfigError(f'{what} {shown}: cannot write in {cut_path(probe)} '
                          f'({e.strerror or type(e).__name__})') from None
    os.close(fd)
    os.unlink(name)
    return p


def check_out_file(path: str | Path, what: str = '--output') -> Path:
    """Refuse an output file that is a directory or whose directory cannot be written."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f'{what} {cut_path(path)}: is a directory, expected a file name')
    check_out_dir(p.parent if str(p.parent) else Path('.'), what=f'{what} {cut_path(path)}:'
                  ' its directory')
    return p


# --------------------------------------------------------------------------------------
# --config and --set
# --------------------------------------------------------------------------------------

def parse_set(items: Iterable[str] | None) -> dict[str, Any]:
    """
    Return the values of ``NAME=VALUE`` pairs, each VALUE read as YAML.

    A VALUE is YAML such as ``2.5``, ``true`` or ``[0.1, 0.2]``, read with the bounds of a params
    file (depth, alias expansion, size).
    """
    out: dict[str, Any] = {}
    for item in items or ():
        name, sep, text = item.partition('=')
        name = name.strip()
        shown = short(item)
        if not sep or not name:
            raise ConfigError(f'--set {shown}: expected NAME=VALUE, e.g. --set tau_max=2.5')
        if len(text) > MAX_SET_CHARS:
            raise ConfigError(f'--set {cut(name, 40)}=...: the value has {len(text)} '
                              f'characters, more than {MAX_SET_CHARS}')
        value = paramsfile.parse_yaml(text, f'--set {cut(name, 40)}') if text.strip() else None
        if name in out and not paramsfile.same_value(out[name], value):
            raise ConfigError(f'--set {cut(name, 40)} given twice ({short(out[name], 30)} and '
                              f'{short(value, 30)}): give it once')
        out[name] = value
    return out


def file_values(path: str | Path, namespace: str | None = None) -> dict[str, Any]:
    """
    Return the values of a ``node: ros__parameters:`` file as one configuration.

    They are read by ``paramsfile.file_values``: every section applied as rcl applies it to the
    graph's nodes in ``namespace``, conflicts refused.

    The recorder's own parameters (``output_dir``, ``run_name``, ...) and the plant's start-up ones
    (:data:`NODE_EXTRAS`) are left out; any other unknown name is refused by ``params.validate``
    later (a typo must not pass silently).
    """
    return paramsfile.file_values(path, namespace, what='--config', skip=NODE_EXTRAS)


def add_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup, *,
                  config_help: str | None = None, set_help: str | None = None) -> None:
    """``--config FILE`` and ``--set NAME=VALUE`` (repeatable) on ``parser``."""
    parser.add_argument('--set', action='append', metavar='NAME=VALUE', default=[],
                        help=set_help or 'any parameter of the table, e.g. --set tau_max=2.5 '
                                         '(repeatable; wins over everything else)')
    parser.add_argument('--config', metavar='FILE',
                        help=config_help or 'params file (node: ros__parameters: ...); '
                                            "default the parameter table's defaults")


def build_config(args: argparse.Namespace, options: Mapping[str, Any] | None = None, *,
                 default_file: str | Path | Callable[[], str | Path] | None = None) -> Config:
    """
    Return the validated configuration of a command line.

    ``args.config`` (else ``default_file``, a path or a function returning one; else the
    table's defaults), then ``options`` (the values the command's own options ask for),
    then ``args.set``; one :func:`params.validate` over the result. The file's sections
    apply to the nodes in ``args.namespace`` (when the command has that option).
    """
    source = args.config if getattr(args, 'config', None) else default_file
    if callable(source):
        source = source()
    namespace = getattr(args, 'namespace', None)
    from_file = file_values(source, namespace) if source is not None else {}
    sets = parse_set(getattr(args, 'set', None))
    merged = {**from_file, **(options or {}), **sets}
    try:
        return params.validate(merged)
    except ConfigError as e:
        # the file's own values break a rule (not what the options changed): name the file
        own = {k: v for k, v in from_file.items() if k not in merged or merged[k] is v}
        try:
            params.validate(own)
        except ConfigError:
            raise ConfigError(f'--config {cut_path(source)}: {e}') from None
        raise


# --------------------------------------------------------------------------------------
# a node's --ros-args --params-file
# --------------------------------------------------------------------------------------

def _ros_args(args: Sequence[str] | None) -> list[tuple[str, str]]:
    """
    Return the ``(option, value)`` pairs inside ``--ros-args`` of a command line.

    The options are ``--params-file F`` and ``-r/--remap A:=B``. A command line of ``None`` is
    ``sys.argv``.
    """
    argv = list(sys.argv if args is None else args)
    out, in_ros = [], False
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == '--ros-args':
            in_ros = True
        elif a == '--':
            in_ros = False
        elif in_ros and a in ('--params-file', '-r', '--remap') and i + 1 < len(argv):
            out.append(('--remap' if a == '-r' else a, argv[i + 1]))
            i += 1
        i += 1
    return out


def params_files(args: Sequence[str] | None) -> list[str]:
    """Return the ``--params-file FILE`` arguments inside ``--ros-args`` of a command line."""
    return [v for o, v in _ros_args(args) if o == '--params-file']


def node_of(factory: Any) -> str | None:
    """
    Return the node name of a node class of the executable table, else None.

    The nodes are named as their executable.
    """
    name = getattr(factory, '__name__', None)
    return next((e.name for e in EXECUTABLES.values()
                 if e.node_class is not None and e.node_class == name), None)


def check_params_files(args: Sequence[str] | None, node: str | None = None) -> None:
    """
    Check every ``--params-file`` of a node's command line before rcl reads it.

    The check covers the file's limits and shape (``paramsfile.read_sections``), and, for the node
    ``node`` (its default name; ``__node:=`` / ``__ns:=`` remaps applied), sections that give one
    parameter different values. Raises :class:`ConfigError` (exit 2, one line).
    """
    pairs = _ros_args(args)
    remaps = dict(v.split(':=', 1) for o, v in pairs if o == '--remap' and ':=' in v)
    name = remaps.get('__node', remaps.get('__name', node))
    for o, f in pairs:
        if o != '--params-file':
            continue
        sections = paramsfile.read_sections(f, '--params-file')
        if name is not None:
            paramsfile.node_values(sections, paramsfile.fqn(name, remaps.get('__ns')),
                                   f'--params-file {cut_path(f)}')
