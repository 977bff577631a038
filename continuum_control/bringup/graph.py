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
The node graph the bringup runs.

Each node's module, the order the nodes start and stop in, and the endpoints each must show in the
graph before the run starts.

The orders and the endpoints are derived from the topic table (``topics.py``), which says
who publishes and who subscribes to each topic; ``test/test_bringup.py`` holds them equal
to what they were when they were written by hand:

- :data:`ENDPOINTS`: per node, its subscriptions (``topics.SUBSCRIPTIONS``) and the
  topics of ``topics.TOPICS`` and ``topics.RUN_STATE`` it publishes (not its parameter
  report ``<node>/config``, not rclpy's ``/parameter_events``), the per-step (``state``)
  topics first, then the latched ones, then ``/clock``, each kind in the table's order
  (the order the nodes create them);
- :data:`START_ORDER`: the fewer of the start gate's (publisher, topic, subscriber)
  pairs (``topics.matched_pairs``) a node publishes, the earlier it starts (a tie: the
  order of ``topics.SUBSCRIPTIONS``): the recorder first (it publishes nothing another
  node takes: it is up before anything it records), the plant last (every node takes its
  measurements; its first one, with ``/clock``, starts the run);
- :data:`STOP_ORDER`: the reverse: the plant first (no new measurement), the recorder last
  (it records to the end, then finalises the bag).
"""
from __future__ import annotations

from continuum_control import topics as topic_table
from continuum_control.executables import EXECUTABLES

PACKAGE = 'continuum_control'

#: executable name (``ros2 run continuum_control NAME``) -> module (``python -m``)
MODULES = {name: e.module for name, e in EXECUTABLES.items()}

#: the QoS kinds in the order a node's publications are listed in :data:`ENDPOINTS`
PUBLICATION_KINDS = (topic_table.STATE, topic_table.LATCHED, topic_table.CLOCK)


def start_order() -> tuple[str, ...]:
    """
    Return the graph's nodes (those of ``topics.SUBSCRIPTIONS``).

    Fewest published start-gate pairs first (a stable sort: a tie keeps the order of
    ``topics.SUBSCRIPTIONS``).
    """
    pairs = topic_table.matched_pairs()
    published = {node: sum(pub == node for pub, _, _ in pairs)
                 for node in topic_table.SUBSCRIPTIONS}
    return tuple(sorted(published, key=published.__getitem__))


def publications(node: str) -> tuple[str, ...]:
    """
    Return the table topics (``TOPICS``, ``RUN_STATE``) ``node`` publishes.

    Per QoS kind in the order of :data:`PUBLICATION_KINDS`, each kind in the table's order.
    """
    mine = [t for t in topic_table.TOPICS + topic_table.RUN_STATE if t.publisher == node]
    return tuple(t.name for kind in PUBLICATION_KINDS for t in mine if t.qos == kind)


START_ORDER: tuple[str, ...] = start_order()
STOP_ORDER: tuple[str, ...] = START_ORDER[::-1]

#: (subscriptions, publications) each node must show in the graph before the run starts
#: (a node started again mid-run: before the run goes on)
ENDPOINTS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    node: (topic_table.SUBSCRIPTIONS[node], publications(node)) for node in START_ORDER}
