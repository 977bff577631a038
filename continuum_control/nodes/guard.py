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
Checks on incoming data.

A message with NaN / inf / a wrong size, or one that fails a plausibility gate (``core/gates.py``),
is dropped, counted (per topic, and per gate) and warned about at most once per period per topic
(no rclpy needed).
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable

from continuum_control.core.gates import encode_counts, Implausible, Rejections
from continuum_control.wire import BadInput  # the one definition (wire.ProtocolError is one)
import numpy as np


def finite_array(values: Any, n: int | None, what: str) -> np.ndarray:
    """
    ``values`` as a float array of ``n`` finite elements (``n=None``: any length).

    Raises :class:`BadInput` naming ``what`` (e.g. ``'command.position [m]'``) otherwise.
    """
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise BadInput(f'{what}: not a list of numbers ({type(values).__name__})') from None
    if n is not None and arr.size != n:
        raise BadInput(f'{what}: {arr.size} values, expected {n}')
    if not np.isfinite(arr).all():
        idx = np.flatnonzero(~np.isfinite(arr))
        shown = ', '.join(f'[{i}] = {arr[i]}' for i in idx[:4])
        raise BadInput(f'{what}: non-finite value {shown}')
    return arr


def finite_scalar(value: Any, what: str) -> float:
    """``value`` as a finite float, or :class:`BadInput` naming ``what``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise BadInput(f'{what}: not a number ({value!r})') from None
    if not math.isfinite(v):
        raise BadInput(f'{what}: non-finite value {v}')
    return v


class BadInputGuard:
    """
    Counts dropped messages per topic and warns at most once per ``period`` [s] per topic.

    The warning names the topic, the problem and how many were dropped since the last one.
    ``logger`` is an rclpy logger (or anything with ``.warning(str)``); ``clock`` returns
    seconds (monotonic by default).
    """

    def __init__(self, logger: Any, period: float = 5.0,
                 clock: Callable[[], float] = time.monotonic):
        if not period >= 0:
            raise ValueError(f'period = {period!r} s: must be >= 0')
        self.logger = logger
        self.period = float(period)
        self.clock = clock
        self.counts: dict[str, int] = {}
        self.last_reason: dict[str, str] = {}
        self._last_warn: dict[str, float] = {}
        self._since_warn: dict[str, int] = {}
        #: messages dropped by a plausibility gate, per gate name, and the last one
        self.rejections = Rejections()

    @property
    def total(self) -> int:
        """Messages dropped on every topic so far."""
        return sum(self.counts.values())

    def report_keys(self) -> dict[str, str]:
        """
        Return the drop keys of this node's ``<node>/config`` report (``nodes/config.py``).

        ``rejected`` / ``rejected_last`` (as on the statuses) and ``dropped`` (every message
        dropped, ``topic=count`` per topic, comma-joined and sorted), each only when there is one
        (an empty dict for a clean node).
        """
        out: dict[str, str] = {}
        if self.rejections.total:
            out['rejected'] = self.rejections.text()
            out['rejected_last'] = self.rejections.last
        if self.total:
            out['dropped'] = encode_counts(self.counts)
        return out

    def drop(self, topic: str, reason: str) -> None:
        """Record one dropped message on ``topic`` because of ``reason`` (throttled warning)."""
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._since_warn[topic] = self._since_warn.get(topic, 0) + 1
        self.last_reason[topic] = reason
        now = self.clock()
        last = self._last_warn.get(topic)
        if last is None or now - last >= self.period:
            n = self._since_warn[topic]
            more = f' ({n} dropped on this topic since the last warning)' if n > 1 else ''
            self.logger.warning(f'dropped a message on {topic}: {reason}{more}; '
                                f'{self.counts[topic]} dropped in total')
            self._last_warn[topic] = now
            self._since_warn[topic] = 0

    def reject(self, topic: str, e: Implausible) -> None:
        """
        Record one message on ``topic`` dropped by the gate of ``e``.

        Counted per gate in :attr:`rejections`, and as a drop on ``topic``.
        """
        self.rejections.add(e.gate, str(e), topic)
        self.drop(topic, f'implausible {e}')

    def parse(self, topic: str, parse: Callable[..., Any], *args: Any) -> Any | None:
        """
        Return the parsed value, or ``None`` after recording a drop on ``topic``.

        ``parse`` is called with ``args``; the drop is recorded when it raises :class:`BadInput`
        (or :class:`Implausible`: a gate).
        """
        try:
            return parse(*args)
        except Implausible as e:
            self.reject(topic, e)
            return None
        except BadInput as e:
            self.drop(topic, str(e))
            return None

    def array(self, topic: str, values: Any, n: int | None, what: str) -> np.ndarray | None:
        """:func:`finite_array`, or ``None`` after recording a drop on ``topic``."""
        return self.parse(topic, finite_array, values, n, what)

    def scalar(self, topic: str, value: Any, what: str) -> float | None:
        """:func:`finite_scalar`, or ``None`` after recording a drop on ``topic``."""
        return self.parse(topic, finite_scalar, value, what)


def log_lines(logger: Any, lines) -> None:
    """
    Log the core's ``(level, text)`` pairs on an rclpy ``logger``.

    A level is ``'error'``, ``'warning'``, else info; there is one call site per severity, as rclpy
    requires.
    """
    for level, text in lines:
        if level == 'error':
            logger.error(text)
        elif level == 'warning':
            logger.warning(text)
        else:
            logger.info(text)
