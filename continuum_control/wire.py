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
The wire protocol of the node graph, without ROS: what every status says and how.

One definition, used by the live nodes (``nodes/protocol.py`` wraps it in rclpy
messages), the bag exporter and reader (``analysis/runs.py``), the graph monitor
(``nodes/graph.py``) and the bringup's observer. No rclpy, no ROS message types.

- **Stamps.** Step k is stamped ``t_k = round(k * 1e9 / rate)`` integer ns
  (:func:`step_ns`); :func:`nearest_step` is the inverse (the one stamp -> step rule,
  scalar and array) and :func:`step_of` the checked one, refusing stamps off the grid.
- **QoS kinds** (``state``, ``latched``, ``clock``) and their depth and durability: the
  topic table (:mod:`continuum_control.topics`), re-exported here.
- **Phases**: :class:`Phase` (``core/status.py``, the one definition): integer codes in
  ``RunLog.phase``, names on the wire (``probe | track | done | hold``).
- **Codes and levels**: StepCode / EstimatorCode (``core/status.py``) and the diagnostic
  level of each (:func:`controller_level`, :func:`estimator_level`).
- **Values** are text: str as is, bool ``true``/``false``, int decimal, float ``repr``
  (exact: ``'0.1'``, ``'nan'``), arrays the comma-separated ``repr`` of their row-major
  elements (:func:`encode_value`). ``repr`` round-trips, so a J read back is bit-identical.
- **Statuses**: :class:`ControllerStatus` / :class:`EstimatorStatus` (plain data,
  ``values()`` -> ``{key: value}``, ``texts()`` -> ``[(key, text)]``, ``level``) and
  :func:`parse_controller_values` / :func:`parse_estimator_values` from ``{key: text}``.

Keys of ``controller/status`` (the analysis reads them; do not rename), in wire order:
``code`` (StepCode int), ``reason``, ``phase``, ``solve_time`` [s] (OSQP), ``wall_time``
[s] (the whole controller step), ``iterations``, ``dy`` (n) [m], ``dx_cmd`` (m) [m],
``tau_pred`` (n) [N], ``J`` (m x n) [m/m] and ``K`` (n x n) [N/m] used, ``x_used`` (m)
[m] and ``tau_used`` (n) [N] (the measurement the step used, exact: the analysis scores
that one when a stamp has several messages; steps that used one), ``J0``/``K0``
(only on the step the probe completes, with the probe report: ``delay`` [steps],
``sigma_x`` (m) [m], ``sigma_tau`` (n) [N], ``deadband`` (n) [m]), ``track_start`` (the
first tracking step; on every status once known), ``violation`` [N],
``stiffness_factor``, ``tension_margin`` (n) [N] (tracking steps that have them),
``jacobian_age_steps`` (-1: no Jacobian), ``jacobian_age_s`` [s] (wall time since that J
arrived), ``late_cycles``, ``rejected`` / ``rejected_last`` / ``qp_resets`` (below),
``step``, then the identity keys (:data:`IDENTITY_KEYS`, when
the sender has them): ``run_id`` (the run, the parameter of that name), ``instance`` (the
sender's token, new each time its process starts, announced in its latched
``<node>/config`` report) and ``intruders`` (other publishers seen on the sender's input
topics: ``node@topic`` comma-joined; only when there are some).

