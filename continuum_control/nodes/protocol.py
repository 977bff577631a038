"""Messages <-> numpy arrays for the node graph, and the status key/value encoding.

Every per-step message carries the stamp of its step (``common.stamp_from_step``); the
converters here never invent stamps, they take the one they are given.

Conventions (see ``continuum_control/topics.py`` for the topics themselves):

- actuators ``insertion, tendon_left, tendon_right`` in that order; ``JointState``
  ``position`` y [m], ``velocity`` dy_applied / dt [m/s], ``effort`` tau [N]; a command
  is a ``JointState`` whose ``position`` is the increment dy [m];
- a tip (and a reference) is a ``PointStamped`` in frame ``task``: ``x = x_lat``,
  ``z = x_ax`` [m], ``y = 0``;
- a matrix is a ``Float64MultiArray``, row-major, two labelled dimensions whose labels
  are the comma-joined row and column names;
- a status is a ``DiagnosticArray`` holding one ``DiagnosticStatus`` whose ``values`` are
  ``KeyValue`` pairs. Floats are written exactly, as ``repr(float)`` (``'0.1'``,
  ``'nan'``), arrays as the comma-separated ``repr`` of their row-major elements, ints as
  decimal. ``repr`` round-trips, so a J read back from a status is bit-identical.

Keys of ``controller/status`` (the analysis reads them; do not rename):
``code`` (StepCode int), ``reason``, ``phase`` (probe | track | done | hold),
``solve_time`` [s] (OSQP), ``wall_time`` [s] (the whole controller step), ``iterations``,
``dy`` (n) [m], ``dx_cmd`` (m) [m], ``tau_pred`` (n) [N], ``J`` (m x n) [m/m] and ``K``
(n x n) [N/m] used, ``J0``/``K0`` (only on the step the probe completes, with the probe
report: ``delay`` [steps], ``sigma_x`` (m) [m], ``sigma_tau`` (n) [N], ``deadband`` (n)
[m]), ``track_start`` (the first tracking step; on every status once known),
``jacobian_age_steps`` (-1: no Jacobian), ``jacobian_age_s`` [s] (wall time since that J
arrived), ``late_cycles``, ``step``.

Keys of ``jacobian_estimator/status``: ``code`` (EstimatorCode int), ``reason``,
``revision``, ``J``, ``K``, ``norm_v`` (||W dy||), ``step``, ``track_start`` and ``delay``
[steps] (once known, learned from the controller's status; a restarted controller takes
them from here).

Parsers accept rclpy messages and anything shaped like them (rosbags' deserialised
messages), so the analysis can use them too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from continuum_control.core.params import ACTUATOR_NAMES, TASK_NAMES
from continuum_control.core.status import EstimatorCode, StepCode
from continuum_control.nodes.common import (
    BadInput, finite_array, stamp_to_ns, step_ns, table_publisher, table_subscription)

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Path
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

TASK_FRAME = 'task'
BASE_FRAME = 'base'
HARDWARE_ID = 'continuum_control'
CONTROLLER_STATUS_NAME = 'controller'
ESTIMATOR_STATUS_NAME = 'jacobian_estimator'

PHASE_PROBE, PHASE_TRACK, PHASE_DONE, PHASE_HOLD = 'probe', 'track', 'done', 'hold'
PHASES = (PHASE_PROBE, PHASE_TRACK, PHASE_DONE, PHASE_HOLD)

LEVEL_OK = DiagnosticStatus.OK
LEVEL_WARN = DiagnosticStatus.WARN
LEVEL_ERROR = DiagnosticStatus.ERROR

ROW_LABEL = ','.join(TASK_NAMES)
COL_LABEL = ','.join(ACTUATOR_NAMES)


class ProtocolError(BadInput):
    """A message that does not follow the graph's protocol (the text says what is wrong)."""


# --------------------------------------------------------------------------------------
# endpoints
# --------------------------------------------------------------------------------------

def publisher(node: Any, name: str):
    """A publisher on a table topic (type and QoS from the table) without the default QoS
    event handlers: each handler is one more waitable that the Python executor walks on
    every wake-up, and every endpoint of the graph takes its QoS from the same table."""
    return table_publisher(node, name,
                           event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))


