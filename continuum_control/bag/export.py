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
The RunLog exporter: the in-process loop's result written as the recorder writes a run.

:func:`write_run_bag` writes a :class:`~continuum_control.core.loop.RunLog` into a rosbag2
bag through the recorder's writer (:class:`.writer.BagSink`: MCAP storage, metadata version
9, the offered QoS of :func:`.qos.table_qos_dict`, the run configuration of
:func:`.runconfig.config_yaml`) with the package's ROS-free CDR encoder (:mod:`.encode`:
:func:`~.encode.encode_fixed` for the per-step topics, :func:`~.encode.encode_diagnostics`
for the statuses, :func:`.types.serialize` for the one-off messages; the same bytes as
rclpy's, tests check). :func:`run_statuses` gives the statuses a RunLog stands for, as the
live nodes would say them (:mod:`continuum_control.wire`). ``analysis.runs.load_run``
reads such a bag back to the same arrays and score.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, TYPE_CHECKING

import numpy as np

from .encode import encode_diagnostics, encode_fixed
from .msgtypes import serialize, typestore
from .qos import table_qos_dict
from .runconfig import config_yaml
from .writer import BagSink
from .. import topics as topic_table
from .. import wire
from ..core import robot
from ..core.status import EstimatorCode, Phase, StepCode

if TYPE_CHECKING:   # annotations only (the loop is not needed to write its log)
    from ..core.loop import RunLog
    from ..core.params import Config

TRACK = int(Phase.TRACK)
_NS = 1_000_000_000


def point_keys(cfg: Config) -> tuple[str, ...]:
    """
    Return the ``geometry_msgs/Point`` fields that hold a task point of ``cfg``.

    Planar ``(x, z)`` (the tip is published as ``(x_lat, 0, x_ax)``), spatial ``(x, y, z)``
    (docs/METHOD.md section 9).
    """
    return ('x', 'y', 'z') if cfg.spatial else ('x', 'z')


def _code_name(enum, code: int) -> str:
    try:
        return enum(int(code)).name.lower()
    except ValueError:
        return str(int(code))


def run_statuses(log: RunLog) -> Iterator[tuple[wire.EstimatorStatus, wire.ControllerStatus]]:
    """
    Yield the statuses a RunLog stands for, row by row, as the live nodes would say them.

    They are said as in :mod:`continuum_control.wire`: the estimator's (code, revision, the J and K
    of the row, ``track_start`` and the delay echoed from the first tracking step) and the
    controller's (code, phase, times, dy, dx_cmd, tau_pred, J, K, the measurement of the row as
    ``x_used`` / ``tau_used``; J0, K0 and the probe report on the step the probe completed;
    ``track_start`` from that step). What the log does not hold is written as the live node writes
    "none": ``norm_v`` and the times NaN, ``iterations`` and ``late_cycles`` 0,
    ``jacobian_age_steps`` 0 where a J was used, else -1. The reason is the code's name.
    """
    cfg, N = log.cfg, len(log)
    n_act, m = cfg.n_act, cfg.m
    tracked = bool(np.any(log.phase == TRACK))
    track_start = int(log.probe_steps) if tracked else None
    meta = log.meta or {}
    probed = cfg['jacobian_init'] == 'probe' and meta.get('J0') is not None
    delay = meta.get('delay')
    if delay is None:
        delay = max(0, int(cfg['measurement_delay']))
    Jf = np.asarray(log.J, float).reshape(N, m, n_act)
    Kf = np.asarray(log.K, float).reshape(N, n_act, n_act)
    j_ok = np.isfinite(Jf.reshape(N, -1)).all(axis=1)
    ec_all = np.asarray(log.est_code, dtype=np.int64)
    revision = np.cumsum(np.isin(ec_all, [EstimatorCode.UPDATED, EstimatorCode.INITIALISED]))
    tau_pred = getattr(log, 'tau_pred', None)
    step_time = getattr(log, 'step_time', None)
    x_all = np.asarray(log.x, float).reshape(N, m)
    tau_all = np.asarray(log.tau, float).reshape(N, n_act)
    nan = float('nan')
    for i in range(N):
        k, ec, code = int(log.k[i]), int(ec_all[i]), int(log.qp_code[i])
        known = track_start is not None and k >= track_start
        est = wire.EstimatorStatus(k, ec, _code_name(EstimatorCode, ec), int(revision[i]),
                                   Jf[i], Kf[i], nan,
                                   track_start=track_start if known else None,
                                   delay=int(delay) if known else None)
        p = int(log.phase[i])
        st = wire.ControllerStatus(
            k, code, _code_name(StepCode, code),
            Phase(p).text if p in Phase._value2member_map_ else wire.PHASE_TRACK,
            log.dy[i], dx_cmd=log.dx_cmd[i],
            tau_pred=None if tau_pred is None else tau_pred[i], J=Jf[i], K=Kf[i],
            solve_time=float(log.qp_time[i]),
            wall_time=nan if step_time is None else float(step_time[i]),
            jacobian_age_steps=0 if j_ok[i] else -1,
            track_start=track_start if track_start is not None and k >= track_start - 1
            else None)
        if np.isfinite(x_all[i]).all() and np.isfinite(tau_all[i]).all():
            st.x_used, st.tau_used = x_all[i], tau_all[i]   # the measurement of the row
        if probed and track_start is not None and k == track_start - 1:
            st.J0, st.K0 = meta['J0'], meta.get('K0')
            st.delay = int(delay)
            st.sigma_x, st.sigma_tau, st.deadband = (
                meta.get(key) for key in ('sigma_x', 'sigma_tau', 'deadband'))
        yield est, st


