"""The closed loop in one process: probe, then track, on any plant and path.

It runs the same sequence of steps that the node graph runs in lockstep (see
docs/DESIGN.md): at measurement k the estimator pairs the increment of step k-1 with the
motion it caused, then the controller answers measurement k. The result is a
:class:`RunLog`: one row per answered measurement, every quantity the paper plots.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from .controller import ControllerCore
from .estimator import ModelEstimator
from .params import Config, validate
from .paths import ReferencePath, path_for
from .plants import Plant, make_plant
from .probe import Probe, probe_step_count, surrogate_jacobian
from .status import EstimatorCode, StepCode

PROBE, TRACK = 0, 1


@dataclass
class RunLog:
    """Time series of one run, row k = measurement k and the answer to it.

    t (N,) [s]; k (N,); phase (N,) 0 probe / 1 track; x, x_true, x_d (N, m) [m] (x_d NaN
    while probing); y, tau (N, n) [m], [N]; t_bb (N,) [N]; dy (N, n) [m]; dx_cmd (N, m) [m];
    qp_code (N,) StepCode; qp_time (N,) OSQP solve time [s]; step_time (N,) whole controller
    step [s]; tau_pred (N, n) [N]; J (N, m, n); K (N, n, n); est_code (N,) EstimatorCode;
    backbone (N, 21, 3) [m] (only when requested); tau_true (N, n) [N] the true tensions
    (simulated plants; None when the run does not have them).
    """

    cfg: Config
    path: ReferencePath
    t: np.ndarray
    k: np.ndarray
    phase: np.ndarray
    x: np.ndarray
    x_true: np.ndarray
    x_d: np.ndarray
    y: np.ndarray
    tau: np.ndarray
    t_bb: np.ndarray
    dy: np.ndarray
    dx_cmd: np.ndarray
    qp_code: np.ndarray
    qp_time: np.ndarray
    step_time: np.ndarray
    tau_pred: np.ndarray
    J: np.ndarray
    K: np.ndarray
    est_code: np.ndarray
    backbone: np.ndarray | None = None
    tau_true: np.ndarray | None = None
    probe_steps: int = 0
    reason: str = 'path complete'
    wall_time: float = 0.0
    meta: dict = field(default_factory=dict)

    @property
    def tracking(self) -> np.ndarray:
        """Boolean mask of the tracking rows."""
        return self.phase == TRACK

    def __len__(self) -> int:
        return len(self.t)


def total_steps(cfg: Mapping, path: ReferencePath) -> int:
    """Probe steps plus tracking steps (one per reference point, or ``max_steps``)."""
    n_track = len(path.points) if int(cfg['max_steps']) <= 0 else int(cfg['max_steps'])
    return probe_step_count(cfg) + n_track


def reference_at(path: ReferencePath, cfg: Mapping, k: int) -> np.ndarray | None:
    """The reference for step k, or None while probing (past the end: the last point)."""
    j = k - probe_step_count(cfg)
    if j < 0:
        return None
    return path.points[min(j, len(path.points) - 1)]


def run_closed_loop(cfg: Config | Mapping | None = None, *, plant: Plant | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    record_backbone: bool = False) -> RunLog:
    """Run probe + tracking in one process and return the time series."""
    cfg = cfg if isinstance(cfg, Config) else validate(cfg or {})
    path = path_for(cfg)
    plant = plant or make_plant(cfg)
    n, m = cfg.n_act, plant.dim
    P = probe_step_count(cfg)
    N = total_steps(cfg, path)
    nan = np.nan
    log = {name: np.full((N,) + shape, nan) for name, shape in (
        ('t', ()), ('x', (m,)), ('x_true', (m,)), ('x_d', (m,)), ('y', (n,)), ('tau', (n,)),
        ('t_bb', ()), ('dy', (n,)), ('dx_cmd', (m,)), ('qp_time', ()), ('step_time', ()),
        ('tau_pred', (n,)), ('J', (m, n)), ('K', (n, n)), ('tau_true', (n,)))}
    k_arr = np.arange(N)
    phase = np.zeros(N, dtype=np.int8)
    qp_code = np.zeros(N, dtype=np.int16)
    est_code = np.zeros(N, dtype=np.int16)
    backbone = np.full((N, 21, 3), nan) if record_backbone else None

    ctrl = ControllerCore(cfg, m)
    model = ModelEstimator(cfg)
    probe = Probe(cfg) if P > 0 else None
    reason = 'path complete'
    J_init = K_init = None
    meas = plant.reset()
    prev = None
    prev_dy = None
    prev_tracking = False
    t_start = time.perf_counter()
    rows = N
    for k in range(N):
        # --- estimator: pair the increment of step k-1 with the motion it caused
        if prev_tracking:
            est = model.update(prev_dy, meas.x - prev.x, meas.tau - prev.tau)
            est_code[k] = est.code
        elif k == 0 and probe is None:
            J_init, K_init = surrogate_jacobian(cfg)
            est_code[k] = model.initialise(J_init, K_init).code
        else:
            est_code[k] = EstimatorCode.NO_PAIR if model.ready else EstimatorCode.WAITING
        # --- controller
        t0 = time.perf_counter()
        if k < P:
            dy = probe.command(meas.x, meas.tau)
            code = StepCode.PROBE_FAILED if probe.failed else StepCode.PROBING
            if probe.done:
                J_init, K_init = probe.J, probe.K
                model.initialise(J_init, K_init)
            tracking = False
        else:
            x_d = reference_at(path, cfg, k)
            res = ctrl.step(meas.x, x_d, meas.tau, meas.y, model.J, model.K)
            dy, code, tracking = res.dy, res.code, True
            log['x_d'][k] = x_d
            log['dx_cmd'][k] = res.dx_cmd
            log['J'][k] = model.J
            log['K'][k] = model.K
            if res.qp is not None:
                log['qp_time'][k] = res.qp.solve_time
                log['tau_pred'][k] = res.qp.tau_pred
        log['step_time'][k] = time.perf_counter() - t0
        phase[k] = TRACK if tracking else PROBE
        qp_code[k] = code
        log['t'][k] = meas.t
        log['x'][k] = meas.x
        log['x_true'][k] = meas.x_true
        log['y'][k] = meas.y
        log['tau'][k] = meas.tau
        log['tau_true'][k] = meas.tau_true
        log['t_bb'][k] = meas.t_bb
        log['dy'][k] = dy
        if backbone is not None:
            backbone[k] = plant.backbone(21)
        if progress is not None:
            progress(k + 1, N)
        if code == StepCode.PROBE_FAILED:
            reason = probe.reason
            rows = k + 1
            break
        prev, prev_dy, prev_tracking = meas, dy, tracking
        meas = plant.step(dy)
    sl = slice(0, rows)
    return RunLog(cfg=cfg, path=path, k=k_arr[sl], phase=phase[sl], qp_code=qp_code[sl],
                  est_code=est_code[sl], backbone=None if backbone is None else backbone[sl],
                  probe_steps=P, reason=reason, wall_time=time.perf_counter() - t_start,
                  meta={'J0': J_init, 'K0': K_init, 'plant': cfg['plant']},
                  **{name: a[sl] for name, a in log.items()})
