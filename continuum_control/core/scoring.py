"""Scoring of a run, exactly as spec section 7 defines it.

Inputs are the tracking rows only (the probe is not scored): measured tip x (N, m) and
reference x_d (N, m) [m], tensions tau (N, n) [N], the controller's step codes and QP
solve times [s]. Distances are reported in mm, times in ms.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Mapping

import numpy as np

from .paths import ReferencePath
from .status import StepCode

CONVERGED_BELOW = 0.002   # [m] convergence: first step with e_k < 2 mm
VERTEX_EXCLUSION = 0.005  # [m] edge error leaves out points within 5 mm of a vertex
TENSION_TOL = 1e-4        # [N] a tension counts as outside its bounds past this (solver tolerance)


@dataclass(frozen=True)
class Stats:
    """mean, RMS, 95th percentile and max [mm] of a series (NaN when empty)."""

    mean: float
    rms: float
    p95: float
    max: float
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
    """The score of one run (tracking phase)."""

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

    def as_dict(self) -> dict:
        return asdict(self)


def score_run(x: np.ndarray, x_d: np.ndarray, path: ReferencePath, tau: np.ndarray,
              tau_min: float, tau_max: float, qp_code: np.ndarray | None = None,
              qp_time: np.ndarray | None = None, rate: float | None = None) -> Score:
    """Score the tracking rows of a run (spec section 7).

    x, x_d (N, m) [m]; tau (N, n) [N] with the tendons in columns 1..; qp_code (N,)
    StepCode values; qp_time (N,) [s]; rate: achieved step rate [Hz] (reported as is).
    """
    x = np.asarray(x, dtype=float)
    x_d = np.asarray(x_d, dtype=float)
    tau = np.asarray(tau, dtype=float)
    N = len(x)
    e = np.linalg.norm(x - x_d, axis=1) if N else np.zeros(0)
    below = np.flatnonzero(e < CONVERGED_BELOW)
    conv = int(below[0]) if len(below) else -1
    steady = np.zeros(N, dtype=bool)
    if conv >= 0:
        steady[conv + 1:] = True
    d = path.deviation(x) if N else np.zeros(0)
    edge = None
    if len(path.vertices):
        away = path.vertex_distance(x) > VERTEX_EXCLUSION if N else np.zeros(0, bool)
        edge = Stats.of(d[steady & away])
    tendons = tau[:, 1:] if tau.ndim == 2 and tau.shape[1] > 1 else tau.reshape(N, -1)
    finite = np.isfinite(tendons).all(axis=1)
    tt = tendons[finite]
    viol = int(np.sum(np.any((tt < tau_min - TENSION_TOL) | (tt > tau_max + TENSION_TOL), axis=1)))
    t_bb = tt.mean(axis=1) if tt.shape[1] == 2 else tt[:, :2].mean(axis=1)
    counts: dict = {}
    if qp_code is not None:
        for c, k in sorted(Counter(int(v) for v in np.asarray(qp_code)).items()):
            counts[StepCode(c).name if c in StepCode._value2member_map_ else str(c)] = k
    qt = np.asarray(qp_time, dtype=float) if qp_time is not None else np.zeros(0)
    qt = qt[np.isfinite(qt)]
    return Score(
        path=path.shape, steps=N, converged=conv >= 0, convergence_step=conv,
        error=Stats.of(e[steady]), deviation=Stats.of(d[steady]), edge_deviation=edge,
        tension_min=tuple(float(v) for v in (tt.min(axis=0) if len(tt) else [np.nan])),
        tension_max=tuple(float(v) for v in (tt.max(axis=0) if len(tt) else [np.nan])),
        t_bb_min=float(t_bb.min()) if len(tt) else np.nan,
        t_bb_max=float(t_bb.max()) if len(tt) else np.nan,
        tension_violations=viol, slack_steps=int(np.sum(np.any(tt <= 1e-9, axis=1))),
        status_counts=counts,
        qp_time_median_ms=float(np.median(qt) * 1e3) if len(qt) else np.nan,
        qp_time_p99_ms=float(np.percentile(qt, 99) * 1e3) if len(qt) else np.nan,
        step_rate_hz=float(rate) if rate else np.nan,
    )


def score_log(log, rate: float | None = None) -> Score:
    """Score a :class:`~continuum_control.core.loop.RunLog` (its tracking rows)."""
    m = log.tracking
    return score_run(log.x[m], log.x_d[m], log.path, log.tau[m], float(log.cfg['tau_min']),
                     float(log.cfg['tau_max']), log.qp_code[m], log.qp_time[m], rate)


def _fmt(v: float, nd: int = 3) -> str:
    return '-' if v is None or not np.isfinite(v) else f'{v:.{nd}f}'


def score_rows(s: Score) -> list[tuple[str, str]]:
    """(label, value) rows of one score, for tables."""
    rows = [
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
        ('tendon L min / max [N]', f'{_fmt(s.tension_min[0])} / {_fmt(s.tension_max[0])}'),
        ('tendon R min / max [N]', f'{_fmt(s.tension_min[-1])} / {_fmt(s.tension_max[-1])}'),
        ('T_bb min / max [N]', f'{_fmt(s.t_bb_min)} / {_fmt(s.t_bb_max)}'),
        ('steps outside tension bounds', str(s.tension_violations)),
        ('steps with a slack tendon', str(s.slack_steps)),
        ('QP status', ', '.join(f'{k.lower()} {v}' for k, v in s.status_counts.items()) or '-'),
        ('QP solve median / p99 [ms]', f'{_fmt(s.qp_time_median_ms, 4)} / '
                                       f'{_fmt(s.qp_time_p99_ms, 4)}'),
        ('step rate [Hz]', _fmt(s.step_rate_hz, 0)),
    ]
    return rows


def format_table(scores: Mapping[str, Score]) -> str:
    """Runs side by side: one column per run, one row per metric."""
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