def subscription(node: Any, name: str, callback):
    """A subscription to a table topic, like :func:`publisher` (no default event
    handlers)."""
    return table_subscription(
        node, name, callback,
        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))


# --------------------------------------------------------------------------------------
# key/value encoding
# --------------------------------------------------------------------------------------

def encode_value(value: Any) -> str:
    """One status value as text: str as is, bool ``true``/``false``, int decimal, float
    ``repr`` (exact), array the comma-separated ``repr`` of its row-major elements,
    ``None`` the empty string."""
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
    """Comma-separated floats (the inverse of :func:`encode_value` for arrays) -> (N,).

    Raises :class:`ProtocolError` when a part is not a number.
    """
    text = text.strip()
    if not text:
        return np.zeros(0)
    try:
        return np.array([float(p) for p in text.split(',')], dtype=float)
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


def status_values(msg: Any, name: str | None = None) -> dict[str, str]:
    """The key/values of the first status of a ``DiagnosticArray`` (or the one called
    ``name``) as a dict of strings. :class:`ProtocolError` when there is none."""
    statuses = list(getattr(msg, 'status', None) or [])
    if not statuses:
        raise ProtocolError('DiagnosticArray without a status')
    st = statuses[0]
    if name is not None:
        for s in statuses:
            if s.name == name:
                st = s
                break
    return {kv.key: kv.value for kv in st.values}


def _level_int(level: Any) -> int:
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


# --------------------------------------------------------------------------------------
# stamps
# --------------------------------------------------------------------------------------

def copy_stamp(stamp: Any) -> Time:
    """A fresh ``builtin_interfaces/Time`` equal to ``stamp``."""
    return Time(sec=int(stamp.sec), nanosec=int(stamp.nanosec))


def ns_of(msg: Any) -> int:
    """The header stamp of a message, in integer nanoseconds."""
    return stamp_to_ns(msg.header.stamp)


#: a stamp further ahead of the last step than this many steps is refused
MAX_AHEAD = 1000


def step_of(msg: Any, rate: float, last_k: int) -> int:
    """The step index of a message's stamp at ``rate`` [Hz].

    Raises :class:`BadInput` when the stamp is not on the step grid or lies more than
    ``MAX_AHEAD`` steps ahead of ``last_k`` (the last step seen; -1 for none).
    """
    ns = ns_of(msg)
    k = int(round(ns * rate / 1e9))
    if k < 0 or step_ns(k, rate) != ns:
        raise BadInput(f'stamp {ns} ns is not a step of the {rate:g} Hz grid')
    if last_k >= 0 and k > last_k + MAX_AHEAD:
        raise BadInput(f'step {k} is more than {MAX_AHEAD} ahead of {last_k}')
    return k


# --------------------------------------------------------------------------------------
# JointState: measurements and commands
# --------------------------------------------------------------------------------------