Rejections (issue #9; present only once there is one): ``rejected`` the messages
dropped by a plausibility gate so far, ``gate=count`` per gate, comma-separated and
sorted (:func:`rejected_counts` reads it; gate names in ``core/gates.py``),
``rejected_last`` the last one (``topic: gate: reason``); on ``controller/status`` also
``qp_resets``, how often OSQP was set up again from scratch after failing.

Keys of ``jacobian_estimator/status``: ``code`` (EstimatorCode int), ``reason``,
``revision``, ``J``, ``K``, ``norm_v`` (||W dy||), ``step``, ``track_start`` and ``delay``
[steps] (once known, learned from the controller's status; a restarted controller takes
them from here), ``rejected`` and ``rejected_last`` (as on ``controller/status``: its
inputs dropped by a gate and its own updates refused by one), and the identity keys as on
``controller/status``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import numbers
from typing import Any, Mapping, Sequence

import numpy as np

from .core.gates import decode_counts
from .core.params import ACTUATOR_NAMES, TASK_NAMES
from .core.status import EstimatorCode, Phase, StepCode, StepStatus
from .topics import CLOCK, entry, LATCHED, QOS_DEPTH, QOS_DURABILITY, STATE

__all__ = [
    'BadInput', 'ProtocolError', 'encode_value', 'decode_floats', 'decode_float',
    'decode_int', 'level_int', 'NS_PER_S', 'MAX_AHEAD', 'StampAhead', 'step_ns', 'steps_ns',
    'stamp_ns', 'nearest_step', 'steps_of', 'step_of',
    'STATE', 'LATCHED', 'CLOCK', 'QOS_DEPTH', 'QOS_DURABILITY', 'qos_kind',
    'Phase', 'PHASE_PROBE', 'PHASE_TRACK', 'PHASE_DONE', 'PHASE_HOLD', 'PHASES',
    'StepCode', 'EstimatorCode', 'LEVEL_OK', 'LEVEL_WARN', 'LEVEL_ERROR',
    'controller_level', 'estimator_level', 'HARDWARE_ID', 'CONTROLLER_STATUS_NAME',
    'ESTIMATOR_STATUS_NAME', 'CONTROLLER_KEYS', 'ESTIMATOR_KEYS', 'PROBE_REPORT_KEYS',
    'probe_report_values', 'parse_probe_report', 'ControllerStatus',
    'EstimatorStatus', 'ParsedControllerStatus', 'ParsedEstimatorStatus',
    'parse_controller_values', 'parse_estimator_values', 'matrix_from_text',
    'optional_step', 'rejected_counts', 'IDENTITY_KEYS',
]


class BadInput(ValueError):
    """
    An incoming value is unusable (NaN / inf / wrong size / wrong type).

    The message says what and why.
    """


class ProtocolError(BadInput):
    """A message that does not follow the graph's protocol (the text says what is wrong)."""


# --------------------------------------------------------------------------------------
# values as text
# --------------------------------------------------------------------------------------

def encode_value(value: Any) -> str:
    """
    Return one status value as text.

    A ``str`` is taken as is, a ``bool`` is ``true``/``false``, an ``int`` decimal, a ``float`` its
    ``repr`` (exact), an array the comma-separated ``repr`` of its row-major elements, ``None`` the
    empty string.
    """
    t = type(value)   # the common types first (same text as the general cases below)
    if t is float:
        return repr(value)
    if t is np.ndarray and value.dtype == np.float64:
        return ','.join(map(repr, value.ravel().tolist()))
    if t is str:
        return value
    if value is None:
        return ''
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)):
        return 'true' if value else 'false'
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return ','.join(map(repr, np.asarray(value, dtype=float).ravel().tolist()))


def decode_floats(text: str) -> np.ndarray:
    """
    Comma-separated floats (the inverse of :func:`encode_value` for arrays) -> (N,).

    Raises :class:`ProtocolError` when a part is not a number.
    """
    return np.array(_float_list(text), dtype=float)


def _float_list(text: str) -> list[float]:
    """:func:`decode_floats` as a list of Python floats."""
    text = text.strip()
    if not text:
        return []
    try:
        return [float(p) for p in text.split(',')]
    except ValueError:
        raise ProtocolError(f'not a comma-separated list of numbers: {text[:60]!r}') from None


def decode_float(text: str) -> float:
    """One float from its text (``'nan'`` allowed); :class:`ProtocolError` otherwise."""
    try:
        return float(text)
    except (TypeError, ValueError):
        raise ProtocolError(f'not a number: {str(text)[:60]!r}') from None


def decode_int(text: str) -> int:
    """One int from its text; :class:`ProtocolError` otherwise."""
    try:
        return int(text)
    except (TypeError, ValueError):
        raise ProtocolError(f'not an integer: {str(text)[:60]!r}') from None


def level_int(level: Any) -> int:
    """Return a diagnostic level as an int (rclpy gives ``bytes`` of one byte, a bag an int)."""
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


# --------------------------------------------------------------------------------------
# stamps and QoS
# --------------------------------------------------------------------------------------

NS_PER_S = 1_000_000_000
#: a stamp further ahead of the last step than this many steps is refused
MAX_AHEAD = 1000


