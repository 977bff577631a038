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
Command ``topic``: look at a live run without ros2cli (``list``, ``echo``, ``hz``).

Works from another terminal while a run is live on the same ``ROS_DOMAIN_ID`` (and the
same ``ROS_AUTOMATIC_DISCOVERY_RANGE``): it starts its own node, in its own rclpy context,
and reads the ROS graph.

    topic list [--all] [--names-only] [--spin-time S]
        every topic of the graph with its type; topics of the topic table are annotated
        with their QoS kind and publisher (``--all``: also table topics not on the graph)
    topic echo NAME [--once] [--count N] [--field a.b] [--timeout S] [--truncate-length N]
        messages as YAML documents separated by ``---`` (as ``ros2 topic echo``), with the
        QoS of the table (transient local for the latched topics, so the path, the
        Jacobian and the run configuration show at once)
    topic hz NAME [--window N] [--count N]
        receive rate [Hz] over the last ``--window`` messages, printed every second

Exit codes: 0 done (or Ctrl-C), 1 nothing received before ``--timeout``, 2 bad usage.
"""
from __future__ import annotations

import argparse
import array
from collections import deque, OrderedDict
import math
import os
import sys
import time
from typing import Any, Callable, Sequence

from continuum_control import topics as topic_table
from continuum_control.cli.config import number, Parser
import yaml

NODE_NAME = 'topic_cli'


# --------------------------------------------------------------------------------------
# message -> YAML (what rosidl_runtime_py.message_to_yaml does; that package has no wheel)
# --------------------------------------------------------------------------------------

def _is_message(value: Any) -> bool:
    return hasattr(value, 'get_fields_and_field_types') and hasattr(value, '__slots__')


def _convert(value: Any, truncate: int | None, no_arr: bool, no_str: bool) -> Any:
    if _is_message(value):
        return message_to_ordereddict(value, truncate_length=truncate, no_arr=no_arr,
                                      no_str=no_str)
    if isinstance(value, (bytes, bytearray)):
        value = list(value)
    if isinstance(value, str):
        if no_str:
            return '<string length: <{}>>'.format(len(value))
        if truncate and len(value) > truncate:
            return value[:truncate] + '...'
        return value
    try:
        import numpy as np  # start-up cost: numpy only for array fields
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, np.generic):
            return value.item()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(value, (array.array, list, tuple)):
        if no_arr:
            return '<sequence type: {}, length: {}>'.format(
                type(value[0]).__name__ if len(value) else 'unknown', len(value))
        items = list(value)
        cut = truncate is not None and truncate > 0 and len(items) > truncate
        if cut:
            items = items[:truncate]
        out = [_convert(v, truncate, no_arr, no_str) for v in items]
        if cut:
            out.append('...')
        return out
    return value


def message_to_ordereddict(msg: Any, *, truncate_length: int | None = None,
                           no_arr: bool = False, no_str: bool = False) -> OrderedDict:
    """Return a ROS message as nested ordered dicts (fields in definition order)."""
    out: OrderedDict = OrderedDict()
    for name in msg.get_fields_and_field_types():
        out[name] = _convert(getattr(msg, name), truncate_length, no_arr, no_str)
    return out


class _Dumper(yaml.SafeDumper):
    pass


def _represent_ordereddict(dumper: yaml.SafeDumper, data: OrderedDict):
    return dumper.represent_mapping('tag:yaml.org,2002:map', data.items())


def _represent_float(dumper: yaml.SafeDumper, data: float):
    # as ros2 topic echo: repr-style floats, .nan/.inf for non-finite values
    if math.isnan(data):
        return dumper.represent_scalar('tag:yaml.org,2002:float', '.nan')
    if math.isinf(data):
        return dumper.represent_scalar('tag:yaml.org,2002:float',
                                       '.inf' if data > 0 else '-.inf')
    return dumper.represent_scalar('tag:yaml.org,2002:float', repr(data))


def _represent_str(dumper: yaml.SafeDumper, data: str):
    # multi-line strings (the run configuration) as literal blocks, readable as they are
    style = '|' if '\n' in data else None
    return dumper.represent_scalar('tag:yaml.org,2002:str', data, style=style)


_Dumper.add_representer(OrderedDict, _represent_ordereddict)
_Dumper.add_representer(str, _represent_str)
_Dumper.add_representer(float, _represent_float)


def message_to_yaml(msg: Any, *, truncate_length: int | None = 128, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """Return a ROS message as YAML text, like ``ros2 topic echo`` prints it (without ``---``)."""
    data = message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr,
                                  no_str=no_str) if _is_message(msg) else msg
    return yaml.dump(data, Dumper=_Dumper, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style, sort_keys=False)


def get_field(msg: Any, path: str) -> Any:
    """``msg.a.b`` for ``path='a.b'``; a clear ValueError when a field does not exist."""
    value = msg
    for part in [p for p in path.split('.') if p]:
        if not hasattr(value, part):
            raise ValueError(f'field {path!r}: {type(value).__name__} has no field {part!r}')
        value = getattr(value, part)
    return value


# --------------------------------------------------------------------------------------
# the graph
# --------------------------------------------------------------------------------------

class _Session:
    """A node in its own context (no signal handlers: Ctrl-C is a KeyboardInterrupt)."""

    def __init__(self) -> None:
        import rclpy  # start-up cost: rclpy only when the graph is used

        # start-up cost: rclpy only when the graph is used
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node  # start-up cost: rclpy only when the graph is used

        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(args=[], context=self.context)
        self.node = Node(NODE_NAME, context=self.context, start_parameter_services=False,
                         enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Spin up to ``seconds`` [s] (forever if negative) or until ``until()`` is true."""
        deadline = None if seconds < 0 else time.monotonic() + seconds
        while deadline is None or time.monotonic() < deadline:
            if until is not None and until():
                return True
            if not self.context.ok():
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return bool(until()) if until is not None else True

    def topics(self) -> dict[str, list[str]]:
        return {n: list(t) for n, t in self.node.get_topic_names_and_types()}

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=0.5)
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)