def joint_state_msg(stamp: Time, position: Sequence[float], velocity: Sequence[float] = (),
                    effort: Sequence[float] = (), names: Sequence[str] = ACTUATOR_NAMES
                    ) -> JointState:
    """A ``JointState``: position [m], velocity [m/s], effort [N], one per actuator."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = np.asarray(position, dtype=float).tolist()
    msg.velocity = np.asarray(velocity, dtype=float).tolist()
    msg.effort = np.asarray(effort, dtype=float).tolist()
    return msg


def command_msg(stamp: Time, dy: Sequence[float]) -> JointState:
    """The controller's command: increment dy (n,) [m] in ``position``, stamped with the
    measurement it answers."""
    return joint_state_msg(stamp, dy)


def _order(names: Sequence[str], want: Sequence[str], what: str) -> list[int] | None:
    """Index of each wanted name in ``names`` (None: positional)."""
    names = list(names)
    if not names:
        return None
    missing = [n for n in want if n not in names]
    if missing or len(names) != len(want) or len(set(names)) != len(names):
        raise ProtocolError(f'{what}.name = {names}: needs exactly {list(want)} (any order) '
                            'or no names (positional)')
    return [names.index(n) for n in want]


def _field(values: Any, order: list[int] | None, n: int, what: str) -> np.ndarray:
    arr = finite_array(values, n, what)
    return arr if order is None else arr[order]


def parse_command(msg: Any, n: int = len(ACTUATOR_NAMES), topic: str = 'command'
                  ) -> np.ndarray:
    """dy (n,) [m] from a command ``JointState`` (3 names in any order, or positional).

    Raises :class:`BadInput` (NaN / inf / wrong size / wrong names) naming ``topic``.
    """
    order = _order(msg.name, ACTUATOR_NAMES[:n], topic)
    return _field(msg.position, order, n, f'{topic}.position [m]')


@dataclass(frozen=True)
class JointMeasurement:
    """The actuator part of measurement k: y (n,) [m], velocity (n,) [m/s] (increment
    applied in the step that led here / dt), tau (n,) [N]."""

    ns: int
    y: np.ndarray
    velocity: np.ndarray
    tau: np.ndarray


def parse_joint_states(msg: Any, n: int = len(ACTUATOR_NAMES), topic: str = 'joint_states'
                       ) -> JointMeasurement:
    """The actuator measurement from a plant ``JointState`` (position, velocity, effort all
    n finite values). Raises :class:`BadInput` naming ``topic``."""
    order = _order(msg.name, ACTUATOR_NAMES[:n], topic)
    return JointMeasurement(
        ns_of(msg),
        _field(msg.position, order, n, f'{topic}.position [m]'),
        _field(msg.velocity, order, n, f'{topic}.velocity [m/s]'),
        _field(msg.effort, order, n, f'{topic}.effort [N]'))


# --------------------------------------------------------------------------------------
# PointStamped: tip and reference
# --------------------------------------------------------------------------------------

def point_msg(stamp: Time, x: Sequence[float], frame: str = TASK_FRAME) -> PointStamped:
    """A task-space point [x_lat, x_ax] [m] as ``PointStamped`` (x = x_lat, z = x_ax)."""
    msg = PointStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    msg.point.x = float(x[0])
    msg.point.z = float(x[1])
    return msg


def parse_point(msg: Any, topic: str) -> np.ndarray:
    """[x_lat, x_ax] (2,) [m] from a task ``PointStamped``; :class:`BadInput` naming
    ``topic`` when not finite."""
    p = msg.point
    vals = np.array([p.x, p.z], dtype=float)
    if not (math.isfinite(vals[0]) and math.isfinite(vals[1]) and math.isfinite(p.y)):
        raise ProtocolError(f'{topic}.point = ({p.x}, {p.y}, {p.z}): non-finite value')
    return vals


# --------------------------------------------------------------------------------------
# Path: backbone shape and reference path
# --------------------------------------------------------------------------------------

def path_msg(stamp: Time, points: np.ndarray, frame: str) -> Path:
    """A ``nav_msgs/Path`` through ``points`` (N, 3) [m] (orientation identity)."""
    msg = Path()
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    fill_path(msg, stamp, points)
    return msg


def fill_path(msg: Path, stamp: Time, points: np.ndarray) -> Path:
    """Update ``msg`` in place (re-using its poses when the count matches): every pose at
    ``points`` (N, 3) [m], every stamp ``stamp``. Returns ``msg``."""
    pts = np.asarray(points, dtype=float).tolist()
    frame = msg.header.frame_id
    msg.header.stamp = stamp
    if len(msg.poses) != len(pts):
        poses = []
        for _ in pts:
            ps = PoseStamped()
            ps.header.frame_id = frame
            ps.pose.orientation.w = 1.0
            poses.append(ps)
        msg.poses = poses
    for ps, (x, y, z) in zip(msg.poses, pts):
        ps.header.stamp = stamp
        pos = ps.pose.position
        pos.x, pos.y, pos.z = x, y, z
    return msg


def task_points_3d(points: np.ndarray) -> np.ndarray:
    """Task-plane points (N, 2) [x_lat, x_ax] -> (N, 3) [x, 0, z] as the topics draw them."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack([p[:, 0], np.zeros(len(p)), p[:, 1]])