def _rate(rate: Any) -> float:
    """``rate`` [Hz] as a float; ValueError unless a positive finite number."""
    if not (isinstance(rate, numbers.Real) and math.isfinite(rate) and rate > 0):
        raise ValueError(f'rate = {rate!r} Hz: must be a positive finite number')
    return float(rate)


def step_ns(k: int, rate: float) -> int:
    """Integer nanoseconds of step ``k`` at ``rate`` [Hz]: ``round(k * 1e9 / rate)``."""
    return int(round(int(k) * 1e9 / _rate(rate)))


def steps_ns(k: Any, rate: float) -> np.ndarray:
    """:func:`step_ns` of an array of steps: (N,) int64 [ns]."""
    return np.rint(np.asarray(k, dtype=np.int64) * 1e9 / float(rate)).astype(np.int64)


def stamp_ns(stamp: Any) -> int:
    """
    Return the integer nanoseconds of a stamp, or of an integer (returned as is).

    A stamp is anything with ``sec`` and ``nanosec``, as a ``builtin_interfaces/Time``.
    """
    if isinstance(stamp, (int, np.integer)):
        return int(stamp)
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def nearest_step(ns: Any, rate: float) -> Any:
    """
    Return the step nearest to a stamp ``ns`` [ns] at ``rate`` [Hz], no grid check.

    The one rule ``round(ns * rate / 1e9)`` (half to even) of every stamp -> step conversion.

    A scalar (int, numpy integer) gives an ``int``; an array (or a list) an int64 array of
    its shape. ValueError unless ``rate`` is a positive finite number. The inverse of
    :func:`step_ns` / :func:`steps_ns` on the grid; :func:`step_of` checks the grid.
    """
    r = _rate(rate)
    if isinstance(ns, (np.ndarray, list, tuple)):
        return np.rint(np.asarray(ns) * r / 1e9).astype(np.int64)
    return int(round(ns * r / 1e9))


def steps_of(ns: Any, rate: float) -> np.ndarray:
    """:func:`nearest_step` of an array of stamps (N,) [ns] (no grid check): (N,) int64."""
    return nearest_step(np.asarray(ns), rate)


def step_of(ns: int, rate: float, last_k: int = -1) -> int:
    """
    Return the step index of a stamp ``ns`` [ns] at ``rate`` [Hz] (:func:`nearest_step`, checked).

    Raises :class:`BadInput` when the stamp is not on the step grid or lies more than
    ``MAX_AHEAD`` steps ahead of ``last_k`` (the last step seen; -1 for none): then
    :class:`StampAhead` (a ``BadInput``) with the step.
    """
    k = nearest_step(ns, rate)
    if k < 0 or step_ns(k, rate) != ns:
        raise BadInput(f'stamp {ns} ns is not a step of the {rate:g} Hz grid')
    if last_k >= 0 and k > last_k + MAX_AHEAD:
        raise StampAhead(k, last_k)
    return k


class StampAhead(BadInput):
    """
    A stamp on the grid but more than ``MAX_AHEAD`` steps ahead.

    It carries ``step`` (its step) and ``last`` (the last step it was compared with).
    """

    def __init__(self, step: int, last: int):
        super().__init__(f'step {step} is more than {MAX_AHEAD} ahead of {last}')
        self.step, self.last = int(step), int(last)


def qos_kind(topic: str) -> tuple[str, int, str]:
    """
    Return (kind, depth, durability) of a topic of the table.

    Any spelling ``topics.entry`` resolves is taken; KeyError for another name. Every kind is
    reliable, keep last ``depth``.
    """
    t = entry(topic)
    if t is None:
        raise KeyError(f'{topic!r} is not a topic of the table')
    return t.qos, QOS_DEPTH[t.qos], QOS_DURABILITY[t.qos]


# --------------------------------------------------------------------------------------
# phases, codes, levels
# --------------------------------------------------------------------------------------

PHASE_PROBE, PHASE_TRACK, PHASE_DONE, PHASE_HOLD = (p.text for p in Phase)
PHASES = tuple(p.text for p in Phase)

LEVEL_OK, LEVEL_WARN, LEVEL_ERROR = 0, 1, 2

HARDWARE_ID = 'continuum_control'
CONTROLLER_STATUS_NAME = 'controller'
ESTIMATOR_STATUS_NAME = 'jacobian_estimator'


