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
Stamps: every step ``k`` stamped with integer nanoseconds, the same rule everywhere.

Step ``k`` has simulated time ``t_k = k / rate`` and is stamped with the integer nanoseconds
``round(k * 1e9 / rate)`` (:func:`stamp_from_step`), everywhere.
"""
from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Time
from continuum_control.wire import (  # the stamp rule, one definition
    nearest_step,
    NS_PER_S,
    stamp_ns,
    step_ns,
)

__all__ = ['NS_PER_S', 'step_ns', 'stamp_from_step', 'stamp_to_ns', 'step_from_stamp']


def stamp_from_step(k: int, rate: float) -> Time:
    """Return the stamp of step ``k`` (simulated time ``t_k = k / rate`` [s], ``rate`` in Hz)."""
    ns = step_ns(k, rate)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


#: integer nanoseconds of a ``builtin_interfaces/Time`` (or an int, returned as is)
stamp_to_ns = stamp_ns


def step_from_stamp(stamp: Any, rate: float) -> int:
    """
    Return the step ``k`` nearest to ``stamp``.

    Inverse of :func:`stamp_from_step`, no grid check: :func:`wire.nearest_step`.
    """
    return nearest_step(stamp_ns(stamp), rate)
