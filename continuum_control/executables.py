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
Every executable of the package (``ros2 run continuum_control NAME``), in one table.

``setup.py`` makes the console scripts from it, ``bringup`` starts nodes with ``python -m``
of their module, ``nodes/graph`` builds the control nodes in one process from their node
class; a test checks the three against ``setup.py``. ``setup.py`` reads this file on its
own (``runpy.run_path``, before the package's dependencies are installed): it imports
nothing but the standard library and nothing of the package.
"""
from __future__ import annotations

import os
import sys
from typing import NamedTuple

#: the package's name (``ros2 run PACKAGE NAME``)
PACKAGE = 'continuum_control'


class Executable(NamedTuple):
    """
    One console script: ``name = module:function``.

    ``node_class`` is the rclpy ``Node`` subclass of ``module``, for a node (``None`` for a
    command).
    """

    name: str
    module: str
    node_class: str | None = None
    function: str = 'main'

    @property
    def target(self) -> str:
        """The console script's entry point, ``module:function``."""
        return f'{self.module}:{self.function}'


EXECUTABLES: dict[str, Executable] = {e.name: e for e in (
    # the node graph (the four control nodes are named after their parameter-table section)
    Executable('plant', 'continuum_control.nodes.plant_node', 'PlantNode'),
    Executable('trajectory', 'continuum_control.nodes.trajectory_node', 'TrajectoryNode'),
    Executable('controller', 'continuum_control.nodes.controller_node', 'ControllerNode'),
    Executable('jacobian_estimator', 'continuum_control.nodes.estimator_node', 'EstimatorNode'),
    Executable('recorder', 'continuum_control.nodes.recorder_node', 'RecorderNode'),
    Executable('replay', 'continuum_control.nodes.replay_node', 'ReplayNode'),
    # a simulated lab robot behind the standard interfaces (plant = hardware drives it)
    Executable('robot_sim', 'continuum_control.nodes.robot_sim_node', 'RobotSimNode'),
    # the run in RViz / Foxglove: markers of the backbone, tip, path, target, tensions
    Executable('viewer', 'continuum_control.nodes.viewer_node', 'ViewerNode'),
    # commands
    Executable('bringup', 'continuum_control.bringup'),
    Executable('loop', 'continuum_control.cli.loop'),
    Executable('topic', 'continuum_control.cli.topic'),
    Executable('analyze', 'continuum_control.analysis.cli'),
    Executable('report', 'continuum_control.analysis.report'),
    Executable('paper_compare', 'continuum_control.analysis.paper'),
)}

#: the executables that are nodes
NODES: dict[str, Executable] = {n: e for n, e in EXECUTABLES.items() if e.node_class}


def console_scripts() -> list[str]:
    """``setup.py``'s ``entry_points['console_scripts']``: ``NAME = module:function``."""
    return [f'{e.name} = {e.target}' for e in EXECUTABLES.values()]


def package_prefix(env: dict | None = None) -> str | None:
    """
    Return the install prefix ``ros2 run`` takes the package from.

    It is found as ament_index's ``get_package_prefix`` finds it: the first entry of
    ``AMENT_PREFIX_PATH`` that holds the package's marker
    ``share/ament_index/resource_index/packages/continuum_control`` (a colcon install, a sourced
    workspace); None when no entry does (a pip venv).
    """
    env = os.environ if env is None else env
    for prefix in (env.get('AMENT_PREFIX_PATH') or '').split(os.pathsep):
        if prefix and os.path.isfile(os.path.join(
                prefix, 'share', 'ament_index', 'resource_index', 'packages', PACKAGE)):
            return prefix
    return None


def find_executable(name: str, env: dict | None = None) -> str | None:
    """
    Return the file ``ros2 run continuum_control NAME`` runs, whatever the install layout.

    That is ``<prefix>/lib/continuum_control/NAME`` of :func:`package_prefix` (colcon, where
    ``setup.cfg`` puts the scripts), else of the running interpreter's prefix (a pip venv:
    ``sys.prefix``, the same ``setup.cfg`` rule); None when neither has an executable file of that
    name (then ``python -m`` of :attr:`Executable.module` starts it).
    """
    prefixes = [package_prefix(env), sys.prefix]
    for prefix in prefixes:
        if not prefix:
            continue
        exe = os.path.join(prefix, 'lib', PACKAGE, name)
        if os.path.isfile(exe) and os.access(exe, os.X_OK):
            return exe
    return None


def command(name: str, args: list[str] | tuple[str, ...] = (), env: dict | None = None,
            python: str | None = None) -> list[str]:
    """
    Return the command line that starts executable ``name`` with ``args`` as ``ros2 run`` would.

    It starts the installed file (:func:`find_executable`), else ``PYTHON -m MODULE`` of the table
    (``python``: default the running interpreter). KeyError for an unknown name.
    """
    entry = EXECUTABLES[name]
    exe = find_executable(name, env)
    if exe:
        return [exe, *args]
    return [python or sys.executable, '-m', entry.module, *args]