def controller_level(code: StepCode, jacobian_stale: bool = False) -> int:
    """
    Return the diagnostic level of a controller step's ``code``.

    OK for solved / probing / done, ERROR for a failed probe or a refusal fault, WARN for any other
    hold or for a solved step that used a Jacobian older than ``jacobian_max_age``.
    """
    if code in (StepCode.PROBE_FAILED, StepCode.FAULT_REFUSED):
        return LEVEL_ERROR
    if code in (StepCode.SOLVED, StepCode.PROBING, StepCode.DONE):
        return LEVEL_WARN if jacobian_stale else LEVEL_OK
    return LEVEL_WARN


def estimator_level(code: EstimatorCode) -> int:
    """WARN while waiting for the initial J or after a rejected pair, else OK."""
    if code in (EstimatorCode.WAITING, EstimatorCode.REJECTED):
        return LEVEL_WARN
    return LEVEL_OK


# --------------------------------------------------------------------------------------
# statuses
# --------------------------------------------------------------------------------------

CONTROLLER_KEYS = ('code', 'reason', 'phase', 'solve_time', 'wall_time', 'iterations', 'dy',
                   'dx_cmd', 'tau_pred', 'J', 'K', 'x_used', 'tau_used', 'J0', 'K0',
                   'delay', 'sigma_x',
                   'sigma_tau', 'deadband', 'track_start', 'violation', 'stiffness_factor',
                   'tension_margin', 'jacobian_age_steps', 'jacobian_age_s', 'late_cycles',
                   'predicted', 'rejected', 'rejected_last', 'qp_resets', 'step', 'run_id',
                   'instance', 'intruders')
"""Every key of ``controller/status``, in wire order (some only on some steps)."""
ESTIMATOR_KEYS = ('code', 'reason', 'revision', 'J', 'K', 'norm_v', 'step', 'track_start',
                  'delay', 'rejected', 'rejected_last', 'run_id', 'instance', 'intruders')
"""Every key of ``jacobian_estimator/status``, in wire order."""
IDENTITY_KEYS = ('run_id', 'instance', 'intruders')
"""The identity keys of both statuses (the last ones; each only when not empty)."""

_M, _N = len(TASK_NAMES), len(ACTUATOR_NAMES)


def _texts(values: Mapping[str, Any]) -> list[tuple[str, str]]:
    return [(k, encode_value(v)) for k, v in values.items()]


def _identity(out: dict, obj: Any) -> dict:
    """
    Add the identity keys of ``obj`` that are not empty to ``out``; return ``out``.

    The identity keys are ``run_id``, ``instance`` and ``intruders``.
    """
    for key in IDENTITY_KEYS:
        v = getattr(obj, key)
        if v:
            out[key] = v
    return out


class ControllerStatus(StepStatus):
    """
    What the controller did with measurement ``step`` (the ``controller/status`` keys).

    It holds the fields of :class:`core.status.StepStatus` (the one definition, what the controller
    session decides), with their wire level and texts.
    """

    @property
    def wire_level(self) -> int:
        """The diagnostic level of this status (:func:`controller_level`)."""
        return controller_level(self.code, self.jacobian_stale)

    def values(self, m: int = _M, n: int = _N) -> dict:
        """``{key: value}`` in wire order (see the module docstring)."""
        nan = float('nan')

        def arr(a, shape):
            return np.full(shape, nan) if a is None else a

        out = {
            'code': int(self.code), 'reason': self.reason, 'phase': self.phase,
            'solve_time': float(self.solve_time), 'wall_time': float(self.wall_time),
            'iterations': int(self.iterations), 'dy': arr(self.dy, n),
            'dx_cmd': arr(self.dx_cmd, m), 'tau_pred': arr(self.tau_pred, n),
            'J': arr(self.J, (m, n)), 'K': arr(self.K, (n, n)),
        }
        if self.x_used is not None and self.tau_used is not None:
            out['x_used'] = np.asarray(self.x_used, dtype=float).reshape(m)
            out['tau_used'] = np.asarray(self.tau_used, dtype=float).reshape(n)
        if self.J0 is not None:
            out['J0'] = self.J0
            out['K0'] = arr(self.K0, (n, n))
            if self.delay is not None:
                out['delay'] = int(self.delay)
            for key in ('sigma_x', 'sigma_tau', 'deadband'):
                v = getattr(self, key)
                if v is not None:
                    out[key] = np.asarray(v, dtype=float)
        if self.track_start is not None:
            out['track_start'] = int(self.track_start)
        if np.isfinite(self.violation):
            out['violation'] = float(self.violation)
        if np.isfinite(self.stiffness_factor):
            out['stiffness_factor'] = float(self.stiffness_factor)
        if self.tension_margin is not None:
            out['tension_margin'] = np.broadcast_to(
                np.asarray(self.tension_margin, dtype=float), (n,)).copy()
        out.update({'jacobian_age_steps': int(self.jacobian_age_steps),
                    'jacobian_age_s': float(self.jacobian_age_s),
                    'late_cycles': int(self.late_cycles)})
        if getattr(self, 'predicted', 0):
            out['predicted'] = int(self.predicted)
        if self.rejected:
            out['rejected'] = self.rejected
            out['rejected_last'] = self.rejected_last
        if self.qp_resets:
            out['qp_resets'] = int(self.qp_resets)
        out['step'] = int(self.step)
        return _identity(out, self)

    def texts(self, m: int = _M, n: int = _N) -> list[tuple[str, str]]:
        """``[(key, text)]``: :meth:`values` encoded (:func:`encode_value`)."""
        return _texts(self.values(m, n))


