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
The closed loop in one process: probe, then track, on any plant and path.

It runs the same sequence of steps that the node graph runs in lockstep (see
docs/DESIGN.md): at measurement k the estimator pairs the increment of step k-1 with the
motion it caused, then the controller answers measurement k. The controller half is the
node's own: a :class:`.session.ControllerSession` takes the joined measurement (tip,
tensions, the reference the trajectory node would send, the estimator's J and K, gated
as the node gates them) and decides; the estimator half does with the probe's status
what the estimator node does with it. The result is a
:class:`RunLog`: one row per answered measurement, every quantity the paper plots.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Callable, Mapping

import numpy as np

from .estimator import ModelEstimator
from .params import Config, validate
from .paths import path_for, ReferencePath
from .plants import make_plant, Plant, PlantFailure
from .probe import probe_step_count, surrogate_jacobian
from .session import (  # noqa: F401  (tracking_steps, total_steps: re-exported)
    ControllerSession,
    Estimate,
    Inputs,
    Joints,
    OCCLUDED,
    reference_at,
    total_steps,
    tracking_steps,
)
from .status import EstimatorCode, Phase

#: ``RunLog.phase`` codes (aliases of :class:`.status.Phase`, the one definition)
PROBE, TRACK = int(Phase.PROBE), int(Phase.TRACK)


