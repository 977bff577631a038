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
Node ``replay``: publish a recorded bag back onto its topics.

    ros2 run continuum_control replay BAG [--rate X] [--step] [--topics T ...]
                                          [--delay S] [--loop] [--hold]

Every recorded message is published as it was recorded, as serialized CDR bytes
(``Publisher.publish(bytes)``), on its recorded topic name with a publisher of its
recorded type (``pkg/msg/Type`` -> the Python message class). QoS follows the topic
table (``continuum_control.topics``): the latched topics (``reference_path``,
``run_config``, ``jacobian``, ``stiffness``) are transient local, so a late subscriber
still gets the last one; a topic outside the table is latched when its recorded offered
QoS says transient local, else reliable / volatile / keep last 100.

Timing:

- default: at recorded speed, by recording time (log time) relative to the first message;
- ``--rate X``: X times faster (``--rate 0``: as fast as possible);
- ``--step``: one recorded step per request: a step is a ``/clock`` message and every
  message after it up to the next ``/clock`` (messages before the first ``/clock``, such
  as ``run_config``, go out at once). A request is a line on stdin (Enter; ``N`` + Enter
  for N steps) or a call of the service ``~/step`` (``std_srvs/srv/Trigger``).

``/clock`` comes from the bag. A bag recorded without ``/clock`` gets a synthesised one:
the recording time since the first message, published before each new recording time.

Where (issue 22 item 4: a replay never drives a live graph): every topic under
``--prefix`` (default ``/replay``: ``/replay/tip``, ``/replay/clock``, ...), where no node
of a run listens; ``--live`` publishes on the recorded names themselves (for a viewer or a
tool that expects them) and refuses (exit 2, one line naming them) when someone else
already publishes on any of them after the ``--delay``, and stops (exit 2, the same line)
when someone starts to while it replays (checked every second; a live graph: its plant
would take the replayed commands, its recorder the replayed data); ``--force`` replays
anyway.