def _table_entry(name: str) -> topic_table.Topic | None:
    """Return the table topic a resolved graph name stands for (``topics.entry``)."""
    return topic_table.entry(name)


def _resolve(name: str, namespace: str = '') -> str:
    """Return an absolute name as is; a relative one under ``namespace`` (default the root)."""
    if name.startswith('/'):
        return name
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    return f'{ns}/{name}'


def _in_namespace(name: str, namespace: str) -> bool:
    """
    Whether a graph name belongs to a run in ``namespace``.

    Its names, or a root name of the table such as ``/clock``.
    """
    ns = namespace.strip('/')
    if not ns:
        return True
    t = _table_entry(name)
    return name.startswith(f'/{ns}/') or (t is not None and t.name.startswith('/'))


def _discover(session: _Session, spin_time: float) -> dict[str, list[str]]:
    """
    Poll the graph up to ``spin_time`` [s].

    Stop early once table topics showed up and the list has not changed for 0.3 s.
    """
    start = time.monotonic()
    seen = session.topics()
    stable_since = time.monotonic()
    while time.monotonic() - start < spin_time:
        session.spin_for(0.05)
        now = session.topics()
        if now != seen:
            seen, stable_since = now, time.monotonic()
        elif (any(_table_entry(n) for n in seen)
              and time.monotonic() - stable_since >= 0.3):
            break
    return seen


