#!/usr/bin/env python3
"""Benchmark: one QP solve and one controller step, beside a CVXPY rebuild per step.

The inputs are those of a real closed-loop run (circle, defaults): every tracking step's
J, K, commanded motion, tensions and positions are replayed through
  1. ActuationQP.solve (OSQP set up once, updated in place): wall time of the call;
  2. ControllerCore.step (clip + QP + bookkeeping): the whole controller step;
  3. the same step plus the estimator update (what one loop iteration costs);
  4. CVXPY: the same QP built and solved from scratch each step (the paper's approach),
     if cvxpy is installed (optional: pip install cvxpy).
Prints median and p99 of each, and the ratios. Absolute times drift on a shared
machine; compare the ratios of one run.

    python3 dev.py exec python benchmarks/bench_qp.py [--steps N] [--repeat R]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from continuum_control.core.controller import ControllerCore, clip_step
from continuum_control.core.estimator import ModelEstimator
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate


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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--steps', type=int, default=1000, help='tracking steps replayed')
    ap.add_argument('--repeat', type=int, default=3, help='passes over the steps')
    ap.add_argument('--cvxpy-steps', type=int, default=300, help='steps for the CVXPY rebuild')
    a = ap.parse_args(argv)

    cfg = validate({'path': 'circle', 'max_steps': a.steps})
    log = run_closed_loop(cfg)
    m = log.tracking
    J, K, x, xd = log.J[m], log.K[m], log.x[m], log.x_d[m]
    tau, y, dy_log = log.tau[m], log.y[m], log.dy[m]
    prev = np.vstack([np.zeros(3), dy_log[:-1]])
    N = len(J)
    print(f'replaying {N} tracking steps of a circle run ({a.repeat} passes), '
          f'cvxpy: {a.cvxpy_steps} steps')

    ctrl = ControllerCore(cfg)
    qp = ctrl.qp
    t_qp, t_osqp = [], []
    for _ in range(a.repeat):
        for i in range(N):
            dx = clip_step(xd[i] - x[i], cfg['s_max'])
            t0 = time.perf_counter()
            r = qp.solve(J[i], K[i], dx, tau[i], y[i], prev[i], ctrl.bounds, ctrl.weights)
            t_qp.append(time.perf_counter() - t0)
            t_osqp.append(r.solve_time)

    t_step = []
    for _ in range(a.repeat):
        ctrl = ControllerCore(cfg)
        for i in range(N):
            t0 = time.perf_counter()
            ctrl.step(x[i], xd[i], tau[i], y[i], J[i], K[i])
            t_step.append(time.perf_counter() - t0)

    t_loop = []
    for _ in range(a.repeat):
        ctrl = ControllerCore(cfg)
        est = ModelEstimator(cfg)
        est.initialise(J[0], K[0])
        for i in range(N - 1):
            t0 = time.perf_counter()
            r = ctrl.step(x[i], xd[i], tau[i], y[i], est.J, est.K)
            est.update(r.dy, x[i + 1] - x[i], tau[i + 1] - tau[i])
            t_loop.append(time.perf_counter() - t0)

    rows = [('QP solve (OSQP in place, whole call)', stats(t_qp)),
            ('  of which OSQP solve_time', stats(t_osqp)),
            ('controller step (clip + QP + bookkeeping)', stats(t_step)),
            ('controller step + estimator update', stats(t_loop))]
    solve = cvxpy_solver()
    t_cvx = []
    if solve is not None:
        diffs = []
        for i in range(min(a.cvxpy_steps, N)):
            dx = clip_step(xd[i] - x[i], cfg['s_max'])
            t0 = time.perf_counter()
            dyc = solve(J[i], K[i], dx, tau[i], y[i], prev[i], cfg)
            t_cvx.append(time.perf_counter() - t0)
            r = qp.solve(J[i], K[i], dx, tau[i], y[i], prev[i], ctrl.bounds, ctrl.weights)
            if dyc is not None:
                diffs.append(np.abs(dyc - r.dy).max())
        rows.append(('CVXPY rebuild + solve per step (paper)', stats(t_cvx)))
    w = max(len(r[0]) for r in rows)
    print(f'\n{"":{w}}  median [ms]   p99 [ms]')
    for name, (med, p99) in rows:
        print(f'{name:{w}}  {med:10.4f}  {p99:9.4f}')
    med_step = stats(t_step)[0]
    print(f'\ntarget: controller step well under 0.2 ms median -> {med_step:.4f} ms '
          f'({"met" if med_step < 0.2 else "NOT met"})')
    if t_cvx:
        ratio = stats(t_cvx)[0] / med_step
        print(f'CVXPY rebuild / controller step (median): {ratio:.0f}x '
              f'(target >= 50x: {"met" if ratio >= 50 else "NOT met"}); '
              f'max |dy_cvxpy - dy_osqp| = {max(diffs):.2e} m')
    else:
        print('cvxpy not installed: comparison skipped (pip install cvxpy)')


if __name__ == '__main__':
    main()
