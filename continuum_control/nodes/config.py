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
Each node's report of the parameters it runs with, on its latched ``<node>/config``.

The message (``std_msgs/String``) is YAML::

    node: controller          # the node's name
    section: controller       # its section of the parameter table
    params: {name: value}     # its declared table parameters, as validated (live values)
    matched: {topic: count}   # per table topic it publishes: matched subscriptions
    instance: 3f2a...         # the node process's token (new each time it starts)
    run_id: 9c1e...           # the run it belongs to
    start_step: 0             # plant only: the step of its first measurement (0: from
                              # home; k > 0: it resumed the run at step k)
    intruders: /x/stray@tip   # only when there are: other publishers on its inputs
    rejected: command_step=1  # plant, trajectory (they have no status topic), only when
                              # there are: messages dropped by a plausibility gate, per
                              # gate (``gate=count``, sorted; as on the statuses, wire.py)
    rejected_last: 'command: command_step: ...'   # with it: the last one (topic: reason)
    dropped: command=2,tip=1  # plant, trajectory, only when there are: every message
                              # dropped (NaN, wrong size, gate, identity), per topic

The drop keys come from ``BadInputGuard.report_keys`` (``nodes/guard.py``); a change of
them is published within ``POLL`` like any other, so the recorder records the counts
(``analyze`` names them in the run's notes).

It is published once the node is set up and again whenever a parameter changes (live
``ros2 param set``) or a publisher's matched count changes, so the recorder assembles the
run's configuration from what ran (whatever started the nodes), and the plant's start
gate knows which subscriptions the other nodes' publishers have matched. The identity
keys (``core/identity.py``) say which process owns the node's statuses and announce a
restarted plant.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

from continuum_control import topics as topic_table
from continuum_control.core.params import node_params
from continuum_control.nodes import protocol
from rclpy.clock import Clock, ClockType
from std_msgs.msg import String
import yaml

#: wall period [s] of the check for a changed parameter or matched count
POLL = 0.1


def _plain(v: Any) -> Any:
    return [float(e) for e in v] if isinstance(v, tuple) else v


def report_text(node: str, section: str, values: Mapping[str, Any],
                matched: Mapping[str, int], extra: Mapping[str, Any] | None = None) -> str:
    """
    Return the YAML of one report (see the module docstring).

    ``extra``: the identity keys (and the plant's and the trajectory's drop keys).
    """
    doc = {'node': node, 'section': section,
           'params': {k: _plain(v) for k, v in values.items()},
           'matched': {k: int(v) for k, v in matched.items()}}
    doc.update(extra or {})
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)


def parse_report(text: str) -> dict[str, Any] | None:
    """Return the mapping of a report (None when the text is not one)."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get('params', {}), dict):
        return None
    doc.setdefault('params', {})
    if not isinstance(doc.get('matched'), dict):
        doc['matched'] = {}
    return doc


class ConfigReporter:
    """
    Publishes ``node``'s report on ``<section>/config`` and keeps it current.

    ``cfg``: the node's :class:`Config` (updated in place on a live change, see
    ``declare_table_params``). Create it after the node's table publishers. ``extra``:
    returns the identity keys of the report (``RunIdentity.report_keys``), with the drop
    keys of the nodes without a status (``BadInputGuard.report_keys``); a change of them
    is published too.
    """

    def __init__(self, node: Any, section: str, cfg: Mapping[str, Any],
                 extra: Callable[[], Mapping[str, Any]] | None = None):
        self.node = node
        self.section = section
        self.cfg = cfg
        self.extra = extra or dict
        self.names = [p.name for p in node_params(section)]
        self.pub = protocol.publisher(node, topic_table.config_topic(section))
        self._own = self.pub.topic_name
        #: topic name -> its table name when it is a table topic this node publishes
        self._entries: dict[str, str | None] = {}
        self._last: tuple | None = None
        self.published = 0
        self.publish_if_changed()
        self._timer = node.create_timer(POLL, self.publish_if_changed,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def matched(self) -> dict[str, int]:
        """Return matched subscriptions per table topic this node publishes (table names)."""
        out: dict[str, int] = {}
        for pub in list(self.node.publishers):
            name = pub.topic_name
            if name == self._own:
                continue
            table_name = self._entries.get(name, False)
            if table_name is False:   # what a name is does not change: looked up once
                t = topic_table.entry(name)
                table_name = self._entries[name] = (
                    None if t is None or t.publisher != self.section
                    or t in topic_table.NODE_CONFIGS else t.name)
            if table_name is None:
                continue
            try:
                out[table_name] = int(pub.get_subscription_count())
            except Exception:  # destroyed meanwhile
                continue
        return out

    def text(self) -> str:
        return report_text(self.node.get_name(), self.section,
                           {n: self.cfg[n] for n in self.names}, self.matched(),
                           self.extra())

    def publish_if_changed(self) -> None:
        """
        Publish the report when a parameter or a matched count changed.

        Cheap when nothing did: no YAML is written.
        """
        matched = self.matched()
        extra = dict(self.extra())
        key = (tuple(self.cfg[n] for n in self.names), tuple(sorted(matched.items())),
               tuple(sorted(extra.items())))
        if key == self._last:
            return
        self._last = key
        text = report_text(self.node.get_name(), self.section,
                           {n: self.cfg[n] for n in self.names}, matched, extra)
        self.pub.publish(String(data=text))
        self.published += 1