def encode_status(stamp_ns: int, st: wire.ControllerStatus | wire.EstimatorStatus,
                  m: int | None = None, n: int | None = None) -> bytes:
    """
    Return the CDR bytes of the ``DiagnosticArray`` of one status (stamp [ns]).

    The message has the same name, level, message, keys and texts as the live node's. ``m`` x
    ``n``: the task and actuator dimensions (default: the planar robot's 2 x 3).
    """
    name = (wire.CONTROLLER_STATUS_NAME if isinstance(st, wire.ControllerStatus)
            else wire.ESTIMATOR_STATUS_NAME)
    dims = {} if m is None and n is None else {
        'm': len(robot.PLANAR_TASK_NAMES) if m is None else int(m),
        'n': len(robot.PLANAR_ACTUATOR_NAMES) if n is None else int(n)}
    return encode_diagnostics(stamp_ns, [(st.wire_level, name, st.reason,
                                         wire.HARDWARE_ID, st.texts(**dims))])


def _new_rows(flat: np.ndarray) -> np.ndarray:
    """
    Return (N,) bool: the rows whose matrix (N, r*c) is new.

    A matrix is new when it is finite and differs from the row before, or comes back after NaN rows
    (the latched ``jacobian`` / ``stiffness`` are published then).
    """
    ok = np.isfinite(flat).all(axis=1)
    if not len(flat):
        return ok
    new = ok & np.concatenate([[True], np.any(flat[1:] != flat[:-1], axis=1)])
    new[1:] |= ok[1:] & ~ok[:-1]
    return new


