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
Scoring of a run, exactly as spec section 7 defines it.

What is scored. A simulated run has the truth: the true tip ``x_true`` (no noise, no
delay; ``ground_truth/tip`` in bags) and the true tensions ``tau_true``
(``ground_truth/joint_states``). Where a row has the truth it is scored; the same
statistics of the measured tip and tensions are reported beside (``measured_*``). A run
without truth (a real robot, an older bag) scores the measured series, and
``tip_source`` / ``tension_source`` say so (``'true'``, ``'measured'``, or ``'mixed'``
when only some rows have the truth: those rows score the truth, the others the
measurement).

Inputs are the tracking rows only (the probe is not scored): measured tip x (N, m) and
reference x_d (N, m) [m], tensions tau (N, n) [N], the controller's step codes, its
increments dy (N, n) [m] and QP solve times [s]. Distances are reported in mm, times in
ms.

Convergence: the first tracking step with path deviation d_k < 2 mm that stays below it
for the next 20 steps (all 21 steps inside the run); steady state is every step after
it. Counts: held steps (``StepCode.held``), recovering steps (``RECOVERING``), and the
longest frozen stretch: the longest run of consecutive tracking steps that commanded no
motion, i.e. every |dy| <= ``FROZEN_DY`` (a row without a recorded dy counts as frozen
when its code is a held one).

The verdict (``Score.verdict``, docs/METHOD.md section 7) has three levels, judged on the
scored series (the truth where the run has it), against :class:`Limits`:

- ``failed`` (``Score.failed``, reasons in ``Score.fail_reasons``): the run never
  converged, was held for more than 5 % of its tracking steps, its probe failed, the
  controller faulted, a tendon went slack or a tension went beyond a bound by more than
  ``Limits.tension_excess`` of ``tau_max``, or a limit below was exceeded
  ``Limits.fail_factor`` times over;
- ``degraded`` (``Score.degraded``, reasons in ``Score.degraded_reasons``): converged, but
  the steady-state deviation mean or its 95th percentile, or the share of steps outside
  the tension bounds, passes its limit;
- ``ok`` otherwise.

A run off its path names the physical limit where the run shows one
(``Score.physical_limit``): a tension bound (the predicted tensions at ``tau_min`` or
``tau_max``) or an actuator's travel, on most of the steps off the path.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from typing import Mapping

import numpy as np

from .paths import ReferencePath, tracking_steps
from .status import Phase, StepCode

CONVERGED_BELOW = 0.002   # [m] convergence: d_k < 2 mm ...
CONVERGED_FOR = 20        # [steps] ... at step k and the next 20 steps
HELD_FAIL_FRACTION = 0.05  # a run held for more than this fraction of its tracking steps fails
FROZEN_DY = 1e-12         # [m] a step with every |dy| at or below this commanded no motion
VERTEX_EXCLUSION = 0.005  # [m] edge error leaves out points within 5 mm of a vertex
TENSION_TOL = 1e-4        # [N] a tension counts as outside its bounds past this (solver tolerance)
TRUE, MEASURED, MIXED = 'true', 'measured', 'mixed'
OK, DEGRADED, FAILED = 'ok', 'degraded', 'failed'
#: a tension within this share of the bound span of a bound is "at the bound" (diagnosis)
BOUND_NEAR = 0.05
#: ... and an actuator within this share of its travel span of a travel limit
TRAVEL_NEAR = 0.01
#: a limit is named the cause when it is active on at least this share of the off-path steps
LIMIT_SHARE = 0.5