def cmd_list(ns: argparse.Namespace, out=None, err=None) -> int:
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    session = _Session()
    try:
        graph = _discover(session, ns.spin_time)
    finally:
        session.close()
    rows: list[tuple[str, str, str]] = []
    shown_table = set()
    for name in sorted(graph):
        if not _in_namespace(name, ns.namespace):
            continue
        types = graph[name]
        t = _table_entry(name)
        note = ''
        if t is not None:
            shown_table.add(t.name)
            note = f'  ({t.qos}, from {t.publisher})'
            if t.type not in types:
                note += f'  [table type is {t.type}]'
        rows.append((name, ', '.join(types), note))
    if ns.all:
        for t in (*topic_table.TOPICS, *topic_table.RUN_STATE):
            if t.name not in shown_table:
                rows.append((_resolve(t.name, ns.namespace), t.type,
                             f'  ({t.qos}, from {t.publisher}; not on the graph)'))
    for name, types, note in rows:
        if ns.names_only:
            print(name, file=out)
        else:
            print(f'{name} [{types}]{note}', file=out)
    if not shown_table:
        dom = os.environ.get('ROS_DOMAIN_ID', '0')
        print(f'note: no continuum_control topic on ROS_DOMAIN_ID={dom} '
              '(is a run live on this domain? --all lists the topic table)', file=err)
    out.flush()
    return 0