def _columns(log: RunLog, s0: int, s1: int, sec: np.ndarray, nsec: np.ndarray
             ) -> dict[str, dict[str, np.ndarray]]:
    """Return the per-step topics of rows s0..s1-1 as ``encode_fixed`` columns."""
    N, n_act = len(log), log.cfg.n_act
    st = {'header.stamp.sec': sec[s0:s1], 'header.stamp.nanosec': nsec[s0:s1]}
    prev_dy = np.asarray(log.dy[max(s0 - 1, 0):s1 - 1], float)
    dt = 1.0 / float(log.cfg['rate'])
    vel = np.nan_to_num(np.vstack([np.zeros((1, n_act))] * (s0 == 0) + [prev_dy]) / dt)
    x, xt, xd = (np.asarray(a[s0:s1], float) for a in (log.x, log.x_true, log.x_d))
    keys = point_keys(log.cfg)

    def point(a: np.ndarray) -> dict:
        return {**st, **{f'point.{c}': a[:, i] for i, c in enumerate(keys)}}
    cols = {
        '/clock': {'clock.sec': sec[s0:s1], 'clock.nanosec': nsec[s0:s1]},
        'joint_states': {**st, 'position': log.y[s0:s1], 'velocity': vel,
                         'effort': log.tau[s0:s1]},
        'tip': point(x),
        'ground_truth/tip': point(xt),
        'backbone_load': {'data': log.t_bb[s0:s1]},
        'reference': point(xd),
        'command': {**st, 'position': log.dy[s0:s1]},
        'jacobian': {'data': np.nan_to_num(np.asarray(log.J, float).reshape(N, -1)[s0:s1])},
        'stiffness': {'data': np.nan_to_num(np.asarray(log.K, float).reshape(N, -1)[s0:s1])},
    }
    tau_true = getattr(log, 'tau_true', None)
    if tau_true is not None:
        cols['ground_truth/joint_states'] = {**st, 'position': log.y[s0:s1], 'velocity': vel,
                                             'effort': np.asarray(tau_true[s0:s1], float)}
    if log.backbone is not None:
        bb = np.asarray(log.backbone[s0:s1], float)
        cols['backbone_shape'] = {
            **st, 'poses[].header.stamp.sec': sec[s0:s1],
            'poses[].header.stamp.nanosec': nsec[s0:s1], 'poses[].pose.position.x': bb[:, :, 0],
            'poses[].pose.position.y': bb[:, :, 1], 'poses[].pose.position.z': bb[:, :, 2]}
    return cols


#: the measurement topics of a row, in the order the plant publishes them
_MEASURED = ('/clock', 'joint_states', 'ground_truth/joint_states', 'tip', 'ground_truth/tip',
             'backbone_load', 'backbone_shape')


