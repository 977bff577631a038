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
Which ``/clock`` messages are the run's own: the recorder keeps those and names the rest.

``/clock`` is at the root of the graph (ROS's convention: ``use_sim_time`` listens there),
so any process on the domain can publish on it: ``ros2 bag play --clock``, a simulator,
a second run in another namespace. rclpy gives no publisher per message, so the gate
judges a tick by its time: the run's own clock is the plant's simulated time, and the
plant publishes each tick with the measurement of the same step, stamped the same
(``tip``). A tick is kept when a tip of exactly its time was recorded and not yet paired
with another tick (one tick per tip: a plant that re-publishes a step re-publishes both);
a tick whose tip has not come yet waits, and is refused once the run's tips are
``wait`` past its time (or when it is the one farthest from the run's time in a full
buffer). So a foreign clock is refused whatever its values, even one that starts at 0
beside a run at 0 (a replay): its ticks find no unpaired tip. A graph without tips (a
recorder of other topics) never turns the gate on; ticks that waited for a first tip that
never came are written unjudged at the end (nothing is lost because a tip was late).

ROS-free: the recorder node feeds it; tests drive it in milliseconds.
"""
from __future__ import annotations

from collections import Counter, deque
from typing import Any, Callable

#: ``metadata.yaml`` ``custom_data`` key of the refused ticks (YAML ``{count, first_ns,
#: run_ns, publishers}``)
FOREIGN_CLOCK_KEY = 'recorder_foreign_clock'

#: unpaired tip stamps remembered (the oldest are forgotten)
TIPS_MAX = 10_000
#: ticks waiting for their tip
PENDING_MAX = 1000


class ClockGate:
    """
    Pairs ``/clock`` ticks with the run's tip stamps (see the module doc).

    ``write(item)``: called for every tick kept, once its tip is known. ``wait_ns``: how
    far [ns] the newest tip may be past a waiting tick's time before the tick is refused
    (the tips and ticks are taken by two subscriptions: one may be behind the other by
    a backlog).
    """

    def __init__(self, write: Callable[[Any], None], *, wait_ns: int):
        self.write = write
        self.wait_ns = int(wait_ns)
        self._tips: Counter[int] = Counter()
        self._tip_order: deque[int] = deque()
        self._pending: dict[int, deque] = {}
        self._n_pending = 0
        #: the newest tip stamp [ns] (None before the first)
        self.newest: int | None = None
        #: ticks refused, the first refused time [ns] and the run's time then [ns]
        self.refused = 0
        self.first_refused_ns: int | None = None
        self.run_ns_at_first: int | None = None

    @classmethod
    def for_rate(cls, write: Callable[[Any], None], rate: float) -> 'ClockGate':
        """
        Return the recorder's gate at ``rate`` [Hz].

        A tick waits for its tip until the tips are 1 s or 100 steps past it, whichever is longer.
        """
        return cls(write, wait_ns=int(max(1e9, 100 * 1e9 / max(float(rate), 1e-9))))

    @property
    def pending(self) -> int:
        """Ticks waiting for their tip."""
        return self._n_pending

    def measured(self, stamp_ns: int) -> None:
        """
        Take a tip of the run (its stamp [ns]).

        Pairs a waiting tick of that time, or is remembered for the tick to come; refuses the ticks
        it leaves too far behind.
        """
        t = int(stamp_ns)
        self.newest = t if self.newest is None else max(self.newest, t)
        waiting = self._pending.get(t)
        if waiting:
            self._take(t, waiting)
        else:
            self._tips[t] += 1
            self._tip_order.append(t)
            while len(self._tip_order) > TIPS_MAX:
                old = self._tip_order.popleft()
                if self._tips[old] > 0:
                    self._tips[old] -= 1
                if self._tips[old] <= 0:
                    del self._tips[old]
        self._expire()

    def offer(self, t_ns: int, item: Any) -> bool | None:
        """
        One ``/clock`` tick at ``t_ns``.

        True kept (written now), None waiting for its tip (or for the tips to pass it: refused
        then).
        """
        t = int(t_ns)
        if self._tips.get(t, 0) > 0:
            self._tips[t] -= 1
            if self._tips[t] <= 0:
                del self._tips[t]
            self.write(item)
            return True
        self._pending.setdefault(t, deque()).append(item)
        self._n_pending += 1
        if self._n_pending > PENDING_MAX:
            if self.newest is None:              # no tip yet: cannot judge, keep it
                first = next(iter(self._pending))
                self.write(self._take_one(first))
            else:                                # the farthest from the run's time
                far = max(self._pending, key=lambda s: abs(s - self.newest))
                self._take_one(far)
                self._refuse(far)
        self._expire()
        return None

    def _take(self, t: int, waiting: deque) -> None:
        self.write(waiting.popleft())
        self._n_pending -= 1
        if not waiting:
            del self._pending[t]

    def _take_one(self, t: int) -> Any:
        waiting = self._pending[t]
        item = waiting.popleft()
        self._n_pending -= 1
        if not waiting:
            del self._pending[t]
        return item

    def _refuse(self, t: int) -> None:
        self.refused += 1
        if self.first_refused_ns is None:
            self.first_refused_ns, self.run_ns_at_first = t, self.newest

    def _expire(self) -> None:
        if self.newest is None or not self._pending:
            return
        limit = self.newest - self.wait_ns
        for t in [s for s in self._pending if s < limit]:
            while t in self._pending:
                self._take_one(t)
                self._refuse(t)

    def close(self) -> None:
        """
        Settle the ticks still waiting at the end of the recording.

        They are refused when the run had tips (theirs never came), written unjudged when it had
        none.
        """
        for t in list(self._pending):
            while t in self._pending:
                item = self._take_one(t)
                if self.newest is None:
                    self.write(item)
                else:
                    self._refuse(t)

    def summary(self, publishers: list[str]) -> dict[str, Any]:
        """Return what :data:`FOREIGN_CLOCK_KEY` records."""
        return {'count': self.refused, 'first_ns': self.first_refused_ns,
                'run_ns': self.run_ns_at_first, 'publishers': list(publishers)}


#: the names rclpy reports for an endpoint whose node is not (or no longer) discovered
UNKNOWN_NODE = ('_NODE_NAME_UNKNOWN_', '_NODE_NAMESPACE_UNKNOWN_')


def foreign_publishers(infos: list[tuple[str, str]], namespace: str) -> list[str]:
    """
    Of ``(node_name, node_namespace)`` pairs publishing on ``/clock``.

    The full names of those that are not the run's plant (``plant`` in ``namespace``), sorted.
    A publisher whose node rclpy does not know (yet, or any more: ``_NODE_NAME_UNKNOWN_``, the
    plant's own endpoint at start-up or while its node goes away) is not named: the next look
    names it once its node is known.
    """
    ns = namespace.rstrip('/') or ''
    out = set()
    for name, node_ns in infos:
        if name == 'plant' and (node_ns.rstrip('/') or '') == ns:
            continue
        if name in UNKNOWN_NODE or node_ns in UNKNOWN_NODE:
            continue
        out.add((node_ns.rstrip('/') + '/' + name) if node_ns not in ('', '/') else '/' + name)
    return sorted(out)


__all__ = ['ClockGate', 'FOREIGN_CLOCK_KEY', 'PENDING_MAX', 'TIPS_MAX', 'foreign_publishers']