@dataclass
class EstimatorStatus:
    """
    What the estimator did at measurement ``step`` (the ``jacobian_estimator/status`` keys).

    ``J`` (m, n) and ``K`` (n, n) exact (None: no J yet, written NaN), ``norm_v`` = ||W dy|| of the
    pair used (0 when none), ``revision`` of J; ``track_start`` and ``delay`` echoed once known.
    """

    step: int
    code: EstimatorCode
    reason: str
    revision: int
    J: np.ndarray | None
    K: np.ndarray | None
    norm_v: float
    track_start: int | None = None
    delay: int | None = None
    rejected: str = ''
    rejected_last: str = ''
    run_id: str = ''
    instance: str = ''
    intruders: str = ''

    @property
    def wire_level(self) -> int:
        """The diagnostic level of this status (:func:`estimator_level`)."""
        return estimator_level(self.code)

    def values(self, m: int = _M, n: int = _N) -> dict:
        """``{key: value}`` in wire order (see the module docstring)."""
        nan = float('nan')
        out = {'code': int(self.code), 'reason': self.reason, 'revision': int(self.revision),
               'J': np.full((m, n), nan) if self.J is None else self.J,
               'K': np.full((n, n), nan) if self.K is None else self.K,
               'norm_v': float(self.norm_v), 'step': int(self.step)}
        if self.track_start is not None:
            out['track_start'] = int(self.track_start)
        if self.delay is not None:
            out['delay'] = int(self.delay)
        if self.rejected:
            out['rejected'] = self.rejected
            out['rejected_last'] = self.rejected_last
        return _identity(out, self)

    def texts(self, m: int = _M, n: int = _N) -> list[tuple[str, str]]:
        """``[(key, text)]``: :meth:`values` encoded (:func:`encode_value`)."""
        return _texts(self.values(m, n))


# --------------------------------------------------------------------------------------
# statuses read back
# --------------------------------------------------------------------------------------

def rejected_counts(values: Mapping[str, str]) -> dict[str, int]:
    """
    ``{gate: count}`` from a status's ``{key: text}`` (``rejected``; {} when absent).

    :class:`ProtocolError` when the text is malformed.
    """
    try:
        return decode_counts(values.get('rejected', ''))
    except ValueError as e:
        raise ProtocolError(f'rejected: {e}') from None


def matrix_from_text(text: str | None, shape: tuple[int, int], what: str) -> np.ndarray:
    """
    Return a matrix from its status text (row-major, comma-separated, finite).

    :class:`ProtocolError` naming ``what`` when absent, of another size or not finite.
    """
    if text is None:
        raise ProtocolError(f'{what}: missing')
    vals = _float_list(text)   # checked as Python floats: cheaper than numpy at this size
    if len(vals) != shape[0] * shape[1]:
        raise ProtocolError(f'{what}: {len(vals)} values, needs {shape[0]}x{shape[1]}')
    if not all(map(math.isfinite, vals)):
        raise ProtocolError(f'{what}: non-finite value')
    return np.array(vals, dtype=float).reshape(shape)


