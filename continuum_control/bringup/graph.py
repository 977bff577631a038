"""The node graph the bringup runs: each node's module, the order the nodes start and stop
in, and the endpoints each must show in the graph before the run starts."""
from __future__ import annotations

from continuum_control import topics as topic_table
from continuum_control.executables import EXECUTABLES

PACKAGE = 'continuum_control'

#: executable name (``ros2 run continuum_control NAME``) -> module (``python -m``)
MODULES = {name: e.module for name, e in EXECUTABLES.items()}
START_ORDER = ('recorder', 'trajectory', 'jacobian_estimator', 'controller', 'plant')
STOP_ORDER = ('plant', 'controller', 'jacobian_estimator', 'trajectory', 'recorder')

#: (subscriptions, publications) each node must show in the graph before the next starts
ENDPOINTS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    'recorder': (topic_table.SUBSCRIPTIONS['recorder'], ('run_config',)),
    'trajectory': (topic_table.SUBSCRIPTIONS['trajectory'], ('reference', 'reference_path')),
    'jacobian_estimator': (topic_table.SUBSCRIPTIONS['jacobian_estimator'],
                           ('jacobian_estimator/status', 'jacobian', 'stiffness')),
    'controller': (topic_table.SUBSCRIPTIONS['controller'], ('command', 'controller/status',
                                                             'controller/phase')),
    'plant': (topic_table.SUBSCRIPTIONS['plant'], ('joint_states', 'tip', 'ground_truth/tip',
                                                   'ground_truth/joint_states', 'backbone_load',
                                                   'backbone_shape', '/clock')),
}
