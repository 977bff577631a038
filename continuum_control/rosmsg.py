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
The rclpy side of the topic table that both the nodes and the ``topic`` command need.

The QoS profile of a QoS kind and the Python class of a message type. It sits below ``nodes`` and
``cli`` (it imports only ``topics`` of the package), so ``cli.topic`` uses it without importing the
nodes; :mod:`continuum_control.nodes.qos` re-exports both.
"""
from __future__ import annotations

import importlib

from continuum_control import topics as topic_table
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def qos_for(kind: str) -> QoSProfile:
    """
    Return the QoS profile of a topic-table QoS kind.

    - ``state``: reliable, volatile, keep last 100 (per-step data and commands);
    - ``latched``: reliable, transient local, keep last 1 (late joiners get the last one);
    - ``clock``: reliable, volatile, keep last 100.
    """
    if kind == topic_table.STATE:
        durability = DurabilityPolicy.VOLATILE
    elif kind == topic_table.LATCHED:
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    elif kind == topic_table.CLOCK:
        durability = DurabilityPolicy.VOLATILE
    else:
        raise ValueError(f'unknown QoS kind {kind!r}: expected one of '
                         f'{topic_table.STATE}, {topic_table.LATCHED}, {topic_table.CLOCK}')
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=topic_table.QOS_DEPTH[kind],
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def message_class(type_name: str) -> type:
    """Return the Python message class of a ROS type name ``pkg/msg/Type`` (or ``pkg/Type``)."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'message type {type_name!r}: expected pkg/msg/Type')
    pkg, sub, cls = parts
    try:
        module = importlib.import_module(f'{pkg}.{sub}')
        return getattr(module, cls)
    except (ImportError, AttributeError):
        raise ValueError(f'message type {type_name!r} is not installed '
                         f'(no Python module {pkg}.{sub} with class {cls})') from None