def parse_path(msg: Any, topic: str) -> np.ndarray:
    """(N, 3) [m] positions of a ``Path``; :class:`BadInput` naming ``topic`` if not finite."""
    pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                    for p in msg.poses], dtype=float).reshape(-1, 3)
    if not np.all(np.isfinite(pts)):
        raise ProtocolError(f'{topic}: non-finite pose position')
    return pts


# --------------------------------------------------------------------------------------
# Float64MultiArray: J and K
# --------------------------------------------------------------------------------------

def matrix_msg(M: np.ndarray, row_label: str = ROW_LABEL, col_label: str = COL_LABEL
               ) -> Float64MultiArray:
    """A matrix (rows, cols) as a row-major ``Float64MultiArray`` with labelled dims."""
    M = np.asarray(M, dtype=float)
    if M.ndim != 2:
        raise ProtocolError(f'matrix_msg needs a 2-D array, got shape {M.shape}')
    r, c = M.shape
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=row_label, size=r, stride=r * c),
                      MultiArrayDimension(label=col_label, size=c, stride=c)]
    msg.data = M.ravel().tolist()
    return msg


def parse_matrix(msg: Any, shape: tuple[int, int], topic: str) -> np.ndarray:
    """The matrix of a ``Float64MultiArray`` with the wanted ``shape``; :class:`BadInput`
    naming ``topic`` when the layout, size or values are wrong."""
    dims = list(msg.layout.dim)
    if len(dims) == 2 and (int(dims[0].size), int(dims[1].size)) != tuple(shape):
        raise ProtocolError(f'{topic}: layout {dims[0].size}x{dims[1].size}, needs '
                            f'{shape[0]}x{shape[1]}')
    arr = finite_array(msg.data, shape[0] * shape[1], f'{topic}.data')
    return arr.reshape(shape)


def matrix_from_text(text: str | None, shape: tuple[int, int], what: str) -> np.ndarray:
    """A matrix from its status text (row-major, comma-separated, finite).

    :class:`ProtocolError` naming ``what`` when absent, of another size or not finite.
    """
    if text is None:
        raise ProtocolError(f'{what}: missing')
    arr = decode_floats(text)
    if arr.size != shape[0] * shape[1]:
        raise ProtocolError(f'{what}: {arr.size} values, needs {shape[0]}x{shape[1]}')
    if not np.all(np.isfinite(arr)):
        raise ProtocolError(f'{what}: non-finite value')
    return arr.reshape(shape)


# --------------------------------------------------------------------------------------
# statuses
# --------------------------------------------------------------------------------------

def diagnostic_msg(stamp: Time, name: str, level: bytes, message: str,
                   values: Mapping[str, Any]) -> DiagnosticArray:
    """A ``DiagnosticArray`` with one status ``name`` and the encoded key/values."""
    st = DiagnosticStatus()
    st.level = level
    st.name = name
    st.message = message
    st.hardware_id = HARDWARE_ID
    st.values = [KeyValue(key=k, value=encode_value(v)) for k, v in values.items()]
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [st]
    return msg


def controller_level(code: StepCode, jacobian_stale: bool = False) -> bytes:
    """OK for solved / probing / done, ERROR for a failed probe, WARN for any other hold
    or for a solved step that used a Jacobian older than ``jacobian_max_age``."""
    if code == StepCode.PROBE_FAILED:
        return LEVEL_ERROR
    if code in (StepCode.SOLVED, StepCode.PROBING, StepCode.DONE):
        return LEVEL_WARN if jacobian_stale else LEVEL_OK
    return LEVEL_WARN


