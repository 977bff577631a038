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
The run configuration (``run_config``): one layout, one writer, one parser.

Layout (YAML; the first message of a bag, latched on ``run_config``, and
``metadata.yaml`` ``custom_data['run_config']``)::

    # continuum_control run configuration
    run:      {name, start_time, start_time_ns, package_version, ros_distro, host, ...}
    config:   {<every parameter of core.params.TABLE>: value, ...}

:func:`dump_run_config` writes it (the recorder through :func:`make_run_config`, the
RunLog exporter through :func:`config_yaml`); :func:`parse_run_config` reads it, and the
layout of older bags too (parameters at the top level, or under ``params`` /
``parameters``).
"""
from __future__ import annotations

import os
import socket
import time
from typing import Any, Mapping

import yaml

from .errors import BagError
from ..core import params as params_mod
from ..core.params import Config, ConfigError

RUN_CONFIG_TOPIC = 'run_config'
ROS_DISTRO = os.environ.get('ROS_DISTRO') or 'jazzy'
HEADER = '# continuum_control run configuration\n'
_CONFIG_KEYS = ('config', 'params', 'parameters')


def package_version() -> str:
    try:
        from importlib.metadata import version
        return version('continuum_control')
    except Exception:
        return 'unknown'


def dump_run_config(cfg: Mapping[str, Any], run: Mapping[str, Any] | None = None) -> str:
    """
    Return the ``run_config`` YAML.

    It holds ``run:`` (metadata, if any), then ``config:`` (every parameter, arrays as lists).
    """
    config = {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()}
    doc: dict[str, Any] = {}
    if run:
        doc['run'] = dict(run)
    doc['config'] = config
    return HEADER + yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)


def run_metadata(run_name: str, start_ns: int | None = None,
                 extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """
    Return the ``run:`` mapping of a live run.

    It holds the name, start wall time, package version, ROS distro, host and domain (plus
    ``extra``).
    """
    start_ns = time.time_ns() if start_ns is None else int(start_ns)
    run = {
        'name': run_name,
        'start_time': time.strftime('%Y-%m-%dT%H:%M:%S', time.gmtime(start_ns / 1e9))
        + f'.{(start_ns // 1_000_000) % 1000:03d}Z',
        'start_time_ns': start_ns,
        'package_version': package_version(),
        'ros_distro': ROS_DISTRO,
        'host': socket.gethostname(),
        'ros_domain_id': int(os.environ.get('ROS_DOMAIN_ID', '0') or 0),
    }
    run.update(extra or {})
    return run


def make_run_config(cfg: Mapping[str, Any], run_name: str, start_ns: int | None = None,
                    extra: Mapping[str, Any] | None = None) -> str:
    """Return the recorder's ``run_config``: :func:`dump_run_config` with :func:`run_metadata`."""
    return dump_run_config(cfg, run_metadata(run_name, start_ns, extra))


def assemble_config(reports: Mapping[str, Mapping[str, Any]], fallback: Mapping[str, Any]
                    ) -> tuple[Config, dict[str, Any]]:
    """
    Return the run's configuration from the nodes' reports.

    ``reports``: ``{node: {name: value}}``, the ``params`` of each ``<node>/config``. Each
    parameter comes from the nodes that declare it (the first of the table's ``nodes`` that
    reported it; nodes that disagree are listed); ``fallback`` (the recorder's own values: the
    table defaults unless it was given parameters) serves only for names no node reported. Returns
    (config, provenance) with provenance ``{'config_sources': {node: [names]}, 'not_reported':
    [names], 'config_conflicts': {name: {node: value}}}`` (empty entries left out). Raises
    :class:`ConfigError` when the merged values break a rule.
    """
    values: dict[str, Any] = {}
    sources: dict[str, list[str]] = {}
    absent: list[str] = []
    conflicts: dict[str, dict[str, Any]] = {}
    for p in params_mod.TABLE:
        given = {n: r[p.name] for n, r in reports.items() if p.name in r}
        if not given:
            values[p.name] = fallback[p.name]
            absent.append(p.name)
            continue
        order = [n for n in p.nodes if n in given] + sorted(n for n in given
                                                            if n not in p.nodes)
        node = order[0]
        values[p.name] = given[node]
        sources.setdefault(node, []).append(p.name)
        norm = {n: (list(v) if isinstance(v, (tuple, list)) else v) for n, v in given.items()}
        if any(v != norm[node] for v in norm.values()):
            conflicts[p.name] = norm
    cfg = params_mod.validate(values)
    prov: dict[str, Any] = {'config_sources': sources}
    if absent:
        prov['not_reported'] = absent
    if conflicts:
        prov['config_conflicts'] = conflicts
    return cfg, prov


def config_yaml(cfg: Mapping[str, Any], meta: Mapping[str, Any] | None = None) -> str:
    """Return the exporter's ``run_config`` (``meta``: the ``run:`` mapping)."""
    return dump_run_config(cfg, meta)


def parse_run_config(text: str | None, *, strict: bool = False
                     ) -> tuple[Config, dict, list[str]]:
    """
    Return the validated parameters and the metadata in a ``run_config`` YAML text.

    Parameters are the keys of the parameter table under ``config`` (or ``params`` /
    ``parameters``, or at the top level: older bags); everything else is metadata
    (``meta['run']``: the run mapping). An older run's unknown keys are dropped, values the
    current table refuses fall back to the default; each such change is a note. Returns
    (config, metadata, notes). ``strict``: any note is a :class:`BagError` instead.
    """
    cfg, meta, notes = _parse(text)
    if strict and notes:
        raise BagError(f'not a complete run_config: {notes[0]}')
    return cfg, meta, notes


def _parse(text: str | None) -> tuple[Config, dict, list[str]]:
    notes: list[str] = []
    if not text:
        notes.append('no run_config: parameters are the defaults of the current table')
        return params_mod.validate({}), {}, notes
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0]
        notes.append(f'run_config is not valid YAML ({first}): parameters are the defaults')
        return params_mod.validate({}), {}, notes
    if not isinstance(doc, dict):
        notes.append('run_config is not a mapping: parameters are the defaults')
        return params_mod.validate({}), {'run_config': doc}, notes
    values: dict[str, Any] = {}
    meta: dict[str, Any] = {}
    for key, val in doc.items():
        if key in _CONFIG_KEYS and isinstance(val, dict):
            values.update(val)
        elif key in params_mod.PARAMS:
            values[key] = val
        else:
            meta[key] = val
    unknown = [k for k in values if k not in params_mod.PARAMS]
    for k in unknown:
        meta.setdefault('unknown_params', {})[k] = values.pop(k)
    if unknown:
        notes.append('run_config has parameters the current table does not know (ignored): '
                     + ', '.join(sorted(unknown)))
    absent = [p.name for p in params_mod.TABLE if p.name not in values]
    if absent:
        notes.append('run_config lacks ' + ', '.join(absent) + ' (defaults used)')
    try:
        return params_mod.validate(values), meta, notes
    except ConfigError:
        pass
    bad = []
    for k in list(values):
        try:
            params_mod.validate({k: values[k]})
        except ConfigError:
            bad.append(k)
            values.pop(k)
    try:
        cfg = params_mod.validate(values)
    except ConfigError as exc:
        notes.append(f'run_config breaks the rules of the current table ({exc}); '
                     'parameters are the defaults')
        return params_mod.validate({}), meta, notes
    notes.append('run_config values refused by the current table (defaults used): '
                 + ', '.join(bad))
    return cfg, meta, notes
