#!/usr/bin/env python3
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
Benchmark: one QP solve and one controller step, beside a CVXPY rebuild per step.

Two cases, side by side: the planar robot (n = 3 actuators, m = 2; the circle, defaults)
and a spatial one (n = 5: insertion + 4 tendons, m = 3; the square at a height). The
inputs are those of a real closed-loop run of each: every tracking step's
J, K, commanded motion, tensions and positions are replayed through
  1. ActuationQP.solve (OSQP set up once, updated in place): wall time of the call;
  2. ControllerCore.step (clip + QP + bookkeeping): the whole controller step;
  3. the same step plus the estimator update (what one loop iteration costs);
  4. CVXPY: the same QP built and solved from scratch each step (the paper's approach),
     if cvxpy is installed (optional; in a venv of its own so that the pinned osqp stays:
     python -m venv /tmp/bv && /tmp/bv/bin/pip install -r requirements.lock cvxpy-base
     "osqp==<the pinned one>" && /tmp/bv/bin/pip install --no-deps -e .).
Prints median and p99 of each, for each case side by side, and the ratios; exit code 1
when a controller step's median is 0.2 ms or more. Absolute times drift on a shared
machine; compare the ratios of one run.

    python3 dev.py exec python benchmarks/bench_qp.py [--steps N] [--repeat R]
"""
from __future__ import annotations

import argparse
import time

from continuum_control.core.controller import clip_step, ControllerCore
from continuum_control.core.estimator import ModelEstimator
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
import numpy as np


def stats(ts):
    a = np.asarray(ts) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def cvxpy_solver():
    try:
        import cvxpy as cp
    except ImportError:
        return None

    def solve(J, K, dx, tau, y, dy_prev, cfg):
        n = len(y)
        dy = cp.Variable(n)
        y0 = cfg.y0
        s, tmax = cfg['s_max'], cfg['tau_max']
        dmax = cfg.arr('dy_max')
        obj = (cfg['lambda_x'] * cp.sum_squares((J @ dy - dx) / s)
               + cfg['lambda_t'] * cp.sum_squares((tau + K @ dy) / tmax)
               + cfg['lambda_y'] * cp.sum_squares(cp.multiply(1.0 / dmax, dy - dy_prev)))
        cons = [tau + K @ dy >= cfg['tau_min'], tau + K @ dy <= tmax,
                dy >= cfg.arr('dy_min'), dy <= dmax,
                y + dy >= y0 + cfg.arr('travel_min'), y + dy <= y0 + cfg.arr('travel_max')]
        prob = cp.Problem(cp.Minimize(obj), cons)
        prob.solve(solver=cp.OSQP, eps_abs=1e-6, eps_rel=1e-6)
        return dy.value
    return solve


#: the spatial case: insertion + 4 tendons at 90 degrees (n = 5), a 3-D tip (m = 3), on the
#: square 20 mm below the home tip (the surrogate plant: the QP's size is what matters here)
SPATIAL_4 = {'task_space': 'spatial', 'tendon_angles': [0.0, 90.0, 180.0, 270.0],
             'tau0': [1.65] * 5, 'plant_stiffness': [90.0] + [400.0] * 4,
             'stiffness': [90.0] + [400.0] * 4, 'dy_max': [1e-3] * 5, 'dy_min': [-1e-3] * 5,
             'travel_min': [-0.1] + [-0.02] * 4, 'travel_max': [0.1] + [0.02] * 4,
             'probe_delta': [5e-4] + [2e-5] * 4, 'probe_delta_max': [1e-2] + [2e-3] * 4,
             'actuator_step_max': [1e-2] + [2e-3] * 4, 'path': 'square',
             'path_center': [0.0, 0.0, -0.02]}


def measure(cfg, repeat: int, cvxpy_steps: int) -> dict:
    """
    Replay the tracking steps of one closed-loop run of ``cfg`` through the QP.

    The controller step, the step plus the estimator update, and CVXPY; returns {row name: (median,
    p99) [ms]} and the largest CVXPY/OSQP difference.
    """
    log = run_closed_loop(cfg)
    m = log.tracking
    J, K, x, xd = log.J[m], log.K[m], log.x[m], log.x_d[m]
    tau, y, dy_log = log.tau[m], log.y[m], log.dy[m]
    prev = np.vstack([np.zeros(cfg.n_act), dy_log[:-1]])
    N = len(J)

    ctrl = ControllerCore(cfg)
    qp = ctrl.qp
    t_qp, t_osqp = [], []
    for _ in range(repeat):
        for i in range(N):
            dx = clip_step(xd[i] - x[i], cfg['s_max'])
            t0 = time.perf_counter()
            r = qp.solve(J[i], K[i], dx, tau[i], y[i], prev[i], ctrl.bounds, ctrl.weights)
            t_qp.append(time.perf_counter() - t0)
            t_osqp.append(r.solve_time)

    t_step = []
    for _ in range(repeat):
        ctrl = ControllerCore(cfg)
        for i in range(N):
            t0 = time.perf_counter()
            ctrl.step(x[i], xd[i], tau[i], y[i], J[i], K[i])
            t_step.append(time.perf_counter() - t0)

    t_loop = []
    for _ in range(repeat):
        ctrl = ControllerCore(cfg)
        est = ModelEstimator(cfg)
        est.initialise(J[0], K[0])
        for i in range(N - 1):
            t0 = time.perf_counter()
            r = ctrl.step(x[i], xd[i], tau[i], y[i], est.J, est.K)
            est.update(r.dy, x[i + 1] - x[i], tau[i + 1] - tau[i])
            t_loop.append(time.perf_counter() - t0)

    out = {'steps': N,
           'QP solve (OSQP in place, whole call)': stats(t_qp),
           '  of which OSQP solve_time': stats(t_osqp),
           'controller step (clip + QP + bookkeeping)': stats(t_step),
           'controller step + estimator update': stats(t_loop)}
    solve = cvxpy_solver()
    if solve is not None:
        diffs, t_cvx = [], []
        for i in range(min(cvxpy_steps, N)):
            dx = clip_step(xd[i] - x[i], cfg['s_max'])
            t0 = time.perf_counter()
            dyc = solve(J[i], K[i], dx, tau[i], y[i], prev[i], cfg)
            t_cvx.append(time.perf_counter() - t0)
            r = qp.solve(J[i], K[i], dx, tau[i], y[i], prev[i], ctrl.bounds, ctrl.weights)
            if dyc is not None:
                diffs.append(np.abs(dyc - r.dy).max())
        out['CVXPY rebuild + solve per step (paper)'] = stats(t_cvx)
        out['diff'] = max(diffs) if diffs else float('nan')
    return out


STEP = 'controller step (clip + QP + bookkeeping)'
CVX = 'CVXPY rebuild + solve per step (paper)'


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    ap.add_argument('--steps', type=int, default=1000, help='tracking steps replayed')
    ap.add_argument('--repeat', type=int, default=3, help='passes over the steps')
    ap.add_argument('--cvxpy-steps', type=int, default=300, help='steps for the CVXPY rebuild')
    a = ap.parse_args(argv)

    cases = {'planar n=3 m=2 (circle)': validate({'path': 'circle', 'max_steps': a.steps}),
             'spatial n=5 m=3 (square)': validate({**SPATIAL_4, 'max_steps': a.steps})}
    res = {}
    for name, cfg in cases.items():
        res[name] = measure(cfg, a.repeat, a.cvxpy_steps)
        print(f'{name}: replayed {res[name]["steps"]} tracking steps ({a.repeat} passes), '
              f'cvxpy: {min(a.cvxpy_steps, res[name]["steps"])} steps')
    rows = [k for k in next(iter(res.values())) if k not in ('steps', 'diff')]
    w = max(len(r) for r in rows)
    head = ''.join(f'  {n[:24]:>24}' for n in res)
    print(f'\n{"median / p99 [ms]":{w}}{head}')
    for row in rows:
        cells = ''.join(f'  {res[n][row][0]:10.4f} / {res[n][row][1]:9.4f}' if row in res[n]
                        else f'  {"-":>24}' for n in res)
        print(f'{row:{w}}{cells}')
    print()
    ok = True
    for name, r in res.items():
        med = r[STEP][0]
        ok &= med < 0.2
        print(f'target {name}: controller step under 0.2 ms median -> {med:.4f} ms '
              f'({"met" if med < 0.2 else "NOT met"})')
        if CVX in r:
            ratio = r[CVX][0] / med
            print(f'  CVXPY rebuild / controller step (median): {ratio:.0f}x '
                  f'(target >= 50x: {"met" if ratio >= 50 else "NOT met"}); '
                  f'max |dy_cvxpy - dy_osqp| = {r["diff"]:.2e} m')
        else:
            print('  cvxpy not installed: comparison skipped (pip install cvxpy)')
    return 0 if ok else 1


if __name__ == '__main__':
    raise SystemExit(main())
