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
The ROS side shared by every node: QoS, parameters from the table, main, stamps, input checks.

One module per concern, all re-exported here (``from continuum_control.nodes.common import
X`` keeps working): :mod:`.qos` (QoS profiles, table publishers and subscriptions),
:mod:`.parameters` (declaration from the table, live re-validation), :mod:`.run`
(``run_node``), :mod:`.stamps` (step <-> stamp), :mod:`.guard` (bad-input checks).

Everything here follows the two tables: :mod:`continuum_control.core.params` (parameters)
and :mod:`continuum_control.topics` (topic names, types and QoS kinds). A node author
typically writes::

    class PlantNode(Node):
        def __init__(self, **kwargs):
            super().__init__('plant', **kwargs)
            self.cfg = declare_table_params(self, params.PLANT, on_change=self._reconfigure)
            self.guard = BadInputGuard(self.get_logger())
            self.pub_tip = table_publisher(self, 'tip')
            self.sub_cmd = table_subscription(self, 'command', self._on_command)

        def _on_command(self, msg):
            dy = self.guard.array('command', msg.position, self.cfg.n_act, 'command.position [m]')
            if dy is None:
                return
            ...

    def main(args=None):
        run_node(PlantNode, args)

Stamps: step ``k`` has simulated time ``t_k = k / rate`` and is stamped with the integer
nanoseconds ``round(k * 1e9 / rate)`` (:func:`stamp_from_step`), everywhere.
"""
from __future__ import annotations

from continuum_control.nodes.guard import BadInput, BadInputGuard, finite_array, finite_scalar
from continuum_control.nodes.parameters import (
    declare_table_params,
    descriptor_for,
    NodeConfigError,
)
from continuum_control.nodes.qos import (
    message_class,
    QOS_DEPTH,
    qos_for,
    qos_for_topic,
    table_publisher,
    table_subscription,
    table_topic,
    UnknownTopicError,
)
from continuum_control.nodes.run import deferred_signals, run_node
from continuum_control.nodes.stamps import (
    NS_PER_S,
    stamp_from_step,
    stamp_to_ns,
    step_from_stamp,
    step_ns,
)

__all__ = [
    'BadInput', 'BadInputGuard', 'NS_PER_S', 'NodeConfigError', 'QOS_DEPTH',
    'UnknownTopicError', 'declare_table_params', 'deferred_signals', 'descriptor_for',
    'finite_array', 'finite_scalar', 'message_class', 'qos_for', 'qos_for_topic', 'run_node',
    'stamp_from_step', 'stamp_to_ns', 'step_from_stamp', 'step_ns', 'table_publisher',
    'table_subscription', 'table_topic',
]
