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
Every params file in config/.

It validates, each node's section holds exactly the table's parameters of that node (the
recorder's: the whole table), the sections agree on the parameters they share; the spatial robots'
files are current (tools/update_docs.py) and run the mechanics plant in 3-D.
"""
from __future__ import annotations

from pathlib import Path

from conftest import update_docs_tool
from continuum_control.core import params, paramsfile
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.scoring import score_log, TENSION_TOL
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / 'config').glob('*.yaml'))
SPATIAL = {'spatial_3tendon.yaml': 3, 'spatial_4tendon.yaml': 4}


def test_the_config_directory_has_the_spatial_files():
    names = {p.name for p in CONFIGS}
    assert {'defaults.yaml', *SPATIAL} <= names


@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: p.name)
def test_each_config_file_validates_with_only_table_params_per_node(path):
    cfg = paramsfile.config_from_yaml(path)          # validates
    sections = paramsfile.load_yaml(path)
    # one section per node of the graph: the table's four and the recorder (which
    # validates and records the whole table: without its section it checked the table's
    # defaults and refused a spatial file's path)
    # (the hardware example has one more: the simulated lab robot's, the plant's values
    # and its own)
    sim = sections.pop('robot_sim', None)
    if sim is not None:
        assert cfg['plant'] == 'hardware', 'a robot_sim section is for plant = hardware'
        own = set(update_docs_tool().ROBOT_SIM_VALUES)
        assert {k: v for k, v in sim.items() if k not in own} == sections['plant']
        assert own <= set(sim)
    assert set(sections) == {*params.NODES, 'recorder'}, 'one section per node of the graph'
    for node, got in sections.items():
        want = {p.name for p in (params.TABLE if node == 'recorder'
                                 else params.node_params(node))}
        extra = sorted(set(got) - want)
        missing = sorted(want - set(got))
        assert not extra and not missing, f'{node}: not its params {extra}, missing {missing}'
        # each node's values, validated as that node would, are the file's configuration
        node_cfg = params.validate(got, only=got)
        for name in got:
            assert node_cfg[name] == cfg[name], f'{node}: {name}'
    # the sections give one value to every parameter they share
    for a in sections:
        for b in sections:
            for name in set(sections[a]) & set(sections[b]):
                assert paramsfile.same_value(sections[a][name], sections[b][name]), (
                    f'{name}: {a} {sections[a][name]!r} vs {b} {sections[b][name]!r}')


@pytest.mark.parametrize('name', sorted(SPATIAL))
def test_the_spatial_config_files_are_current_and_spatial(name):
    path = ROOT / 'config' / name
    assert path.read_text() == update_docs_tool().spatial_yaml(name), (
        'run: python3 dev.py exec python tools/update_docs.py')
    cfg = paramsfile.config_from_yaml(path)
    assert cfg.spatial and cfg.n_tendons == SPATIAL[name] and cfg.m == 3
    assert cfg['plant'] == 'mechanics' and cfg['estimate_stiffness'] is True
    assert cfg['path_center'][2] < 0.0      # the square at a height below home


@pytest.mark.parametrize('name', sorted(SPATIAL))
def test_a_short_spatial_mechanics_run_converges_inside_the_tension_bounds(name):
    """
    One spatial mechanics case per tendon count.

    Short (200 tracking steps of the square, 0.05 mm tip noise): converged, every tendon taut and
    under tau_max.
    """
    cfg = paramsfile.config_from_yaml(ROOT / 'config' / name,
                                      {'tip_noise': 5e-5, 'max_steps': 200})
    log = run_closed_loop(cfg)
    s = score_log(log)
    assert log.reason == 'path complete' and s.steps == 200
    assert s.converged and s.convergence_step < 100, s
    assert s.tension_violations == 0 and s.slack_steps == 0 and s.held_steps == 0
    assert s.deviation.mean < 0.2
    tt = log.tau_true[:, 1:]                  # every step, the probe's included
    assert tt.min() >= cfg['tau_min'] - TENSION_TOL and tt.max() <= cfg['tau_max'] + TENSION_TOL
    assert log.x.shape[1] == 3 and np.all(np.isfinite(log.x))