@dataclass
class ControllerStatus:
    """What the controller did with measurement ``step`` (the ``controller/status`` keys).

    Arrays: dy (n,) [m], dx_cmd (m,) [m], tau_pred (n,) [N], J (m, n) [m/m], K (n, n)
    [N/m]; J0/K0 only on the step the probe completes, with the probe report ``delay``
    [steps], ``sigma_x`` (m,) [m], ``sigma_tau`` (n,) [N], ``deadband`` (n,) [m].
    ``track_start``: the first tracking step (None: not known yet). Tracking steps also
    carry ``violation`` [N] (how far the predicted tensions end outside their bounds: > 0
    on RECOVERING steps), ``stiffness_factor`` (the tension trust factor c: the QP used
    c K) and ``tension_margin`` (n,) [N] (how far the bounds were tightened). Times in [s].
    ``jacobian_age_steps`` -1 means no Jacobian in use; ``jacobian_stale`` raises the level
    to WARN.
    """

    step: int
    code: StepCode
    reason: str
    phase: str
    dy: np.ndarray
    dx_cmd: np.ndarray | None = None
    tau_pred: np.ndarray | None = None
    J: np.ndarray | None = None
    K: np.ndarray | None = None
    J0: np.ndarray | None = None
    K0: np.ndarray | None = None
    delay: int | None = None
    sigma_x: np.ndarray | None = None
    sigma_tau: np.ndarray | None = None
    deadband: np.ndarray | None = None
    track_start: int | None = None
    violation: float = float('nan')
    stiffness_factor: float = float('nan')
    tension_margin: np.ndarray | None = None
    solve_time: float = float('nan')
    wall_time: float = float('nan')
    iterations: int = 0
    jacobian_age_steps: int = -1
    jacobian_age_s: float = float('nan')
    late_cycles: int = 0
    jacobian_stale: bool = False
    level: int = field(default=-1)

    def values(self, m: int = len(TASK_NAMES), n: int = len(ACTUATOR_NAMES)) -> dict:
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
        if self.J0 is not None:
            out['J0'] = self.J0
            out['K0'] = arr(self.K0, (n, n))
            if self.delay is not None:
                out['delay'] = int(self.delay)
            if self.sigma_x is not None:
                out['sigma_x'] = np.asarray(self.sigma_x, dtype=float)
            if self.sigma_tau is not None:
                out['sigma_tau'] = np.asarray(self.sigma_tau, dtype=float)
            if self.deadband is not None:
                out['deadband'] = np.asarray(self.deadband, dtype=float)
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
                    'late_cycles': int(self.late_cycles), 'step': int(self.step)})
        return out

    def to_msg(self, stamp: Time) -> DiagnosticArray:
        level = controller_level(self.code, self.jacobian_stale)
        return diagnostic_msg(stamp, CONTROLLER_STATUS_NAME, level, self.reason, self.values())


@dataclass(frozen=True)
class ParsedControllerStatus:
    """``controller/status`` read back: what the estimator and the bringup need.

    ``J0``/``K0`` (and the probe report ``delay``, ``sigma_x``, ``sigma_tau``,
    ``deadband``; each None when absent) are present only on the step the probe
    completed; ``J``/``K`` are None when not finite (probe steps); ``track_start`` None
    until the controller knows it."""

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


def _optional_matrix(vals: dict, key: str, shape: tuple[int, int], topic: str
                     ) -> np.ndarray | None:
    text = vals.get(key)
    if text is None or text == '':
        return None
    arr = decode_floats(text)
    if arr.size != shape[0] * shape[1]:
        raise ProtocolError(f'{topic} {key}: {arr.size} values, needs {shape[0]}x{shape[1]}')
    if np.all(np.isnan(arr)):
        return None
    if not np.all(np.isfinite(arr)):
        raise ProtocolError(f'{topic} {key}: non-finite value')
    return arr.reshape(shape)


def _optional_vector(vals: dict, key: str, size: int, topic: str) -> np.ndarray | None:
    """A finite vector of ``size`` under ``key``, or None when the key is absent/empty."""
    text = vals.get(key)
    if text is None or text == '':
        return None
    arr = decode_floats(text)
    if arr.size != size:
        raise ProtocolError(f'{topic} {key}: {arr.size} values, needs {size}')
    if not np.all(np.isfinite(arr)):
        raise ProtocolError(f'{topic} {key}: non-finite value')
    return arr


def _optional_step(vals: dict, key: str, topic: str) -> int | None:
    """A non-negative step under ``key``, or None when absent/empty."""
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