def _optional_matrix(vals: Mapping[str, str], key: str, shape: tuple[int, int], topic: str
                     ) -> np.ndarray | None:
    """Return a finite matrix under ``key``; None when absent, empty or all NaN."""
    text = vals.get(key)
    if text is None or text == '':
        return None
    arr = _float_list(text)   # checked as Python floats (as in matrix_from_text)
    if len(arr) != shape[0] * shape[1]:
        raise ProtocolError(f'{topic} {key}: {len(arr)} values, needs {shape[0]}x{shape[1]}')
    if all(map(math.isnan, arr)):
        return None
    if not all(map(math.isfinite, arr)):
        raise ProtocolError(f'{topic} {key}: non-finite value')
    return np.array(arr, dtype=float).reshape(shape)


def _optional_vector(vals: Mapping[str, str], key: str, size: int, topic: str
                     ) -> np.ndarray | None:
    """Return a finite vector of ``size`` under ``key``, or None when the key is absent/empty."""
    text = vals.get(key)
    if text is None or text == '':
        return None
    arr = _float_list(text)
    if len(arr) != size:
        raise ProtocolError(f'{topic} {key}: {len(arr)} values, needs {size}')
    if not all(map(math.isfinite, arr)):
        raise ProtocolError(f'{topic} {key}: non-finite value')
    return np.array(arr, dtype=float)


def optional_step(vals: Mapping[str, str], key: str, topic: str) -> int | None:
    """Return a non-negative step under ``key``, or None when absent/empty."""
    text = vals.get(key)
    if text is None or text == '':
        return None
    v = decode_int(text)
    if v < 0:
        raise ProtocolError(f'{topic} {key}: negative step {v}')
    return v


def _required_code(vals: Mapping[str, str], keys: Sequence[str], enum: Any, topic: str) -> Any:
    """Check that every key of ``keys`` is there and decode ``code`` into ``enum``."""
    for key in keys:
        if key not in vals:
            raise ProtocolError(f'{topic}: key {key!r} missing')
    code_i = decode_int(vals['code'])
    if code_i not in enum._value2member_map_:
        raise ProtocolError(f'{topic}: unknown code {code_i}')
    return enum(code_i)


@dataclass(frozen=True)
class ParsedControllerStatus:
    """
    ``controller/status`` read back: what the estimator and the bringup need.

    ``J0``/``K0`` (and the probe report ``delay``, ``sigma_x``, ``sigma_tau``,
    ``deadband``; each None when absent) are present only on the step the probe
    completed; ``J``/``K`` are None when not finite (probe steps); ``track_start`` None
    until the controller knows it.
    """

    ns: int
    step: int
    code: StepCode
    phase: str
    reason: str
    level: int
    J: np.ndarray | None
    K: np.ndarray | None
    J0: np.ndarray | None
    K0: np.ndarray | None
    late_cycles: int
    values: dict
    track_start: int | None = None
    delay: int | None = None
    sigma_x: np.ndarray | None = None
    sigma_tau: np.ndarray | None = None
    deadband: np.ndarray | None = None
    run_id: str = ''
    instance: str = ''


def parse_controller_values(vals: Mapping[str, str], *, ns: int = -1, level: int = -1,
                            m: int = _M, n: int = _N, topic: str = 'controller/status'
                            ) -> ParsedControllerStatus:
    """
    Return a ``controller/status`` from its ``{key: text}``.

    :class:`ProtocolError` naming ``topic`` when a key is missing or malformed (J0 must be finite
    when present).
    """
    code = _required_code(vals, ('code', 'phase', 'step'), StepCode, topic)
    phase = vals['phase']
    if phase not in PHASES:
        raise ProtocolError(f'{topic}: unknown phase {phase!r}')
    J0 = K0 = None
    if 'J0' in vals:
        J0 = matrix_from_text(vals['J0'], (m, n), f'{topic} J0')
        K0 = matrix_from_text(vals.get('K0'), (n, n), f'{topic} K0')
    report = {'delay': None if vals.get('delay', '') == '' else decode_int(vals['delay']),
              'sigma_x': _optional_vector(vals, 'sigma_x', m, topic),
              'sigma_tau': _optional_vector(vals, 'sigma_tau', n, topic),
              'deadband': _optional_vector(vals, 'deadband', n, topic)}
    if report['delay'] is not None and report['delay'] < 0:
        raise ProtocolError(f"{topic}: negative delay {report['delay']}")
    return ParsedControllerStatus(
        ns=ns, step=decode_int(vals['step']), code=code, phase=phase,
        reason=vals.get('reason', ''), level=level,
        J=_optional_matrix(vals, 'J', (m, n), topic),
        K=_optional_matrix(vals, 'K', (n, n), topic),
        J0=J0, K0=K0, late_cycles=decode_int(vals.get('late_cycles', '0')), values=dict(vals),
        track_start=optional_step(vals, 'track_start', topic),
        run_id=vals.get('run_id', ''), instance=vals.get('instance', ''), **report)


