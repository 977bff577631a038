"""The configuration of every command that takes parameters (``bringup``, ``loop``,
``paper_compare``): ``--config FILE``, the command's own options, ``--set NAME=VALUE``.

They merge in that order (a later one wins) over the parameter table's defaults and are
checked once with :func:`params.validate`, so a broken rule is one :class:`ConfigError`
naming the value and the rule, before anything runs. ROS-free.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import yaml

from continuum_control.core import params
from continuum_control.core.params import Config, ConfigError

#: start-up parameters outside the table that a params file may hold (a run's own file
#: does): not configuration of the method, so they are not merged
NODE_EXTRAS = {'plant': {'wait_for_nodes', 'start_timeout'}}


def parse_set(items: Iterable[str] | None) -> dict[str, Any]:
    """``NAME=VALUE`` pairs; VALUE is read as YAML (``2.5``, ``true``, ``[0.1, 0.2]``)."""
    out: dict[str, Any] = {}
    for item in items or ():
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or not name:
            raise ConfigError(f'--set {item!r}: expected NAME=VALUE, e.g. --set tau_max=2.5')
        try:
            out[name] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(f'--set {item!r}: VALUE is not valid YAML') from None
    return out


def file_values(path: str | Path) -> dict[str, Any]:
    """Every section of a ``node: ros__parameters:`` file merged into one dict.

    The recorder's own parameters (``output_dir``, ``run_name``, ...) and the plant's
    start-up ones (:data:`NODE_EXTRAS`) are left out; any other unknown name is refused by
    ``params.validate`` later (a typo must not pass silently).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f'--config {path}: no such file')
    sections = params.load_yaml(path)
    merged: dict[str, Any] = {}
    for node, values in sections.items():
        for k, v in values.items():
            if k not in params.PARAMS and (node == 'recorder' or k == 'run_id'
                                           or k in NODE_EXTRAS.get(node, ())):
                continue
            merged[k] = v
    return merged


def add_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup, *,
                  config_help: str | None = None, set_help: str | None = None) -> None:
    """``--config FILE`` and ``--set NAME=VALUE`` (repeatable) on ``parser``."""
    parser.add_argument('--set', action='append', metavar='NAME=VALUE', default=[],
                        help=set_help or 'any parameter of the table, e.g. --set tau_max=2.5 '
                                         '(repeatable; wins over everything else)')
    parser.add_argument('--config', metavar='FILE',
                        help=config_help or 'params file (node: ros__parameters: ...); '
                                            'default the parameter table\'s defaults')


def build_config(args: argparse.Namespace, options: Mapping[str, Any] | None = None, *,
                 default_file: str | Path | Callable[[], str | Path] | None = None) -> Config:
    """The validated configuration of a command line.

    ``args.config`` (else ``default_file``, a path or a function returning one; else the
    table's defaults), then ``options`` (the values the command's own options ask for),
    then ``args.set``; one :func:`params.validate` over the result.
    """
    source = args.config if getattr(args, 'config', None) else default_file
    if callable(source):
        source = source()
    merged = file_values(source) if source is not None else {}
    merged.update(options or {})
    merged.update(parse_set(getattr(args, 'set', None)))
    return params.validate(merged)