class _Messages:
    """
    Typestore messages of the recorder's types.

    They are the exporter's templates and one-offs, serialized by :func:`.types.serialize`, the
    encoder :func:`.encode.encode_fixed` uses.
    """

    def __init__(self, store):
        self.T = store.types

    def header(self, ns: int, frame: str):
        T = self.T
        return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
            sec=int(ns // _NS), nanosec=int(ns % _NS)), frame_id=frame)

    def point(self, ns: int, v, frame: str = 'task'):
        """Return a task point: 2 values (planar: ``(x_lat, 0, x_ax)``) or 3 (spatial)."""
        T = self.T
        p = (float(v[0]), 0.0, float(v[1])) if len(v) == 2 else tuple(float(c) for c in v)
        return T['geometry_msgs/msg/PointStamped'](
            header=self.header(ns, frame),
            point=T['geometry_msgs/msg/Point'](x=p[0], y=p[1], z=p[2]))

    def path(self, ns: int, xyz: np.ndarray, frame: str):
        T = self.T
        Point, Pose = T['geometry_msgs/msg/Point'], T['geometry_msgs/msg/Pose']
        Quat, PoseStamped = T['geometry_msgs/msg/Quaternion'], T['geometry_msgs/msg/PoseStamped']
        h = self.header(ns, frame)
        return T['nav_msgs/msg/Path'](header=h, poses=[
            PoseStamped(header=h, pose=Pose(position=Point(x=float(p[0]), y=float(p[1]),
                                                           z=float(p[2])),
                                            orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))
            for p in xyz])

    def matrix(self, a: np.ndarray, rows_label: str, cols_label: str):
        T = self.T
        Dim = T['std_msgs/msg/MultiArrayDimension']
        r, c = a.shape
        return T['std_msgs/msg/Float64MultiArray'](
            layout=T['std_msgs/msg/MultiArrayLayout'](
                dim=[Dim(label=rows_label, size=r, stride=r * c),
                     Dim(label=cols_label, size=c, stride=c)], data_offset=0),
            data=np.ascontiguousarray(a, dtype=np.float64).ravel())

    def templates(self, n_act: int, m_bb: int, task: tuple[str, ...] = robot.PLANAR_TASK_NAMES
                  ) -> dict:
        """
        Return one message per per-step topic, the shape ``encode_fixed`` fills in.

        The messages have ``n_act`` joints named as ``robot.actuator_names``, the task coordinates
        named by ``task`` and ``m_bb`` backbone points.
        """
        T = self.T
        JointState = T['sensor_msgs/msg/JointState']
        names, zeros = list(robot.actuator_names(n_act)), np.zeros(n_act)
        acts = ','.join(names)
        m, origin = len(task), (0.0,) * len(task)

        def joints(vel_eff: np.ndarray):
            return JointState(header=self.header(0, ''), name=names, position=zeros,
                              velocity=vel_eff, effort=vel_eff)
        return {
            '/clock': T['rosgraph_msgs/msg/Clock'](
                clock=T['builtin_interfaces/msg/Time'](sec=0, nanosec=0)),
            'joint_states': joints(zeros), 'ground_truth/joint_states': joints(zeros),
            'tip': self.point(0, origin), 'ground_truth/tip': self.point(0, origin),
            'reference': self.point(0, origin),
            'backbone_load': T['std_msgs/msg/Float64'](data=0.0),
            'backbone_shape': self.path(0, np.zeros((m_bb, 3)), 'base'),
            'command': joints(np.zeros(0)),
            'jacobian': self.matrix(np.zeros((m, n_act)), ','.join(task), acts),
            'stiffness': self.matrix(np.zeros((n_act, n_act)), acts, acts),
        }


def _topics_of(log: RunLog, topics: Iterable[str] | None) -> list:
    """Return the table topics to write: ``topics`` (default all) less those the log lacks."""
    want = {t.name for t in topic_table.TOPICS} if topics is None else set(topics)
    lacks = {'backbone_shape': log.backbone is None,
             'ground_truth/joint_states': getattr(log, 'tau_true', None) is None}
    return [t for t in topic_table.TOPICS if t.name in want and not lacks.get(t.name)]


def write_run_bag(path: str | Path, log: RunLog, *, meta: Mapping[str, Any] | None = None,
                  log_time_ns: np.ndarray | None = None, topics: Iterable[str] | None = None,
                  namespace: str = '', compression: str = 'zstd') -> Path:
    """
    Write a RunLog as a rosbag2 MCAP directory with the recorder's topics and types.

    It writes through the recorder's :class:`.writer.BagSink`.

    Per row k (stamp ``round(k * 1e9 / rate)`` ns): ``/clock``, ``joint_states``, ``tip``,
    ``ground_truth/tip``, ``ground_truth/joint_states`` (when the log has ``tau_true``),
    ``backbone_load``, ``backbone_shape`` (when the log has a backbone: on the rows where it is
    finite, as the plant publishes it every ``shape_period`` steps), ``reference`` (tracking rows),
    ``command``, ``controller/status``, ``jacobian_estimator/status``, ``jacobian`` / ``stiffness``
    (when they change); once at the start: ``run_config`` and ``reference_path``. ``log_time_ns``
    (N,) sets the recording times (default: the stamps); ``topics`` restricts to some table names;
    ``namespace`` prefixes the relative names; ``compression``: the MCAP chunks' (the recorder's
    default, zstd; ``lz4``, ``none``). The statuses are :func:`run_statuses` encoded as the live
    nodes encode them (:mod:`continuum_control.wire`: the same keys, texts and levels; floats and
    arrays exact, ``nan`` where the log has none). Returns the bag directory.
    """
    store = typestore()
    msgs = _Messages(store)
    cfg = log.cfg
    N, m, n_act = len(log), cfg.m, cfg.n_act
    stamps = wire.steps_ns(log.k, float(cfg['rate']))
    lt = stamps if log_time_ns is None else np.asarray(log_time_ns, dtype=np.int64)
    out = Path(path)
    sec, nsec = stamps // _NS, stamps % _NS
    j_new = _new_rows(np.asarray(log.J, float).reshape(N, -1))
    k_new = _new_rows(np.asarray(log.K, float).reshape(N, -1))
    statuses = run_statuses(log)
    # a shape only on the rows that have one (the plant publishes it every shape_period)
    bb_ok = (np.ones(N, dtype=bool) if log.backbone is None else
             np.isfinite(np.asarray(log.backbone, float).reshape(N, -1)).all(axis=1))
    templates = msgs.templates(cfg.n_act, 0 if log.backbone is None else log.backbone.shape[1],
                               cfg.task_names)

    # the recorder's writer; no flush by the clock (one commit at the end: an export is
    # not a recording to survive a kill, and it is not synced to disk)
    with BagSink(out, compression=compression, fsync=False, clock=lambda: 0.0) as sink:
        conns: dict[str, tuple[str, str]] = {}     # table name -> (bag topic, type)
        for t in _topics_of(log, topics):
            full = t.name if t.name.startswith('/') else f'{namespace}/{t.name}'
            sink.add_topic(full, t.type, [table_qos_dict(t.qos)])
            conns[t.name] = (full, t.type)

        def put(name: str, ns: int, data) -> None:
            c = conns.get(name)
            if c is not None:
                if not isinstance(data, (bytes, bytearray, memoryview)):
                    data = serialize(store, data, c[1])
                sink.write(c[0], data, int(ns), int(ns))

        t0 = int(lt[0]) if N else 0
        run_meta = {'name': out.name, 'source': 'write_run_bag', 'rows': N,
                    'reason': getattr(log, 'reason', ''), **dict(meta or {})}
        put('run_config', t0, msgs.T['std_msgs/msg/String'](data=config_yaml(cfg, run_meta)))
        poly = log.path.polyline
        put('reference_path', t0, msgs.path(0, robot.to_xyz(poly, cfg['task_space']), 'task'))

        def enc(name: str, cols: dict, n: int) -> list | None:
            if name not in conns:
                return None
            return encode_fixed(store, conns[name][1], templates[name], cols, n)

        CH = 2048
        for s0 in range(0, N, CH):
            s1 = min(N, s0 + CH)
            batch = {name: enc(name, c, s1 - s0)
                     for name, c in _columns(log, s0, s1, sec, nsec).items()}

            def put_row(name: str, j: int, at: int) -> None:
                b = batch.get(name)
                if b is not None:
                    put(name, at, b[j])

            for i in range(s0, s1):
                j, ns, at = i - s0, int(stamps[i]), int(lt[i])
                for name in _MEASURED:
                    if name != 'backbone_shape' or bb_ok[i]:
                        put_row(name, j, at)
                if np.isfinite(np.asarray(log.x_d[i], float)).all():
                    put_row('reference', j, at)
                # estimator (lockstep step 3), then controller (step 4)
                est_st, ctrl_st = next(statuses)
                if 'jacobian_estimator/status' in conns:
                    put('jacobian_estimator/status', at, encode_status(ns, est_st, m, n_act))
                if j_new[i]:
                    put_row('jacobian', j, at)
                if k_new[i]:
                    put_row('stiffness', j, at)
                put_row('command', j, at)
                if 'controller/status' in conns:
                    put('controller/status', at, encode_status(ns, ctrl_st, m, n_act))
    return out
