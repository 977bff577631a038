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
A run's configuration and its directory.

The validated configuration of each path (the ``--config`` file, the options, ``--set``), the
namespace, the params file every node starts with, and the run directory (its name, the params
file, the plant's files).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
from typing import Any, Mapping, Sequence

from continuum_control.bag.locate import RUN_LOGS, RUN_PARAMS
from continuum_control.bringup.graph import PACKAGE, START_ORDER
from continuum_control.cli import config as cli_config
from continuum_control.core import params, paramsfile
from continuum_control.core.params import Config, ConfigError
from continuum_control.core.paths import SHAPES
from continuum_control.core.plants import PLANTS
import yaml

#: the plant's state file in the run directory (removed when the run ends)
PLANT_STATE = 'plant.state'
#: the estimator's, beside it (a restarted estimator takes its J and K back from it)
ESTIMATOR_STATE = 'jacobian_estimator.state'


def normalise_namespace(ns: str | None) -> str:
    """
    ``''`` (the root) or ``/a/b`` (leading slash, no trailing one).

    ValueError when it is not a valid ROS namespace.
    """
    ns = (ns or '').strip()
    if ns in ('', '/'):
        return ''
    ns = '/' + ns.strip('/')
    for part in ns[1:].split('/'):
        if not part or not (part[0].isalpha() or part[0] == '_') or not all(
                c.isalnum() or c == '_' for c in part):
            raise ValueError(f'namespace {ns!r}: each part must be letters, digits and _, '
                             'not starting with a digit')
    return ns


def default_config_file() -> Path:
    """
    Return the package's ``config/defaults.yaml``.

    The installed share directory when there is one, else the source tree that holds this package.
    """
    candidates = []
    try:
        # optional: ament_index_python, only when installed
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / 'config'
                          / 'defaults.yaml')
    except Exception:  # not an ament install (pip / venv): fall through
        pass
    candidates.append(Path(__file__).resolve().parents[2] / 'config' / 'defaults.yaml')
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'config' / 'defaults.yaml')
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError('config/defaults.yaml of the package not found (looked in '
                      + ', '.join(str(c) for c in candidates) + '); pass --config FILE')


def option_values(args: argparse.Namespace) -> tuple[dict[str, Any], list[str]]:
    """Return the table values the command-line options ask for, and notes for the user."""
    v: dict[str, Any] = {}
    notes: list[str] = []
    for opt, name in (('plant', 'plant'), ('timing', 'timing'), ('rate', 'rate'),
                      ('tip_noise', 'tip_noise'), ('tension_noise', 'tension_noise'),
                      ('backlash', 'backlash'), ('max_steps', 'max_steps')):
        val = getattr(args, opt)
        if val is not None:
            v[name] = val
    if args.delay is not None:
        v['delay_steps'] = args.delay
    if args.wall:
        v['wall_enabled'] = True
    if args.gain_step is not None:
        v['gain_step_time'], v['gain_step_factor'] = args.gain_step
    if args.estimate_stiffness:
        v['estimate_stiffness'] = True
    return v, notes


def build_configs(args: argparse.Namespace) -> tuple[list[Config], list[str]]:
    """
    One validated :class:`Config` per path, and notes.

    Raises :class:`ConfigError`.
    """
    opts, notes = option_values(args)
    # the file, the options, --set; every rule, before anything starts
    base = cli_config.build_config(args, opts, default_file=default_config_file)
    if args.duration is not None:
        if args.max_steps is not None:
            raise ConfigError('--duration and --max-steps: give one of them')
        steps = max(1, int(math.ceil(args.duration * float(base['rate']) - 1e-9)))
        base = base.with_(max_steps=steps)
        notes.append(f'--duration {args.duration:g} s at {base["rate"]:g} Hz: '
                     f'{steps} tracking steps')
    paths = list(SHAPES) if args.path == 'all' else [args.path]
    notes.extend(own_settings_note(getattr(args, 'config', None)))
    return [base.with_(path=p) for p in paths], notes


