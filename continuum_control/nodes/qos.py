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
QoS profiles, publishers and subscriptions of the topic table.

The table is :mod:`continuum_control.topics` (names, message types, QoS kinds); ``qos_for`` and
``message_class`` live in :mod:`continuum_control.rosmsg` (re-exported here).
"""
from __future__ import annotations

from typing import Any, Callable

from continuum_control import topics as topic_table
from continuum_control.rosmsg import message_class, qos_for
from rclpy.node import Node
from rclpy.qos import QoSProfile

#: depth of each QoS kind (messages kept per topic): the topic table's
QOS_DEPTH = topic_table.QOS_DEPTH


__all__ = [
    'QOS_DEPTH', 'UnknownTopicError', 'drop_default_event_handlers', 'message_class', 'qos_for',
    'qos_for_topic', 'table_publisher', 'table_subscription', 'table_topic',
]


class UnknownTopicError(KeyError):
    """A topic name that is not in :data:`continuum_control.topics.TOPICS`."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0]) if self.args else 'unknown topic'


def table_topic(name: str) -> topic_table.Topic:
    """
    Return the table entry of a topic, by its table name (``tip``) or a resolved name.

    A resolved name (``/tip``, ``/ns/tip``) gives the longest table name that is a suffix of it;
    see ``topics.entry``.
    """
    t = topic_table.entry(name)
    if t is None:
        raise UnknownTopicError(f'topic {name!r} is not in the topic table '
                                f'(continuum_control/topics.py): known are '
                                f'{", ".join(t.name for t in topic_table.TOPICS)}')
    return t


def qos_for_topic(name: str) -> QoSProfile:
    """Return the QoS profile of a topic of the table (see :func:`table_topic` for the name)."""
    return qos_for(table_topic(name).qos)


def table_publisher(node: Node, name: str, **kwargs: Any):
    """Return a publisher on a table topic, with the table's type and QoS."""
    t = table_topic(name)
    return node.create_publisher(message_class(t.type), name, qos_for(t.qos), **kwargs)


def table_subscription(node: Node, name: str, callback: Callable, **kwargs: Any):
    """
    Return a subscription to a table topic, with the table's type and QoS.

    ``raw=True`` passes serialized CDR bytes to ``callback``.
    """
    t = table_topic(name)
    return node.create_subscription(message_class(t.type), name, callback, qos_for(t.qos),
                                    **kwargs)


def drop_default_event_handlers(node: Node, publisher: Any) -> None:
    """
    Remove the default QoS event handlers rclpy gave a publisher it created itself.

    That publisher is the node's ``/parameter_events``. Like the table endpoints
    (``protocol.publisher``), no endpoint of the nodes has them, each being one more waitable the
    executor walks on every wake-up.
    """
    handlers = list(getattr(publisher, 'event_handlers', None) or [])
    for h in handlers:
        node.remove_waitable(h)
        h.destroy()
    if handlers:
        publisher.event_handlers = []
