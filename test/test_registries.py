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

"""One registry each for plants, paths and executables; every list derives from it."""
from __future__ import annotations

import argparse
import importlib
from pathlib import Path
import runpy

from continuum_control import executables
from continuum_control.core import params, paths, plants
import pytest
import setuptools

ROOT = Path(__file__).resolve().parent.parent


def _choices(parser, dest):
    return next(a.choices for a in parser._actions if a.dest == dest)


def _setup_kwargs(monkeypatch) -> dict:
    """Return what setup.py hands to ``setuptools.setup`` (run as colcon and pip run it)."""
    got = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kw: got.update(kw))
    monkeypatch.chdir(ROOT)
    runpy.run_path(str(ROOT / 'setup.py'), run_name='__main__')
    return got


def test_setup_py_console_scripts_are_the_executables_table(monkeypatch):
    scripts = _setup_kwargs(monkeypatch)['entry_points']['console_scripts']
    assert scripts == executables.console_scripts()
    by_name = dict(s.split(' = ') for s in scripts)
    assert set(by_name) == set(executables.EXECUTABLES)
    for name, e in executables.EXECUTABLES.items():
        assert by_name[name] == e.target
        assert callable(getattr(importlib.import_module(e.module), e.function)), name


def test_bringup_modules_and_graph_node_classes_follow_the_table():
    from continuum_control import bringup
    from continuum_control.nodes import graph
    from rclpy.node import Node

    for name in (*bringup.START_ORDER, *bringup.STOP_ORDER, *bringup.ENDPOINTS):
        assert name in executables.NODES, name
        assert bringup.MODULES[name] == executables.EXECUTABLES[name].module
    assert set(graph.NODE_CLASSES) == set(params.NODES)
    for section, (module, cls) in graph.NODE_CLASSES.items():
        e = executables.EXECUTABLES[section]
        assert (module, cls) == (e.module, e.node_class)
    for name, e in executables.NODES.items():
        node_cls = getattr(importlib.import_module(e.module), e.node_class)
        assert issubclass(node_cls, Node), name


def test_plant_registry_feeds_the_table_make_plant_and_every_command_line():
    from continuum_control import bringup
    from continuum_control.analysis import paper
    from continuum_control.cli import loop
    from continuum_control.core.plant_rules import HARDWARE

    names = tuple(plants.PLANTS)      # the simulated ones; then a real robot's
    assert params.PARAMS['plant'].choices == (*names, HARDWARE)
    for name, cls in plants.PLANTS.items():
        assert issubclass(cls, plants.Plant)
        assert type(plants.make_plant({'plant': name})) is cls
    assert tuple(_choices(bringup.make_parser(), 'plant')) == (*names, HARDWARE)
    assert tuple(_choices(loop.build_parser(), 'plant')) == names   # the loop simulates
    with pytest.raises(SystemExit):
        paper.main(['--plant', 'no_such_plant'])


def test_path_registry_feeds_the_table_make_path_and_every_command_line():
    from continuum_control import bringup
    from continuum_control.cli import loop

    names = tuple(paths.PATHS)
    # SHAPES: the paper's three (what --path all runs), every one a path of the registry
    assert paths.SHAPES == ('circle', 'pentagon', 'square') and set(paths.SHAPES) <= set(names)
    assert params.PARAMS['path'].choices == names
    for name in names:
        space = 'spatial' if name in paths.SPATIAL_PATHS else 'planar'
        p = paths.make_path(name, 0.05, 0.001, task_space=space)
        assert p.shape == name and len(p.points) > 10
    with pytest.raises(paths.PathError, match='circle, pentagon, square'):
        paths.make_path('hexagon', 0.05, 0.001)
    assert tuple(_choices(bringup.make_parser(), 'path')) == (*names, 'all')
    assert tuple(_choices(loop.build_parser(), 'path')) == (*names, 'all')


