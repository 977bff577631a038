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
What the launch file gives each node (``continuum_control.launch_plan``), without launch.

Overrides only when given, the file and the arguments checked together before start, the recorder
given the run's table, and the exit rules. The real launch: ``test_launch.py``.
"""
from __future__ import annotations

from pathlib import Path

from continuum_control import launch_plan
from continuum_control.core import params
from continuum_control.core.params import ConfigError
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = str(ROOT / 'config' / 'defaults.yaml')
SPATIAL = str(ROOT / 'config' / 'spatial_4tendon.yaml')


def test_no_argument_given_overrides_nothing_of_the_file():
    plan = launch_plan.plan(SPATIAL, run_id='r1', plant='', path='', timing='')
    for node in ('trajectory', 'jacobian_estimator', 'controller', 'plant'):
        assert not {'plant', 'path', 'timing'} & set(plan[node]), plan[node]
        assert plan[node]['run_id'] == 'r1'
    assert plan['controller']['exit_when_done'] is True
    assert sorted(plan['plant']['wait_for_nodes']) == sorted(
        ['recorder', 'trajectory', 'jacobian_estimator', 'controller'])
    # the recorder records what the file runs: the spatial robot on its square
    rec = plan['recorder']
    assert rec['task_space'] == 'spatial' and rec['plant'] == 'mechanics'
    assert rec['path'] == 'square' and rec['tendon_angles'] == [0.0, 90.0, 180.0, 270.0]
    assert set(params.PARAMS) <= set(rec) and rec['run_name'] == ''
    assert 'output_dir' not in rec and 'run_id' not in rec


def test_a_given_argument_goes_to_every_node_that_declares_it():
    plan = launch_plan.plan(DEFAULTS, path='pentagon', timing='realtime', plant='mechanics')
    for node in ('trajectory', 'controller'):
        assert plan[node]['path'] == 'pentagon'
    assert 'path' not in plan['plant'] and 'path' not in plan['jacobian_estimator']
    assert plan['plant']['plant'] == 'mechanics' and 'plant' not in plan['controller']
    for node in launch_plan.NODES:
        assert plan[node]['timing'] == 'realtime'
    assert plan['recorder']['path'] == 'pentagon'


def test_bad_arguments_and_files_are_one_message_before_start(tmp_path):
    with pytest.raises(ConfigError, match=r'path:=helix: invalid configuration:\n  path = '
                                          r'helix: a 3-D path, needs task_space = spatial'):
        launch_plan.plan(DEFAULTS, path='helix')
    with pytest.raises(ConfigError, match='launch argument plant:=spring: not one of '
                                          'surrogate, mechanics'):
        launch_plan.plan(DEFAULTS, plant='spring')
    with pytest.raises(ConfigError, match='launch argument'):
        launch_plan.plan(DEFAULTS, colour='red')
    with pytest.raises(ConfigError, match='no such file'):
        launch_plan.plan(str(tmp_path / 'missing.yaml'))
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump({'/**/controller': {'ros__parameters': {'tau_max': 0.1}}}))
    with pytest.raises(ConfigError, match='tau_max'):
        launch_plan.plan(str(bad))


def test_a_run_params_file_gets_a_new_bag_directory():
    """
    A run's own params.yaml names its bag (run_name).

    A new launch writes a new one, and its output_dir holds unless output_dir:= is given.
    """
    plan = launch_plan.plan(DEFAULTS, output_dir='/tmp/x', run_name='')
    assert plan['recorder']['output_dir'] == '/tmp/x' and plan['recorder']['run_name'] == ''


def test_exit_rules():
    assert launch_plan.exit_ends_run_ok('controller', 0)
    assert not launch_plan.exit_ends_run_ok('controller', 1)
    assert not launch_plan.exit_ends_run_ok('plant', 0)
    why = launch_plan.exit_reason('plant', 2, ['starting', '\x1b[31m--params-file x: bad\x1b[0m',
                                               ''])
    assert why == 'plant ended (exit code 2) before the run was done: --params-file x: bad'
    assert launch_plan.exit_reason('recorder', -9, []) == (
        'recorder ended (killed by signal 9) before the run was done')


HARDWARE = str(ROOT / 'config' / 'hardware_example.yaml')


def test_robot_sim_is_planned_beside_the_graph_for_a_hardware_file_only():
    plan = launch_plan.plan(HARDWARE, robot_sim='mujoco')
    assert plan[launch_plan.ROBOT_SIM] == {'sim_plant': 'mujoco'}
    assert launch_plan.ROBOT_SIM not in launch_plan.plan(HARDWARE)
    with pytest.raises(ConfigError, match='robot_sim:=surrogate: a simulated lab robot is '
                                          'for plant = hardware'):
        launch_plan.plan(DEFAULTS, robot_sim='surrogate')
    with pytest.raises(ConfigError, match='robot_sim:=hardware: not one of surrogate'):
        launch_plan.plan(HARDWARE, robot_sim='hardware')


def test_enable_true_starts_the_robot_enabled_and_anything_else_is_refused():
    assert launch_plan.plan(HARDWARE, enable='true')['controller']['require_enable'] is False
    for off in ('', 'false'):
        assert 'require_enable' not in launch_plan.plan(HARDWARE, enable=off)['controller']
    with pytest.raises(ConfigError, match='enable:=maybe: not true or false'):
        launch_plan.plan(HARDWARE, enable='maybe')