def _qos_for_echo(session: _Session, name: str, t: topic_table.Topic | None):
    # start-up cost: rclpy only when the graph is used
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    if t is not None:
        # start-up cost: rclpy only when the graph is used
        from continuum_control.rosmsg import qos_for
        return qos_for(t.qos)
    infos = session.node.get_publishers_info_by_topic(name)
    reliable = bool(infos) and all(
        i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(depth=10,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def _find_type(session: _Session, name: str, given: str | None, timeout: float,
               err) -> tuple[str | None, topic_table.Topic | None]:
    t = _table_entry(name)
    if given:
        return given, t
    if t is not None:
        return t.type, t
    warned = False
    start = time.monotonic()
    found: list[str] = []

    def look() -> bool:
        found[:] = session.topics().get(name, [])
        return bool(found)

    while not look():
        if timeout >= 0 and time.monotonic() - start >= timeout:
            return None, None
        if not warned and time.monotonic() - start > 1.0:
            print(f'waiting for {name} to appear on the graph '
                  f'(not in the topic table, so its type comes from a publisher)', file=err)
            warned = True
        session.spin_for(0.1)
    return found[0], None


def cmd_echo(ns: argparse.Namespace, out=None, err=None) -> int:
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    # start-up cost: rclpy only when the graph is used
    from continuum_control.rosmsg import message_class

    name = _resolve(ns.name, ns.namespace)
    count = 1 if ns.once else ns.count
    session = _Session()
    got = [0]
    try:
        msgtype, t = _find_type(session, name, ns.type, ns.timeout, err)
        if msgtype is None:
            print(f'{name}: not on the graph after {ns.timeout:g} s', file=err)
            return 1
        try:
            cls = message_class(msgtype)
        except ValueError as e:
            print(str(e), file=err)
            return 2
        truncate = None if ns.full_length else ns.truncate_length

        def on_msg(msg: Any) -> None:
            if count and got[0] >= count:
                return
            value = msg
            if ns.field:
                value = get_field(msg, ns.field)
            text = message_to_yaml(value, truncate_length=truncate, no_arr=ns.no_arr,
                                   no_str=ns.no_str, flow_style=ns.flow_style)
            if not _is_message(value) and text.endswith('\n...\n'):
                text = text[:-4]
            out.write(text)
            out.write('---\n')
            out.flush()
            got[0] += 1

        session.node.create_subscription(cls, name, on_msg, _qos_for_echo(session, name, t))
        if not session.spin_for(ns.timeout, until=lambda: got[0] > 0):
            if session.context.ok():
                print(f'{name}: no message within {ns.timeout:g} s', file=err)
                return 1
            return 0
        if count:
            session.spin_for(-1, until=lambda: got[0] >= count)
        else:
            session.spin_for(-1)
        return 0
    except ValueError as e:  # --field that does not exist
        print(str(e), file=err)
        return 2
    except KeyboardInterrupt:
        return 0
    finally:
        session.close()


def cmd_hz(ns: argparse.Namespace, out=None, err=None) -> int:
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    # start-up cost: rclpy only when the graph is used
    from continuum_control.rosmsg import message_class

    name = _resolve(ns.name, ns.namespace)
    session = _Session()
    stamps: deque[float] = deque(maxlen=max(2, ns.window))
    try:
        msgtype, t = _find_type(session, name, ns.type, ns.timeout, err)
        if msgtype is None:
            print(f'{name}: not on the graph after {ns.timeout:g} s', file=err)
            return 1
        received = [0]

        def on_data(_data: bytes) -> None:
            stamps.append(time.monotonic())
            received[0] += 1

        session.node.create_subscription(message_class(msgtype), name, on_data,
                                         _qos_for_echo(session, name, t), raw=True)
        reports = 0
        last_total = 0
        while not ns.count or reports < ns.count:
            session.spin_for(1.0)
            total = received[0]
            if total == last_total or len(stamps) < 2:
                print('no new messages', file=out, flush=True)
                last_total = total
                continue
            last_total = total
            ts = list(stamps)
            gaps = [b - a for a, b in zip(ts, ts[1:])]
            mean = sum(gaps) / len(gaps)
            std = math.sqrt(sum((g - mean) ** 2 for g in gaps) / len(gaps))
            rate = 1.0 / mean if mean > 0 else float('inf')
            print(f'average rate: {rate:.3f} Hz\n\tmin: {min(gaps):.3f}s max: {max(gaps):.3f}s '
                  f'std dev: {std:.5f}s window: {len(ts)}', file=out, flush=True)
            reports += 1
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        session.close()


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog='topic', description=__doc__.strip().split('\n\n')[0],
               formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest='command', required=True)

    pl = sub.add_parser('list', help='topics of the live graph with their types')
    pl.add_argument('--all', action='store_true',
                    help='also list the topics of the table that are not on the graph')
    pl.add_argument('-n', '--names-only', action='store_true', help='names only')
    pl.add_argument('--namespace', default='', metavar='NS',
                    help='only the topics of the run in this namespace (bringup --namespace)')
    pl.add_argument('--spin-time', type=number(0.0, 3600.0), default=2.0,
                    help='longest wait for discovery [s] (default 2)')

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument('name', help='topic name (relative names are taken from the root, or '
                        'from --namespace)')
        sp.add_argument('--namespace', default='', metavar='NS',
                        help='the namespace of the run (bringup --namespace): relative names '
                        'resolve under it')
        sp.add_argument('--type', help='message type pkg/msg/Type (default: the table, '
                        'else the graph)')
        sp.add_argument('--timeout', type=number(None, 1e6), default=-1.0,
                        help='give up (exit 1) when nothing arrives within this many seconds '
                        '(default: wait forever)')

    pe = sub.add_parser('echo', help='print messages as YAML')
    common(pe)
    pe.add_argument('--once', action='store_true', help='print one message and exit')
    pe.add_argument('--count', type=number(0, integer=True), default=0,
                    help='exit after N messages')
    pe.add_argument('--field', help='print only this field (e.g. point.x)')
    pe.add_argument('--truncate-length', type=number(0, integer=True), default=128,
                    help='cut arrays and strings longer than this (default 128)')
    pe.add_argument('--full-length', action='store_true', help='do not cut anything')
    pe.add_argument('--no-arr', action='store_true', help='print array sizes, not contents')
    pe.add_argument('--no-str', action='store_true', help='print string sizes, not contents')
    pe.add_argument('--flow-style', action='store_true', help='YAML flow style')

    ph = sub.add_parser('hz', help='print the receive rate')
    common(ph)
    ph.add_argument('--window', type=number(2, 1_000_000, integer=True), default=100,
                    help='messages in the window')
    ph.add_argument('--count', type=number(0, integer=True), default=0,
                    help='exit after N reports')
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``topic``; returns the exit code."""
    ns = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if getattr(ns, 'count', 0) < 0:
        print('--count must be >= 0', file=sys.stderr)
        return 2
    try:
        if ns.command == 'list':
            return cmd_list(ns)
        if ns.command == 'echo':
            return cmd_echo(ns)
        return cmd_hz(ns)
    except KeyboardInterrupt:
        return 0


if __name__ == '__main__':
    sys.exit(main())
