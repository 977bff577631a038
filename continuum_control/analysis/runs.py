"""A recorded run as the in-process loop sees it: bag -> RunLog + config + score.

:func:`load_run` reads a bag (:mod:`.bagio`), takes the run's parameters from its
``run_config`` message (validated with ``core.params.validate``), aligns every per-step
topic on the measurement stamp ``t_k`` (not on arrival) and builds a
:class:`continuum_control.core.loop.RunLog`, the same structure ``run_closed_loop``
returns, so figures and scores work on both. The score is ``core.scoring.score_log`` of
that RunLog: computed from the bag alone.

Row alignment. Rows are the stamps the controller answered (``controller/status``; a
stamp answered twice counts once, the last answer wins); without controller status, the
measurement stamps (``joint_states`` / ``tip``). Every other series is looked up by
stamp; a row a topic has no message for is NaN (codes: -1).

Phase codes in ``RunLog.phase``: 0 probe, 1 track (``RunLog.tracking``), 2 done (path
finished, the controller holds), 3 held before tracking (no reference yet). The status
``phase`` text decides; without it, the StepCode does.

:func:`write_run_bag` does the reverse: it writes a RunLog into a bag with the recorder's
topics and types (used by the benchmark, the tests and anyone exporting an in-process
run for replay).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from .. import topics as topic_table
from ..core import params as params_mod
from ..core.loop import PROBE, TRACK, RunLog
from ..core.params import ACTUATOR_NAMES, Config
from ..core.paths import PathError, ReferencePath, path_for
from ..core.probe import probe_step_count
from ..core.scoring import Score, score_log
from ..core.status import EstimatorCode, StepCode
from . import bagio
from ..bag.runconfig import config_yaml, parse_run_config  # noqa: F401 - re-exported

DONE, HOLD = 2, 3
PHASES = {'probe': PROBE, 'track': TRACK, 'done': DONE, 'hold': HOLD}
PHASE_NAMES = {v: k for k, v in PHASES.items()}
_NS = 1_000_000_000
RUN_FIELDS = {'backbone_shape': ['header.*', 'poses[].pose.position.*'],
              'reference_path': ['header.*', 'poses[].pose.position.*']}
"""Numeric fields a run needs of the Path topics (orientations and per-pose stamps are
not decoded: they would double the memory of a long run)."""


class RunError(Exception):
    """A bag that holds no run (no measurement at all); the message is one line."""


@dataclass
class Run:
    """One run, from a bag or from the in-process loop.

    name: label for tables (the bag directory name); log: the RunLog (SI units);
    score: ``core.scoring`` of its tracking rows; source: the bag path (None in-process);
    missing: topic-table names the bag lacks; notes: what was degraded and why;
    meta: run metadata from ``run_config`` (everything that is not a parameter);
    stamps: (N,) int64 [ns] row stamps; recorded_path: (M, 2) reference polyline from the
    ``reference_path`` topic [m] (None if not recorded); info: the :class:`bagio.Bag`
    (types, counts, warnings, truncated; :func:`load_run` empties its ``topics``).
    """

    name: str
    log: RunLog
    score: Score
    source: Path | None = None
    missing: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    stamps: np.ndarray | None = None
    recorded_path: np.ndarray | None = None
    info: bagio.Bag | None = None

    @property
    def cfg(self) -> Config:
        return self.log.cfg

    @property
    def path(self) -> ReferencePath:
        return self.log.path


# --------------------------------------------------------------------------------------
# alignment
# --------------------------------------------------------------------------------------

def _index_by_stamp(stamps: np.ndarray | None, rows: np.ndarray) -> np.ndarray:
    """For each row stamp, the index of the last message with that stamp (-1: none)."""
    if stamps is None or len(stamps) == 0:
        return np.full(len(rows), -1, dtype=np.int64)
    order = np.argsort(stamps, kind='stable')
    s = stamps[order]
    i = np.searchsorted(s, rows, side='right') - 1
    ok = (i >= 0) & (s[np.clip(i, 0, None)] == rows)
    out = np.full(len(rows), -1, dtype=np.int64)
    out[ok] = order[i[ok]]
    return out


def _take(values: np.ndarray, idx: np.ndarray, fill=np.nan) -> np.ndarray:
    """values[idx] with ``fill`` where idx < 0 (float output unless fill is an int)."""
    values = np.asarray(values)
    shape = (len(idx),) + values.shape[1:]
    dtype = values.dtype if (isinstance(fill, (int, np.integer)) or values.dtype == object) \
        else np.result_type(values.dtype, np.float64)
    out = np.full(shape, fill, dtype=dtype)
    ok = idx >= 0
    if ok.any():
        out[ok] = values[idx[ok]]
    return out


def _fit(a: np.ndarray, width: int) -> np.ndarray:
    """(N, width) float: a (N, w) array cut or NaN-padded to ``width`` columns."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.shape[1] == width:
        return a
    out = np.full((a.shape[0], width), np.nan)
    w = min(width, a.shape[1])
    out[:, :w] = a[:, :w]
    return out


