"""Stamps: step ``k`` has simulated time ``t_k = k / rate`` and is stamped with the integer
nanoseconds ``round(k * 1e9 / rate)`` (:func:`stamp_from_step`), everywhere."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from builtin_interfaces.msg import Time

from continuum_control.wire import NS_PER_S, step_ns  # the stamp rule, one definition

__all__ = ['NS_PER_S', 'step_ns', 'stamp_from_step', 'stamp_to_ns', 'step_from_stamp']


def stamp_from_step(k: int, rate: float) -> Time:
    """The stamp of step ``k`` (simulated time ``t_k = k / rate`` [s], ``rate`` in Hz)."""
    ns = step_ns(k, rate)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def stamp_to_ns(stamp: Any) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (or an int, returned as is)."""
    if isinstance(stamp, (int, np.integer)):
        return int(stamp)
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def step_from_stamp(stamp: Any, rate: float) -> int:
    """The step ``k`` whose stamp is ``stamp`` (inverse of :func:`stamp_from_step`)."""
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ValueError(f'rate = {rate!r} Hz: must be a positive finite number')
    return int(round(stamp_to_ns(stamp) * float(rate) / 1e9))
