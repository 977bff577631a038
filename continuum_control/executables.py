"""Every executable of the package (``ros2 run continuum_control NAME``), in one table.

``setup.py`` makes the console scripts from it, ``bringup`` starts nodes with ``python -m``
of their module, ``nodes/graph`` builds the control nodes in one process from their node
class; a test checks the three against ``setup.py``. ``setup.py`` reads this file on its
own (``runpy.run_path``, before the package's dependencies are installed): it imports
nothing but the standard library and nothing of the package.
"""
from __future__ import annotations

from typing import NamedTuple


class Executable(NamedTuple):
    """One console script: ``name = module:function``; ``node_class``, the rclpy ``Node``
    subclass of ``module``, for a node (``None`` for a command)."""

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
