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
Node ``recorder``: subscribes to every topic of the graph and hands the bytes to a bag sink.

The sink is a :class:`continuum_control.bag.BagSink` (rosbag2, MCAP storage; the writer, its
durability and the bag layout are in :mod:`continuum_control.bag.writer`).

It subscribes (``raw=True``) to every topic of the topic table and to
``topics.RECORDED`` (``/parameter_events``: live parameter changes) (or the ``topics``
parameter), with the table's QoS (transient local for the latched ones, so a late recorder
still gets the path and the run configuration), and hands each message to the sink with
log time = receive time [ns since the epoch].

The run configuration: at start the recorder validates the full parameter table (declared
read-only), publishes it latched on ``run_config`` (``std_msgs/String``, YAML, see
:mod:`continuum_control.bag.runconfig`) and writes that message first into the bag; the
same YAML is in ``metadata.yaml`` ``custom_data['run_config']``. Then, from each node's
latched report (``<node>/config``, :mod:`continuum_control.nodes.config`) it assembles the
configuration the nodes actually run with (:func:`continuum_control.bag.runconfig.
assemble_config`: each parameter from a node that declares it, its own values only for
names no node reports; ``run: config_sources`` says which node gave what) and, whenever
that changes, publishes and records it again on ``run_config`` (the analysis reads the
last one) and updates ``custom_data``.

Floods and losses. Every recording subscription keeps all it receives (``keep_all``,
default: KEEP_ALL history, reliable as the table says), so a flood on one topic neither
evicts another publisher's messages on that topic nor costs any other topic a message:
DDS flow control slows the flooder down instead. Whatever DDS still reports lost
(the ``message_lost`` event of each subscription) is counted per topic and written into
``metadata.yaml`` ``custom_data['recorder_lost']`` (YAML ``{topic: count}``; absent when
nothing was lost), at the next commit, so the analysis can say exactly what is missing
(on a latched topic DDS also says "lost" for a sample its keep-last-1 publisher replaced
before it arrived, a late join: not a loss, the newest is recorded; logged once, not counted);
messages received but refused by the bag (a second type on a topic) are counted the same
way in ``custom_data['recorder_dropped']``.

Continuing a bag: with ``append`` (the bringup sets it when it restarts the recorder) an
existing ``<output_dir>/<run_name>`` is continued in its next file (``<run>_1.mcap``, ...;
see :class:`continuum_control.bag.BagSink`) and ``metadata.yaml`` lists every file.

