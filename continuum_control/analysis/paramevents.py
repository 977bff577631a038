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
Live parameter changes of a recorded run and the tension bounds in force at each step.

Every rclpy node publishes ``/parameter_events`` (``rcl_interfaces/msg/ParameterEvent``): its
declarations (``new_parameters``, at start), every accepted change (``changed_parameters``, e.g.
``ros2 param set``) and deletions. The recorder records the topic; :func:`param_changes` reads it
back (messages decoded with the bag's typestore) and keeps the changes, each with the value it
replaced (the node's declaration, an earlier change, or the run's configuration). A change takes
effect at the first step the controller answered after it arrived (:func:`step_of_changes`, by
recording time); the controller's ``tau_min`` / ``tau_max`` are the bounds it works to, so
:func:`tension_bounds` gives them per row for :func:`core.scoring.score_log`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

PARAMETER_EVENTS = '/parameter_events'
#: ParameterValue.type -> the field holding the value (rcl_interfaces/msg/ParameterType)
_VALUE_FIELDS = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value',
                 5: 'byte_array_value', 6: 'bool_array_value', 7: 'integer_array_value',
                 8: 'double_array_value', 9: 'string_array_value'}
#: the node whose tension bounds the score uses
BOUNDS_NODE = 'controller'


@dataclass(frozen=True)
class ParamChange:
    """
    One live change of a parameter.

    Its recording time [ns], the node (name without namespace), the parameter, the value before
    (None: not known) and after; ``step``: the first step answered after it (-1 until
    :func:`step_of_changes`; None: after the last one).
    """

    log_time: int
    node: str
    name: str
    old: Any
    new: Any
    step: int | None = -1

    def format(self, rate: float | None = None) -> str:  # noqa: A003 (as str.format)
        """``from step N (t_N = ... s): node name old -> new`` (``rate`` [Hz] for t_N)."""
        if self.step is None:
            at = 'after the last step'
        else:
            at = f'from step {self.step}'
            if rate:
                at += f' (t = {self.step / float(rate):.2f} s)'
        return f'{at}: {self.node} {self.name} {_text(self.old)} -> {_text(self.new)}'


def _text(v: Any) -> str:
    if v is None:
        return '?'
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_text(e) for e in v) + ']'
    return f'{v:g}' if isinstance(v, float) else str(v)


def value_of(pv: Any) -> Any:
    """Return the Python value of a ``ParameterValue`` (None when not set)."""
    fieldname = _VALUE_FIELDS.get(int(pv.type))
    if fieldname is None:
        return None
    v = getattr(pv, fieldname)
    if isinstance(v, np.ndarray):
        return v.tolist()
    return list(v) if isinstance(v, (list, tuple)) else v


def _short(node: str) -> str:
    return node.rstrip('/').rsplit('/', 1)[-1]


def changes_from_events(events: Iterable[tuple[int, Any]],
                        initial: Mapping[str, Any] | None = None) -> list[ParamChange]:
    """
    Return the changes in ``(log_time, ParameterEvent)`` pairs (recording order).

    ``initial``: the run's configuration (the old value of a change whose declaration was not
    seen).
    """
    known: dict[tuple[str, str], Any] = {}
    out = []
    for t, ev in events:
        node = _short(str(ev.node))
        for p in ev.new_parameters:
            known[(node, p.name)] = value_of(p.value)
        for p in ev.changed_parameters:
            key = (node, p.name)
            old = known.get(key, (initial or {}).get(p.name))
            if isinstance(old, tuple):
                old = list(old)
            new = value_of(p.value)
            known[key] = new
            out.append(ParamChange(int(t), node, str(p.name), old, new))
        for p in ev.deleted_parameters:
            known.pop((node, p.name), None)
    return out


def read_events(path: str | Path) -> list[tuple[int, Any]]:
    """``(log_time, ParameterEvent)`` of a bag's ``/parameter_events`` (none: [])."""
    from ..bag import iter_raw  # start-up cost: the bag reader only when a bag is read

    # start-up cost: rosbags typestore only when a bag is read
    from ..bag.msgtypes import ensure_type, typestore

    store = typestore()
    out = []
    for raw in iter_raw(path, [PARAMETER_EVENTS]):
        ensure_type(store, raw.msgtype)
        out.append((int(raw.log_time), store.deserialize_cdr(raw.data, raw.msgtype)))
    return out


def step_of_changes(changes: Iterable[ParamChange], row_steps: np.ndarray,
                    row_times: np.ndarray) -> list[ParamChange]:
    """
    Return each change with its ``step`` set.

    ``step`` is the first row step whose answer was recorded after the change (``row_times`` [ns],
    NaN/negative where unknown).
    """
    steps = np.asarray(row_steps)
    times = np.asarray(row_times, dtype=float)
    ok = np.isfinite(times)
    out = []
    for c in changes:
        after = np.nonzero(ok & (times > c.log_time))[0]
        step = int(steps[after[0]]) if len(after) else None
        out.append(ParamChange(c.log_time, c.node, c.name, c.old, c.new, step))
    return out


def tension_bounds(changes: Iterable[ParamChange], row_steps: np.ndarray, tau_min: float,
                   tau_max: float, node: str = BOUNDS_NODE) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``(tau_min, tau_max)`` per row [N].

    They are the configured values, then each change of ``node`` from its step on.
    """
    steps = np.asarray(row_steps)
    lo = np.full(len(steps), float(tau_min))
    hi = np.full(len(steps), float(tau_max))
    for c in changes:
        if c.node != node or c.step is None or c.step < 0:
            continue
        target = {'tau_min': lo, 'tau_max': hi}.get(c.name)
        if target is not None:
            target[steps >= c.step] = float(c.new)
    return lo, hi