def parse_controller_status(msg: Any, m: int = len(TASK_NAMES), n: int = len(ACTUATOR_NAMES),
                            topic: str = 'controller/status') -> ParsedControllerStatus:
    """Read a ``controller/status``; :class:`ProtocolError` naming ``topic`` when a key
    is missing or malformed (J0 must be finite when present)."""
    vals = status_values(msg, CONTROLLER_STATUS_NAME)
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
        ns=ns_of(msg), step=decode_int(vals['step']), code=code, phase=phase,
        reason=vals.get('reason', ''), level=_level_int(msg.status[0].level),
        J=_optional_matrix(vals, 'J', (m, n), topic),
        K=_optional_matrix(vals, 'K', (n, n), topic),
        J0=J0, K0=K0, late_cycles=decode_int(vals.get('late_cycles', '0')), values=vals,
        track_start=_optional_step(vals, 'track_start', topic), **report)


def track_start_of(msg: Any, topic: str = 'status') -> int | None:
    """The ``track_start`` key of a ``controller/status`` or ``jacobian_estimator/status``
    (None when absent: not known yet); :class:`ProtocolError` when malformed."""
    return _optional_step(status_values(msg), 'track_start', topic)


def estimator_level(code: EstimatorCode) -> bytes:
    """WARN while waiting for the initial J or after a rejected pair, else OK."""
    if code in (EstimatorCode.WAITING, EstimatorCode.REJECTED):
        return LEVEL_WARN
    return LEVEL_OK


def estimator_status_msg(stamp: Time, step: int, code: EstimatorCode, reason: str,
                         revision: int, J: np.ndarray | None, K: np.ndarray | None,
                         norm_v: float, m: int = len(TASK_NAMES),
                         n: int = len(ACTUATOR_NAMES), track_start: int | None = None,
                         delay: int | None = None) -> DiagnosticArray:
    """The ``jacobian_estimator/status`` of one step: J (m, n) and K (n, n) exact (NaN
    when there is no J yet), ``norm_v`` = ||W dy|| of the pair used (0 when none)."""
    nan = float('nan')
    vals = {'code': int(code), 'reason': reason, 'revision': int(revision),
            'J': np.full((m, n), nan) if J is None else J,
            'K': np.full((n, n), nan) if K is None else K,
            'norm_v': float(norm_v), 'step': int(step)}
    if track_start is not None:
        vals['track_start'] = int(track_start)
    if delay is not None:
        vals['delay'] = int(delay)
    return diagnostic_msg(stamp, ESTIMATOR_STATUS_NAME, estimator_level(code), reason, vals)


@dataclass(frozen=True)
class ParsedEstimatorStatus:
    """``jacobian_estimator/status`` read back. ``J`` is None while the estimator waits
    for its initial Jacobian; ``K`` likewise."""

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


def parse_estimator_status(msg: Any, m: int = len(TASK_NAMES), n: int = len(ACTUATOR_NAMES),
                           topic: str = 'jacobian_estimator/status') -> ParsedEstimatorStatus:
    """Read a ``jacobian_estimator/status``; :class:`ProtocolError` naming ``topic`` when
    a key is missing, or J / K is of the wrong size or partly non-finite."""
    vals = status_values(msg, ESTIMATOR_STATUS_NAME)
    code = _required_code(vals, ('code', 'J', 'K'), EstimatorCode, topic)
    J = _optional_matrix(vals, 'J', (m, n), topic)
    K = _optional_matrix(vals, 'K', (n, n), topic)
    if J is None and code != EstimatorCode.WAITING:
        raise ProtocolError(f'{topic}: no J with code {code.name}')
    ns = ns_of(msg)
    return ParsedEstimatorStatus(ns=ns, step=decode_int(vals.get('step', '-1')), code=code,
                                 reason=vals.get('reason', ''),
                                 revision=decode_int(vals.get('revision', '0')), J=J, K=K,
                                 norm_v=decode_float(vals.get('norm_v', 'nan')),
                                 track_start=_optional_step(vals, 'track_start', topic),
                                 delay=_optional_step(vals, 'delay', topic))


def names_of(values: Iterable[str]) -> str:
    """``'a, b, c'`` (for messages)."""
    return ', '.join(values)
