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
A recorded run as the in-process loop sees it: bag -> RunLog + config + score.

:func:`load_run` reads a bag (:mod:`.bagio`), takes the run's parameters from its
``run_config`` message (validated with ``core.params.validate``), aligns every per-step
topic on the measurement stamp ``t_k`` (not on arrival) and builds a
:class:`continuum_control.core.loop.RunLog`, the same structure ``run_closed_loop``
returns, so figures and scores work on both. The score is ``core.scoring.score_log`` of
that RunLog: computed from the bag alone.

Row alignment. Rows are the stamps the controller answered (``controller/status``; a
stamp answered twice counts once, the last answer wins); without controller status, the
measurement stamps (``joint_states`` / ``tip``). Every other series is looked up by
stamp; a row a topic has no message for is NaN (codes: -1). Of several messages with one
stamp, a row takes the one the nodes used: the ``tip`` / ``joint_states`` the controller
says it used (``x_used`` / ``tau_used``), else the first received (the statuses: the
last, the sender's last word); the duplicates are reported in the notes. Values that
cannot be scored (not finite, beyond a physical range) are set NaN and counted in a note
(:mod:`.rowcheck`); a bag not read whole says so (``partial bag: ...``).

Dimensions. n and m are the recorded configuration's (``cfg.n_act``, ``cfg.m``; joint
names ``cfg.actuator_names``): a planar run's task points are the (x, z) of the
``PointStamped`` (published as ``(x_lat, 0, x_ax)``), a spatial run's its (x, y, z)
(:func:`point_keys`; docs/METHOD.md section 9); J is (m, n), K (n, n).

Phase codes in ``RunLog.phase`` are ``core.status.Phase``: 0 probe, 1 track
(``RunLog.tracking``), 2 done (path finished, the controller holds), 3 held before
tracking (no reference yet). The status ``phase`` text decides; without it, the StepCode
does. Status keys, codes and phases are those of :mod:`continuum_control.wire`.

:func:`run_from_bag` is a sequence of per-signal extractors (``_points``, ``_joints``,
``_backbone_load``, ``_matrices``, ``_phases``, ...), each taking its topic(s) and the
row stamps.

