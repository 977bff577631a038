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
Realtime actuation: a late command moves the actuators to the position it meant.

It never moves them on top of a move the controller did not see.

In realtime the plant steps on its own timer and applies the newest command received since
the last tick. A command answers one measurement: it is the increment ``dy`` (n,) [m] from
the actuator positions ``y_s`` of that measurement (stamp ``s``). Applied as an increment
from wherever the actuators are when it arrives, a late command stacks on the one before it,
which its quadratic program never saw: two increments where the tension rows allowed one
(at a load of 14-19 on two cores tendons went to -3.7 N and 5.1 N, bounds 0.3-3 N, issue
#22). Applied as the target it meant, ``y_s + dy``, it cannot: the actuators go where the
controller planned from the state it measured, as a position-controlled motor
(ros2_control's forward command controller) does with an absolute command. On time
(``s`` is the newest measurement) the increment is ``dy`` itself, bit for bit.

ROS-free: the plant node feeds it; tests drive it without a graph.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

#: measurements whose actuator positions are kept (a command older than these is dropped)
KEEP = 1000


@dataclass(frozen=True)
class Actuation:
    """
    What one tick applies.

    ``dy``: the increment (n,) [m] (None: nothing, hold); ``late``: the command answered an older
    measurement than the newest one (applied as its target); ``why``: why it was dropped ('' when
    applied).
    """

    dy: np.ndarray | None
    late: bool = False
    why: str = ''


class TargetCommands:
    """
    The actuator positions of the last :data:`KEEP` measurements, by stamp.

    From them it gives the increment that takes the actuators to a command's target.
    """

    def __init__(self, keep: int = KEEP):
        self.keep = max(1, int(keep))
        self._y: OrderedDict[int, np.ndarray] = OrderedDict()
        self.newest: int | None = None
        #: commands applied late (as their target) and dropped (their stamp unknown)
        self.late = 0
        self.dropped = 0

    def measured(self, ns: int, y: np.ndarray) -> None:
        """Measurement ``ns`` [ns] went out with the actuators at ``y`` (n,) [m]."""
        ns = int(ns)
        self._y[ns] = np.array(y, dtype=float, copy=True)
        self._y.move_to_end(ns)
        self.newest = ns if self.newest is None else max(self.newest, ns)
        while len(self._y) > self.keep:
            self._y.popitem(last=False)

    def base(self, ns: int) -> np.ndarray | None:
        """Return the actuator positions (n,) [m] of measurement ``ns``, None if not kept."""
        return self._y.get(int(ns))

    def increment(self, ns: int, dy: np.ndarray, y_now: np.ndarray) -> Actuation:
        """
        Return the increment that applies the command ``dy`` answering measurement ``ns``.

        ``dy`` is (n,) [m] and the actuators are now at ``y_now`` (n,) [m]. The increment is ``dy``
        when ``ns`` is the newest measurement, else ``y_ns + dy - y_now``; the command is dropped
        when ``ns`` is not kept (a step before a restart, or older than :data:`KEEP` steps).
        """
        ns = int(ns)
        dy = np.asarray(dy, dtype=float)
        if ns == self.newest:
            return Actuation(dy)
        base = self.base(ns)
        if base is None or base.shape != dy.shape:
            self.dropped += 1
            ahead = self.newest is not None and ns > self.newest
            return Actuation(None, why='it answers a step not measured yet' if ahead
                             else f'it answers a step older than the last {self.keep}')
        self.late += 1
        return Actuation(base + dy - np.asarray(y_now, dtype=float), late=True)


__all__ = ['Actuation', 'KEEP', 'TargetCommands']
