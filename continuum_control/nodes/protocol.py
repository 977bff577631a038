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
Messages <-> numpy arrays for the node graph: the rclpy side of :mod:`continuum_control.wire`.

The wire protocol itself (status keys and their text encoding, codes, levels, phases, the
stamp rule, QoS kinds) is :mod:`continuum_control.wire`, which imports no ROS; this
module builds and parses the rclpy messages on top of it. Every per-step message carries
the stamp of its step (``common.stamp_from_step``); the converters here never invent
stamps, they take the one they are given.

Conventions (see ``continuum_control/topics.py`` for the topics themselves):

- actuators: the configuration's ``Config.actuator_names`` in that order (the planar
  robot: ``insertion, tendon_left, tendon_right``; n tendons: ``insertion, tendon_1 ..
  tendon_n``, :func:`continuum_control.core.robot.actuator_names`); ``JointState``
  ``position`` y [m], ``velocity`` dy_applied / dt [m/s], ``effort`` tau [N]; a command
  is a ``JointState`` whose ``position`` is the increment dy [m];
- a tip (and a reference) is a ``PointStamped`` in frame ``task``: planar (m = 2)
  ``x = x_lat``, ``z = x_ax`` [m], ``y = 0`` (a planar reader checks y finite and drops it,
  whatever it is: the planar robot never leaves its bending plane); spatial (m = 3) the
  tip ``(x, y, z)`` [m] (``core.robot.to_xyz`` / ``from_xyz``);
- a matrix is a ``Float64MultiArray``, row-major, two labelled dimensions whose labels
  are the comma-joined row and column names (rows ``Config.task_names``, columns
  ``Config.actuator_names``: :func:`label`);
- a status is a ``DiagnosticArray`` holding one ``DiagnosticStatus`` whose ``values`` are
  ``KeyValue`` pairs: the keys and texts of :class:`wire.ControllerStatus` /
  :class:`wire.EstimatorStatus`, the level of :func:`wire.controller_level` /
  :func:`wire.estimator_level`.

Parsers accept rclpy messages and anything shaped like them (rosbags' deserialised
messages), so the analysis can use them too.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping, Sequence

from builtin_interfaces.msg import Time
from continuum_control import wire
from continuum_control.core import robot
from continuum_control.core.gates import Implausible
from continuum_control.core.params import ACTUATOR_NAMES, TASK_NAMES
from continuum_control.core.status import EstimatorCode, StepCode
from continuum_control.nodes.common import (
    finite_array,
    stamp_to_ns,
    table_publisher,
    table_subscription,
)
from continuum_control.wire import (  # noqa: F401  (the protocol's names, re-exported)
    CONTROLLER_STATUS_NAME,
    decode_float,
    decode_floats,
    decode_int,
    encode_value,
    ESTIMATOR_STATUS_NAME,
    HARDWARE_ID,
    matrix_from_text,
    MAX_AHEAD,
    ParsedControllerStatus,
    ParsedEstimatorStatus,
    PHASE_DONE,
    PHASE_HOLD,
    PHASE_PROBE,
    PHASE_TRACK,
    PHASES,
    ProtocolError,
)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Path
import numpy as np
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

TASK_FRAME = 'task'
BASE_FRAME = 'base'
#: the levels as the rclpy message field takes them (one byte); wire.LEVEL_* as ints
LEVEL_OK = DiagnosticStatus.OK
LEVEL_WARN = DiagnosticStatus.WARN
LEVEL_ERROR = DiagnosticStatus.ERROR

#: the planar robot's matrix labels (a configuration's own: :func:`label`)
ROW_LABEL = ','.join(TASK_NAMES)
COL_LABEL = ','.join(ACTUATOR_NAMES)


def label(names: Sequence[str]) -> str:
    """
    Return a matrix dimension's label: its comma-joined names.

    The names are ``cfg.task_names`` for the rows of J, ``cfg.actuator_names`` for its columns and
    for K.
    """
    return ','.join(names)


# --------------------------------------------------------------------------------------
# endpoints
# --------------------------------------------------------------------------------------

def publisher(node: Any, name: str):
    """
    Return a publisher on a table topic without the default QoS event handlers.

    Its type and QoS come from the table. Each handler is one more waitable that the Python
    executor walks on every wake-up, and every endpoint of the graph takes its QoS from the same
    table.
    """
    return table_publisher(node, name,
                           event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))


def subscription(node: Any, name: str, callback):
    """
    Return a subscription to a table topic, like :func:`publisher`.

    It has no default event handlers.
    """
    return table_subscription(
        node, name, callback,
        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))


# --------------------------------------------------------------------------------------
# status key/values
# --------------------------------------------------------------------------------------