Write errors: a bag that cannot be written (full disk, I/O error, read-only file system)
ends the recorder with exit code :data:`EXIT_WRITE_ERROR` and ``fatal: <reason>`` on
stderr; what was committed before stays readable.
"""
from __future__ import annotations

import os
from pathlib import Path
import struct
import sys
import time
from typing import Any

from continuum_control import topics as topic_table
from continuum_control.bag import (
    BagError,
    BagSink,
    make_run_config,
    message_definition,
    qos_dict_from_profile,
    table_qos_dict,
)
from continuum_control.bag.clockgate import ClockGate, FOREIGN_CLOCK_KEY, foreign_publishers

# the custom_data keys of the per-topic counts of messages DDS reported lost, and of those
# received but not recorded (the analysis reads them by the same names)
from continuum_control.bag.reader import DROPPED_KEY, LOST_KEY
from continuum_control.bag.runconfig import assemble_config, RUN_CONFIG_TOPIC
from continuum_control.bag.writer import BagWriteError
from continuum_control.core.params import ConfigError
import yaml

try:  # the node needs ROS
    from continuum_control.nodes.common import (
        declare_table_params,
        deferred_signals,
        message_class,
        NodeConfigError,
        qos_for,
        run_node,
        table_topic,
        UnknownTopicError,
    )
    from continuum_control.nodes.run import executor_kind, FatalNodeError, uninterrupted
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.clock import Clock, ClockType
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import String
    HAVE_RCLPY = True
except ImportError:  # pragma: no cover - exercised only where rclpy is missing
    Node = object  # type: ignore[assignment,misc]
    HAVE_RCLPY = False

__all__ = ['EXIT_WRITE_ERROR', 'LOST_KEY', 'RecorderNode', 'main']

#: exit code of a recorder whose bag could not be written (the bringup does not restart it)
EXIT_WRITE_ERROR = 3
#: messages taken from one subscription in one callback (:meth:`RecorderNode._on_batch`)
DRAIN_MAX = 500
#: a write error met while closing the bag (main exits with EXIT_WRITE_ERROR)
_WRITE_FAILED: list[str] = []


#: wall period [s] of the check of the publishers on ``/clock``
CLOCK_WATCH_PERIOD = 1.0


def _stamp_ns(data: bytes) -> int | None:
    """
    Return the first ``builtin_interfaces/Time`` of a CDR message [ns], None if too short.

    That is ``/clock``'s time or a ``header.stamp``, right after the 4-byte encapsulation header.
    """
    if len(data) < 12:
        return None
    sec, nsec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    return sec * 1_000_000_000 + nsec


def _default_run_name() -> str:
    return time.strftime('run_%Y%m%d_%H%M%S')


class RecorderNode(Node):
    """
    Node ``recorder``: records the graph into ``<output_dir>/<run_name>/`` (see module doc).

    Parameters (read-only): ``output_dir`` (default ``bags``), ``run_name`` (default
    ``run_<local date>_<time>``), ``topics`` (default: every topic of the table),
    ``flush_period`` [s] (0.5), ``fsync`` (true), ``compression`` (zstd), ``keep_all``
    (true), ``queue_depth`` (1000 messages per subscription when not ``keep_all``),
    ``append`` (false: continue an existing bag), plus the whole parameter table,
    validated and recorded as the run configuration.
    """

    def __init__(self, **kwargs: Any):
        if not HAVE_RCLPY:
            raise BagError('the recorder node needs rclpy')
        super().__init__('recorder', **kwargs)
        log = self.get_logger()
        self.cfg = declare_table_params(self, None, read_only=True)

        def ro(description: str, **kw: Any) -> ParameterDescriptor:
            return ParameterDescriptor(description=description, read_only=True, **kw)

        self.declare_parameter('output_dir', 'bags', ro('directory of the bags (one '
                               'sub-directory per run)'))
        self.declare_parameter('run_name', '', ro('bag directory name under output_dir '
                               '(empty: run_<date>_<time>)'))
        default_topics = [t.name for t in (*topic_table.ALL_TOPICS, *topic_table.RECORDED)
                          if t.name != RUN_CONFIG_TOPIC]
        self.declare_parameter('topics', default_topics, ro(
            'topics to record (relative names follow the namespace); names not in the topic '
            'table are recorded once a publisher shows their type'))
        self.declare_parameter('flush_period', 0.5, ro(
            'largest time between commits to disk [s]; a kill loses at most this much',
            floating_point_range=[FloatingPointRange(from_value=0.02, to_value=1.0, step=0.0)]))
        self.declare_parameter('fsync', True, ro('fsync the bag at each commit (power-loss '
                               'safety; a process kill needs only the commit)'))
        self.declare_parameter('compression', 'zstd', ro('MCAP chunk compression',
                               additional_constraints='one of: zstd, lz4, none'))
        self.declare_parameter('queue_depth', 1000, ro(
            'history depth of every recording subscription [messages]: the table depth '
            '(1 for the latched topics) would drop messages whenever the recorder falls '
            'behind a burst; depth does not affect QoS matching',
            integer_range=[IntegerRange(from_value=1, to_value=1_000_000, step=0)]))
        self.queue_depth = int(self.get_parameter('queue_depth').value)
        self.declare_parameter('keep_all', True, ro(
            'KEEP_ALL history on every recording subscription: a flood on one topic cannot '
            'evict other messages (flow control slows the flooder); false: KEEP_LAST '
            'queue_depth'))
        self.keep_all = bool(self.get_parameter('keep_all').value)
        #: run under EventsExecutor (CONTINUUM_EXECUTOR=events): message-only callbacks
        #: (the first message of a burst is recorded without its MessageInfo: publish time
        #: = receive time, sequence 0; the drained ones keep theirs)
        try:
            self.events_executor = executor_kind() == 'events'
        except ConfigError:
            self.events_executor = False
        self.declare_parameter('append', False, ro(
            'continue an existing bag <output_dir>/<run_name> in its next file (a restarted '
            'recorder); false: refuse an existing bag'))
        append = bool(self.get_parameter('append').value)
        #: messages DDS reported lost, per topic
        self.lost: dict[str, int] = {}
        #: samples of a latched topic its publisher replaced before they reached the
        #: recorder (per topic): not lost data, see :meth:`_on_lost`
        self.superseded: dict[str, int] = {}

        out_dir = Path(self.get_parameter('output_dir').value or 'bags').expanduser()
        run_name = str(self.get_parameter('run_name').value or '')
        explicit = bool(run_name)
        if not explicit:
            run_name = _default_run_name()
        if run_name in ('.', '..') or '/' in run_name or os.sep in run_name:
            raise self._config_error(f'run_name = {run_name!r}: must be a plain directory name')
        bag = out_dir / run_name
        if bag.exists() and not explicit:
            i = 1
            while (out_dir / f'{run_name}_{i}').exists():
                i += 1
            run_name = f'{run_name}_{i}'
            bag = out_dir / run_name
        self.run_name = run_name
        try:
            self.sink = BagSink(bag, compression=str(self.get_parameter('compression').value),
                                flush_period=float(self.get_parameter('flush_period').value),
                                fsync=bool(self.get_parameter('fsync').value),
                                append=append and explicit)
        except BagWriteError as e:
            log.error(f'cannot write the bag: {e}')
            raise FatalNodeError(str(e), EXIT_WRITE_ERROR) from None
        except BagError as e:
            raise self._config_error(str(e)) from None
        if self.sink.previous:
            log.warning(f'continuing the bag {bag} in {self.sink.mcap_path.name} (after '
                        + ', '.join(f'{f["path"]}: {f["count"]} messages'
                                    for f in self.sink.previous) + ')')
            prior = self.sink.custom_data.get(LOST_KEY)
            try:
                self.lost = {str(k): int(v) for k, v in (yaml.safe_load(prior) or {}).items()}
            except (yaml.YAMLError, AttributeError, TypeError, ValueError):
                self.lost = {}
        self.bag_path = bag
        self._error_times: dict[str, float] = {}
        self.dropped = 0
        #: messages received but refused by the bag (e.g. a second type), per topic
        self.dropped_by_topic: dict[str, int] = {}
        try:
            self._start(log)
        except BagWriteError as e:
            self.close_bag()
            raise FatalNodeError(str(e), EXIT_WRITE_ERROR) from None
        except BaseException:
            # e.g. Ctrl-C / SIGTERM during start-up (the context is gone): keep a closed bag
            self.close_bag()
            raise

    def _start(self, log: Any) -> None:
        run_name, bag = self.run_name, self.bag_path

        # the run configuration: first message of the bag, latched on the graph
        start_ns = time.time_ns()
        self.start_ns = start_ns
        self._config_topics = {self.resolve_topic_name(t.name): t.publisher
                               for t in topic_table.NODE_CONFIGS}
        self.reports: dict[str, dict] = {}
        self._assembled: str | None = None
        self.run_config_yaml = make_run_config(self.cfg, run_name, start_ns,
                                               {'config_sources': {}})
        self._pub_config = self.create_publisher(String, RUN_CONFIG_TOPIC,
                                                 qos_for(topic_table.LATCHED))
        own = self._pub_config.topic_name
        msg = String(data=self.run_config_yaml)
        self.sink.set_custom_data('run_config', self.run_config_yaml)
        self.sink.set_custom_data('run_name', run_name)
        self.sink.add_topic(own, 'std_msgs/msg/String', [table_qos_dict(topic_table.LATCHED)])
        self.sink.write(own, serialize_message(msg), start_ns, start_ns)
        self.sink.flush()
        self._pub_config.publish(msg)

        # subscriptions
        self._subs: dict[str, Any] = {}
        #: per recorded topic: its type name and message class (the drain at close)
        self._sub_types: dict[str, tuple[str, type]] = {}
        self._pending: dict[str, str] = {}  # resolved name -> as given (type not known yet)
        for name in self.get_parameter('topics').value or []:
            resolved = self.resolve_topic_name(name)
            if resolved == own or resolved in self._subs or resolved in self._pending:
                continue
            try:
                t = table_topic(name)
                if self.resolve_topic_name(t.name) != resolved:
                    raise UnknownTopicError(name)
            except UnknownTopicError:
                self._pending[resolved] = name
                continue
            self._subscribe(resolved, t.type, qos_for(t.qos))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._flush_timer = self.create_timer(min(self.sink.flush_period, 0.25), self._on_flush,
                                              clock=steady)
        self._discover_timer = None
        if self._pending:
            self._discover_timer = self.create_timer(0.5, self._discover, clock=steady)
            self._discover()
        self._setup_clock_gate(steady)
        log.info(f'recording {len(self._subs)} topics to {bag}'
                 + (f' (waiting for {", ".join(self._pending)})' if self._pending else ''))

    def _setup_clock_gate(self, steady: 'Clock') -> None:
        """
        With ``/clock`` and ``tip`` both recorded, keep only the run's own ticks.

        The gate is a :class:`continuum_control.bag.clockgate.ClockGate`; every other publisher on
        ``/clock`` is named (checked every :data:`CLOCK_WATCH_PERIOD` s).
        """
        self._clock_topic = self.resolve_topic_name('/clock')
        self._tip_topic = self.resolve_topic_name('tip')
        self._clock_gate: ClockGate | None = None
        self._clock_publishers: list[str] = []
        self._clock_watch = None
        if self._clock_topic not in self._subs or self._tip_topic not in self._subs:
            return
        self._clock_gate = ClockGate.for_rate(lambda item: self._write(*item),
                                              float(self.cfg['rate']))
        self._clock_watch = self.create_timer(CLOCK_WATCH_PERIOD, self._watch_clock,
                                              clock=steady)

    def _watch_clock(self) -> None:
        """Name, once each, the publishers on ``/clock`` that are not this run's plant."""
        try:
            infos = self.get_publishers_info_by_topic(self._clock_topic)
        except Exception:  # noqa: BLE001 - the graph is going away
            return
        found = foreign_publishers([(i.node_name, i.node_namespace) for i in infos],
                                   self.get_namespace())
        new = [n for n in found if n not in self._clock_publishers]
        if new:
            self._clock_publishers.extend(new)
            self.get_logger().warning(
                f"{self._clock_topic} has a publisher that is not this run's plant: "
                f'{", ".join(new)}; its ticks outside this run\'s time are not recorded '
                '(within it they cannot be told apart: rclpy names no publisher per message)')
            self._note_foreign_clock()

    def _note_foreign_clock(self) -> None:
        gate = self._clock_gate
        if gate is None:
            return
        self.sink.set_custom_data(FOREIGN_CLOCK_KEY, yaml.safe_dump(
            gate.summary(self._clock_publishers), default_flow_style=True,
            width=1 << 16).strip())

    def _on_foreign_tick(self) -> None:
        gate = self._clock_gate
        self._note_foreign_clock()
        self._warn('foreign-clock',
                   f'{self._clock_topic}: {gate.refused} tick(s) not of this run ignored (no '
                   f'measurement of the run has their time; the first at '
                   f'{(gate.first_refused_ns or 0) / 1e9:.3f} s while the run was at '
                   f'{(gate.run_ns_at_first or 0) / 1e9:.3f} s; publishers other than the '
                   f'plant: {", ".join(self._clock_publishers) or "none seen yet"}; counted '
                   f'in metadata.yaml custom_data {FOREIGN_CLOCK_KEY})')

    # -- helpers ---------------------------------------------------------------------------

    def _config_error(self, text: str) -> 'NodeConfigError':
        text = f'node {self.get_name()!r}: {text}'
        self.get_logger().error(text)
        return NodeConfigError(text, logged=True)

    def _warn(self, key: str, text: str, period: float = 5.0) -> None:
        now = time.monotonic()
        if now - self._error_times.get(key, -1e9) >= period:
            self._error_times[key] = now
            self.get_logger().error(text)

    def _subscribe(self, resolved: str, msgtype: str, qos: 'QoSProfile') -> None:
        cls = message_class(msgtype)
        if self.keep_all:
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                             reliability=qos.reliability, durability=qos.durability)
        else:
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST,
                             depth=max(int(qos.depth), self.queue_depth),
                             reliability=qos.reliability, durability=qos.durability)
        events = SubscriptionEventCallbacks(
            message_lost=lambda info, n=resolved: self._on_lost(n, info))
        if self.events_executor:
            # EventsExecutor (this rclpy build) fails with "SystemError: null argument to
            # internal routine" on any subscription whose callback takes a MessageInfo:
            # a message-only callback here, the drain still takes the rest with theirs
            def callback(data, n=resolved, ty=msgtype, c=cls):
                self._on_batch(n, ty, c, data, None)
        else:
            def callback(data, info, n=resolved, ty=msgtype, c=cls):
                self._on_batch(n, ty, c, data, info)
        self._sub_types[resolved] = (msgtype, cls)
        self._subs[resolved] = self.create_subscription(
            cls, resolved, callback, qos, raw=True, event_callbacks=events)

    def _on_batch(self, topic: str, msgtype: str, cls: type, data: bytes, info: Any) -> None:
        """
        Take one message from the executor, then every one already waiting on its subscription.

        Those waiting on the same subscription, up to :data:`DRAIN_MAX`: one executor round per
        burst, not per message, so the recorder keeps up with a flood.
        """
        self._on_message(topic, msgtype, data, info)
        sub = self._subs.get(topic)
        if sub is None:
            return
        try:
            with sub.handle:
                for _ in range(DRAIN_MAX):
                    got = sub.handle.take_message(cls, True)
                    if got is None:
                        return
                    self._on_message(topic, msgtype, got[0], got[1])
        except Exception as e:  # destroyed meanwhile: the executor takes the rest
            if isinstance(e, FatalNodeError):
                raise
            return

    def _on_lost(self, topic: str, info: Any) -> None:
        """
        Count messages on ``topic`` that DDS says were lost before we took them.

        They are counted into ``custom_data[LOST_KEY]`` (written at the next commit).
        """
        n = int(getattr(info, 'total_count_change', 0) or 0)
        if n <= 0:
            return
        sub = self._subs.get(topic)
        qos = getattr(sub, 'qos_profile', None)
        if getattr(qos, 'durability', None) == DurabilityPolicy.TRANSIENT_LOCAL:
            # latched (reliable, transient local, keep last 1 at the publisher): DDS says
            # "lost" for a sample the publisher replaced by a newer one before it reached
            # us (a late join, two reports in quick succession); the newest is recorded,
            # which is all a latched topic holds: not lost data, said once, not counted
            first = topic not in self.superseded
            self.superseded[topic] = self.superseded.get(topic, 0) + n
            if first:
                self.get_logger().info(
                    f'{topic}: {n} superseded sample(s) of this latched topic were not '
                    'delivered (its publisher keeps only the latest, which is recorded): '
                    'harmless')
            return
        self.lost[topic] = self.lost.get(topic, 0) + n
        self.sink.set_custom_data(LOST_KEY, yaml.safe_dump(dict(sorted(self.lost.items())),
                                                           default_flow_style=True).strip())
        now = time.monotonic()
        if now - self._error_times.get('lost:' + topic, -1e9) >= 5.0:
            self._error_times['lost:' + topic] = now
            self.get_logger().warning(f'{topic}: DDS lost {self.lost[topic]} messages so far '
                                      f'(counted in metadata.yaml custom_data {LOST_KEY})')

    def _offered_qos(self, resolved: str, fallback: str | None) -> list[dict[str, Any]]:
        try:
            infos = self.get_publishers_info_by_topic(resolved)
        except Exception:
            infos = []
        out = [qos_dict_from_profile(i.qos_profile) for i in infos]
        if not out and fallback is not None:
            out = [table_qos_dict(fallback)]
        return out

    # -- callbacks -------------------------------------------------------------------------

    def _on_message(self, topic: str, msgtype: str, data: bytes, info: Any) -> None:
        """
        Put one message into the bag.

        A Ctrl-C meanwhile is raised once it is in (:func:`uninterrupted`: an MCAP record cut in
        the middle would corrupt the chunk).
        """
        with uninterrupted():
            self._record(topic, msgtype, data, info)

    def _record(self, topic: str, msgtype: str, data: bytes, info: Any) -> None:
        now = time.time_ns()
        pub_t = now
        seq = 0
        if isinstance(info, dict):
            pub_t = int(info.get('source_timestamp') or now)
            seq = int(info.get('publication_sequence_number') or 0)
        try:
            gate = self._clock_gate
            if gate is not None:
                before = gate.refused
                if topic == self._clock_topic:   # the run's own ticks only
                    t = _stamp_ns(data)
                    gate.offer(t if t is not None else -1,
                               (topic, msgtype, data, now, pub_t, seq))
                    if gate.refused > before:
                        self._on_foreign_tick()
                    return
                if topic == self._tip_topic:
                    t = _stamp_ns(data)
                    if t is not None:
                        gate.measured(t)
                        if gate.refused > before:
                            self._on_foreign_tick()
            self._write(topic, msgtype, data, now, pub_t, seq)
            node = self._config_topics.get(topic)
            if node is not None:
                self._on_report(node, data)
        except BagWriteError as e:
            self._fatal(e)

    def _write(self, topic: str, msgtype: str, data: bytes, now: int, pub_t: int,
               seq: int) -> None:
        """One message into the bag (log time ``now`` [ns]); refused ones counted."""
        try:
            if not self.sink.has_topic(topic):
                try:
                    kind = table_topic(topic).qos
                except UnknownTopicError:
                    kind = None
                self.sink.add_topic(topic, msgtype, self._offered_qos(topic, kind))
            self.sink.write(topic, data, now, pub_t, seq)
        except BagWriteError:
            raise
        except BagError as e:
            self.dropped += 1
            self.dropped_by_topic[topic] = self.dropped_by_topic.get(topic, 0) + 1
            self.sink.set_custom_data(DROPPED_KEY, yaml.safe_dump(
                dict(sorted(self.dropped_by_topic.items())), default_flow_style=True).strip())
            self._warn(topic, f'not recorded on {topic}: {e} ({self.dropped} dropped)')

    def _on_report(self, node: str, data: bytes) -> None:
        """
        Handle a node's ``<node>/config``: assemble the run configuration again.

        Record and publish it when it changed.
        """
        # start-up cost: node messages only when a report comes
        from continuum_control.nodes.config import parse_report

        try:
            doc = parse_report(deserialize_message(data, String).data)
        except Exception as e:  # a foreign message must not stop the recording
            doc = None
            self._warn('report:' + node, f'{node}/config: {type(e).__name__}: {e}')
        if doc is None:
            self._warn('report:' + node, f'{node}/config is not a report; ignored')
            return
        self.reports[node] = dict(doc['params'])
        try:
            cfg, prov = assemble_config(self.reports, self.cfg)
        except ConfigError as e:
            self._warn('assemble', f'the reported parameters break a rule ({e}); '
                       'run_config kept')
            return
        key = repr((dict(cfg), prov))
        if key == self._assembled:
            return
        self._assembled = key
        text = make_run_config(cfg, self.run_name, self.start_ns, prov)
        self.run_config_yaml = text
        own = self._pub_config.topic_name
        msg = String(data=text)
        now = time.time_ns()
        self.sink.set_custom_data('run_config', text)
        self.sink.write(own, serialize_message(msg), now, now)  # a BagWriteError: fatal
        self._pub_config.publish(msg)

    def _on_flush(self) -> None:
        try:
            with uninterrupted():   # a commit cut in the middle: see _on_message
                self.sink.flush_if_due()
        except BagWriteError as e:
            self._fatal(e)
        except BagError as e:
            self._warn('flush', str(e))

    def _fatal(self, e: BagWriteError) -> None:
        """Stop recording and exit with EXIT_WRITE_ERROR: the bag cannot be written."""
        self.get_logger().error(f'cannot write the bag, stopping: {e}')
        raise FatalNodeError(f'the bag cannot be written: {e}', EXIT_WRITE_ERROR) from None

    def _discover(self) -> None:
        if not self._pending:
            if self._discover_timer is not None:
                self._discover_timer.cancel()
            return
        graph = dict(self.get_topic_names_and_types())
        for resolved in list(self._pending):
            types = graph.get(resolved)
            if not types:
                continue
            msgtype = types[0]
            if len(types) > 1:
                self.get_logger().warning(f'{resolved} has several types {types}; '
                                          f'recording {msgtype}')
            infos = self.get_publishers_info_by_topic(resolved)
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for i in infos) and bool(infos)
            latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                          for i in infos) and bool(infos)
            qos = QoSProfile(depth=100,
                             reliability=(ReliabilityPolicy.RELIABLE if reliable
                                          else ReliabilityPolicy.BEST_EFFORT),
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                         else DurabilityPolicy.VOLATILE))
            try:
                message_class(msgtype)
                message_definition(msgtype)
            except (ValueError, BagError) as e:
                self._warn(resolved, f'cannot record {resolved}: {e}', period=60.0)
                continue
            del self._pending[resolved]
            self._subscribe(resolved, msgtype, qos)
            self.get_logger().info(f'recording {resolved} [{msgtype}]')

    # -- results and shutdown ---------------------------------------------------------------

    @property
    def stats(self) -> dict[str, int]:
        """Messages recorded per topic so far."""
        return self.sink.stats

    def summary(self) -> str:
        """One line per topic: ``name: count``, and the bag path."""
        lines = [f'bag {self.bag_path}: {self.sink.message_count} messages']
        lines += [f'  {name}: {n}' + (f' ({self.lost[name]} lost)' if self.lost.get(name)
                                      else '') for name, n in sorted(self.stats.items())]
        return '\n'.join(lines)

    def _drain(self) -> None:
        """
        Before the bag closes, put into it what DDS delivered but the executor has not handed over.

        A Ctrl-C mid-run stops the spin with messages waiting.
        """
        for topic, sub in list(self._subs.items()):
            msgtype, cls = self._sub_types.get(topic, (None, None))
            if cls is None:
                continue
            try:
                with sub.handle:
                    for _ in range(DRAIN_MAX):
                        got = sub.handle.take_message(cls, True)
                        if got is None:
                            break
                        self._on_message(topic, msgtype, got[0], got[1])
            except Exception:  # noqa: BLE001 - closing anyway: keep what was taken
                continue

    def close_bag(self) -> None:
        """Finalise the bag (idempotent); called by :meth:`destroy_node`."""
        sink = getattr(self, 'sink', None)
        if sink is not None and not sink.closed:
            if sink.failed is not None:
                sink.close()  # only the file: the bag stays as its last good commit
                print(f'[recorder] bag {self.bag_path}: not finalised ({sink.failed}); '
                      'readable up to the last commit', file=sys.stderr, flush=True)
                return
            try:
                with deferred_signals():
                    self._drain()
                    gate = getattr(self, '_clock_gate', None)
                    if gate is not None:
                        gate.close()
                        if gate.refused:
                            self._note_foreign_clock()
                    sink.close()
            except BagError as e:
                if isinstance(e, BagWriteError):
                    _WRITE_FAILED.append(str(e))
                print(f'[recorder] closing the bag failed: {e}', file=sys.stderr, flush=True)
                return
            if self.context.ok():
                self.get_logger().info(self.summary())
            else:  # after Ctrl-C the ROS logger can no longer reach /rosout
                print(f'[recorder] {self.summary()}', file=sys.stderr, flush=True)

    def finalise(self) -> None:
        """Make the node's own work final before the DDS teardown (``run_node``)."""
        self.close_bag()

    def destroy_node(self) -> None:
        self.close_bag()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the executable ``recorder``."""
    # Build the typestore (and the definitions of the table's types) before ROS starts:
    # rosbags generates classes with exec(), and a Ctrl-C landing inside an exec() of a
    # string makes CPython 3.11 exit with SIGINT (-2) even when the KeyboardInterrupt is
    # caught (the bag is fine either way; the exit code is what this avoids; run_node also
    # clears that note after its clean-up).
    for t in (*topic_table.TOPICS, *topic_table.RECORDED):
        try:
            message_definition(t.type)
        except BagError:
            pass
    _WRITE_FAILED.clear()
    run_node(RecorderNode, args)
    if _WRITE_FAILED:  # the bag could not be finalised (it is readable as last committed)
        print(f'fatal: the bag cannot be written: {_WRITE_FAILED[0]}', file=sys.stderr,
              flush=True)
        sys.exit(EXIT_WRITE_ERROR)


if __name__ == '__main__':
    main()