@dataclass
class RunLog:
    """
    Time series of one run, row k = measurement k and the answer to it.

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


def run_closed_loop(cfg: Config | Mapping | None = None, *, plant: Plant | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    record_backbone: bool = False,
                    occluded: Callable[[int], bool] | None = None) -> RunLog:
    """
    Run probe + tracking in one process and return the time series.

    The probe's length depends on what it measures (delay, dead band); tracking starts at
    the step after the one that brought the robot home, and lasts ``tracking_steps``.
    ``occluded(k)``: the tracking steps whose tip the tracker does not see (the session
    gets ``OCCLUDED``, the estimator no pair); ``meta['x_predicted']`` then holds the
    tip predicted on each of them, ``{k: (m,)}``.
    """
    cfg = cfg if isinstance(cfg, Config) else validate(cfg or {})
    path = path_for(cfg)
    plant = plant or make_plant(cfg)
    n, m = cfg.n_act, plant.dim
    n_track = tracking_steps(cfg, path)
    nan = np.nan
    fields = (('t', ()), ('x', (m,)), ('x_true', (m,)), ('x_d', (m,)), ('y', (n,)),
              ('tau', (n,)), ('t_bb', ()), ('dy', (n,)), ('dx_cmd', (m,)), ('qp_time', ()),
              ('step_time', ()), ('tau_pred', (n,)), ('J', (m, n)), ('K', (n, n)),
              ('tau_true', (n,)))
    cap = [max(16, probe_step_count(cfg) + n_track)]
    log = {name: np.full((cap[0],) + shape, nan) for name, shape in fields}
    ints = {'phase': np.zeros(cap[0], dtype=np.int8), 'qp_code': np.zeros(cap[0], np.int16),
            'est_code': np.zeros(cap[0], np.int16)}
    backbone = [] if record_backbone else None

    def grow(k: int) -> None:
        if k < cap[0]:
            return
        new = 2 * cap[0]
        for d in (log, ints):
            for name, a in d.items():
                b = np.full((new,) + a.shape[1:], nan) if a.dtype.kind == 'f' else \
                    np.zeros((new,) + a.shape[1:], a.dtype)
                b[:cap[0]] = a
                d[name] = b
        cap[0] = new

    session = ControllerSession(cfg, m)
    model = ModelEstimator(cfg)
    probe_init = cfg['jacobian_init'] == 'probe'
    reason = 'path complete'
    J_init = K_init = None
    report = None
    meas = plant.reset()
    prev = None
    prev_dy = None
    prev_tracking = False
    predicted: dict[int, np.ndarray] = {}
    hidden = set()
    t_start = time.perf_counter()
    k = 0
    while session.track_start is None or k < session.track_start + n_track:
        grow(k)
        # --- estimator: pair the increment of step k-1 with the motion it caused
        lost = occluded is not None and session.track_start is not None and \
            k >= session.track_start and bool(occluded(k))
        if lost:
            hidden.add(k)
        if prev_tracking and not lost and k - 1 not in hidden:
            res = model.update(prev_dy, meas.x - prev.x, meas.tau - prev.tau)
            ints['est_code'][k] = res.code
        elif prev_tracking:
            ints['est_code'][k] = EstimatorCode.NO_PAIR   # no tip: nothing to pair
        elif k == 0 and not probe_init:
            J_init, K_init = surrogate_jacobian(cfg)
            ints['est_code'][k] = model.initialise(J_init, K_init).code
        else:
            ints['est_code'][k] = EstimatorCode.NO_PAIR if model.ready else EstimatorCode.WAITING
        # --- controller: the joined measurement of step k, decided by the session
        t0 = time.perf_counter()
        x_d = reference_at(path, session.track_start, k)
        est, _, _ = session.gate_estimate(k, Estimate(model.J, model.K))
        d = session.decide(Inputs(k, OCCLUDED if lost else meas.x, Joints(meas.y, meas.tau),
                                  x_d, est, now=t0))
        st = d.status
        if lost and session.x_predicted is not None and st is not None and st.predicted:
            predicted[k] = session.x_predicted.copy()
        if st is None:
            raise RuntimeError(f'step {k}: the controller waits for an input the loop gave')
        tracking = st.phase == Phase.TRACK.text
        if st.J0 is not None:   # the probe completed: what the estimator node does with it
            J_init, K_init = st.J0, st.K0
            report = session.probe.report
            model.set_probe(st.delay, st.sigma_tau, st.deadband, st.sigma_x)
            model.initialise(J_init, K_init)
        if tracking:
            log['x_d'][k] = x_d
            for name, v in (('dx_cmd', st.dx_cmd), ('J', st.J), ('K', st.K),
                            ('qp_time', st.solve_time), ('tau_pred', st.tau_pred)):
                if v is not None:
                    log[name][k] = v
        dy = np.zeros(n) if d.dy is None else d.dy
        log['step_time'][k] = time.perf_counter() - t0
        ints['phase'][k] = TRACK if tracking else PROBE
        ints['qp_code'][k] = st.code
        log['t'][k] = meas.t
        log['x'][k] = meas.x
        log['x_true'][k] = meas.x_true
        log['y'][k] = meas.y
        log['tau'][k] = meas.tau
        log['tau_true'][k] = meas.tau_true
        log['t_bb'][k] = meas.t_bb
        log['dy'][k] = dy
        if backbone is not None:
            backbone.append(plant.backbone(21))
        if progress is not None:
            start = session.track_start
            progress(k + 1, (start if start is not None else probe_step_count(cfg)) + n_track)
        if d.end is not None:   # the probe failed (the loop never passes its end)
            reason = d.end.reason
            k += 1
            break
        prev, prev_dy, prev_tracking = meas, dy, tracking
        k += 1
        try:
            meas = plant.step(dy)
        except PlantFailure as e:   # the plant cannot go on: the run ends here, failed
            reason = f'plant failed: {e}'
            break
    rows = k
    sl = slice(0, rows)
    meta = {'J0': J_init, 'K0': K_init, 'plant': cfg['plant']}
    if occluded is not None:
        meta['x_predicted'] = predicted
    if report is not None:
        meta.update(delay=report.delay, delay_measured=report.delay_measured,
                    sigma_x=report.sigma_x, sigma_tau=report.sigma_tau,
                    deadband=report.deadband, settle=report.settle)
    return RunLog(cfg=cfg, path=path, k=np.arange(rows), backbone=None if backbone is None
                  else np.array(backbone).reshape(-1, 21, 3), probe_steps=(
                      session.track_start if session.track_start is not None else rows),
                  reason=reason, wall_time=time.perf_counter() - t_start, meta=meta,
                  **{name: a[sl] for name, a in ints.items()},
                  **{name: a[sl] for name, a in log.items()})