def status_values(msg: Any, name: str | None = None) -> dict[str, str]:
    """
    Return the key/values of a ``DiagnosticArray``'s first status as a dict of strings.

    With ``name``, those of the status called ``name``. Raises :class:`ProtocolError` when there is
    none.
    """
    statuses = list(getattr(msg, 'status', None) or [])
    if not statuses:
        raise ProtocolError('DiagnosticArray without a status')
    st = statuses[0]
    if name is not None:
        for s in statuses:
            if s.name == name:
                st = s
                break
    try:   # rclpy's KeyValue: its slots (the properties return them, at a cost)
        return {kv._key: kv._value for kv in st.values}
    except AttributeError:   # anything shaped like it (a bag reader's messages)
        return {kv.key: kv.value for kv in st.values}


# --------------------------------------------------------------------------------------
# stamps
# --------------------------------------------------------------------------------------

def copy_stamp(stamp: Any) -> Time:
    """Return a fresh ``builtin_interfaces/Time`` equal to ``stamp``."""
    return Time(sec=int(stamp.sec), nanosec=int(stamp.nanosec))


def ns_of(msg: Any) -> int:
    """Return the header stamp of a message, in integer nanoseconds."""
    return stamp_to_ns(msg.header.stamp)


def step_of(msg: Any, rate: float, last_k: int) -> int:
    """
    Return the step index of a message's stamp at ``rate`` [Hz].

    :func:`wire.step_of`: off the grid or more than ``MAX_AHEAD`` steps ahead of ``last_k`` is
    :class:`BadInput`.
    """
    return wire.step_of(ns_of(msg), rate, last_k)


# --------------------------------------------------------------------------------------
# JointState: measurements and commands
# --------------------------------------------------------------------------------------

def joint_state_msg(stamp: Time, position: Sequence[float], velocity: Sequence[float] = (),
                    effort: Sequence[float] = (), names: Sequence[str] | None = None
                    ) -> JointState:
    """
    Return a ``JointState``: position [m], velocity [m/s], effort [N], one per actuator.

    ``names`` default: :func:`robot.actuator_names` of as many as ``position`` has (the planar
    robot's three for three).
    """
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(robot.actuator_names(len(position)) if names is None else names)
    msg.position = np.asarray(position, dtype=float).tolist()
    msg.velocity = np.asarray(velocity, dtype=float).tolist()
    msg.effort = np.asarray(effort, dtype=float).tolist()
    return msg


def command_msg(stamp: Time, dy: Sequence[float], names: Sequence[str] | None = None
                ) -> JointState:
    """
    Return the controller's command.

    It carries the increment dy (n,) [m] in ``position`` (named as :func:`joint_state_msg`),
    stamped with the measurement it answers.
    """
    return joint_state_msg(stamp, dy, names=names)


def _order(names: Sequence[str], want: Sequence[str], what: str) -> list[int] | None:
    """Index of each wanted name in ``names`` (None: positional)."""
    names = list(names)
    if not names:
        return None
    if names == list(want):   # the usual order: the same indices, without the search
        return _IN_ORDER.setdefault(len(names), list(range(len(names))))
    missing = [n for n in want if n not in names]
    if missing or len(names) != len(want) or len(set(names)) != len(names):
        raise ProtocolError(f'{what}.name = {names}: needs exactly {list(want)} (any order) '
                            'or no names (positional)')
    return [names.index(n) for n in want]


_IN_ORDER: dict[int, list[int]] = {}


def _field(values: Any, order: list[int] | None, n: int, what: str) -> np.ndarray:
    arr = finite_array(values, n, what)
    return arr if order is None else arr[order]


def _names(n: int) -> tuple[str, ...]:
    """Return the n actuators' names (:func:`robot.actuator_names`, cached)."""
    names = _NAMES.get(n)
    if names is None:
        names = _NAMES[n] = robot.actuator_names(n)
    return names


_NAMES: dict[int, tuple[str, ...]] = {}


def parse_command(msg: Any, n: int = len(ACTUATOR_NAMES), topic: str = 'command'
                  ) -> np.ndarray:
    """
    Return dy (n,) [m] from a command ``JointState``.

    Its names are the n actuators' names, :func:`robot.actuator_names`, in any order, or none:
    positional.

    Raises :class:`BadInput` (NaN / inf / wrong size / wrong names) naming ``topic``.
    """
    order = _order(msg.name, _names(n), topic)
    return _field(msg.position, order, n, f'{topic}.position [m]')


@dataclass(frozen=True)
class JointMeasurement:
    """
    The actuator part of measurement k.

    Its y (n,) [m], velocity (n,) [m/s] (increment applied in the step that led here / dt) and tau
    (n,) [N].
    """

    ns: int
    y: np.ndarray
    velocity: np.ndarray
    tau: np.ndarray