:func:`continuum_control.bag.export.write_run_bag` does the reverse (a RunLog into a
bag through the recorder's writer and encoder; re-exported here, with
:func:`~continuum_control.bag.export.run_statuses` and ``encode_status``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping
import warnings

import numpy as np
import yaml

from . import bagio, rejections, rowcheck, tables
from . import paramevents as pe
from .. import topics as topic_table
from .. import wire

# the exporter moved to bag.export; its names stay importable here for existing callers
from ..bag.export import encode_status, point_keys, run_statuses, write_run_bag  # noqa: F401
from ..bag.reader import LOST_KEY
from ..bag.runconfig import config_yaml, parse_run_config  # noqa: F401 - re-exported
from ..bag.supervisor import read_result
from ..core import params as params_mod
from ..core import robot
from ..core.loop import RunLog
from ..core.params import Config
from ..core.paths import path_for, PathError, ReferencePath
from ..core.probe import probe_step_count
from ..core.scoring import Score, score_log
from ..core.session import tracking_steps
from ..core.status import Phase, StepCode

PROBE, TRACK, DONE, HOLD = (int(p) for p in Phase)   # RunLog.phase codes (core.status)
_NS = 1_000_000_000
RUN_FIELDS = {'backbone_shape': ['header.*', 'poses[].pose.position.*'],
              'reference_path': ['header.*', 'poses[].pose.position.*']}
"""Numeric fields a run needs of the Path topics (orientations and per-pose stamps are
not decoded: they would double the memory of a long run)."""


class RunError(Exception):
    """A bag that holds no run (no measurement at all); the message is one line."""


@dataclass
class Run:
    """
    One run, from a bag or from the in-process loop.

    ``name``: label for tables (the bag directory name); ``log``: the RunLog (SI units); ``score``:
    ``core.scoring`` of its tracking rows; ``source``: the bag path (None in-process); ``missing``:
    topic-table names the bag lacks; ``notes``: what was degraded and why; ``meta``: run metadata
    from ``run_config`` (everything that is not a parameter); ``stamps``: (N,) int64 [ns] row
    stamps; ``recorded_path``: (M, m) reference polyline from the ``reference_path`` topic [m]
    (None if not recorded); ``info``: the :class:`bagio.Bag` (types, counts, warnings, truncated;
    :func:`load_run` empties its ``topics``); ``param_changes``: the live parameter changes
    recorded on ``/parameter_events`` (:class:`.paramevents.ParamChange`, each with the step it
    took effect); ``tension_bounds``: ``(tau_min, tau_max)`` per row [N] when a change moved them
    (the score uses them); ``rejections``: per node, what it dropped
    (:func:`.rejections.node_rejections`: gate counts, drops, OSQP resets, intruders; only nodes
    with something; a note each).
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
    param_changes: list = field(default_factory=list)
    tension_bounds: tuple[np.ndarray, np.ndarray] | None = None
    rejections: dict = field(default_factory=dict)

    def signals(self) -> dict:
        """Every per-step signal, name -> {column: (N,)} (:mod:`.tables`)."""
        return tables.signals(self)

    def to_dataframe(self):
        """Every signal in one pandas DataFrame indexed by the step (pandas optional)."""
        return tables.to_dataframe(self)

    def to_csv(self, directory) -> list:
        """One CSV per signal into ``directory``; the files written."""
        return tables.write_csv(self, directory)

    @property
    def cfg(self) -> Config:
        return self.log.cfg

    @property
    def path(self) -> ReferencePath:
        return self.log.path


# --------------------------------------------------------------------------------------
# alignment
# --------------------------------------------------------------------------------------

def _index_by_stamp(stamps: np.ndarray | None, rows: np.ndarray, last: bool = True
                    ) -> np.ndarray:
    """
    Return, for each row stamp, the index of a message with that stamp (-1: none).

    Of several messages with one stamp, the index is the last one's in recording order with
    ``last``, else the first one's.
    """
    if stamps is None or len(stamps) == 0:
        return np.full(len(rows), -1, dtype=np.int64)
    order = np.argsort(stamps, kind='stable')
    s = stamps[order]
    i = (np.searchsorted(s, rows, side='right') - 1 if last
         else np.searchsorted(s, rows, side='left'))
    i = np.clip(i, -1, len(s) - 1)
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


def _named(s: bagio.TopicSeries, key: str, expected: tuple[str, ...], n_act: int,
           notes: list[str] | None = None) -> np.ndarray:
    """
    Return a ``JointState`` column (``position``, ``effort``) as (N, n_act) float.

    Its columns are in the order of ``expected`` (the configuration's actuator names), mapped by
    each message's ``name``: a driver may list its joints in any order, as the live nodes read
    them. A message without names, or one that lacks an expected name, is mapped by position (noted
    once).
    """
    a = np.asarray(s.column(key), dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    names = s.strings.get('name')
    want = tuple(expected)[:n_act]
    if names is None or not len(names):
        return _fit(a, n_act)
    out = _fit(a, n_act)
    groups: dict[tuple, list[int]] = {}
    for i, t in enumerate(names):
        groups.setdefault(tuple(t) if isinstance(t, (tuple, list)) else (), []).append(i)
    for t, idx in groups.items():
        if not t or t[:len(want)] == want:
            continue   # no names, or already in order: by position
        if not set(want) <= set(t):
            if notes is not None and key == 'position':
                notes.append(f'{s.name}: names {t} lack some of {want}: read by position')
            continue
        rows = np.asarray(idx)
        cols = [t.index(name) for name in want]
        block = np.full((len(rows), n_act), np.nan)
        for j, c in enumerate(cols):
            if c < a.shape[1]:
                block[:, j] = a[rows, c]
        out[rows] = block
        if notes is not None and key == 'position':
            notes.append(f'{s.name}: joints listed as {t}: mapped by name to {want}')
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

def _recorded_path(bag: bagio.Bag, cfg: Config) -> np.ndarray | None:
    """Return the last recorded ``reference_path`` as task points (M, m) [m]; None without it."""
    s = bag.get('reference_path')
    if s is None or len(s) == 0 or 'poses[].pose.position.x' not in s.fields:
        return None
    xyz = s.vec('poses[].pose.position')[-1]
    pts = robot.from_xyz(xyz, cfg['task_space'])
    pts = pts[np.isfinite(pts).all(axis=1)]
    return pts if len(pts) else None


def _path_from_polyline(poly: np.ndarray, spacing: float) -> ReferencePath:
    """
    Return a ReferencePath for a recorded outline.

    Without a run_config the planar default holds, so ``poly`` is (M, 2). The corners are where the
    heading turns by more than 10 degrees.
    """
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
    """
    Return a bag as a :class:`Run` (RunLog, config, score); see the module docstring.

    Raises :class:`bagio.BagError` (not a bag) or :class:`RunError` (no measurement).
    """
    wanted = [t.name for t in (*topic_table.TOPICS, *topic_table.RECORDED,
                               *topic_table.NODE_CONFIGS)]
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bagio.BagWarning)
        bag = bagio.load(path, topics=wanted, fields=RUN_FIELDS, warn=False)
    run = run_from_bag(bag, name=name)
    _live_changes(run, bag, path)
    bag.topics = {}  # the RunLog holds what a run needs: release the decoded topics
    if warn:
        for msg in run.notes:
            warnings.warn(f'{run.name}: {msg}', bagio.BagWarning, stacklevel=2)
    return run


#: topics whose last message of a stamp is the sender's last word on that step (the nodes'
#: own statuses: a stale placeholder is followed by the real answer)
LAST_WINS = ('controller/status', 'jacobian_estimator/status')


class _Rows:
    """
    The row stamps of a run (N,) [ns] and the look-up of any series on them.

    Of several messages with one stamp, the one the nodes used is looked up (:attr:`pick`, set from
    the controller's ``x_used`` / ``tau_used``), else the first received (the last for the
    statuses, :data:`LAST_WINS`).
    """

    def __init__(self, stamps: np.ndarray, last: Iterable[str] = ()):
        self.stamps = stamps
        self.n = len(stamps)
        self.last = set(last)                 # recorded names: last message wins
        self.pick: dict[str, np.ndarray] = {}  # recorded name -> index per row
        #: (N,) bool: rows of measured steps the controller did not answer
        self.silent = np.zeros(self.n, dtype=bool)

    def idx(self, s: bagio.TopicSeries | None) -> np.ndarray:
        """For each row, the index of the message of ``s`` it uses (-1: none)."""
        if s is not None and s.name in self.pick:
            return self.pick[s.name]
        return _index_by_stamp(None if s is None else s.stamp, self.stamps,
                               last=s is not None and s.name in self.last)

    def take(self, s: bagio.TopicSeries, values: np.ndarray, fill=np.nan) -> np.ndarray:
        """``values`` (one per message of ``s``) on the rows, ``fill`` where none."""
        return _take(values, self.idx(s), fill=fill)

    def nan(self, *shape: int) -> np.ndarray:
        return np.full((self.n,) + shape, np.nan)


def _has(s: bagio.TopicSeries | None) -> bool:
    return s is not None and len(s) > 0


def _file_windows(bag: bagio.Bag) -> list[tuple[int, int]]:
    """
    Return the [first, last] log times [ns] of each file of the bag that was read.

    Each file is one recorder's. The bag gives one open window when it does not say.
    """
    spans = [(int(s[1]), int(s[2])) for s in getattr(bag, 'spans', ())
             if len(s) > 2 and s[1] is not None and s[2] is not None]
    return spans or [(np.iinfo(np.int64).min, np.iinfo(np.int64).max)]


def _silent_steps(bag: bagio.Bag, ctrl: bagio.TopicSeries, answered: np.ndarray
                  ) -> np.ndarray:
    """
    Return the measured stamps without a controller status.

    Each file of the bag (one recorder) is taken on its own: only the stamps between the first and
    the last status that file recorded count. A restarted recorder subscribes topic by topic, so
    the measurements it records before its first status (or after its last) say nothing of the
    controller.
    """
    meas = [s for s in (bag.get('joint_states'), bag.get('tip')) if _has(s)]
    if not meas:
        return np.zeros(0, dtype=answered.dtype)
    out = []
    for t0, t1 in _file_windows(bag):
        inside = (ctrl.log_time >= t0) & (ctrl.log_time <= t1)
        if not inside.any():
            continue
        a = ctrl.stamp[inside]
        lo, hi = a.min(), a.max()
        for s in meas:
            st = s.stamp[(s.log_time >= t0) & (s.log_time <= t1)]
            out.append(st[(st > lo) & (st < hi)])
    if not out:
        return np.zeros(0, dtype=answered.dtype)
    return np.setdiff1d(np.unique(np.concatenate(out)), answered, assume_unique=True)


def _answered_unrecorded(bag: bagio.Bag, silent: np.ndarray, lockstep: bool,
                         rate: float) -> np.ndarray:
    """
    Return the ``silent`` stamps that the controller did answer, its answer only not recorded.

    The ``silent`` stamps are measured, with no controller status recorded. A restarted
    controller's writers match the recorder a moment after the plant's, and the graph went on. A
    stamp was answered when a command of that step was recorded or, lockstep, when the plant
    measured the next step (it only advances on a command).
    """
    cmd = bag.get('command')
    done = np.isin(silent, cmd.stamp) if _has(cmd) else np.zeros(len(silent), dtype=bool)
    if lockstep:
        meas = [s.stamp for s in (bag.get('joint_states'), bag.get('tip')) if _has(s)]
        if meas:
            k = wire.steps_of(silent, rate)
            measured = np.unique(wire.steps_of(np.unique(np.concatenate(meas)), rate))
            done |= np.isin(k + 1, measured)
    return done


def _rows_of(bag: bagio.Bag, notes: list[str], lockstep: bool = False,
             rate: float = 100.0) -> _Rows:
    """
    Return the row stamps of a run.

    They are the answered stamps (``controller/status``) and the measured steps between the first
    and the last answered one that have no status (a controller stopped or stalled: no answer is a
    step that commanded nothing, :data:`NO_STATUS`); without a controller status, the measurement
    stamps.
    """
    ctrl = bag.get('controller/status')
    last = [n for n in (bag.resolve(t) for t in LAST_WINS) if n is not None]
    if _has(ctrl):
        answered = np.unique(ctrl.stamp)
        silent = _silent_steps(bag, ctrl, answered)
        if len(silent):
            told = _answered_unrecorded(bag, silent, lockstep, rate)
            if told.any():
                notes.append(f'{int(told.sum())} measured step(s) without a recorded '
                             'controller status were answered (a recorded command, or '
                             'lockstep: the plant went on): not counted as held')
                silent = silent[~told]
        if len(silent):
            notes.append(f'{len(silent)} measured step(s) without a controller status '
                         '(the controller did not answer them): counted as held')
            rows = _Rows(np.union1d(answered, silent), last)
            rows.silent = np.isin(rows.stamps, silent)
            return rows
        return _Rows(answered, last)
    cands = [s.stamp for s in (bag.get('joint_states'), bag.get('tip')) if _has(s)]
    if not cands:
        raise RunError(f'{bag.path}: no controller/status, joint_states or tip message: '
                       'nothing to analyse')
    notes.append('no controller/status: rows are the measurement stamps, codes unknown')
    return _Rows(np.unique(np.concatenate(cands)), last)


def _points(s: bagio.TopicSeries | None, rows: _Rows, keys: tuple[str, ...] = ('x', 'z')
            ) -> np.ndarray:
    """
    Return a task-space point topic (``tip``, ``reference``, ...) on the rows as (N, m) [m].

    ``m`` is ``len(keys)`` (:func:`point_keys`).
    """
    if not _has(s):
        return rows.nan(len(keys))
    return rows.take(s, s.vec('point', keys))


def _joints(js: bagio.TopicSeries | None, rows: _Rows, n_act: int, notes: list[str],
            expected: tuple[str, ...] = robot.PLANAR_ACTUATOR_NAMES
            ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return y (N, n) [m] and tau (N, n) [N] from ``joint_states``.

    ``expected``: the joint names of the configuration (``Config.actuator_names``; others are
    noted).
    """
    if not _has(js):
        return rows.nan(n_act), rows.nan(n_act)
    return (rows.take(js, _named(js, 'position', expected, n_act, notes)),
            rows.take(js, _named(js, 'effort', expected, n_act)))


def _true_tensions(gjs: bagio.TopicSeries | None, rows: _Rows, n_act: int,
                   expected: tuple[str, ...] = robot.PLANAR_ACTUATOR_NAMES
                   ) -> np.ndarray | None:
    """
    Return tau_true (N, n) [N] from ``ground_truth/joint_states`` (by joint name).

    None without it (a real robot, an older bag).
    """
    if not _has(gjs):
        return None
    return rows.take(gjs, _named(gjs, 'effort', expected, n_act))


def _backbone_load(bl: bagio.TopicSeries | None, js: bagio.TopicSeries | None, rows: _Rows,
                   tau: np.ndarray, notes: list[str]) -> np.ndarray:
    """
    T_bb (N,) [N].

    ``Float64`` has no header: the plant publishes it with the measurement, so it pairs with the
    ``joint_states`` of the same step by recording order (by recording time when the counts
    differ). Without it: the mean tendon tension, (tau_l + tau_r) / 2 for the planar pair.
    """
    if not _has(bl) or bl.stamp is not None:
        if not _has(bl):
            notes.append('no backbone_load: T_bb computed as the mean tendon tension'
                         if tau.shape[1] > 3 else
                         'no backbone_load: T_bb computed as (tau_l + tau_r) / 2')
        if tau.shape[1] == 3:
            return 0.5 * (tau[:, 1] + tau[:, 2])
        return tau[:, 1:].mean(axis=1) if tau.shape[1] > 3 else rows.nan()
    data = np.asarray(bl.column('data'), float)
    if _has(js) and len(js) == len(bl):
        return rows.take(js, data)
    t_bb = rows.nan()
    if _has(js):
        ij = rows.idx(js)
        j = np.searchsorted(bl.log_time, js.log_time[np.clip(ij, 0, None)], 'left')
        ok = (ij >= 0) & (j < len(bl))
        t_bb[ok] = data[j[ok]]
    notes.append('backbone_load count differs from joint_states: paired by recording time')
    return t_bb


def _commands(cmd: bagio.TopicSeries | None, ctrl: bagio.TopicSeries | None, rows: _Rows,
              n_act: int) -> np.ndarray:
    """Return dy (N, n) [m]: the ``command`` topic, else the ``dy`` key of the status."""
    if _has(cmd):
        return rows.take(cmd, _fit(cmd.column('position'), n_act))
    v = None if ctrl is None else ctrl.value_vector('dy', n_act)
    return rows.nan(n_act) if v is None else rows.take(ctrl, v)


def _status_vector(s: bagio.TopicSeries | None, key: str, width: int, rows: _Rows
                   ) -> np.ndarray | None:
    """Return a vector key of a status topic on the rows (N, width); None if no message has it."""
    v = None if s is None else s.value_vector(key, width)
    return None if v is None else rows.take(s, v)


def _status_scalar(s: bagio.TopicSeries | None, key: str, rows: _Rows) -> np.ndarray:
    """Return a numeric key of a status topic on the rows (N,), NaN where absent."""
    v = None if s is None else s.value_float(key)
    return rows.nan() if v is None else rows.take(s, v)


#: the code of a measured step the controller did not answer: it commanded nothing, as
#: a step held for want of a fresh input (:func:`_rows_of`)
NO_STATUS = StepCode.HELD_STALE


def _status_codes(s: bagio.TopicSeries | None, rows: _Rows) -> np.ndarray:
    """Return the ``code`` key of a status topic on the rows (N,) int16, -1 where absent."""
    v = None if s is None else s.value_float('code')
    if v is None:
        return np.full(rows.n, -1, dtype=np.int16)
    v = np.where(np.isfinite(v), v, -1)
    return rows.take(s, v.astype(np.int16), fill=-1).astype(np.int16)


def _controller_codes(ctrl: bagio.TopicSeries | None, rows: _Rows) -> np.ndarray:
    """Return the controller's codes on the rows, :data:`NO_STATUS` on steps it did not answer."""
    codes = _status_codes(ctrl, rows)
    codes[rows.silent] = int(NO_STATUS)
    return codes


def _matrices(ctrl: bagio.TopicSeries | None, est: bagio.TopicSeries | None, rows: _Rows,
              m: int, n_act: int, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """J (N, m, n) and K (N, n, n) the controller used (its status), else the estimator's."""
    J = _status_vector(ctrl, 'J', m * n_act, rows)
    if J is None or not np.isfinite(J).any():
        J2 = _status_vector(est, 'J', m * n_act, rows)
        if J2 is not None:
            J = J2
            notes.append('J from jacobian_estimator/status (controller/status has none)')
    K = _status_vector(ctrl, 'K', n_act * n_act, rows)
    if K is None or not np.isfinite(K).any():
        K2 = _status_vector(est, 'K', n_act * n_act, rows)
        K = K2 if K2 is not None else K
    J = rows.nan(m, n_act) if J is None else J.reshape(rows.n, m, n_act)
    K = rows.nan(n_act, n_act) if K is None else K.reshape(rows.n, n_act, n_act)
    return J, K


def _steps(ctrl: bagio.TopicSeries | None, rows: _Rows, rate: float) -> np.ndarray:
    """Return k (N,): the ``step`` key, else the stamp rule inverted."""
    fallback = wire.steps_of(rows.stamps, rate)
    kf = None if ctrl is None else ctrl.value_float('step')
    if kf is None:
        return fallback
    kf = rows.take(ctrl, kf)
    return np.where(np.isfinite(kf), kf, fallback).astype(np.int64)


def _phases(ctrl: bagio.TopicSeries | None, rows: _Rows, qp_code: np.ndarray, k: np.ndarray,
            has_ref: np.ndarray, cfg: Config) -> np.ndarray:
    """
    Return ``RunLog.phase`` (N,) int8, as the status ``phase`` text decides.

    A ``hold`` row with a reference is tracking. Without the text the StepCode decides (without any
    status, the nominal probe length).
    """
    phase = np.full(rows.n, -1, dtype=np.int8)
    ptxt = None if ctrl is None else ctrl.value_text('phase')
    if ptxt is not None:
        ptxt = rows.take(ctrl, ptxt, fill=None)
        for p in Phase:
            phase[ptxt == p.text] = p
        # a step held after tracking began is a tracking step that commanded nothing,
        # with or without its reference (a bad reference is held, and counts as held)
        start = _track_start(ctrl)
        after = (k >= start) if start is not None else np.zeros(rows.n, dtype=bool)
        phase[(phase == HOLD) & (has_ref | after)] = TRACK
    unset = phase < 0
    if unset.any():
        if ctrl is None:
            by_code = np.where(k < probe_step_count(cfg), PROBE,
                               np.where(has_ref, TRACK, HOLD))
        else:
            start = _track_start(ctrl)
            after = (k >= start) if start is not None else np.zeros(rows.n, dtype=bool)
            by_code = np.where(np.isin(qp_code, [StepCode.PROBING, StepCode.PROBE_FAILED]),
                               PROBE, np.where(qp_code == StepCode.DONE, DONE,
                                               np.where(has_ref | after, TRACK, HOLD)))
        phase[unset] = by_code[unset]
    return phase


def _track_start(ctrl: bagio.TopicSeries | None) -> int | None:
    """Return the first tracking step as the controller announced it (older bags: None)."""
    ts = None if ctrl is None else ctrl.value_float('track_start')
    if ts is not None and np.isfinite(ts).any():
        return int(np.nanmax(ts))
    return None


def _reference_path(bag: bagio.Bag, cfg: Config, has_config: bool, notes: list[str]
                    ) -> tuple[ReferencePath, np.ndarray | None]:
    """
    Return the path to score against and the recorded ``reference_path`` polyline.

    The path is run_config's, or the recorded outline without one; the polyline is None if not
    recorded.
    """
    recorded = _recorded_path(bag, cfg)
    try:
        path = path_for(cfg)
    except PathError as exc:
        path = None
        notes.append(f'reference path from run_config failed ({exc})')
    if (not has_config or path is None) and recorded is not None:
        path = _path_from_polyline(recorded, float(cfg['ref_spacing']))
        notes.append('reference path taken from the recorded reference_path topic')
    elif recorded is not None and path is not None:
        dev = float(np.max(path.deviation(recorded))) if len(recorded) else 0.0
        if dev > 1e-6:
            notes.append(f'recorded reference_path is up to {dev * 1e3:.3f} mm off the path '
                         'run_config describes (scored against run_config)')
    if path is None:
        path = path_for(params_mod.validate({}))
    return path, recorded


def _unscorable_to_hold(phase: np.ndarray, x: np.ndarray, x_d: np.ndarray,
                        notes: list[str], qp_code: np.ndarray | None = None) -> None:
    """
    Tracking rows without a reference or a tip are not scored: phase HOLD (in place).

    A row the controller held (a held code: a bad reference or tip, no answer) stays a tracking
    row: it counts as held and in the frozen stretch; its deviation, unknown, is left out of the
    statistics.
    """
    tracking = phase == TRACK
    held = np.zeros(len(phase), dtype=bool) if qp_code is None else \
        np.isin(qp_code, [int(c) for c in StepCode if c.held])
    has_ref = np.isfinite(x_d).all(axis=1)
    if not has_ref[tracking].all():
        notes.append(f'{int(np.sum(~has_ref[tracking]))} tracking rows have no reference: '
                     'not scored' + (f' ({int(np.sum(~has_ref & tracking & held))} held: '
                                     'counted as held)' if (~has_ref & tracking & held).any()
                                     else ''))
        phase[tracking & ~has_ref & ~held] = HOLD
        tracking = tracking & (has_ref | held)
    has_x = np.isfinite(x).all(axis=1)
    if not has_x[tracking].all():
        notes.append(f'{int(np.sum(~has_x[tracking]))} tracking rows have no tip measurement: '
                     'not scored')
        phase[tracking & ~has_x & ~held] = HOLD


def _backbone(bb: bagio.TopicSeries | None, rows: _Rows) -> np.ndarray | None:
    """Return the backbone shape (N, P, 3) [m], None if not recorded."""
    if _has(bb) and 'poses[].pose.position.x' in bb.fields:
        return rows.take(bb, bb.vec('poses[].pose.position'))
    return None


def _timing(bag: bagio.Bag) -> tuple[float, float | None]:
    """(wall [s], achieved step rate [Hz] or None) from the recording clock."""
    ctrl, js = bag.get('controller/status'), bag.get('joint_states')
    src = ctrl if _has(ctrl) else (js if js is not None else bag.get('tip'))
    if src is None or len(src) <= 1:
        return 0.0, None
    wall = float(src.log_time[-1] - src.log_time[0]) / _NS
    uniq = len(np.unique(src.stamp)) if src.stamp is not None else len(src)
    return wall, ((uniq - 1) / wall if wall > 0 else None)


def _last_reason(ctrl: bagio.TopicSeries | None) -> str:
    r = None if ctrl is None else ctrl.value_text('reason')
    if r is None:
        return ''
    r = [v for v in r if v is not None]
    return str(r[-1]) if r else ''


def _ranges(steps: np.ndarray) -> str:
    """``0-502, 610, 700-702`` of sorted distinct steps."""
    out = []
    start = prev = int(steps[0])
    for k in (int(v) for v in steps[1:]):
        if k != prev + 1:
            out.append(f'{start}' if start == prev else f'{start}-{prev}')
            start = k
        prev = k
    out.append(f'{start}' if start == prev else f'{start}-{prev}')
    return ', '.join(out)


def coverage_gaps(bag: bagio.Bag, rate: float, track_start: int | None,
                  every: Mapping[str, int] | None = None) -> dict[str, np.ndarray]:
    """
    Return the steps each per-step topic of the table misses in the recording.

    The per-step topics are those of the stamped, state or clock kind. A topic's missing steps run
    from its first expected step (0; ``reference``: ``track_start``) to the last one it recorded: a
    recording that starts late or has gaps. Topics with none are left out. ``every``: topic ->
    period [steps] of a topic published only on the multiples of it (``backbone_shape``:
    ``shape_period``); only those steps are expected.
    """
    out: dict[str, np.ndarray] = {}
    for t in topic_table.TOPICS:
        if t.qos not in (topic_table.STATE, topic_table.CLOCK):
            continue
        s = bag.get(t.name)
        if not _has(s) or s.stamp is None:
            continue
        first = 0
        if t.name == 'reference':
            if track_start is None:
                continue
            first = int(track_start)
        steps = np.unique(wire.nearest_step(s.stamp.astype(np.float64), rate))
        steps = steps[steps >= first]
        if not len(steps):
            continue
        want = np.arange(first, int(steps[-1]) + 1, dtype=np.int64)
        period = int((every or {}).get(t.name, 1))
        if period > 1:
            want = want[want % period == 0]
        miss = np.setdiff1d(want, steps, assume_unique=True)
        if len(miss):
            out[t.name] = miss
    return out


#: the topics a simulated plant publishes on every step, whatever happens to the run: steps
#: missing from them between their first and last recorded one were lost on the way to the bag
#: (a hardware plant publishes nothing while a sensor is stale, and no tip while the tracker is
#: lost, so only what the recorder counted lost tells there)
EVERY_STEP = ('/clock', 'joint_states', 'tip')


def lost_messages(run: 'Run') -> list[str]:
    """
    Return what the run's bag lost, one line each (none: the recording is complete).

    A bag lost messages when the recorder counted messages DDS reported lost before it took
    them (``metadata.yaml`` ``custom_data`` ``recorder_lost``, on a topic of the table), or when
    a topic a simulated plant publishes on every step (:data:`EVERY_STEP`) misses steps between
    its first and its last recorded one (a recorder that fell behind its publisher's queue, or
    one that was down). Either is a defect of the recording: the bringup fails such a run.
    """
    out = []
    custom = ((run.info.metadata if run.info is not None else None) or {}).get('custom_data')
    try:
        lost = yaml.safe_load((custom or {}).get(LOST_KEY) or '') or {}
        lost = {str(t): int(n) for t, n in lost.items() if int(n) > 0}
    except (yaml.YAMLError, AttributeError, TypeError, ValueError):
        lost = {}
    table = {t.name for t in topic_table.TOPICS}
    lost = {t: n for t, n in lost.items() if _table_name(t) in table}
    if lost:
        out.append(f'the recorder lost {sum(lost.values())} message(s) DDS reported lost: '
                   + ', '.join(f'{t} {n}' for t, n in sorted(lost.items())))
    if run.log.cfg['plant'] != 'hardware':
        missing = run.log.meta.get('missing_steps') or {}
        gaps = {t: m for t, m in missing.items() if t in EVERY_STEP and len(m)}
        if gaps:
            out.append('the bag is missing steps the plant published: '
                       + '; '.join(f'{t} {_ranges(np.asarray(m))}' for t, m in gaps.items()))
    return out


def _table_name(recorded: str) -> str:
    """Return the table name of a recorded topic name (``/ns/tip`` -> ``tip``)."""
    for t in topic_table.TOPICS:
        if t.name.startswith('/'):
            if recorded == t.name:
                return t.name
        elif recorded == t.name or recorded.endswith('/' + t.name):
            return t.name
    return recorded


def coverage_note(gaps: Mapping[str, np.ndarray]) -> str | None:
    """One note line for :func:`coverage_gaps` (None when there is none)."""
    if not gaps:
        return None
    return ('recorded data starts late or has gaps (missing steps): '
            + '; '.join(f'{name} {_ranges(miss)}' for name, miss in gaps.items()))


def _start_config_index(rc: bagio.TopicSeries, js: bagio.TopicSeries | None) -> int:
    """
    Return which ``run_config`` message is the configuration the run started with.

    The recorder writes one at its start (the bringup's hint) and again whenever the nodes' reports
    change the assembly: first while the reports come in, later after a live change. The start
    configuration is the first one that names every node any message names as a source (the
    assembly complete), if it was recorded before the first measurement; otherwise the last one
    before the first measurement (and the last of all for a bag without measurements).
    """
    n = len(rc.log_time)
    if n <= 1:
        return -1
    t0 = int(js.log_time.min()) if _has(js) else None
    sources = []
    for i in range(n):
        try:
            doc = yaml.safe_load(rc.text('data', i) or '') or {}
            src = (doc.get('run') or {}).get('config_sources') or {}
            sources.append(set(src) if isinstance(src, dict) else set())
        except yaml.YAMLError:
            sources.append(set())
    everyone = set().union(*sources)
    before = [i for i in range(n) if t0 is None or int(rc.log_time[i]) <= t0]
    if everyone:
        complete = [i for i in range(n) if sources[i] >= everyone]
        if complete and (t0 is None or int(rc.log_time[complete[0]]) <= t0 + START_SLACK_NS):
            return complete[0]
    return before[-1] if before else (-1 if t0 is None else 0)


#: a start configuration may be recorded this long after the first measurement [ns]
#: (the nodes' reports and the first measurement are sent at about the same time)
START_SLACK_NS = 2_000_000_000


#: the steps a run can have: this many times its nominal length (probe and tracking),
#: plus :data:`HORIZON_EXTRA`: a stamp beyond it is not one of the run's (a stray message,
#: another graph's, a foreign ``/clock``), however long the adaptive probe took
HORIZON_FACTOR = 10
HORIZON_EXTRA = 10 * wire.MAX_AHEAD


def run_horizon(cfg: Config) -> int:
    """Return the last step a run of ``cfg`` can have (see :data:`HORIZON_FACTOR`)."""
    try:
        nominal = probe_step_count(cfg) + tracking_steps(cfg, path_for(cfg))
    except (PathError, ValueError, KeyError):
        nominal = probe_step_count(cfg)
    return HORIZON_FACTOR * int(nominal) + HORIZON_EXTRA


def drop_stray_stamps(bag: bagio.Bag, rate: float, horizon: int) -> str | None:
    """
    Drop the stray messages from every stamped topic of ``bag`` (in place).

    Stray are the messages stamped before step 0 or after step ``horizon`` of the run at ``rate``
    [Hz]: one stray message (the end of time, another process's ``/clock``) must not make a run
    unreadable (a step grid to its stamp) or falsify it. Returns the note naming what was dropped,
    or None.
    """
    last_ns = wire.step_ns(int(horizon), rate)
    dropped = {}
    for name, s in list(bag.topics.items()):
        st = s.stamp
        if st is None or not len(st):
            continue
        keep = (st >= 0) & (st <= last_ns)
        if keep.all():
            continue
        dropped[name] = (int((~keep).sum()), int(st[~keep][0]))
        bag.topics[name] = s.select(keep)
    if not dropped:
        return None
    return (f"messages stamped outside the run's steps 0-{horizon} ignored (not this "
            "run's: a stray or foreign sender, e.g. another /clock): " + '; '.join(
                f'{name} {n} (first stamp {ns} ns)' for name, (n, ns) in dropped.items()))


def run_from_bag(bag: bagio.Bag, name: str | None = None) -> Run:
    """Build a :class:`Run` from a loaded :class:`bagio.Bag` (see :func:`load_run`)."""
    notes = list(bag.warnings)
    name = name or (bag.path.name if bag.path.is_dir() else bag.path.stem)
    missing = bag.missing()
    if missing:
        notes.append('missing topics: ' + ', '.join(missing))
    rc = bag.get('run_config')
    js = bag.get('joint_states')
    # the configuration the run started with: the last run_config recorded before the
    # first measurement (the recorder writes it again once the nodes report what they run;
    # a later one follows a live change, which /parameter_events places in time)
    idx = _start_config_index(rc, js) if _has(rc) else -1
    cfg, meta, cfg_notes = parse_run_config(rc.text('data', idx) if _has(rc) else None)
    notes.extend(cfg_notes)
    rate, n_act, m = float(cfg['rate']), cfg.n_act, cfg.m
    stray = drop_stray_stamps(bag, rate, run_horizon(cfg))
    if stray:
        notes.append(stray)
    keys = point_keys(cfg)
    ctrl, est = bag.get('controller/status'), bag.get('jacobian_estimator/status')

    rows = _rows_of(bag, notes, lockstep=cfg['timing'] != 'realtime', rate=rate)
    # (the notes keep the order of these lines)
    _pick_used(bag, ctrl, rows, m, n_act, rate, notes, keys)
    x = _points(bag.get('tip'), rows, keys)
    x_d = _points(bag.get('reference'), rows, keys)
    y, tau = _joints(js, rows, n_act, notes, cfg.actuator_names)
    t_bb = _backbone_load(bag.get('backbone_load'), js, rows, tau, notes)
    J, K = _matrices(ctrl, est, rows, m, n_act, notes)
    qp_code = _controller_codes(ctrl, rows)
    k = _steps(ctrl, rows, rate)
    phase = _phases(ctrl, rows, qp_code, k, np.isfinite(x_d).all(axis=1), cfg)
    track_start = _track_start(ctrl)
    gaps = coverage_gaps(bag, rate, track_start,
                         every={'backbone_shape': int(cfg['shape_period'])})
    note = coverage_note(gaps)
    if note:
        notes.append(note)
    path, recorded = _reference_path(bag, cfg, _has(rc), notes)
    x_true = _points(bag.get('ground_truth/tip'), rows, keys)
    tau_true = _true_tensions(bag.get('ground_truth/joint_states'), rows, n_act,
                              cfg.actuator_names)
    x, x_d, x_true, tau, tau_true = _drop_unscorable(
        bag, rows, rate, notes, x=x, x_d=x_d, x_true=x_true, tau=tau, tau_true=tau_true)
    _unscorable_to_hold(phase, x, x_d, notes, qp_code)
    dx_cmd, tau_pred = (_status_vector(ctrl, key, w, rows) for key, w in
                        (('dx_cmd', m), ('tau_pred', n_act)))
    wall, step_rate = _timing(bag)

    log = RunLog(cfg=cfg, path=path, t=rows.stamps / 1e9, k=k, phase=phase, x=x,
                 x_true=x_true, x_d=x_d, y=y, tau=tau,
                 t_bb=t_bb, dy=_commands(bag.get('command'), ctrl, rows, n_act),
                 dx_cmd=rows.nan(m) if dx_cmd is None else dx_cmd, qp_code=qp_code,
                 qp_time=_status_scalar(ctrl, 'solve_time', rows),
                 step_time=_status_scalar(ctrl, 'wall_time', rows),
                 tau_pred=rows.nan(n_act) if tau_pred is None else tau_pred, J=J, K=K,
                 est_code=_status_codes(est, rows),
                 backbone=_backbone(bag.get('backbone_shape'), rows),
                 tau_true=tau_true,
                 probe_steps=(int(np.sum(phase == PROBE)) if track_start is None
                              else track_start), reason=_last_reason(ctrl), wall_time=wall,
                 meta={'source': str(bag.path), 'run': meta, 'notes': notes,
                       'step_rate_hz': step_rate,
                       'missing_steps': {k: v.tolist() for k, v in gaps.items()}})
    gap = rowcheck.file_gap_note(bag, ctrl, rate)
    if gap:   # (says more than the reader's note on the files: steps too)
        notes[:] = [n for n in notes if ' continues in ' not in n]
    for extra in (gap, rowcheck.partial_note(bag, rows.stamps, rate)):
        if extra:
            notes.append(extra)
    dropped = rejections.node_rejections(bag)   # what the nodes dropped (issue #9)
    notes.extend(rejections.rejection_notes(dropped))
    if bag.partial:
        log.meta['partial_recording'] = True
    pred = None if ctrl is None else ctrl.value_float('predicted')
    n_pred = 0 if pred is None else int(np.sum(np.nan_to_num(pred) > 0))
    if n_pred:   # the tracker lost: counted apart (their tips are the controller's guess)
        log.meta['predicted_steps'] = n_pred
        notes.append(f'{n_pred} steps were tracked on a predicted tip (the tracker lost, '
                     'occlusion_max): no tip of theirs is in the bag, they are not scored')
    said = read_result(bag.metadata)
    if said is not None and not said['ok']:
        log.meta['supervisor_failure'] = f'the bringup ended the run FAILED: {said["reason"]}'
        notes.append(f'{log.meta["supervisor_failure"]} (after {said["steps"]} of '
                     f'{said["total"]} steps)')
    score = score_log(log, step_rate)
    return Run(name=name, log=log, score=score, source=bag.path, missing=missing,
               notes=notes, meta=meta, stamps=rows.stamps, recorded_path=recorded, info=bag,
               rejections=dropped)


#: per-step topics whose duplicates are reported (table names)
_DUP_TOPICS = ('tip', 'joint_states', 'ground_truth/tip', 'ground_truth/joint_states',
               'reference', 'command')


def _pick_used(bag: bagio.Bag, ctrl: bagio.TopicSeries | None, rows: _Rows, m: int,
               n_act: int, rate: float, notes: list[str],
               keys: tuple[str, ...] = ('x', 'z')) -> bool:
    """
    Pick the one the controller used of several ``tip`` / ``joint_states`` messages with one stamp.

    The controller's status says which (``x_used`` / ``tau_used``); the duplicates go in a note.
    Returns True when the status says which measurement it used. ``keys``: the point fields of a
    task point (:func:`point_keys`).
    """
    xu = _status_vector(ctrl, 'x_used', m, rows)
    tu = _status_vector(ctrl, 'tau_used', n_act, rows)
    absent = rowcheck.pick_used(rows, bag.get('tip'), xu, tuple(f'point.{k}' for k in keys))
    js = bag.get('joint_states')
    if js is not None and 'effort' in js.fields:
        width = np.asarray(js.fields['effort']).reshape(len(js), -1).shape[1]
        absent += rowcheck.pick_used(rows, js, None if tu is None or width != n_act else tu,
                                     ('effort',))
    note = rowcheck.duplicate_note(bag, _DUP_TOPICS, rate, used=[1] if xu is not None else [])
    if note:
        notes.append(note)
    if absent:
        notes.append(f'{absent} row(s): the measurement the controller used is not in the '
                     'bag (scored the first received)')
    return xu is not None


def _drop_unscorable(bag: bagio.Bag, rows: _Rows, rate: float, notes: list[str],
                     **series: np.ndarray | None) -> list:
    """
    Return the tip / tension series with the rows that cannot be scored set NaN.

    Those rows (not finite, or beyond any physical range) are counted in a note per series.
    """
    limits = {'x': (rowcheck.TIP_RANGE_M, 'tip'), 'x_d': (rowcheck.TIP_RANGE_M, 'reference'),
              'x_true': (rowcheck.TIP_RANGE_M, 'ground_truth/tip'),
              'tau': (rowcheck.TENSION_RANGE_N, 'joint_states'),
              'tau_true': (rowcheck.TENSION_RANGE_N, 'ground_truth/joint_states')}
    out = []
    for key, a in series.items():
        if a is None:
            out.append(None)
            continue
        limit, topic = limits[key]
        present = rows.idx(bag.get(topic)) >= 0
        a, note = rowcheck.unscorable(a, limit, topic, rows.stamps, rate, present)
        if note:
            notes.append(note)
        out.append(a)
    return out


def _live_changes(run: Run, bag: bagio.Bag, path: str | Path) -> None:
    """
    Take the run's live parameter changes (``/parameter_events``) into ``run``.

    With them go the steps they took effect and, when the controller's tension bounds changed, the
    score against the bounds in force at each step (a note says so).
    """
    ev = bag.topics.get(pe.PARAMETER_EVENTS)
    names = None if ev is None else ev.strings.get('changed_parameters[].name')
    if names is None or not any(n for n in names):
        return   # no live change: spare the exact (second) read
    changes = pe.changes_from_events(pe.read_events(path), run.cfg)
    if not changes:
        return
    # the recording time of the controller's (last) answer of each row
    row_times = np.full(len(run.log), np.nan)
    ctrl = bag.get('controller/status')
    if _has(ctrl) and run.stamps is not None:
        last = {int(s): int(t) for s, t in zip(ctrl.stamp, ctrl.log_time)}
        row_times = np.array([last.get(int(s), np.nan) for s in run.stamps], dtype=float)
    changes = pe.step_of_changes(changes, run.log.k, row_times)
    run.param_changes = changes
    lo, hi = pe.tension_bounds(changes, run.log.k, float(run.cfg['tau_min']),
                               float(run.cfg['tau_max']))
    if np.any(lo != float(run.cfg['tau_min'])) or np.any(hi != float(run.cfg['tau_max'])):
        run.tension_bounds = (lo, hi)
        run.score = score_log(run.log, run.log.meta.get('step_rate_hz'), bounds=(lo, hi))
        run.notes.append('tension bounds changed live: violations are counted against the '
                         'bounds in force at each step')


def run_from_log(log: RunLog, name: str = 'in-process', rate: float | None = None) -> Run:
    """
    Return an in-process RunLog as a :class:`Run`.

    ``rate``: achieved step rate [Hz]; default: steps / wall time when the log has one.
    """
    if rate is None and getattr(log, 'wall_time', 0) and len(log) > 1:
        rate = len(log) / float(log.wall_time)
    stamps = wire.steps_ns(log.k, float(log.cfg['rate']))
    return Run(name=name, log=log, score=score_log(log, rate), stamps=stamps)