# --------------------------------------------------------------------------------------
# bag -> RunLog
# --------------------------------------------------------------------------------------

def _recorded_path(bag: bagio.Bag) -> np.ndarray | None:
    s = bag.get('reference_path')
    if s is None or len(s) == 0 or 'poses[].pose.position.x' not in s.fields:
        return None
    xyz = s.vec('poses[].pose.position')[-1]
    pts = xyz[:, [0, 2]]
    pts = pts[np.isfinite(pts).all(axis=1)]
    return pts if len(pts) else None


def _path_from_polyline(poly: np.ndarray, spacing: float) -> ReferencePath:
    """A ReferencePath for a recorded outline (no run_config): corners where the heading
    turns by more than 10 degrees."""
    closed = poly if np.allclose(poly[0], poly[-1]) else np.vstack([poly, poly[:1]])
    d = np.diff(closed, axis=0)
    seg = np.linalg.norm(d, axis=1)
    d = d[seg > 0]
    closed = np.vstack([closed[:1], closed[1:][seg > 0]])
    h = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(np.angle(np.exp(1j * (h - np.roll(h, 1)))))
    vertices = closed[:-1][turn > np.deg2rad(10.0)] if len(d) < 64 else np.zeros((0, 2))
    size = float(np.max(np.linalg.norm(closed, axis=1)))
    return ReferencePath('recorded', size, spacing, closed[:-1].copy(), closed, vertices)


def load_run(path: str | Path, name: str | None = None, *, warn: bool = True) -> Run:
    """A bag as a :class:`Run` (RunLog, config, score); see the module docstring.

    Raises :class:`bagio.BagError` (not a bag) or :class:`RunError` (no measurement).
    """
    wanted = [t.name for t in topic_table.TOPICS]
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bagio.BagWarning)
        bag = bagio.load(path, topics=wanted, fields=RUN_FIELDS, warn=False)
    run = run_from_bag(bag, name=name)
    bag.topics = {}  # the RunLog holds what a run needs: release the decoded topics
    if warn:
        for msg in run.notes:
            warnings.warn(f'{run.name}: {msg}', bagio.BagWarning, stacklevel=2)
    return run


def _status_codes(series: bagio.TopicSeries | None, idx: np.ndarray, key: str = 'code'
                  ) -> np.ndarray:
    if series is None:
        return np.full(len(idx), -1, dtype=np.int16)
    v = series.value_float(key)
    if v is None:
        return np.full(len(idx), -1, dtype=np.int16)
    v = np.where(np.isfinite(v), v, -1)
    return _take(v.astype(np.int16), idx, fill=-1).astype(np.int16)