def parse_joint_states(msg: Any, n: int = len(ACTUATOR_NAMES), topic: str = 'joint_states'
                       ) -> JointMeasurement:
    """
    Return the actuator measurement from a plant ``JointState``.

    Position, velocity and effort are each n finite values; names as :func:`parse_command`. Raises
    :class:`BadInput` naming ``topic``.
    """
    order = _order(msg.name, _names(n), topic)
    return JointMeasurement(
        ns_of(msg),
        _field(msg.position, order, n, f'{topic}.position [m]'),
        _field(msg.velocity, order, n, f'{topic}.velocity [m/s]'),
        _field(msg.effort, order, n, f'{topic}.effort [N]'))


# --------------------------------------------------------------------------------------
# PointStamped: tip and reference
# --------------------------------------------------------------------------------------

def point_msg(stamp: Time, x: Sequence[float], frame: str = TASK_FRAME) -> PointStamped:
    """
    Return a task-space point as ``PointStamped``.

    Planar ``[x_lat, x_ax]`` (2,) [m] as (x_lat, 0, x_ax); spatial ``[x, y, z]`` (3,) [m] as it is.
    """
    msg = PointStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    msg.point.x = float(x[0])
    if len(x) == 3:
        msg.point.y = float(x[1])
        msg.point.z = float(x[2])
    else:
        msg.point.z = float(x[1])
    return msg


def parse_point(msg: Any, topic: str, m: int = 2, frame: str | None = None) -> np.ndarray:
    """
    Return the task coordinates of a task ``PointStamped``.

    With m = 2 (planar), ``[x_lat, x_ax]`` = (x, z) [m], its y checked finite and dropped (as
    ``robot.from_xyz``); with m = 3 (spatial), ``[x, y, z]`` [m]. :class:`BadInput` naming
    ``topic`` when not finite; ``frame`` given (not empty) and its ``frame_id`` another:
    ``gates.Implausible`` (gate ``frame``: refused and counted as a stranger's point, its step not
    marked bad).
    """
    if frame and msg.header.frame_id != frame:
        raise Implausible('frame', f'{topic} in frame {str(msg.header.frame_id)[:40]!r}, not '
                          f'the task frame {frame!r} (task_frame)')
    p = msg.point
    vals = np.array([p.x, p.y, p.z] if m == 3 else [p.x, p.z], dtype=float)
    if not (math.isfinite(p.x) and math.isfinite(p.y) and math.isfinite(p.z)):
        raise ProtocolError(f'{topic}.point = ({p.x}, {p.y}, {p.z}): non-finite value')
    return vals


# --------------------------------------------------------------------------------------
# Path: backbone shape and reference path
# --------------------------------------------------------------------------------------

def path_msg(stamp: Time, points: np.ndarray, frame: str) -> Path:
    """Return a ``nav_msgs/Path`` through ``points`` (N, 3) [m] (orientation identity)."""
    msg = Path()
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    fill_path(msg, stamp, points)
    return msg


def fill_path(msg: Path, stamp: Time, points: np.ndarray) -> Path:
    """
    Update ``msg`` in place (re-using its poses when the count matches).

    Every pose at ``points`` (N, 3) [m], every stamp ``stamp``. Returns ``msg``.
    """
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


def task_points_3d(points: np.ndarray, task_space: str = robot.PLANAR) -> np.ndarray:
    """
    Return task points (N, m) as (N, 3), as the topics draw them.

    Planar [x_lat, x_ax] -> [x, 0, z]; spatial (N, 3) as they are.
    """
    if task_space == robot.SPATIAL:
        return np.asarray(points, dtype=float).reshape(-1, 3).copy()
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
    """Return a matrix (rows, cols) as a row-major ``Float64MultiArray`` with labelled dims."""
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
    """
    Return the matrix of a ``Float64MultiArray`` with the wanted ``shape``.

    Raises :class:`BadInput` naming ``topic`` when the layout, size or values are wrong.
    """
    dims = list(msg.layout.dim)
    if len(dims) == 2 and (int(dims[0].size), int(dims[1].size)) != tuple(shape):
        raise ProtocolError(f'{topic}: layout {dims[0].size}x{dims[1].size}, needs '
                            f'{shape[0]}x{shape[1]}')
    arr = finite_array(msg.data, shape[0] * shape[1], f'{topic}.data')
    return arr.reshape(shape)


# --------------------------------------------------------------------------------------
# statuses
# --------------------------------------------------------------------------------------