@dataclass(frozen=True)
class ParsedEstimatorStatus:
    """
    ``jacobian_estimator/status`` read back.

    ``J`` is None while the estimator waits for its initial Jacobian; ``K`` likewise.
    """

    ns: int
    step: int
    code: EstimatorCode
    reason: str
    revision: int
    J: np.ndarray | None
    K: np.ndarray | None
    norm_v: float
    track_start: int | None = None
    delay: int | None = None
    run_id: str = ''
    instance: str = ''


def parse_estimator_values(vals: Mapping[str, str], *, ns: int = -1, m: int = _M,
                           n: int = _N, topic: str = 'jacobian_estimator/status'
                           ) -> ParsedEstimatorStatus:
    """
    Return a ``jacobian_estimator/status`` from its ``{key: text}``.

    :class:`ProtocolError` naming ``topic`` when a key is missing, or J / K is of the wrong size or
    partly non-finite.
    """
    code = _required_code(vals, ('code', 'J', 'K'), EstimatorCode, topic)
    J = _optional_matrix(vals, 'J', (m, n), topic)
    K = _optional_matrix(vals, 'K', (n, n), topic)
    if J is None and code != EstimatorCode.WAITING:
        raise ProtocolError(f'{topic}: no J with code {code.name}')
    return ParsedEstimatorStatus(ns=ns, step=decode_int(vals.get('step', '-1')), code=code,
                                 reason=vals.get('reason', ''),
                                 revision=decode_int(vals.get('revision', '0')), J=J, K=K,
                                 norm_v=decode_float(vals.get('norm_v', 'nan')),
                                 track_start=optional_step(vals, 'track_start', topic),
                                 delay=optional_step(vals, 'delay', topic),
                                 run_id=vals.get('run_id', ''),
                                 instance=vals.get('instance', ''))


# --------------------------------------------------------------------------------------
# the probe report in the estimator's latched ``<node>/config`` report
# --------------------------------------------------------------------------------------

#: the keys of the probe report the estimator adds to its ``jacobian_estimator/config``
#: report once it took J0 (each only when known): a controller that joins the run later
#: takes them (its statuses, and every bag's, stay as they were)
PROBE_REPORT_KEYS = ('probe_sigma_tau', 'probe_deadband')


def probe_report_values(sigma_tau: Any, deadband: Any) -> dict[str, str]:
    """
    Return ``{key: text}`` of the probe's tension noise (n,) [N] and dead band (n,) [m].

    The keys are :data:`PROBE_REPORT_KEYS`, the text exact as on a status; a None one is left out.
    """
    out = {}
    for key, v in zip(PROBE_REPORT_KEYS, (sigma_tau, deadband)):
        if v is not None:
            out[key] = encode_value(np.asarray(v, dtype=np.float64))
    return out


def parse_probe_report(doc: Mapping[str, Any], n: int, topic: str = 'jacobian_estimator/config'
                       ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """
    Return (sigma_tau (n,) [N], deadband (n,) [m]) of a report (None: not in it).

    :class:`ProtocolError` naming ``topic`` when one is not n finite values >= 0.
    """
    out = []
    for key in PROBE_REPORT_KEYS:
        text = doc.get(key)
        if text is None:
            out.append(None)
            continue
        v = decode_floats(str(text))
        if v.shape != (n,) or not np.isfinite(v).all() or (v < 0.0).any():
            raise ProtocolError(f'{topic}: {key} must be {n} finite values >= 0, got '
                                f'{str(text)[:80]!r}')
        out.append(v)
    return out[0], out[1]
