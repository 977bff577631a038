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
``/diagnostics`` as ``diagnostic_updater`` users expect it (issue #23, item 5).

Each node publishes a ``diagnostic_msgs/DiagnosticArray`` with one ``DiagnosticStatus`` of itself
about once a second (wall clock), at a real level (OK / WARN / ERROR / STALE), a message and
key/values; ``rqt_robot_monitor``, Foxglove's diagnostics panel and a ``diagnostic_aggregator``
read it.

The node gives a function returning ``(level, message, values)``; what the level means is
the node's (the controller: held, recovering, a fault; the plant: a stale sensor).
``/diagnostics`` is at the root (as the aggregator expects); the status's ``name`` is the
node's full name (``/ns/controller``), so two graphs in two namespaces stay apart.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

from continuum_control.core.status import Health as Level
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

#: the topic (root: diagnostic_aggregator's)
TOPIC = '/diagnostics'
#: wall period [s]
PERIOD = 1.0
#: the hardware_id of every status
HARDWARE_ID = 'continuum_control'

__all__ = ['Diagnostics', 'Level']


class Diagnostics:
    """
    Publishes the ``report()`` of ``node`` on :data:`TOPIC` every :data:`PERIOD` s.

    ``report()`` -> ``(Level, message, {key: value})``. A ``report`` that raises is sent as ERROR
    with the exception (the diagnostics never take the node down).
    """

    def __init__(self, node: Any, report: Callable[[], tuple[Level, str, Mapping]],
                 period: float = PERIOD):
        self.node = node
        self.report = report
        self.pub = node.create_publisher(DiagnosticArray, TOPIC, 10)
        self.name = node.get_fully_qualified_name()
        self.sent = 0
        self.timer = node.create_timer(period, self.publish,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    def status(self) -> DiagnosticStatus:
        try:
            level, message, values = self.report()
        except Exception as e:  # noqa: BLE001 - a diagnostics bug must not stop the node
            level, message, values = Level.ERROR, f'diagnostics failed: {e!r}'[:200], {}
        return DiagnosticStatus(
            level=bytes([int(level)]), name=self.name, message=str(message)[:500],
            hardware_id=HARDWARE_ID,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in dict(values).items()])

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = [self.status()]
        self.pub.publish(msg)
        self.sent += 1