Ends after the last message (``--loop``: starts again; ``--hold``: keeps the publishers,
so the latched topics stay available, until Ctrl-C). Jazzy-style main: Ctrl-C and
external shutdown end it cleanly (``destroy_node`` then ``rclpy.try_shutdown``); a path
that is not a bag prints one line and exits 1.
"""
from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
import sys
import threading
import time
from typing import Iterable, Iterator, Sequence

from continuum_control import bag as bagio
from continuum_control.cli import config as cli_config
from continuum_control.nodes.qos import message_class, qos_for, table_topic, UnknownTopicError
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

CLOCK_TOPIC = '/clock'
#: wall period [s] of ``--live``'s check for other publishers on the replayed names
LIVE_CHECK_PERIOD = 1.0
#: the namespace a replay publishes under by default (``--prefix``)
REPLAY_PREFIX = '/replay'
_NS = 1_000_000_000


def _qos_for_recorded(name: str, recorded_qos: str) -> QoSProfile:
    """Table QoS for a table topic; otherwise from the recorded offered QoS text."""
    try:
        return qos_for(table_topic(name).qos)
    except UnknownTopicError:
        pass
    latched = 'transient_local' in recorded_qos.lower() or \
        'durability: 1' in recorded_qos.lower()
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else 100,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


class ReplayNode(Node):
    """
    Publishes the messages of ``bag`` (see the module docstring).

    rate: speed factor (1 recorded speed, 0 as fast as possible); step: publish one
    recorded step per request (:meth:`request_steps`, stdin, service ``~/step``);
    topics: table or absolute names to replay (default: all); delay [s]: wait before the
    first message (lets subscribers match); loop: replay again at the end.
    ``published``: topic -> messages published; ``finished``: all published (not looping).
    """

    def __init__(self, bag: str | Path, *, rate: float = 1.0, step: bool = False,
                 topics: Iterable[str] | None = None, delay: float = 0.5, loop: bool = False,
                 stdin: bool | None = None, prefix: str = REPLAY_PREFIX, force: bool = False,
                 **kwargs) -> None:
        super().__init__('replay', **kwargs)
        self.prefix = '/' + prefix.strip('/') if prefix.strip('/') else ''
        self.check_live = not self.prefix and not force
        self._next_live_check = 0.0
        #: why the replay was refused (``--live`` onto a live graph), None when it was not
        self.refused: str | None = None
        if not (rate >= 0.0):
            raise ValueError(f'rate = {rate!r}: must be >= 0 (0: as fast as possible)')
        self.bag = Path(bag)
        self.rate = float(rate)
        self.step_mode = bool(step)
        self.loop = bool(loop)
        self.topics = list(topics) if topics is not None else None
        self.info = bagio.inspect(self.bag)
        if not any(self.info.counts.values()):
            raise bagio.BagError(f'{self.bag}: the bag holds no messages')
        self.has_clock = CLOCK_TOPIC in self.info.types
        self.published: Counter = Counter()
        self.finished = False
        self.laps = 0
        self._pubs: dict[str, object] = {}
        self._lock = threading.Lock()
        self._steps = 0
        self._clock_pub = None
        self._last_clock_ns: int | None = None
        self._start_at = time.monotonic() + max(0.0, float(delay))
        self._it: Iterator[bagio.RawMessage] | None = None
        self._next: bagio.RawMessage | None = None
        self._t0_bag: int | None = None
        self._t0_wall: float | None = None
        self._restart()
        log = self.get_logger()
        self.notes = list(self.info.warnings)   # what of the bag did not load, and why
        self.partial_note = None
        if self.info.partial:
            self.partial_note = (
                f'partial bag: {", ".join(f.name for f in self.info.files)} not read whole; '
                f'replaying what was recovered ({sum(self.info.counts.values())} messages)')
            log.warning(self.partial_note)
        for note in self.notes:
            log.warning(note)
        if not self.has_clock:
            from rosgraph_msgs.msg import Clock  # start-up cost: only when the bag has no /clock

            self._clock_pub = self.create_publisher(Clock, self.name_of(CLOCK_TOPIC),
                                                    _qos_for_recorded(CLOCK_TOPIC, ''))
            log.warning('the bag has no /clock: publishing the recording time since the '
                        'first message instead')
        if self.step_mode:
            from std_srvs.srv import Trigger  # start-up cost: only in step mode

            self._srv = self.create_service(Trigger, '~/step', self._on_step_service)
            use_stdin = sys.stdin is not None and sys.stdin.isatty() if stdin is None \
                else bool(stdin)
            if use_stdin:
                threading.Thread(target=self._stdin_steps, daemon=True).start()
            log.info(f'replaying {self.bag} step by step: Enter (or N Enter) on stdin, or '
                     f'call {self.get_fully_qualified_name()}/step')
        else:
            log.info(f'replaying {self.bag} at ' +
                     ('full speed' if self.rate == 0 else f'{self.rate:g}x recorded speed'))
        self._timer = self.create_timer(0.001, self._tick)

    # -- the message source ----------------------------------------------------------------

    def _restart(self) -> None:
        self._it = bagio.iter_raw(self.bag, self.topics)
        self._next = next(self._it, None)
        self._t0_bag = None if self._next is None else self._next.log_time
        self._t0_wall = None

    def name_of(self, topic: str) -> str:
        """Return the name a recorded topic is published on (under :attr:`prefix`)."""
        return self.prefix + topic if self.prefix else topic

    def live_publishers(self) -> list[str]:
        """Return the recorded topics someone else publishes on now (``--live``: a live graph)."""
        mine = {CLOCK_TOPIC} if self._clock_pub is not None else set()
        return sorted(t for t in self.info.types
                      if self.count_publishers(t) > (1 if t in mine or t in self._pubs else 0))

    def _publisher(self, msg: bagio.RawMessage):
        pub = self._pubs.get(msg.topic)
        if pub is None:
            pub = self.create_publisher(message_class(msg.msgtype), self.name_of(msg.topic),
                                        _qos_for_recorded(msg.topic, msg.qos))
            self._pubs[msg.topic] = pub
        return pub

    def _publish(self, msg: bagio.RawMessage) -> None:
        if self._clock_pub is not None and msg.log_time != self._last_clock_ns:
            # start-up cost: only when the bag has no /clock
            from builtin_interfaces.msg import Time
            from rosgraph_msgs.msg import Clock  # start-up cost: only when the bag has no /clock

            rel = msg.log_time - (self._t0_bag or 0)
            self._clock_pub.publish(Clock(clock=Time(sec=rel // _NS, nanosec=rel % _NS)))
            self._last_clock_ns = msg.log_time
            self.published[CLOCK_TOPIC] += 1
        self._publisher(msg).publish(msg.data)
        self.published[msg.topic] += 1

    def _advance(self) -> bagio.RawMessage | None:
        msg = self._next
        self._next = next(self._it, None) if self._it is not None else None
        return msg

    def _at_end(self) -> bool:
        if self._next is not None:
            return False
        if self.loop:
            self.laps += 1
            self._restart()
            return self._next is None
        if not self.finished:
            self.finished = True
            total = sum(self.published.values())
            self.get_logger().info(f'replay done: {total} messages on '
                                   f'{len(self.published)} topics')
        return True

    # -- timing ----------------------------------------------------------------------------

    def _tick(self) -> None:
        now = time.monotonic()
        if now < self._start_at or self.finished:
            return
        if self.check_live and now >= self._next_live_check:
            # after the delay (discovery), then every LIVE_CHECK_PERIOD while it replays:
            # never onto a live graph, also not one started after the replay began
            first = self._next_live_check == 0.0
            self._next_live_check = now + LIVE_CHECK_PERIOD
            busy = self.live_publishers()
            if busy:
                self.refused = (
                    f'{", ".join(busy)} ' + ('already published' if first else
                                             'published meanwhile (replay stopped)')
                    + ' by another node (a live graph?): a replay on those names would '
                    'drive it and mix into its bag; replay without --live (under '
                    f'{REPLAY_PREFIX}) or add --force')
                self.finished = True
                return
        if self.step_mode:
            self._publish_preamble()
            with self._lock:
                n, self._steps = self._steps, 0
            for _ in range(n):
                self.publish_step()
            return
        if self._t0_wall is None:
            self._t0_wall = now
        budget = 20_000
        while budget and not self._at_end():
            if self._t0_wall is None:  # (again, after a loop restart)
                self._t0_wall = now
            due = (self._next.log_time - self._t0_bag) / _NS
            if self.rate > 0 and self._t0_wall + due / self.rate > now:
                break
            self._publish(self._advance())
            budget -= 1

    def _publish_preamble(self) -> None:
        """Messages before the first /clock (run_config, the path): at once."""
        while self._next is not None and self.has_clock and \
                self._next.topic != CLOCK_TOPIC and self.published[CLOCK_TOPIC] == 0:
            self._publish(self._advance())

    def publish_step(self) -> int:
        """Publish one recorded step now; returns the messages published (0 at the end)."""
        self._publish_preamble()
        if self._at_end():
            return 0
        count = 0
        if not self.has_clock:  # a step: every message of one recording time
            t = self._next.log_time
            while self._next is not None and self._next.log_time == t:
                self._publish(self._advance())
                count += 1
        else:
            self._publish(self._advance())  # the /clock that opens the step
            count += 1
            while self._next is not None and self._next.topic != CLOCK_TOPIC:
                self._publish(self._advance())
                count += 1
        self._at_end()
        return count

    def request_steps(self, n: int = 1) -> None:
        """Ask for ``n`` more steps (thread-safe; the timer publishes them)."""
        with self._lock:
            self._steps += max(0, int(n))

    def _on_step_service(self, request, response):
        self._publish_preamble()
        n = self.publish_step()
        response.success = n > 0
        response.message = (f'published {n} messages' if n else 'the bag is finished')
        return response

    def _stdin_steps(self) -> None:
        for line in sys.stdin:
            text = line.strip()
            try:
                self.request_steps(int(text) if text else 1)
            except ValueError:
                self.get_logger().warning(f'stdin: {text!r}: press Enter, or type a number '
                                          'of steps')


def _parse(argv: Sequence[str]) -> argparse.Namespace:
    ap = cli_config.Parser(prog='replay', description='Publish a recorded bag back '
                           'onto its topics (recorded serialized messages).')
    ap.add_argument('bag', type=Path, help='rosbag2 directory or .mcap file')
    ap.add_argument('--rate', type=cli_config.number(0.0, 1e6), default=1.0,
                    help='speed factor (default 1: recorded speed; 0: as fast as possible)')
    ap.add_argument('--step', action='store_true',
                    help='one recorded step per Enter on stdin or per ~/step service call')
    ap.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                    help='replay only these topics (table names or absolute)')
    ap.add_argument('--delay', type=cli_config.number(0.0, 3600.0), default=0.5,
                    help='seconds to wait before the first message (default 0.5)')
    ap.add_argument('--loop', action='store_true', help='start again at the end')
    ap.add_argument('--prefix', default=REPLAY_PREFIX, metavar='NS',
                    help=f'publish every topic under this namespace (default {REPLAY_PREFIX}: '
                    'no live graph listens there)')
    ap.add_argument('--live', action='store_true',
                    help='publish on the recorded names themselves (refused when another '
                    'node publishes on them: a live graph)')
    ap.add_argument('--force', action='store_true',
                    help='with --live: replay even onto topics others publish on')
    ap.add_argument('--hold', action='store_true',
                    help='after the last message keep running (latched topics stay) until '
                    'Ctrl-C')
    args = ap.parse_args(list(argv))
    if args.rate < 0:
        ap.error('--rate must be >= 0')
    return args


def main(args: list[str] | None = None) -> None:
    """Entry point of ``replay`` (Jazzy style: Ctrl-C and external shutdown are clean)."""
    try:  # before rcl reads them (remove_ros_args parses the params files too)
        cli_config.check_params_files(sys.argv if args is None else ['replay', *args])
    except cli_config.ConfigError as e:
        print(cli_config.error_line('replay', e), file=sys.stderr, flush=True)
        sys.exit(2)
    argv = remove_ros_args(args=sys.argv if args is None else ['replay', *args])[1:]
    opts = _parse(argv)
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = ReplayNode(opts.bag, rate=opts.rate, step=opts.step, topics=opts.topics,
                          delay=opts.delay, loop=opts.loop,
                          prefix='' if opts.live else opts.prefix, force=opts.force)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and (opts.hold or not node.finished) and node.refused is None:
            executor.spin_once(timeout_sec=0.05)
        if node.refused is not None:
            print(f'replay: refused: {node.refused}', file=sys.stderr, flush=True)
            code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except bagio.BagError as e:
        print(f'replay: {e}', file=sys.stderr, flush=True)
        code = getattr(e, 'exit_status', 1)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        sys.exit(code)


if __name__ == '__main__':
    main()