#: parameters of a params file the bringup sets itself for every run
BRINGUP_SETS = {'output_dir': '--out', 'run_name': 'one per run',
                'run_id': 'one per run'}


def own_settings_note(config: str | Path | None) -> list[str]:
    """
    Return a note when the ``--config`` file sets what the bringup sets itself for every run.

    Those settings (``output_dir``, ``run_name``, ``run_id``) are not taken, and the user is told
    (they used to be replaced silently).
    """
    if not config:
        return []
    try:
        sections = paramsfile.read_sections(config)
    except ConfigError:
        return []
    found = sorted({k for sec in sections for k in sec.values if k in BRINGUP_SETS})
    if not found:
        return []
    return [f'--config {cli_config.cut_path(config)} sets {", ".join(found)}: not taken, '
            'the bringup sets ' + ', '.join(f'{k} ({BRINGUP_SETS[k]})' for k in found)
            + ' for every run']


def params_document(cfg: Mapping[str, Any], output_dir: str | Path, run_name: str,
                    wait_for: Sequence[str] = (), run_id: str = '') -> dict:
    """
    Return the params file of one run.

    It holds every node's section of the table, plus ``recorder`` (the whole table, ``output_dir``,
    ``run_name``); ``wait_for``: the plant's ``wait_for_nodes`` (the nodes it waits for before
    measurement 0); ``run_id``: the run's identity, on every control node. Each section is keyed
    ``/**/<node>`` (the node in any namespace: the file applies under ``-r __ns:=/NS`` too; rcl's
    wildcard).
    """
    doc = paramsfile.to_yaml_sections(cfg, recorder=True)
    doc['recorder']['ros__parameters'].update(output_dir=str(output_dir), run_name=run_name)
    if wait_for:
        doc[params.PLANT]['ros__parameters']['wait_for_nodes'] = list(wait_for)
    if run_id:
        for node in params.NODES:
            doc[node]['ros__parameters']['run_id'] = run_id
    return {f'/**/{node}': section for node, section in doc.items()}


def unique_run_name(out: Path, base: str) -> str:
    name, i = base, 1
    while (out / name).exists() or (out / f'{name}.params.yaml').exists():  # older layout
        name = f'{base}_{i}'
        i += 1
    return name


def write_run_dir(cfg: Config, out: Path, run_name: str, run_id: str, *, record: bool
                  ) -> tuple[Path, Path, Path, Path]:
    """
    Make the run's directory ``<out>/<run_name>/`` and write its params file and the plant's files.

    The params file names the nodes started together and this process's observer in the plant's
    ``wait_for_nodes``. Returns the run directory, the params file, the log directory (not made
    yet) and the plant's state file (not written yet).
    """
    run_dir = out / run_name          # one directory: params, logs and the bag's files
    params_file = run_dir / RUN_PARAMS
    log_dir = run_dir / RUN_LOGS
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(params_file, 'w', encoding='utf-8') as f:
        f.write(f'# run {run_name}: written by continuum_control.bringup; start a node with\n'
                f'#   ros2 run {PACKAGE} NAME --ros-args --params-file {params_file.name}\n')
        # the nodes started together, and this process's observer (topics.OBSERVERS): the
        # plant holds measurement 0 until all of them are matched
        others = [n for n in START_ORDER if n != 'plant' and (record or n != 'recorder')]
        others.append('bringup')
        yaml.safe_dump(params_document(cfg, out, run_name, others, run_id), f,
                       sort_keys=False)
    # what the plant keeps of itself (the MuJoCo plant: its generated model, to open in
    # MuJoCo's viewer)
    plant = PLANTS.get(cfg['plant'])   # (a real robot has no model files)
    for fname, text in (plant.run_files(cfg) if plant is not None else {}).items():
        (run_dir / fname).write_text(text, encoding='utf-8')
    return run_dir, params_file, log_dir, run_dir / PLANT_STATE