@dataclass(frozen=True)
class Limits:
    """
    The verdict's limits (docs/METHOD.md section 7).

    deviation_mean, deviation_p95 [mm]: steady-state path deviation, its mean and 95th
    percentile; violation_pct [% of tracking steps]: steps with a tendon outside
    [tau_min, tau_max]. Past one of these a converged run is ``degraded``; past
    ``fail_factor`` times one it is ``failed``. tension_excess [fraction of tau_max]: a
    tension beyond a bound by more than this fails the run (a broken or slack tendon).
    """

    deviation_mean: float = 0.5
    deviation_p95: float = 2.0
    violation_pct: float = 0.5
    fail_factor: float = 10.0
    tension_excess: float = 0.1

    def __post_init__(self):
        for name in ('deviation_mean', 'deviation_p95', 'violation_pct', 'tension_excess'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ScoringError(f'limit {name} must be a finite number >= 0, got {v!r}')
        if not (np.isfinite(self.fail_factor) and self.fail_factor >= 1.0):
            raise ScoringError(f'limit fail_factor must be >= 1, got {self.fail_factor!r}')

    def text(self) -> str:
        """One line for the score table."""
        return f'{self.deviation_mean:g} / {self.deviation_p95:g}, {self.violation_pct:g} %'


DEFAULT_LIMITS = Limits()


class ScoringError(ValueError):
    """Arrays that cannot be scored together (mismatched lengths or widths)."""


@dataclass(frozen=True)
class Stats:
    """mean, RMS, 95th percentile and max [mm] of a series (NaN when empty)."""

    mean: float
    rms: float
    p95: float
    max: float  # noqa: A003 (the score column's name)
    n: int

    @classmethod
    def of(cls, values_m: np.ndarray) -> 'Stats':
        v = np.asarray(values_m, dtype=float) * 1e3
        v = v[np.isfinite(v)]
        if len(v) == 0:
            return cls(np.nan, np.nan, np.nan, np.nan, 0)
        return cls(float(v.mean()), float(np.sqrt(np.mean(v * v))),
                   float(np.percentile(v, 95)), float(v.max()), int(len(v)))


@dataclass(frozen=True)
class Score:
    """
    The score of one run (tracking phase).

    ``error``, ``deviation``, ``edge_deviation`` and the tension fields are of the scored
    series: the truth where the run has it (``tip_source`` / ``tension_source``), the
    measurement otherwise; ``measured_*`` are the same statistics of the measurement (the
    same as the scored ones when the source is ``'measured'``).
    """

    path: str
    steps: int
    converged: bool
    convergence_step: int                 # -1 when never converged
    error: Stats                          # e_k = ||x_k - x_d(k)||, steady state [mm]
    deviation: Stats                      # d_k = distance to the reference polyline [mm]
    edge_deviation: Stats | None          # polygons: d_k away from the vertices [mm]
    tension_min: tuple[float, ...]        # per tendon [N]
    tension_max: tuple[float, ...]
    t_bb_min: float
    t_bb_max: float
    tension_violations: int               # steps with a tendon outside [tau_min, tau_max]
    slack_steps: int                      # steps with a slack tendon (tension <= 0)
    status_counts: dict = field(default_factory=dict)   # StepCode name -> steps
    qp_time_median_ms: float = float('nan')
    qp_time_p99_ms: float = float('nan')
    step_rate_hz: float = float('nan')
    tip_source: str = MEASURED            # 'true', 'measured' or 'mixed' (see the module)
    tension_source: str = MEASURED
    measured_error: Stats | None = None   # the same statistics of the measured tip [mm]
    measured_deviation: Stats | None = None
    measured_edge_deviation: Stats | None = None
    measured_tension_min: tuple[float, ...] = ()   # per tendon, measured [N]
    measured_tension_max: tuple[float, ...] = ()
    measured_tension_violations: int = 0
    held_steps: int = 0                   # tracking steps with a held code (StepCode.held)
    recovering_steps: int = 0             # tracking steps with RECOVERING
    longest_frozen: int = 0               # longest run of tracking steps without motion [steps]
    probe_failed: bool = False
    failed: bool = False
    fail_reasons: list[str] = field(default_factory=list)   # human sentences
    degraded: bool = False                # converged, but a limit of ``limits`` is passed
    degraded_reasons: list[str] = field(default_factory=list)
    violation_pct: float = 0.0            # tension_violations, % of tracking steps
    tension_excess: float = 0.0           # largest distance of a tension beyond a bound [N]
    physical_limit: str = ''              # the limit that held the run off its path ('': none,
    #                                       or the run on its path: deviation within limits)
    limits: Limits = DEFAULT_LIMITS

    @property
    def verdict(self) -> str:
        """'failed', 'degraded' or 'ok' (see the module docstring)."""
        return FAILED if self.failed else DEGRADED if self.degraded else OK

    def as_dict(self) -> dict:
        d = asdict(self)
        d['verdict'] = self.verdict
        return d


def _rows(a, N: int, name: str, width: int | None = None) -> np.ndarray | None:
    """Return ``a`` as a float (N, ...) array, None when absent; ScoringError on a wrong length."""
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    if a.ndim == 0 or len(a) != N:
        raise ScoringError(f'{name}: {0 if a.ndim == 0 else len(a)} rows, expected {N}')
    if width is not None:
        a = a.reshape(N, width) if N == 0 else a.reshape(N, -1)
        if a.shape[1] != width:
            raise ScoringError(f'{name}: {a.shape[1]} columns, expected {width}')
    return a


def _with_truth(meas: np.ndarray, truth: np.ndarray | None) -> tuple[np.ndarray, str]:
    """
    Return the scored series and its source.

    The series is the truth in rows that have it (all finite), the measurement elsewhere.
    """
    if truth is None or len(meas) == 0:
        return meas, MEASURED if truth is None else TRUE
    has = np.isfinite(truth.reshape(len(truth), -1)).all(axis=1)
    if not has.any():
        return meas, MEASURED
    out = np.where(has.reshape((-1,) + (1,) * (meas.ndim - 1)), truth, meas)
    return out, TRUE if has.all() else MIXED


def convergence_step(d: np.ndarray, below: float = CONVERGED_BELOW,
                     hold: int = CONVERGED_FOR) -> int:
    """First index k with d[k .. k + hold] all < ``below`` [m] (-1: never)."""
    ok = np.asarray(d, dtype=float) < below   # NaN counts as not below
    w = hold + 1
    if len(ok) < w:
        return -1
    c = np.concatenate([[0], np.cumsum(ok)])
    full = np.flatnonzero(c[w:] - c[:-w] == w)
    return int(full[0]) if len(full) else -1


def longest_true_run(mask: np.ndarray) -> int:
    """Length of the longest run of consecutive True values."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return int((edges[1::2] - edges[::2]).max()) if len(edges) else 0


def _is_held(codes: np.ndarray) -> np.ndarray:
    held = {int(c) for c in StepCode if c.held}
    return np.isin(codes, list(held))


def _per_row(bound, n: int) -> np.ndarray:
    """Return a tension bound as one value per row: a number (the same for every row) or (n,)."""
    b = np.asarray(bound, dtype=float)
    if b.ndim == 0:
        return np.full(n, float(b))
    if b.shape != (n,):
        raise ValueError(f'per-step tension bounds: {b.shape} for {n} rows')
    return b


def _tension_stats(tendons: np.ndarray, tau_min, tau_max):
    finite = np.isfinite(tendons).all(axis=1)
    tt = tendons[finite]
    b_lo = _per_row(tau_min, len(tendons))[finite][:, None]
    b_hi = _per_row(tau_max, len(tendons))[finite][:, None]
    viol = int(np.sum(np.any((tt < b_lo - TENSION_TOL) | (tt > b_hi + TENSION_TOL),
                             axis=1)))
    lo = tuple(float(v) for v in (tt.min(axis=0) if len(tt) else [np.nan]))
    hi = tuple(float(v) for v in (tt.max(axis=0) if len(tt) else [np.nan]))
    return tt, viol, lo, hi


def _tendons(tau: np.ndarray, N: int) -> np.ndarray:
    if tau.ndim == 2:
        return tau[:, 1:] if tau.shape[1] > 1 else tau
    return tau.reshape(N, -1) if N else tau.reshape(0, 1)


def _limit_diagnosis(off: np.ndarray, tendons: np.ndarray, tau_pred: np.ndarray | None,
                     tau_min, tau_max, y: np.ndarray | None, y_min, y_max,
                     names: tuple[str, ...] | None) -> str:
    """
    Return the physical limit active on most steps off the path (``off`` (N,) mask), or ''.

    tendons (N, nt) the scored tendon tensions [N]; tau_pred (N, n) the QP's predicted
    tensions (tendons in 1..) or None; y (N, n) actuator positions [m] with their travel
    ``y_min``, ``y_max`` (n,) [m] (None: unknown); names (n,) actuator names.
    """
    n_off = int(off.sum())
    if n_off == 0:
        return ''
    N = len(off)
    lo = _per_row(tau_min, N)[:, None]
    hi = _per_row(tau_max, N)[:, None]
    near = BOUND_NEAR * (hi - lo)
    t = tendons
    if tau_pred is not None:
        tp = _tendons(np.asarray(tau_pred, dtype=float), N)
        if tp.shape == t.shape:
            t = np.where(np.isfinite(tp), tp, t)
    with np.errstate(invalid='ignore'):
        at_hi = (t >= hi - near)[off]
        at_lo = (t <= lo + near)[off]
    nm = (lambda j: names[j + 1]) if names and len(names) == t.shape[1] + 1 else (
        lambda j: f'tendon {j + 1}')
    parts = []
    share = float(np.mean(at_hi.any(axis=1) | at_lo.any(axis=1)))
    if share >= LIMIT_SHARE:
        which = []
        for lab, a in (('tau_max', at_hi), ('tau_min', at_lo)):
            cnt = a.sum(axis=0)
            if cnt.max() > 0:
                j = int(np.argmax(cnt))
                which.append(f'{nm(j)} at {lab} on {100.0 * cnt[j] / n_off:.0f} %')
        parts.append(f'tension bound ({", ".join(which)} of the {n_off} steps off the path: '
                     'the reference lies outside the workspace these bounds allow)')
    if y is not None and y_min is not None and y_max is not None:
        yy = np.asarray(y, dtype=float).reshape(N, -1)
        ymin, ymax = np.asarray(y_min, float), np.asarray(y_max, float)
        if yy.shape[1] == len(ymin):
            span = TRAVEL_NEAR * (ymax - ymin)
            with np.errstate(invalid='ignore'):
                at = ((yy <= ymin + span) | (yy >= ymax - span))[off]
            if float(np.mean(at.any(axis=1))) >= LIMIT_SHARE:
                j = int(np.argmax(at.sum(axis=0)))
                act = names[j] if names and len(names) == yy.shape[1] else f'actuator {j}'
                parts.append(f'travel ({act} at its travel limit on '
                             f'{100.0 * at[:, j].mean():.0f} % of the steps off the path)')
    return '; '.join(parts)


def judge(s: Score, tau_max: float, limits: Limits = DEFAULT_LIMITS
          ) -> tuple[list[str], list[str]]:
    """
    Return the verdict's reasons, (failed, degraded) sentences, from a score's statistics.

    They come from the slack steps, the tension excess beyond a bound (``tau_max`` [N], the largest
    upper bound in force, scales ``limits.tension_excess``), the steady-state deviation and the
    share of steps outside the tension bounds, against ``limits``; with the physical limit named
    where there is one. (Never converging, held, probe failure and a fault are :func:`score_run`'s
    own reasons.)
    """
    fail, deg = [], []
    L, f = limits, limits.fail_factor
    src = s.tip_source
    if s.slack_steps:
        fail.append(f'a tendon went slack on {s.slack_steps} steps')
    tmax = (max(s.tension_max) if s.tension_max else float('nan'))
    if s.steps and np.isfinite(s.tension_excess) and not s.slack_steps \
            and s.tension_excess > L.tension_excess * tau_max:
        fail.append(f'a tension went {s.tension_excess:.3f} N beyond its bound (more than '
                    f'{100 * L.tension_excess:g} % of tau_max; largest tension {tmax:.3f} N)')
    if not s.converged:
        return fail, deg
    checks = (
        (s.deviation.mean, L.deviation_mean, f'steady {src} deviation mean', 'mm'),
        (s.deviation.p95, L.deviation_p95, f'steady {src} deviation p95', 'mm'),
        (s.violation_pct, L.violation_pct, 'steps outside the tension bounds', '%'),
    )
    for v, lim, what, unit in checks:
        if not np.isfinite(v):
            continue
        sp = '' if unit == '%' else ' '
        if v > f * lim:
            fail.append(f'{what} {v:.3f}{sp}{unit}, more than {f:g} x its limit '
                        f'{lim:g}{sp}{unit}')
        elif v > lim:
            deg.append(f'{what} {v:.3f}{sp}{unit} above its limit {lim:g}{sp}{unit}')
    if (fail or deg) and s.physical_limit:
        (fail if fail else deg).append('physical limit: ' + s.physical_limit)
    return fail, deg


def _code_stats(codes: np.ndarray | None, dy: np.ndarray | None, N: int
                ) -> tuple[dict, int, int, int]:
    """
    Return the step counts and the longest frozen stretch of N tracking rows.

    Returned as (steps per code name, held steps, recovering steps, longest frozen stretch), from
    codes (N,) or None and dy (N, n) [m] or None (frozen: no motion).
    """
    counts: dict = {}
    held = recovering = 0
    frozen = np.zeros(N, dtype=bool)
    if codes is not None:
        for c, k in sorted(Counter(int(v) for v in codes).items()):
            counts[StepCode(c).name if c in StepCode._value2member_map_ else str(c)] = k
        is_held = _is_held(codes)
        held = int(is_held.sum())
        recovering = int(np.sum(codes == StepCode.RECOVERING))
        frozen |= is_held
    if dy is not None and N:
        dyf = dy.reshape(N, -1)
        known = np.isfinite(dyf).all(axis=1)
        still = known & (np.abs(np.nan_to_num(dyf)) <= FROZEN_DY).all(axis=1)
        frozen = np.where(known, still, frozen)
    return counts, held, recovering, longest_true_run(frozen)


def _run_failures(N: int, conv: int, d: np.ndarray, tip_source: str,
                  codes: np.ndarray | None, held: int, longest: int, probe_failed: bool,
                  probe_reason: str, ended_early: str) -> list[str]:
    """
    Return the failures a run's course shows, in order.

    Those are the probe, no tracking step, never converged, a controller fault, an early end and
    held too long; the statistics' failures are :func:`judge`'s.
    """
    reasons: list[str] = []
    if probe_failed:
        reasons.append('the probe failed' + (f': {probe_reason}' if probe_reason else ''))
    if N == 0:
        if not probe_failed:
            reasons.append('no tracking step: the run never reached the path')
    elif conv < 0:
        best = float(np.nanmin(d)) * 1e3 if np.isfinite(d).any() else float('nan')
        reasons.append(f'never converged: the {tip_source} path deviation never stayed below '
                       f'{CONVERGED_BELOW * 1e3:g} mm for {CONVERGED_FOR + 1} consecutive '
                       f'steps (smallest {best:.3f} mm, {N} tracking steps)')
    if codes is not None and N and np.any(codes == StepCode.FAULT_REFUSED):
        first = int(np.flatnonzero(codes == StepCode.FAULT_REFUSED)[0])
        reasons.append(f'controller fault from tracking step {first}: every measurement was '
                       'refused (FAULT_REFUSED: a plausibility gate or bad input for '
                       'measurement_timeout); it held for good')
    if ended_early:
        reasons.append(ended_early)
    if N and held > HELD_FAIL_FRACTION * N:
        reasons.append(f'held for {held} of {N} tracking steps ({100.0 * held / N:.1f} %, more '
                       f'than {100 * HELD_FAIL_FRACTION:g} %); longest frozen stretch '
                       f'{longest} steps')
    return reasons


def score_run(x: np.ndarray, x_d: np.ndarray, path: ReferencePath, tau: np.ndarray,
              tau_min: float | np.ndarray, tau_max: float | np.ndarray,
              qp_code: np.ndarray | None = None,
              qp_time: np.ndarray | None = None, rate: float | None = None, *,
              x_true: np.ndarray | None = None, tau_true: np.ndarray | None = None,
              dy: np.ndarray | None = None, probe_failed: bool = False,
              probe_reason: str = '', limits: Limits = DEFAULT_LIMITS,
              tau_pred: np.ndarray | None = None, y: np.ndarray | None = None,
              y_min: np.ndarray | None = None, y_max: np.ndarray | None = None,
              names: tuple[str, ...] | None = None, ended_early: str = '',
              degraded_by: str = '') -> Score:
    """
    Score the tracking rows of a run (spec section 7; see the module docstring).

    ``ended_early``: why the run stopped before its last tracking step ('' when it did not): a
    failure reason of its own. ``degraded_by``: a reason the run is at best degraded (a recording
    that ends before the run did).

    x, x_d (N, m) [m]: measured tip and reference; tau (N, n) [N] measured tensions with
    the tendons in columns 1..; tau_min, tau_max [N]: the tension bounds, numbers or (N,)
    (the bounds in force at each row); qp_code (N,) StepCode values; qp_time (N,) [s]; rate:
    achieved step rate [Hz] (reported as is); x_true (N, m) [m] and tau_true (N, n) [N]:
    the truth (None or NaN rows where the run lacks it); dy (N, n) [m] commanded
    increments (for the frozen stretch); probe_failed / probe_reason: the run's probe
    failed (before these rows), and why. Raises :class:`ScoringError` on mismatched rows.
    """
    x = np.asarray(x, dtype=float)
    N = len(x)
    x_d = _rows(x_d, N, 'x_d')
    tau = _rows(tau, N, 'tau')
    x_true = _rows(x_true, N, 'x_true', x.shape[1] if x.ndim == 2 else None)
    tau_true = _rows(tau_true, N, 'tau_true', tau.shape[1] if tau.ndim == 2 else None)
    dy = _rows(dy, N, 'dy')
    codes = None if qp_code is None else np.asarray(qp_code).astype(np.int64).reshape(N)

    xs, tip_source = _with_truth(x, x_true)
    ts, tension_source = _with_truth(tau, None if tau_true is None
                                     else tau_true.reshape(tau.shape))

    def tip_series(p):
        e = np.linalg.norm(p - x_d, axis=1) if N else np.zeros(0)
        d = path.deviation(p) if N else np.zeros(0)
        return e, d

    e, d = tip_series(xs)
    conv = convergence_step(d)
    steady = np.zeros(N, dtype=bool)
    if conv >= 0:
        steady[conv + 1:] = True

    def edge_of(p, dev):
        if not len(path.vertices):
            return None
        away = path.vertex_distance(p) > VERTEX_EXCLUSION if N else np.zeros(0, bool)
        return Stats.of(dev[steady & away])

    edge = edge_of(xs, d)
    if tip_source == MEASURED:
        em, dm, edge_m = e, d, edge
    else:
        em, dm = tip_series(x)
        edge_m = edge_of(x, dm)

    tt, viol, t_lo, t_hi = _tension_stats(_tendons(ts, N), tau_min, tau_max)
    _, viol_m, m_lo, m_hi = _tension_stats(_tendons(tau, N), tau_min, tau_max)
    t_bb = tt.mean(axis=1)   # the mean tendon tension (eq. 6 for two)

    counts, held, recovering, longest = _code_stats(codes, dy, N)
    reasons = _run_failures(N, conv, d, tip_source, codes, held, longest, probe_failed,
                            probe_reason, ended_early)

    # the largest distance of a scored tension beyond a bound [N], and the off-path steps'
    # physical limit
    excess = 0.0
    if len(tt):
        fin = np.isfinite(_tendons(ts, N)).all(axis=1)
        b_lo = _per_row(tau_min, N)[fin][:, None]
        b_hi = _per_row(tau_max, N)[fin][:, None]
        excess = float(max(0.0, np.max(np.maximum(b_lo - tt, tt - b_hi))))
    dev_lim = limits.deviation_mean * 1e-3
    with np.errstate(invalid='ignore'):
        off = steady & (d > dev_lim)
    dev_st = Stats.of(d[steady])
    off_path = N and (dev_st.mean > limits.deviation_mean or dev_st.p95 > limits.deviation_p95)
    physical = _limit_diagnosis(off, _tendons(ts, N), tau_pred, tau_min, tau_max, y, y_min,
                                y_max, names) if off_path else ''
    qt = np.asarray(qp_time, dtype=float) if qp_time is not None else np.zeros(0)
    qt = qt[np.isfinite(qt)]
    score = Score(
        path=path.shape, steps=N, converged=conv >= 0, convergence_step=conv,
        error=Stats.of(e[steady]), deviation=Stats.of(d[steady]), edge_deviation=edge,
        tension_min=t_lo, tension_max=t_hi,
        t_bb_min=float(t_bb.min()) if len(tt) else np.nan,
        t_bb_max=float(t_bb.max()) if len(tt) else np.nan,
        tension_violations=viol, slack_steps=int(np.sum(np.any(tt <= 1e-9, axis=1))),
        status_counts=counts,
        qp_time_median_ms=float(np.median(qt) * 1e3) if len(qt) else np.nan,
        qp_time_p99_ms=float(np.percentile(qt, 99) * 1e3) if len(qt) else np.nan,
        step_rate_hz=float(rate) if rate else np.nan,
        tip_source=tip_source, tension_source=tension_source,
        measured_error=Stats.of(em[steady]), measured_deviation=Stats.of(dm[steady]),
        measured_edge_deviation=edge_m, measured_tension_min=m_lo, measured_tension_max=m_hi,
        measured_tension_violations=viol_m, held_steps=held, recovering_steps=recovering,
        longest_frozen=longest, probe_failed=bool(probe_failed),
        violation_pct=100.0 * viol / N if N else 0.0, tension_excess=excess,
        physical_limit=physical, limits=limits,
    )
    hi_max = float(np.nanmax(_per_row(tau_max, max(N, 1)))) if N else float(
        np.max(np.asarray(tau_max, dtype=float)))
    more_fail, degraded = judge(score, hi_max, limits)
    if degraded_by:
        degraded = degraded + [degraded_by]
    reasons = reasons + more_fail
    return replace(score, failed=bool(reasons), fail_reasons=reasons,
                   degraded=bool(degraded) and not reasons,
                   degraded_reasons=[] if reasons else degraded)


def probe_failure(log) -> tuple[bool, str]:
    """(failed, reason) of a RunLog's probe: any PROBE_FAILED code in the log."""
    codes = np.asarray(log.qp_code)
    failed = bool(np.any(codes == StepCode.PROBE_FAILED))
    reason = str(getattr(log, 'reason', '') or '')
    return failed, (reason if failed and reason not in ('path complete', 'probe_failed')
                    else '')


def ended_early(log, failed: bool) -> str:
    """
    Return why a RunLog stopped before its last tracking step, or ''.

    A log stopped early has fewer tracking rows than the path and ``max_steps`` ask for: a plant
    failure, a killed or stopped graph, a time limit. The answer is '' when it did not stop early
    or when another failure says it (the probe failed, a controller fault).
    """
    if failed:
        return ''
    codes = np.asarray(log.qp_code)
    if np.any(codes == StepCode.FAULT_REFUSED):
        return ''
    try:
        want = tracking_steps(log.cfg, log.path)
    except (KeyError, TypeError, ValueError, AttributeError):
        return ''
    # how far the run got: its last step from the tracking start on (the closing DONE
    # step not); a recording with gaps (a restarted recorder) still got to its end
    k = np.asarray(log.k)
    start = int(getattr(log, 'probe_steps', 0) or 0)
    reached = k[(k >= start) & (np.asarray(log.phase) != int(Phase.DONE))]
    got = int(reached.max()) - start + 1 if len(reached) else 0
    if got >= want:
        return ''
    reason = str(getattr(log, 'reason', '') or '')
    why = '' if not reason or reason.startswith('path complete') else f' ({reason})'
    if (getattr(log, 'meta', None) or {}).get('partial_recording'):
        return (f"the recording ends after {got} of the run's {want} tracking steps (a "
                'partial bag: the scores are of what was recorded)')
    return f'the run ended after {got} of its {want} tracking steps{why}'


def score_log(log, rate: float | None = None, bounds: tuple | None = None,
              limits: Limits = DEFAULT_LIMITS) -> Score:
    """
    Score a :class:`~continuum_control.core.loop.RunLog` (its tracking rows).

    It scores the true tip and tensions where the log has them (``x_true``, ``tau_true``), the
    measured ones otherwise, with the measured statistics beside. The tension bounds in force at
    each row are ``bounds``, ``(tau_min, tau_max)``, each (len(log),) [N] (a run whose bounds
    changed live); default the configured ``tau_min`` / ``tau_max``. ``limits``: the verdict's
    (:class:`Limits`). The physical-limit diagnosis reads the log's predicted tensions
    ``tau_pred``, positions ``y`` and the configured travel.
    """
    m = log.tracking
    tau_true = getattr(log, 'tau_true', None)
    failed, why = probe_failure(log)
    if bounds is None:
        lo, hi = float(log.cfg['tau_min']), float(log.cfg['tau_max'])
    else:
        lo, hi = (np.asarray(b, dtype=float)[m] for b in bounds)
    return score_run(log.x[m], log.x_d[m], log.path, log.tau[m], lo, hi,
                     log.qp_code[m], log.qp_time[m], rate,
                     x_true=None if log.x_true is None else log.x_true[m],
                     tau_true=None if tau_true is None else np.asarray(tau_true)[m],
                     dy=None if log.dy is None else log.dy[m],
                     probe_failed=failed, probe_reason=why, limits=limits,
                     **_end_of(log, failed), **_travel_of(log, m))


def _end_of(log, failed: bool) -> dict:
    """
    score_run's ``ended_early`` / ``degraded_by`` of a RunLog.

    The supervisor's failure (``meta['supervisor_failure']``, from the bag) and :func:`ended_early`
    (of a partial recording, ``meta['partial_recording']``: degraded, not failed).
    """
    meta = getattr(log, 'meta', None) or {}
    early = ended_early(log, failed)
    partial = bool(early) and bool(meta.get('partial_recording'))
    fail = [str(meta.get('supervisor_failure') or ''), '' if partial else early]
    return {'ended_early': '; '.join(filter(None, fail)),
            'degraded_by': early if partial else ''}


def _travel_of(log, m: np.ndarray) -> dict:
    """Return the diagnosis inputs of a log (what it has of them): tau_pred, y, travel, names."""
    out: dict = {}
    tp = getattr(log, 'tau_pred', None)
    if tp is not None:
        out['tau_pred'] = np.asarray(tp, dtype=float)[m]
    y = getattr(log, 'y', None)
    cfg = getattr(log, 'cfg', None)
    try:
        y0 = cfg.y0
        out['y_min'] = y0 + cfg.arr('travel_min')
        out['y_max'] = y0 + cfg.arr('travel_max')
        out['names'] = tuple(cfg.actuator_names)
        if y is not None:
            out['y'] = np.asarray(y, dtype=float)[m]
    except (AttributeError, KeyError, TypeError, ValueError):
        out.pop('y_min', None)
        out.pop('y_max', None)
    return out


def _fmt(v: float, nd: int = 3) -> str:
    """
    Return a table value: ``-`` for none (NaN), ``inf`` / ``-inf`` as such.

    A huge or tiny magnitude in ``g`` form (no 300-digit floats), else ``nd`` decimals.
    """
    if v is None or np.isnan(v):
        return '-'
    if not np.isfinite(v):
        return 'inf' if v > 0 else '-inf'
    if abs(v) >= 1e6:
        return f'{v:.{nd + 1}g}'
    return f'{v:.{nd}f}'


def _source_text(s: Score) -> str:
    def one(src):
        return {TRUE: 'true', MIXED: 'true where recorded, else measured'}.get(
            src, 'measured (no ground truth)')
    if s.tip_source == s.tension_source:
        return one(s.tip_source)
    return f'tip {one(s.tip_source)}, tensions {one(s.tension_source)}'


def _mean_rms(st: Stats | None) -> str:
    return '-' if st is None else f'{_fmt(st.mean)} / {_fmt(st.rms)}'


def score_rows(s: Score) -> list[tuple[str, str]]:
    """
    (label, value) rows of one score, for tables.

    The unprefixed rows are the scored series (``scored tip / tensions`` says which); ``measured
    ...`` rows the measurement.
    """
    rows = [
        ('result', {FAILED: 'FAILED', DEGRADED: 'DEGRADED'}.get(s.verdict, 'ok')),
        ('limits dev mean / p95 [mm], oob', s.limits.text()),
        ('scored tip / tensions', _source_text(s)),
        ('steps (tracking)', str(s.steps)),
        ('converged at step', str(s.convergence_step) if s.converged else 'never'),
        ('error mean / rms [mm]', f'{_fmt(s.error.mean)} / {_fmt(s.error.rms)}'),
        ('error p95 / max [mm]', f'{_fmt(s.error.p95)} / {_fmt(s.error.max)}'),
        ('deviation mean / rms [mm]', f'{_fmt(s.deviation.mean)} / {_fmt(s.deviation.rms)}'),
        ('deviation p95 / max [mm]', f'{_fmt(s.deviation.p95)} / {_fmt(s.deviation.max)}'),
    ]
    if s.edge_deviation is not None:
        e = s.edge_deviation
        rows.append(('edge dev mean / max [mm]', f'{_fmt(e.mean)} / {_fmt(e.max)}'))
    rows += [
        ('measured error mean / rms [mm]', _mean_rms(s.measured_error)),
        ('measured deviation mean / rms [mm]', _mean_rms(s.measured_deviation)),
    ]
    if s.measured_deviation is not None:
        md = s.measured_deviation
        rows.append(('measured deviation p95 / max [mm]', f'{_fmt(md.p95)} / {_fmt(md.max)}'))
    if s.measured_edge_deviation is not None:
        e = s.measured_edge_deviation
        rows.append(('measured edge dev mean / max [mm]', f'{_fmt(e.mean)} / {_fmt(e.max)}'))
    rows += [
    ]
    if len(s.tension_min) == 2:
        rows += [
            ('tendon L min / max [N]', f'{_fmt(s.tension_min[0])} / {_fmt(s.tension_max[0])}'),
            ('tendon R min / max [N]',
             f'{_fmt(s.tension_min[-1])} / {_fmt(s.tension_max[-1])}')]
    else:
        rows += [(f'tendon {j + 1} min / max [N]', f'{_fmt(lo)} / {_fmt(hi)}')
                 for j, (lo, hi) in enumerate(zip(s.tension_min, s.tension_max))]
    rows += [
        ('T_bb min / max [N]', f'{_fmt(s.t_bb_min)} / {_fmt(s.t_bb_max)}'),
        ('steps outside tension bounds', str(s.tension_violations)
         + (f' ({s.violation_pct:.2f} %, up to {s.tension_excess:.3f} N beyond)'
            if s.tension_violations else '')),
        ('steps with a slack tendon', str(s.slack_steps)),
    ]
    if s.physical_limit and (s.failed or s.degraded):
        rows.append(('physical limit', '; '.join(p.split(' (')[0]
                                                 for p in s.physical_limit.split('; '))))
    if s.measured_tension_min:
        lo, hi = min(s.measured_tension_min), max(s.measured_tension_max)
        rows.append(('measured tendons min / max [N]', f'{_fmt(lo)} / {_fmt(hi)}'))
    rows += [
        ('measured steps outside bounds', str(s.measured_tension_violations)),
        ('QP status', ', '.join(f'{k.lower()} {v}' for k, v in s.status_counts.items()) or '-'),
        ('held / recovering steps', f'{s.held_steps} / {s.recovering_steps}'),
        ('longest frozen stretch [steps]', str(s.longest_frozen)),
        ('QP solve median / p99 [ms]', f'{_fmt(s.qp_time_median_ms, 4)} / '
                                       f'{_fmt(s.qp_time_p99_ms, 4)}'),
        ('step rate [Hz]', _fmt(s.step_rate_hz, 0)),
    ]
    return rows


def failure_lines(scores: Mapping[str, Score]) -> list[str]:
    """One ``FAILED: <run>: <reason>`` line per failed run (reasons joined by '; ')."""
    return [f'FAILED: {name}: ' + '; '.join(s.fail_reasons or ['failed'])
            for name, s in scores.items() if s.failed]


def degraded_lines(scores: Mapping[str, Score]) -> list[str]:
    """One ``DEGRADED: <run>: <reason>`` line per degraded run (reasons joined by '; ')."""
    return [f'DEGRADED: {name}: ' + '; '.join(s.degraded_reasons or ['degraded'])
            for name, s in scores.items() if s.degraded and not s.failed]


def verdict_exit(scores: Mapping[str, Score], strict: bool = False) -> int:
    """
    Return the exit status of a set of scored runs.

    1 when one failed (or, ``strict``, one is degraded), else 0.
    """
    bad = any(s.failed or (strict and s.degraded) for s in scores.values())
    return 1 if bad else 0


def format_table(scores: Mapping[str, Score]) -> str:
    """Return runs side by side: one column per run, one row per metric."""
    names = list(scores)
    cols = [score_rows(scores[n]) for n in names]
    if not cols:
        return '(no runs)'
    labels = [r[0] for r in max(cols, key=len)]
    table = [['metric'] + names]
    for lab in labels:
        row = [lab]
        for c in cols:
            row.append(dict(c).get(lab, '-'))
        table.append(row)
    widths = [max(len(r[i]) for r in table) for i in range(len(table[0]))]
    lines = ['  '.join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in table]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)