_new_key_value = KeyValue.__new__
_KEY_VALUE_CHECK = KeyValue()._check_fields   # ROS_PYTHON_CHECK_FIELDS, as the class has it


def _key_value(key: str, text: str) -> KeyValue:
    """
    Return ``KeyValue(key=key, value=text)``, built without the generated constructor.

    It skips the constructor's keyword and setter work (a tenth of its time; a status has some 30
    of them): the same message.
    """
    kv = _new_key_value(KeyValue)
    kv._check_fields = _KEY_VALUE_CHECK
    kv._key = key
    kv._value = text
    return kv


def diagnostic_msg(stamp: Time, name: str, level: bytes | int, message: str,
                   values: Mapping[str, Any]) -> DiagnosticArray:
    """Return a ``DiagnosticArray`` with one status ``name`` and the encoded key/values."""
    st = DiagnosticStatus()
    st.level = bytes([level]) if isinstance(level, int) else level
    st.name = name
    st.message = message
    st.hardware_id = HARDWARE_ID
    st.values = [_key_value(k, encode_value(v)) for k, v in values.items()]
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [st]
    return msg


def controller_level(code: StepCode, jacobian_stale: bool = False) -> bytes:
    """:func:`wire.controller_level` as the message field takes it (one byte)."""
    return bytes([wire.controller_level(code, jacobian_stale)])


def estimator_level(code: EstimatorCode) -> bytes:
    """:func:`wire.estimator_level` as the message field takes it (one byte)."""
    return bytes([wire.estimator_level(code)])


class ControllerStatus(wire.ControllerStatus):
    """:class:`wire.ControllerStatus` with :meth:`to_msg` (the live ``controller/status``)."""

    def to_msg(self, stamp: Time, m: int = len(TASK_NAMES), n: int = len(ACTUATOR_NAMES)
               ) -> DiagnosticArray:
        """
        Return the status message.

        ``m`` task coordinates, ``n`` actuators: the sizes of its placeholders.
        """
        return diagnostic_msg(stamp, CONTROLLER_STATUS_NAME, self.wire_level, self.reason,
                              self.values(m, n))


def parse_controller_status(msg: Any, m: int = len(TASK_NAMES), n: int = len(ACTUATOR_NAMES),
                            topic: str = 'controller/status') -> ParsedControllerStatus:
    """
    Read a ``controller/status`` (:func:`wire.parse_controller_values`).

    Raises :class:`ProtocolError` naming ``topic`` when a key is missing or malformed.
    """
    vals = status_values(msg, CONTROLLER_STATUS_NAME)
    return wire.parse_controller_values(vals, ns=ns_of(msg),
                                        level=wire.level_int(msg.status[0].level),
                                        m=m, n=n, topic=topic)


def track_start_of(msg: Any, topic: str = 'status') -> int | None:
    """
    Return the ``track_start`` key of a ``controller/status`` or ``jacobian_estimator/status``.

    None when absent (not known yet); :class:`ProtocolError` when malformed.
    """
    return wire.optional_step(status_values(msg), 'track_start', topic)


def estimator_status_msg(stamp: Time, step: int, code: EstimatorCode, reason: str,
                         revision: int, J: np.ndarray | None, K: np.ndarray | None,
                         norm_v: float, m: int = len(TASK_NAMES),
                         n: int = len(ACTUATOR_NAMES), track_start: int | None = None,
                         delay: int | None = None, rejected: str = '',
                         rejected_last: str = '', run_id: str = '', instance: str = '',
                         intruders: str = '') -> DiagnosticArray:
    """
    Return the ``jacobian_estimator/status`` of one step (:class:`wire.EstimatorStatus`).

    J (m, n) and K (n, n) exact (NaN when there is no J yet), ``norm_v`` = ||W dy|| of the pair
    used (0 when none); ``rejected``/``rejected_last`` the gate counts (wire.py).
    """
    st = wire.EstimatorStatus(step, code, reason, revision, J, K, norm_v,
                              track_start=track_start, delay=delay, rejected=rejected,
                              rejected_last=rejected_last, run_id=run_id,
                              instance=instance, intruders=intruders)
    return diagnostic_msg(stamp, ESTIMATOR_STATUS_NAME, st.wire_level, reason,
                          st.values(m, n))


def parse_estimator_status(msg: Any, m: int = len(TASK_NAMES), n: int = len(ACTUATOR_NAMES),
                           topic: str = 'jacobian_estimator/status') -> ParsedEstimatorStatus:
    """Read a ``jacobian_estimator/status`` (:func:`wire.parse_estimator_values`)."""
    vals = status_values(msg, ESTIMATOR_STATUS_NAME)
    return wire.parse_estimator_values(vals, ns=ns_of(msg), m=m, n=n, topic=topic)