def run_from_bag(bag: bagio.Bag, name: str | None = None) -> Run:
    """Build a :class:`Run` from a loaded :class:`bagio.Bag` (see :func:`load_run`)."""
    notes = list(bag.warnings)
    name = name or (bag.path.name if bag.path.is_dir() else bag.path.stem)
    missing = bag.missing()
    if missing:
        notes.append('missing topics: ' + ', '.join(missing))

    rc = bag.get('run_config')
    text = rc.text('data', 0) if rc is not None and len(rc) else None
    cfg, meta, cfg_notes = parse_run_config(text)
    notes.extend(cfg_notes)
    rate = float(cfg['rate'])
    n_act, m = cfg.n_act, 2

    ctrl = bag.get('controller/status')
    est = bag.get('jacobian_estimator/status')
    js = bag.get('joint_states')
    tip = bag.get('tip')

    # --- rows: the answered stamps
    if ctrl is not None and len(ctrl):
        rows = np.unique(ctrl.stamp)
    else:
        cands = [s.stamp for s in (js, tip) if s is not None and len(s)]
        if not cands:
            raise RunError(f'{bag.path}: no controller/status, joint_states or tip message: '
                           'nothing to analyse')
        rows = np.unique(np.concatenate(cands))
        notes.append('no controller/status: rows are the measurement stamps, codes unknown')
    N = len(rows)

    def idx_of(s: bagio.TopicSeries | None) -> np.ndarray:
        return _index_by_stamp(None if s is None else s.stamp, rows)

    def point(s: bagio.TopicSeries | None) -> np.ndarray:
        if s is None or len(s) == 0:
            return np.full((N, m), np.nan)
        return _take(s.vec('point', ('x', 'z')), idx_of(s))

    x = point(tip)
    x_true = point(bag.get('ground_truth/tip'))
    ref = bag.get('reference')
    x_d = point(ref)

    if js is not None and len(js):
        ij = idx_of(js)
        y = _take(_fit(js.column('position'), n_act), ij)
        tau = _take(_fit(js.column('effort'), n_act), ij)
        if 'name' in js.strings:
            names = js.text('name', 0)
            if names and tuple(names) != tuple(ACTUATOR_NAMES)[:len(names)]:
                notes.append(f'joint_states names {names} differ from {ACTUATOR_NAMES}')
    else:
        y = np.full((N, n_act), np.nan)
        tau = np.full((N, n_act), np.nan)
    gjs = bag.get('ground_truth/joint_states')
    tau_true = None     # no ground_truth/joint_states (a real robot, an older bag): None
    if gjs is not None and len(gjs):
        tau_true = _take(_fit(gjs.column('effort'), n_act), idx_of(gjs))
    bl = bag.get('backbone_load')
    if bl is not None and len(bl) and bl.stamp is None:
        # Float64 has no header: the plant publishes it with the measurement, so pair it
        # with the joint_states of the same step by recording order.
        t_bb = np.full(N, np.nan)
        if js is not None and len(js) == len(bl):
            t_bb = _take(np.asarray(bl.column('data'), float), idx_of(js))
        else:
            lt = js.log_time if js is not None and len(js) else None
            if lt is not None:
                j = np.searchsorted(bl.log_time, lt[np.clip(idx_of(js), 0, None)], 'left')
                ok = (idx_of(js) >= 0) & (j < len(bl))
                t_bb[ok] = np.asarray(bl.column('data'), float)[j[ok]]
            notes.append('backbone_load count differs from joint_states: paired by '
                         'recording time')
    else:
        t_bb = 0.5 * (tau[:, 1] + tau[:, 2]) if n_act >= 3 else np.full(N, np.nan)
        if bl is None or len(bl) == 0:
            notes.append('no backbone_load: T_bb computed as (tau_l + tau_r) / 2')

    ic = idx_of(ctrl)
    cmd = bag.get('command')
    if cmd is not None and len(cmd):
        dy = _take(_fit(cmd.column('position'), n_act), idx_of(cmd))
    elif ctrl is not None and ctrl.value_text('dy') is not None:
        dy = _take(ctrl.value_vector('dy', n_act), ic)
    else:
        dy = np.full((N, n_act), np.nan)

    def vec(series, key, width):
        if series is None:
            return None
        v = series.value_vector(key, width)
        return None if v is None else _take(v, idx_of(series))

    dx_cmd = vec(ctrl, 'dx_cmd', m)
    dx_cmd = np.full((N, m), np.nan) if dx_cmd is None else dx_cmd
    tau_pred = vec(ctrl, 'tau_pred', n_act)
    tau_pred = np.full((N, n_act), np.nan) if tau_pred is None else tau_pred
    qp_code = _status_codes(ctrl, ic)
    def scalar(series, key):
        v = None if series is None else series.value_float(key)
        return np.full(N, np.nan) if v is None else _take(v, idx_of(series))

    qp_time = scalar(ctrl, 'solve_time')
    step_time = scalar(ctrl, 'wall_time')
    J = vec(ctrl, 'J', m * n_act)
    if J is None or not np.isfinite(J).any():
        J2 = vec(est, 'J', m * n_act)
        if J2 is not None:
            J = J2
            notes.append('J from jacobian_estimator/status (controller/status has none)')
    J = np.full((N, m, n_act), np.nan) if J is None else J.reshape(N, m, n_act)
    K = vec(ctrl, 'K', n_act * n_act)
    if K is None or not np.isfinite(K).any():
        K2 = vec(est, 'K', n_act * n_act)
        K = K2 if K2 is not None else K
    K = np.full((N, n_act, n_act), np.nan) if K is None else K.reshape(N, n_act, n_act)
    est_code = _status_codes(est, idx_of(est))

    # --- steps and phases
    if ctrl is not None and ctrl.value_float('step') is not None:
        kf = _take(ctrl.value_float('step'), ic)
        fallback = np.rint(rows * rate / 1e9)
        k = np.where(np.isfinite(kf), kf, fallback).astype(np.int64)
    else:
        k = np.rint(rows * rate / 1e9).astype(np.int64)
    has_ref = np.isfinite(x_d).all(axis=1)
    phase = np.full(N, -1, dtype=np.int8)
    ptxt = None if ctrl is None else ctrl.value_text('phase')
    if ptxt is not None:
        ptxt = _take(ptxt, ic, fill=None)
        for txt, code in PHASES.items():
            phase[ptxt == txt] = code
        phase[(phase == HOLD) & has_ref] = TRACK
    unset = phase < 0
    if unset.any():
        by_code = np.where(np.isin(qp_code, [StepCode.PROBING, StepCode.PROBE_FAILED]), PROBE,
                           np.where(qp_code == StepCode.DONE, DONE,
                                    np.where(has_ref, TRACK, HOLD)))
        if ctrl is None:  # no statuses at all: the probe is the nominal probe_step_count
            by_code = np.where(k < probe_step_count(cfg), PROBE,
                               np.where(has_ref, TRACK, HOLD))
        phase[unset] = by_code[unset]
    tracking = phase == TRACK
    # the first tracking step, as the controller announced it (older bags: not there)
    track_start = None
    ts = None if ctrl is None else ctrl.value_float('track_start')
    if ts is not None and np.isfinite(ts).any():
        track_start = int(np.nanmax(ts))

    # --- the reference path
    recorded = _recorded_path(bag)
    try:
        path = path_for(cfg)
    except PathError as exc:
        path = None
        notes.append(f'reference path from run_config failed ({exc})')
    if (rc is None or not len(rc) or path is None) and recorded is not None:
        path = _path_from_polyline(recorded, float(cfg['ref_spacing']))
        notes.append('reference path taken from the recorded reference_path topic')
    elif recorded is not None and path is not None:
        dev = float(np.max(path.deviation(recorded))) if len(recorded) else 0.0
        if dev > 1e-6:
            notes.append(f'recorded reference_path is up to {dev * 1e3:.3f} mm off the path '
                         'run_config describes (scored against run_config)')
    if path is None:
        path = path_for(params_mod.validate({}))
    if not np.isfinite(x_d[tracking]).all():
        bad = int(np.sum(~np.isfinite(x_d[tracking]).all(axis=1)))
        notes.append(f'{bad} tracking rows have no reference: not scored')
        tracking_rows = tracking & has_ref
        phase[tracking & ~has_ref] = HOLD
        tracking = tracking_rows
    if not np.isfinite(x[tracking]).all():
        bad = int(np.sum(~np.isfinite(x[tracking]).all(axis=1)))
        notes.append(f'{bad} tracking rows have no tip measurement: not scored')
        phase[tracking & ~np.isfinite(x).all(axis=1)] = HOLD

    # --- backbone
    backbone = None
    bb = bag.get('backbone_shape')
    if bb is not None and len(bb) and 'poses[].pose.position.x' in bb.fields:
        backbone = _take(bb.vec('poses[].pose.position'), idx_of(bb))

    # --- timing: achieved step rate from the recording clock
    wall = 0.0
    step_rate = None
    src = ctrl if ctrl is not None and len(ctrl) else (js if js is not None else tip)
    if src is not None and len(src) > 1:
        wall = float(src.log_time[-1] - src.log_time[0]) / _NS
        uniq = len(np.unique(src.stamp)) if src.stamp is not None else len(src)
        step_rate = (uniq - 1) / wall if wall > 0 else None

    reason = ''
    if ctrl is not None and ctrl.value_text('reason') is not None:
        r = ctrl.value_text('reason')
        r = r[[i for i in range(len(r)) if r[i] is not None]] if len(r) else r
        reason = str(r[-1]) if len(r) else ''

    log = RunLog(cfg=cfg, path=path, t=rows / 1e9, k=k, phase=phase, x=x, x_true=x_true,
                 x_d=x_d, y=y, tau=tau, t_bb=t_bb, dy=dy, dx_cmd=dx_cmd, qp_code=qp_code,
                 qp_time=qp_time, step_time=step_time, tau_pred=tau_pred, J=J, K=K,
                 est_code=est_code, backbone=backbone, tau_true=tau_true,
                 probe_steps=(int(np.sum(phase == PROBE)) if track_start is None
                              else track_start), reason=reason, wall_time=wall,
                 meta={'source': str(bag.path), 'run': meta, 'notes': notes,
                       'step_rate_hz': step_rate})
    score = score_log(log, step_rate)
    return Run(name=name, log=log, score=score, source=bag.path, missing=missing,
               notes=notes, meta=meta, stamps=rows, recorded_path=recorded, info=bag)


