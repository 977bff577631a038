"""Node ``recorder``: subscribes to every topic of the graph and hands the bytes to a
:class:`continuum_control.bag.BagSink` (rosbag2, MCAP storage; the writer, its durability
and the bag layout are in :mod:`continuum_control.bag.writer`).

It subscribes to every topic of the topic table and to ``topics.RECORDED``
(``/parameter_events``: live parameter changes) (or the ``topics`` parameter), with the
table's QoS (transient local for the latched ones, so a late recorder still gets the path
and the run configuration), and hands each message, serialized, to the sink with log time =
receive time [ns since the epoch], publish time = the source timestamp and sequence = the
publication sequence number.

How it takes its messages: in batches, with no executor callback per message (issue #10:
rclpy costs ~400 us of CPU per received message under the SingleThreadedExecutor, most of
it the wait-set rebuild of every wake-up, and the recorder receives 13 messages a step).
Each recording subscription is an rcl subscription created on the node's handle
(``rclpy_implementation.Subscription``): the graph shows it under node ``recorder``,
matched like any other (the plant's start gate sees it), but it is in no executor's wait
set. A steady timer every ``drain_period`` [s] (default :data:`DRAIN_PERIOD`; measured
in the lockstep graph, ~100-190 steps/s: the recorder's CPU per step drops from 1.3-2.2 ms
to 0.7-0.9 ms under the SingleThreadedExecutor and from 0.7-0.9 to 0.5-0.6 ms under the
EventsExecutor with 0.01 or 0.02 s alike, 0.005 s costs 30-40 % more; each tick costs
0.15-0.3 ms of CPU under the single executor, ~0.1 ms under events, even idle, so a shorter
period only adds wake-ups, a longer one only delays the writes) takes every waiting message
from every subscription (``take_message(raw=True)``: the bytes and the message info), at
most :data:`DRAIN_MAX` per subscription and tick so that a flood cannot starve the other
callbacks (parameter services, reports, commits), and writes them merged by receive time
(``received_timestamp`` of the message info): each topic's messages in the order received,
the batch in receive-time order across topics, so log times never decrease in the file
(the sink also holds them monotonic). The subscriptions' events (message lost,
incompatible QoS or type offered) are polled at each commit timer tick, not waited on. On
stop (SIGINT/SIGTERM, ``destroy_node``) a final drain writes what is still waiting (at
most :data:`FINAL_DRAIN_MAX` s of it) before the bag is closed. Being no executor
callbacks, the takes work the same under ``CONTINUUM_EXECUTOR=events`` (whose
subscription callbacks with message info fail in this rclpy build): every message keeps
its info.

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
DDS flow control slows the flooder down instead (also when it outruns the drain's
:data:`DRAIN_MAX` per tick). Whatever DDS still reports lost (the ``message_lost``
event of each subscription) is counted per topic and written into
``metadata.yaml`` ``custom_data['recorder_lost']`` (YAML ``{topic: count}``; absent when
nothing was lost), at the next commit, so the analysis can say exactly what is missing;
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

import heapq
import os
import sys
import time
from operator import itemgetter
from pathlib import Path
from typing import Any

import yaml

from continuum_control import topics as topic_table
from continuum_control.bag import (
    BagError, BagSink, make_run_config, message_definition, qos_dict_from_profile,
    table_qos_dict,
)
from continuum_control.bag.runconfig import RUN_CONFIG_TOPIC, assemble_config
from continuum_control.bag.writer import BagWriteError
from continuum_control.core.params import ConfigError

try:  # the node needs ROS
    from rclpy.clock import Clock, ClockType
    from rclpy.event_handler import QoSSubscriptionEventType, UnsupportedEventTypeError
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message, serialize_message
    from rclpy.type_support import check_is_valid_msg_type
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from std_msgs.msg import String

    from continuum_control.nodes.common import (
        NodeConfigError, UnknownTopicError, declare_table_params, deferred_signals,
        message_class, qos_for, run_node, table_topic,
    )
    from continuum_control.nodes.run import FatalNodeError
    HAVE_RCLPY = True
except ImportError:  # pragma: no cover - exercised only where rclpy is missing
    Node = object  # type: ignore[assignment,misc]
    HAVE_RCLPY = False

__all__ = ['EXIT_WRITE_ERROR', 'LOST_KEY', 'RecorderNode', 'main']

#: exit code of a recorder whose bag could not be written (the bringup does not restart it)
EXIT_WRITE_ERROR = 3
#: ``custom_data`` key of the per-topic counts of messages DDS reported lost
LOST_KEY = 'recorder_lost'
#: messages taken from one subscription in one drain tick (:meth:`RecorderNode.drain`): the
#: bound on a tick's work, so a flood cannot starve the other callbacks (parameter
#: services, reports, commits); a flood beyond DRAIN_MAX / drain_period is slowed by DDS
DRAIN_MAX = 500
#: default ``drain_period`` [s] (measured: see the module doc)
DRAIN_PERIOD = 0.02
#: longest final drain at shutdown [s] (a flood still running must not hold the stop)
FINAL_DRAIN_MAX = 2.0
#: ``custom_data`` key of the per-topic counts of messages received but not recorded
DROPPED_KEY = 'recorder_dropped'
#: a write error met while closing the bag (main exits with EXIT_WRITE_ERROR)
_WRITE_FAILED: list[str] = []


if HAVE_RCLPY:
    _LOST = QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST
    _INCOMPATIBLE_QOS = QoSSubscriptionEventType.RCL_SUBSCRIPTION_REQUESTED_INCOMPATIBLE_QOS
    #: the events of a recording subscription, polled (:meth:`RecorderNode._poll_events`)
    _EVENTS = (_LOST, _INCOMPATIBLE_QOS,
               QoSSubscriptionEventType.RCL_SUBSCRIPTION_INCOMPATIBLE_TYPE)


class _Recording:
    """One recording subscription (see :meth:`RecorderNode._subscribe`)."""

    __slots__ = ('topic', 'msgtype', 'cls', 'handle', 'events')

    def __init__(self, topic: str, msgtype: str, cls: type, handle: Any,
                 events: list) -> None:
        self.topic, self.msgtype, self.cls = topic, msgtype, cls
        self.handle, self.events = handle, events


def _default_run_name() -> str:
    return time.strftime('run_%Y%m%d_%H%M%S')


class RecorderNode(Node):
    """Node ``recorder``: records the graph into ``<output_dir>/<run_name>/`` (see module doc).

    Parameters (read-only): ``output_dir`` (default ``bags``), ``run_name`` (default
    ``run_<local date>_<time>``), ``topics`` (default: every topic of the table),
    ``flush_period`` [s] (0.5), ``fsync`` (true), ``compression`` (zstd), ``keep_all``
    (true), ``queue_depth`` (1000 messages per subscription when not ``keep_all``),
    ``drain_period`` [s] (:data:`DRAIN_PERIOD`, in [0.001, 0.1]: how often the waiting
    messages are taken),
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
        self.declare_parameter('drain_period', DRAIN_PERIOD, ro(
            'period of the drain that takes every waiting message from the recording '
            f'subscriptions and writes it [s] (at most {DRAIN_MAX} per topic and tick; no '
            'executor callback per message)',
            floating_point_range=[FloatingPointRange(from_value=0.001, to_value=0.1,
                                                     step=0.0)]))
        self.drain_period = float(self.get_parameter('drain_period').value)
        self.declare_parameter('append', False, ro(
            'continue an existing bag <output_dir>/<run_name> in its next file (a restarted '
            'recorder); false: refuse an existing bag'))
        append = bool(self.get_parameter('append').value)
        #: messages DDS reported lost, per topic
        self.lost: dict[str, int] = {}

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
        self._subs: dict[str, _Recording] = {}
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
        self._drain_timer = self.create_timer(self.drain_period, self._on_drain, clock=steady)
        self._flush_timer = self.create_timer(min(self.sink.flush_period, 0.25), self._on_flush,
                                              clock=steady)
        self._discover_timer = None
        if self._pending:
            self._discover_timer = self.create_timer(0.5, self._discover, clock=steady)
            self._discover()
        log.info(f'recording {len(self._subs)} topics to {bag}'
                 + (f' (waiting for {", ".join(self._pending)})' if self._pending else ''))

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
        """A recording subscription: an rcl subscription on the node's handle (the graph
        shows it under this node, matched as any other) that no executor waits on; the
        drain timer takes its messages, the flush timer polls its events."""
        cls = message_class(msgtype)
        if self.keep_all:
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                             reliability=qos.reliability, durability=qos.durability)
        else:
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST,
                             depth=max(int(qos.depth), self.queue_depth),
                             reliability=qos.reliability, durability=qos.durability)
        check_is_valid_msg_type(cls)  # imports the type support
        with self.handle:
            impl = _rclpy.Subscription(self.handle, cls, resolved, qos.get_c_qos_profile())
        events = []
        with impl:
            for kind in _EVENTS:
                try:
                    events.append((kind, _rclpy.EventHandle(impl, kind)))
                except UnsupportedEventTypeError:
                    pass
        self._subs[resolved] = _Recording(resolved, msgtype, cls, impl, events)

    def _on_drain(self) -> None:
        self.drain(DRAIN_MAX)

    def drain(self, limit: int = DRAIN_MAX) -> int:
        """Take up to ``limit`` waiting messages from every recording subscription and
        write them, merged by receive time (each topic's messages in the order received),
        with log time = receive time; the number taken."""
        now = time.time_ns()
        runs = []
        for rec in list(self._subs.values()):
            got = []
            try:
                with rec.handle:
                    take = rec.handle.take_message
                    for _ in range(limit):
                        m = take(rec.cls, True)
                        if m is None:
                            break
                        got.append(m)
            except Exception:  # noqa: BLE001 - destroyed meanwhile: nothing more to take
                pass
            if got:
                runs.append([(info.get('received_timestamp') or now, rec, data, info)
                             for data, info in got])
        if not runs:
            return 0
        n = 0
        for t, rec, data, info in (runs[0] if len(runs) == 1
                                   else heapq.merge(*runs, key=itemgetter(0))):
            self._on_message(rec.topic, rec.msgtype, data, info, t)
            n += 1
        return n

    def _poll_events(self) -> None:
        """The subscriptions' events (polled, not waited on): messages lost (counted),
        incompatible QoS or type offered (warned)."""
        for rec in list(self._subs.values()):
            for kind, ev in rec.events:
                try:
                    with ev:
                        st = ev.take_event()
                except Exception:  # noqa: BLE001 - destroyed meanwhile
                    continue
                if int(getattr(st, 'total_count_change', 0) or 0) <= 0:
                    continue
                if kind == _LOST:
                    self._on_lost(rec.topic, st)
                elif kind == _INCOMPATIBLE_QOS:
                    self._warn('qos:' + rec.topic, f'a publisher on {rec.topic} offers an '
                               'incompatible QoS: its messages are not recorded', 60.0)
                else:
                    self._warn('type:' + rec.topic, f'a publisher on {rec.topic} has an '
                               'incompatible type: its messages are not recorded', 60.0)

    def _on_lost(self, topic: str, info: Any) -> None:
        """DDS says messages on ``topic`` were lost before we took them: count them, into
        ``custom_data[LOST_KEY]`` (written at the next commit)."""
        n = int(getattr(info, 'total_count_change', 0) or 0)
        if n <= 0:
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

    def _on_message(self, topic: str, msgtype: str, data: bytes, info: Any,
                    log_time: int | None = None) -> None:
        now = time.time_ns() if log_time is None else int(log_time)
        try:
            if not self.sink.has_topic(topic):
                try:
                    kind = table_topic(topic).qos
                except UnknownTopicError:
                    kind = None
                self.sink.add_topic(topic, msgtype, self._offered_qos(topic, kind))
            pub_t = now
            seq = 0
            if isinstance(info, dict):
                pub_t = int(info.get('source_timestamp') or now)
                seq = int(info.get('publication_sequence_number') or 0)
            self.sink.write(topic, data, now, pub_t, seq)
            node = self._config_topics.get(topic)
            if node is not None:
                self._on_report(node, data, now)
        except BagWriteError as e:
            self._fatal(e)
        except BagError as e:
            self.dropped += 1
            self.dropped_by_topic[topic] = self.dropped_by_topic.get(topic, 0) + 1
            self.sink.set_custom_data(DROPPED_KEY, yaml.safe_dump(
                dict(sorted(self.dropped_by_topic.items())), default_flow_style=True).strip())
            self._warn(topic, f'not recorded on {topic}: {e} ({self.dropped} dropped)')

    def _on_report(self, node: str, data: bytes, log_time: int | None = None) -> None:
        """A node's ``<node>/config``: assemble the run configuration again; record and
        publish it when it changed (log time: the report's)."""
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
        now = time.time_ns() if log_time is None else int(log_time)
        self.sink.set_custom_data('run_config', text)
        self.sink.write(own, serialize_message(msg), now, now)  # a BagWriteError: fatal
        self._pub_config.publish(msg)

    def _on_flush(self) -> None:
        self._poll_events()
        try:
            self.sink.flush_if_due()
        except BagWriteError as e:
            self._fatal(e)
        except BagError as e:
            self._warn('flush', str(e))

    def _fatal(self, e: BagWriteError) -> None:
        """The bag cannot be written: stop recording, exit with EXIT_WRITE_ERROR."""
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

    def final_drain(self) -> None:
        """Everything still waiting on the subscriptions into the bag (at most
        :data:`FINAL_DRAIN_MAX` s of it: a flood may still be running), and the events."""
        sink = getattr(self, 'sink', None)
        if sink is None or sink.closed or sink.failed is not None or not hasattr(self, '_subs'):
            return
        try:
            deadline = time.monotonic() + FINAL_DRAIN_MAX
            while self.drain(DRAIN_MAX) and time.monotonic() < deadline:
                pass
            self._poll_events()
        except FatalNodeError as e:  # the bag failed meanwhile: main exits 3
            _WRITE_FAILED.append(str(e))

    def _destroy_subscriptions(self) -> None:
        for rec in list(getattr(self, '_subs', {}).values()):
            for _, ev in rec.events:
                ev.destroy_when_not_in_use()
            rec.handle.destroy_when_not_in_use()
        getattr(self, '_subs', {}).clear()

    def close_bag(self) -> None:
        """Finalise the bag (idempotent) after a final drain; called by
        :meth:`destroy_node`."""
        self.final_drain()
        sink = getattr(self, 'sink', None)
        if sink is not None and not sink.closed:
            if sink.failed is not None:
                sink.close()  # only the file: the bag stays as its last good commit
                print(f'[recorder] bag {self.bag_path}: not finalised ({sink.failed}); '
                      'readable up to the last commit', file=sys.stderr, flush=True)
                return
            try:
                with deferred_signals():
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

    def destroy_node(self) -> None:
        self.close_bag()
        self._destroy_subscriptions()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Executable ``recorder``."""
    # Build the typestore (and the definitions of the table's types) before ROS starts:
    # rosbags generates classes with exec(), and a Ctrl-C landing inside an exec() of a
    # string makes CPython 3.11 exit with SIGINT (-2) even when the KeyboardInterrupt is
    # caught (the bag is fine either way; the exit code is what this avoids).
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