def test_one_command_line_config_helper(tmp_path):
    """--config FILE, the options, --set: merged in that order, validated once."""
    from continuum_control.cli import config as cli_config

    f = tmp_path / 'run.params.yaml'
    f.write_text('plant:\n  ros__parameters:\n    plant: mechanics\n    tau_max: 2.9\n'
                 '    wait_for_nodes: [controller]\n'
                 'recorder:\n  ros__parameters:\n    output_dir: bags\n    tau_max: 2.9\n')
    ap = argparse.ArgumentParser()
    cli_config.add_arguments(ap)
    args = ap.parse_args(['--config', str(f), '--set', 'tau_max=2.8', '--set', 'laps=2.0'])
    cfg = cli_config.build_config(args, {'plant': 'surrogate', 'tau_max': 2.7})
    assert cfg['plant'] == 'surrogate' and cfg['tau_max'] == 2.8 and cfg['laps'] == 2.0
    assert cli_config.build_config(ap.parse_args([]))['plant'] == params.defaults()['plant']
    with pytest.raises(params.ConfigError, match='expected NAME=VALUE'):
        cli_config.parse_set(['tau_max'])
    with pytest.raises(params.ConfigError, match='no such file'):
        cli_config.build_config(ap.parse_args(['--config', str(tmp_path / 'nope.yaml')]))
    with pytest.raises(params.ConfigError, match='tau_min < tau_max'):
        cli_config.build_config(ap.parse_args(['--set', 'tau_min=5']))


def test_nodes_common_re_exports_each_concern_module():
    """nodes/common.py is split by concern; every name it had still imports from it."""
    from continuum_control.nodes import common, guard, parameters, qos, run, stamps

    homes = {}
    for mod in (guard, parameters, qos, run, stamps):
        homes.update({n: mod for n in dir(mod) if not n.startswith('_')})
    for name in common.__all__:
        assert getattr(common, name) is getattr(homes[name], name), name
    assert not hasattr(common, 'config_values')          # dead, removed
    assert 'rclpy' not in guard.__dict__                  # the input checks need no ROS


def _install(prefix: Path, names, marker: bool = True) -> Path:
    """
    Return a fake install prefix.

    ``lib/continuum_control/NAME`` scripts, and the ament index marker (a colcon install) when
    ``marker``.
    """
    lib = prefix / 'lib' / executables.PACKAGE
    lib.mkdir(parents=True)
    for n in names:
        (lib / n).write_text('#!/bin/sh\n')
        (lib / n).chmod(0o755)
    if marker:
        idx = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
        idx.mkdir(parents=True)
        (idx / executables.PACKAGE).write_text('')
    return lib


def test_executables_are_found_as_ros2_run_finds_them_in_any_layout(tmp_path, monkeypatch):
    """
    Check that executables are found as ``ros2 run`` finds them, in any layout.

    The layouts: colcon install (AMENT_PREFIX_PATH, the prefix with the package's marker),
    pip venv (sys.prefix/lib/continuum_control), neither (python -m of the table's module).
    """
    colcon = _install(tmp_path / 'ws' / 'install' / 'continuum_control', ['plant'])
    venv = _install(tmp_path / 'venv', ['plant', 'recorder'], marker=False)
    other = tmp_path / 'opt' / 'ros'        # a prefix without the package
    other.mkdir(parents=True)
    monkeypatch.setattr(executables.sys, 'prefix', str(tmp_path / 'venv'))
    env = {'AMENT_PREFIX_PATH': f'{other}:{colcon.parent.parent}'}
    assert executables.package_prefix(env) == str(colcon.parent.parent)
    assert executables.find_executable('plant', env) == str(colcon / 'plant')
    # not in the colcon prefix: the venv's
    assert executables.find_executable('recorder', env) == str(venv / 'recorder')
    assert executables.package_prefix({}) is None
    assert executables.find_executable('plant', {}) == str(venv / 'plant')
    # nowhere: python -m of the table's module (the estimator's module is estimator_node)
    monkeypatch.setattr(executables.sys, 'prefix', str(other))
    assert executables.find_executable('jacobian_estimator', env) is None
    assert executables.command('jacobian_estimator', ['--ros-args'], env, python='py') == [
        'py', '-m', 'continuum_control.nodes.estimator_node', '--ros-args']
    assert executables.command('plant', ['-x'], env) == [str(colcon / 'plant'), '-x']
    with pytest.raises(KeyError):
        executables.command('jacobian_estimator_node', [], env)


def test_bringup_exe_launcher_uses_the_same_lookup(tmp_path, monkeypatch):
    from continuum_control import bringup

    colcon = _install(tmp_path / 'install', ['plant'])
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'install'))
    monkeypatch.setattr(executables.sys, 'prefix', str(tmp_path / 'nothing'))
    f = tmp_path / 'params.yaml'
    assert bringup.node_command('plant', f, 'exe')[0] == str(colcon / 'plant')
    with pytest.raises(bringup.BringupError, match='no executable trajectory'):
        bringup.node_command('trajectory', f, 'exe')
    assert bringup.node_command('trajectory', f, 'module')[:3] == [
        bringup.sys.executable, '-m', 'continuum_control.nodes.trajectory_node']