def run_from_log(log: RunLog, name: str = 'in-process', rate: float | None = None) -> Run:
    """An in-process RunLog as a :class:`Run` (``rate``: achieved step rate [Hz]; default:
    steps / wall time when the log has one)."""
    if rate is None and getattr(log, 'wall_time', 0) and len(log) > 1:
        rate = len(log) / float(log.wall_time)
    stamps = np.rint(np.asarray(log.k) * 1e9 / float(log.cfg['rate'])).astype(np.int64)
    return Run(name=name, log=log, score=score_log(log, rate), stamps=stamps)


# --------------------------------------------------------------------------------------
# RunLog -> bag (the recorder's topics)
# --------------------------------------------------------------------------------------

def _level(code: int) -> int:
    if code in (StepCode.SOLVED, StepCode.PROBING, StepCode.DONE):
        return 0
    if code in (StepCode.PROBE_FAILED, StepCode.HELD_BAD_INPUT):
        return 2
    return 1


def _csv(v: Iterable[float]) -> str:
    return ','.join(repr(float(a)) for a in np.ravel(v))


def _code_name(enum, code: int) -> str:
    try:
        return enum(int(code)).name.lower()
    except ValueError:
        return str(int(code))


def write_run_bag(path: str | Path, log: RunLog, *, meta: Mapping[str, Any] | None = None,
                  log_time_ns: np.ndarray | None = None, topics: Iterable[str] | None = None,
                  namespace: str = '') -> Path:
    """Write a RunLog as a rosbag2 MCAP directory with the recorder's topics and types.

    Per row k (stamp ``round(k * 1e9 / rate)`` ns): ``/clock``, ``joint_states``,
    ``tip``, ``ground_truth/tip``, ``ground_truth/joint_states`` (when the log has
    ``tau_true``), ``backbone_load``, ``backbone_shape`` (when the log has a backbone), ``reference`` (tracking rows), ``command``, ``controller/status``,
    ``jacobian_estimator/status``, ``jacobian`` / ``stiffness`` (when they change); once
    at the start: ``run_config`` and ``reference_path``. ``log_time_ns`` (N,) sets the
    recording times (default: the stamps); ``topics`` restricts to some table names;
    ``namespace`` prefixes the relative names. Status values follow
    ``nodes/protocol.py``: every key on every step, floats and arrays as ``repr`` (exact,
    ``nan`` where the log has none); ``track_start`` (``log.probe_steps``) from the
    step the probe completed on, when the run tracked. Returns the bag directory.
    """
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, \
        QosReliability, QosTime
    from rosbags.rosbag2 import StoragePlugin, Writer

    track_start = int(log.probe_steps) if bool(np.any(log.phase == TRACK)) else None
    store = bagio.typestore()
    T = store.types
    Time, Header = T['builtin_interfaces/msg/Time'], T['std_msgs/msg/Header']
    Point, PointStamped = T['geometry_msgs/msg/Point'], T['geometry_msgs/msg/PointStamped']
    Pose, PoseStamped = T['geometry_msgs/msg/Pose'], T['geometry_msgs/msg/PoseStamped']
    Quat = T['geometry_msgs/msg/Quaternion']
    PathMsg, JointState = T['nav_msgs/msg/Path'], T['sensor_msgs/msg/JointState']
    Float64, String = T['std_msgs/msg/Float64'], T['std_msgs/msg/String']
    F64MA = T['std_msgs/msg/Float64MultiArray']
    Layout, Dim = T['std_msgs/msg/MultiArrayLayout'], T['std_msgs/msg/MultiArrayDimension']
    KV = T['diagnostic_msgs/msg/KeyValue']
    DStatus, DArray = T['diagnostic_msgs/msg/DiagnosticStatus'], T['diagnostic_msgs/msg/DiagnosticArray']
    Clock = T['rosgraph_msgs/msg/Clock']

    cfg = log.cfg
    rate = float(cfg['rate'])
    dt = 1.0 / rate
    N = len(log)
    stamps = np.rint(np.asarray(log.k, dtype=np.int64) * 1e9 / rate).astype(np.int64)
    lt = stamps if log_time_ns is None else np.asarray(log_time_ns, dtype=np.int64)
    want = set(t.name for t in topic_table.TOPICS) if topics is None else set(topics)
    zero_t = Time(sec=0, nanosec=0)

    def qos(kind: str) -> list:
        dur = QosDurability.TRANSIENT_LOCAL if kind == topic_table.LATCHED \
            else QosDurability.VOLATILE
        depth = {topic_table.STATE: 100, topic_table.LATCHED: 1, topic_table.CLOCK: 10}[kind]
        return [Qos(QosHistory.KEEP_LAST, depth, QosReliability.RELIABLE, dur, QosTime(0, 0),
                    QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)]

    def tm(ns: int):
        return Time(sec=int(ns // _NS), nanosec=int(ns % _NS))

    def hdr(ns: int, frame: str):
        return Header(stamp=tm(ns), frame_id=frame)

    def pt(ns: int, v: np.ndarray, frame: str = 'task'):
        return PointStamped(header=hdr(ns, frame),
                            point=Point(x=float(v[0]), y=0.0, z=float(v[1])))

    def path_msg(ns: int, xyz: np.ndarray, frame: str):
        h = hdr(ns, frame)
        return PathMsg(header=h, poses=[
            PoseStamped(header=h, pose=Pose(position=Point(x=float(p[0]), y=float(p[1]),
                                                           z=float(p[2])),
                                            orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))
            for p in xyz])

    def matrix(a: np.ndarray, rows_label: str, cols_label: str):
        r, c = a.shape
        return F64MA(layout=Layout(dim=[Dim(label=rows_label, size=r, stride=r * c),
                                        Dim(label=cols_label, size=c, stride=c)],
                                   data_offset=0),
                     data=np.ascontiguousarray(a, dtype=np.float64).ravel())

    def status(ns: int, name: str, level: int, message: str, values: list[tuple[str, str]]):
        return DArray(header=hdr(ns, ''), status=[DStatus(
            level=level, name=name, message=message, hardware_id='continuum_control',
            values=[KV(key=k, value=v) for k, v in values])])

    out = Path(path)
    n_act = cfg.n_act
    names = list(ACTUATOR_NAMES)[:n_act]
    sec, nsec = stamps // _NS, stamps % _NS
    zeros = np.zeros(n_act)
    j_ok = np.isfinite(np.asarray(log.J, float).reshape(N, -1)).all(axis=1)
    k_ok = np.isfinite(np.asarray(log.K, float).reshape(N, -1)).all(axis=1)
    Jf = np.asarray(log.J, float).reshape(N, -1)
    Kf = np.asarray(log.K, float).reshape(N, -1)
    j_new = j_ok & np.concatenate([[True], np.any(Jf[1:] != Jf[:-1], axis=1)]) if N else j_ok
    k_new = k_ok & np.concatenate([[True], np.any(Kf[1:] != Kf[:-1], axis=1)]) if N else k_ok
    # republish a J/K that comes back after NaN rows
    for ok, new in ((j_ok, j_new), (k_ok, k_new)):
        new[1:] |= ok[1:] & ~ok[:-1]
    ec_all = np.asarray(log.est_code, dtype=np.int64)
    revision = np.cumsum(np.isin(ec_all, [EstimatorCode.UPDATED, EstimatorCode.INITIALISED]))
    tau_true = getattr(log, 'tau_true', None)
    tau_pred = getattr(log, 'tau_pred', None)
    step_time = getattr(log, 'step_time', None)
    step_time = np.full(N, np.nan) if step_time is None else np.asarray(step_time, float)
    m_bb = 0 if log.backbone is None else log.backbone.shape[1]
    templates = {
        '/clock': Clock(clock=zero_t),
        'joint_states': JointState(header=hdr(0, ''), name=names, position=zeros,
                                   velocity=zeros, effort=zeros),
        'ground_truth/joint_states': JointState(header=hdr(0, ''), name=names,
                                                position=zeros, velocity=zeros,
                                                effort=zeros),
        'tip': pt(0, (0.0, 0.0)), 'ground_truth/tip': pt(0, (0.0, 0.0)),
        'reference': pt(0, (0.0, 0.0)),
        'backbone_load': Float64(data=0.0),
        'backbone_shape': path_msg(0, np.zeros((m_bb, 3)), 'base'),
        'command': JointState(header=hdr(0, ''), name=names, position=zeros,
                              velocity=np.zeros(0), effort=np.zeros(0)),
        'jacobian': matrix(np.zeros((2, n_act)), 'x_lat,x_ax',
                           'insertion,tendon_left,tendon_right'),
        'stiffness': matrix(np.zeros((n_act, n_act)), 'insertion,tendon_left,tendon_right',
                            'insertion,tendon_left,tendon_right'),
    }

    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for t in topic_table.TOPICS:
            if t.name not in want:
                continue
            if t.name == 'backbone_shape' and log.backbone is None:
                continue
            if t.name == 'ground_truth/joint_states' and tau_true is None:
                continue
            full = t.name if t.name.startswith('/') else f'{namespace}/{t.name}'
            conns[t.name] = w.add_connection(full, t.type, typestore=store,
                                             offered_qos_profiles=qos(t.qos))

        def put(name: str, ns: int, data) -> None:
            c = conns.get(name)
            if c is not None:
                if not isinstance(data, (bytes, bytearray, memoryview)):
                    data = store.serialize_cdr(data, c.msgtype)
                w.write(c, int(ns), data)

        t0 = int(lt[0]) if N else 0
        run_meta = {'name': out.name, 'source': 'write_run_bag', 'rows': N,
                    'reason': getattr(log, 'reason', ''), **dict(meta or {})}
        put('run_config', t0, String(data=config_yaml(cfg, run_meta)))
        poly = log.path.polyline
        put('reference_path', t0, path_msg(0, np.column_stack(
            [poly[:, 0], np.zeros(len(poly)), poly[:, 1]]), 'task'))

        def enc(name: str, cols: dict, n: int) -> list | None:
            if name not in conns:
                return None
            return bagio.encode_fixed(store, conns[name].msgtype, templates[name], cols, n)

        CH = 2048
        for s0 in range(0, N, CH):
            s1 = min(N, s0 + CH)
            n = s1 - s0
            st = {'header.stamp.sec': sec[s0:s1], 'header.stamp.nanosec': nsec[s0:s1]}
            prev_dy = np.asarray(log.dy[max(s0 - 1, 0):s1 - 1], float)
            vel = np.vstack([zeros[None, :]] * (s0 == 0) + [prev_dy]) / dt
            x, xt, xd = (np.asarray(a[s0:s1], float) for a in (log.x, log.x_true, log.x_d))
            batch = {
                '/clock': enc('/clock', {'clock.sec': sec[s0:s1],
                                         'clock.nanosec': nsec[s0:s1]}, n),
                'joint_states': enc('joint_states', {
                    **st, 'position': log.y[s0:s1], 'velocity': np.nan_to_num(vel),
                    'effort': log.tau[s0:s1]}, n),
                'ground_truth/joint_states': None if tau_true is None else enc(
                    'ground_truth/joint_states', {
                        **st, 'position': log.y[s0:s1], 'velocity': np.nan_to_num(vel),
                        'effort': np.asarray(tau_true[s0:s1], float)}, n),
                'tip': enc('tip', {**st, 'point.x': x[:, 0], 'point.z': x[:, 1]}, n),
                'ground_truth/tip': enc('ground_truth/tip', {
                    **st, 'point.x': xt[:, 0], 'point.z': xt[:, 1]}, n),
                'backbone_load': enc('backbone_load', {'data': log.t_bb[s0:s1]}, n),
                'reference': enc('reference', {**st, 'point.x': xd[:, 0],
                                               'point.z': xd[:, 1]}, n),
                'command': enc('command', {**st, 'position': log.dy[s0:s1]}, n),
                'jacobian': enc('jacobian', {'data': np.nan_to_num(Jf[s0:s1])}, n),
                'stiffness': enc('stiffness', {'data': np.nan_to_num(Kf[s0:s1])}, n),
            }
            if log.backbone is not None and 'backbone_shape' in conns:
                bb = np.asarray(log.backbone[s0:s1], float)
                batch['backbone_shape'] = enc('backbone_shape', {
                    **st, 'poses[].header.stamp.sec': sec[s0:s1],
                    'poses[].header.stamp.nanosec': nsec[s0:s1],
                    'poses[].pose.position.x': bb[:, :, 0],
                    'poses[].pose.position.y': bb[:, :, 1],
                    'poses[].pose.position.z': bb[:, :, 2]}, n)
            for j in range(n):
                i = s0 + j
                ns, at = int(stamps[i]), int(lt[i])
                for name in ('/clock', 'joint_states', 'ground_truth/joint_states', 'tip',
                             'ground_truth/tip', 'backbone_load', 'backbone_shape'):
                    b = batch.get(name)
                    if b is not None:
                        put(name, at, b[j])
                if batch['reference'] is not None and np.isfinite(xd[j]).all():
                    put('reference', at, batch['reference'][j])
                # estimator (lockstep step 3), then controller (step 4)
                ec = int(ec_all[i])
                est_vals = [('code', str(ec)), ('reason', _code_name(EstimatorCode, ec)),
                            ('revision', str(int(revision[i]))), ('J', _csv(Jf[i])),
                            ('K', _csv(Kf[i])), ('step', str(int(log.k[i])))]
                if 'jacobian_estimator/status' in conns:
                    put('jacobian_estimator/status', at, bagio.encode_diagnostics(ns, [(
                        0 if ec != EstimatorCode.REJECTED else 1, 'jacobian_estimator',
                        _code_name(EstimatorCode, ec), 'continuum_control', est_vals)]))
                if j_new[i] and batch['jacobian'] is not None:
                    put('jacobian', at, batch['jacobian'][j])
                if k_new[i] and batch['stiffness'] is not None:
                    put('stiffness', at, batch['stiffness'][j])
                if batch['command'] is not None:
                    put('command', at, batch['command'][j])
                if 'controller/status' not in conns:
                    continue
                code = int(log.qp_code[i])
                ph = PHASE_NAMES.get(int(log.phase[i]), 'track')
                vals = [('code', str(code)), ('reason', _code_name(StepCode, code)),
                        ('phase', ph), ('solve_time', repr(float(log.qp_time[i]))),
                        ('wall_time', repr(float(step_time[i]))),
                        ('dy', _csv(log.dy[i])), ('dx_cmd', _csv(log.dx_cmd[i])),
                        ('tau_pred', _csv(tau_pred[i] if tau_pred is not None
                                          else np.full(n_act, np.nan))),
                        ('J', _csv(Jf[i])), ('K', _csv(Kf[i])), ('step', str(int(log.k[i])))]
                if track_start is not None and int(log.k[i]) >= track_start - 1:
                    vals.append(('track_start', str(track_start)))
                put('controller/status', at, bagio.encode_diagnostics(ns, [(
                    _level(code), 'controller', _code_name(StepCode, code),
                    'continuum_control', vals)]))
    return out
