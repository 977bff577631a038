"""The actuation QP (eq. 10), solved with OSQP set up once and updated in place.

    minimise   l_x ||(J dy - dx) / s_max||^2 + l_t ||(tau + K dy) / tau_max||^2
             + l_y ||(dy - dy_prev) / dy_max||^2
    subject to tau_min <= tau + K dy <= tau_max
               dy_min <= dy <= dy_max,   y_min <= y + dy <= y_max

The decision variable is scaled, ``u = dy / dy_max`` (dimensionless, about [-1, 1]), and
the tension rows are divided by ``tau_max``, so OSQP's tolerances mean the same in any
unit. The sparsity pattern of P (upper triangle, dense) and A (``[K; I]``, dense K) is
fixed at set-up, so an entry of J or K passing through zero never changes it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp

from .status import StepCode


@dataclass(frozen=True)
class QPResult:
    """One solve.

    solved: a solution was found and is returned in ``dy`` (n,) [m]; otherwise ``dy`` is
    zero (hold) and ``reason`` says why. ``solve_time`` [s] is OSQP's own time,
    ``wall_time`` [s] the whole call (update + solve). ``tau_pred`` (n,) [N] = tau + K dy.
    """

    solved: bool
    dy: np.ndarray
    code: StepCode
    status: str
    reason: str
    solve_time: float
    wall_time: float
    iterations: int
    tau_pred: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class QPBounds:
    """Constraint data: tensions [N], per-step increments [m], absolute travel [m]."""

    tau_min: float
    tau_max: float
    dy_min: np.ndarray
    dy_max: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray


@dataclass(frozen=True)
class QPWeights:
    """Weights (dimensionless) and the step cap s_max [m] that normalises tracking."""

    l_x: float
    l_t: float
    l_y: float
    s_max: float


class ActuationQP:
    """OSQP problem for ``n`` actuators and an ``m``-dimensional task.

    ``solve`` updates q, l, u, P and A in place and warm-starts from the last solution.
    """

    def __init__(self, n: int, m: int, *, eps: float = 1e-7, max_iter: int = 4000,
                 polish: bool = False):
        self.n, self.m = n, m
        # CSC upper triangle, column-major: column j holds rows 0..j
        cols = [(i, j) for j in range(n) for i in range(j + 1)]
        self._p_rows = np.array([i for i, _ in cols])
        self._p_cols = np.array([j for _, j in cols])
        p_indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
        P0 = sp.csc_matrix((np.ones(len(cols)), self._p_rows, p_indptr), shape=(n, n))
        # A = [K / tau_max; I]: column j holds rows 0..n-1 (K) and n + j (I)
        a_rows = np.concatenate([np.r_[np.arange(n), n + j] for j in range(n)])
        a_indptr = np.arange(0, (n + 1) * (n + 1), n + 1)
        A0 = sp.csc_matrix((np.ones(len(a_rows)), a_rows, a_indptr), shape=(2 * n, n))
        self._prob = osqp.OSQP()
        self._prob.setup(P0, np.zeros(n), A0, -np.ones(2 * n), np.ones(2 * n),
                         verbose=False, eps_abs=eps, eps_rel=eps, max_iter=max_iter,
                         polishing=polish, warm_starting=True)
        self._Ax = np.ones(len(a_rows))
        self._ident = np.arange(n) * (n + 1) + n  # positions of the identity entries in Ax
        self._Ax[self._ident] = 1.0
        self._kpos = np.array([j * (n + 1) + i for j in range(n) for i in range(n)])
        self.solves = 0

    @staticmethod
    def _hold(n: int, code: StepCode, status: str, reason: str, t0: float,
              solve_time: float = 0.0, iters: int = 0, tau=None) -> QPResult:
        return QPResult(False, np.zeros(n), code, status, reason, solve_time,
                        time.perf_counter() - t0, iters,
                        np.zeros(n) if tau is None else np.asarray(tau, float).copy())

    def solve(self, J: np.ndarray, K: np.ndarray, dx: np.ndarray, tau: np.ndarray,
              y: np.ndarray, dy_prev: np.ndarray, bounds: QPBounds,
              weights: QPWeights) -> QPResult:
        """Solve for the increment.

        J (m, n) [m/m]; K (n, n) [N/m]; dx (m,) commanded tip motion [m]; tau (n,) measured
        tensions [N]; y (n,) actuator positions [m]; dy_prev (n,) last increment [m].
        """
        t0 = time.perf_counter()
        n = self.n
        S = np.asarray(bounds.dy_max, dtype=float)
        Ju = J * S                       # (m, n): tip per unit u
        Ku = (K * S) / bounds.tau_max    # (n, n): normalised tension per unit u
        tau_n = tau / bounds.tau_max
        a = weights.l_x / weights.s_max ** 2
        Pfull = a * (Ju.T @ Ju) + weights.l_t * (Ku.T @ Ku) + weights.l_y * np.eye(n)
        q = -a * (Ju.T @ dx) + weights.l_t * (Ku.T @ tau_n) - weights.l_y * (dy_prev / S)
        lo_dy = np.maximum(bounds.dy_min, bounds.y_min - y)
        hi_dy = np.minimum(bounds.dy_max, bounds.y_max - y)
        bad = np.flatnonzero(lo_dy > hi_dy)
        if len(bad):
            i = int(bad[0])
            return self._hold(n, StepCode.HELD_INFEASIBLE, 'infeasible',
                              f'actuator {i} at {y[i]:.6g} m is outside its travel '
                              f'[{bounds.y_min[i]:.6g}, {bounds.y_max[i]:.6g}] m by more than '
                              f'one step', t0, tau=tau)
        l = np.concatenate([(bounds.tau_min - tau) / bounds.tau_max, lo_dy / S])
        u = np.concatenate([(bounds.tau_max - tau) / bounds.tau_max, hi_dy / S])
        self._Ax[self._kpos] = Ku.T.reshape(-1)  # column-major K entries
        Px = Pfull[self._p_rows, self._p_cols]
        self._prob.update(q=q, l=l, u=u, Px=Px, Ax=self._Ax)
        res = self._prob.solve(raise_error=False)
        self.solves += 1
        info = res.info
        st = info.status_val
        solve_time = float(info.solve_time) + float(getattr(info, 'update_time', 0.0) or 0.0)
        if st in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE) \
                and res.x is not None and np.all(np.isfinite(res.x)):
            dy = np.clip(res.x * S, lo_dy, hi_dy)
            tau_pred = tau + K @ dy
            return QPResult(True, dy, StepCode.SOLVED, str(info.status), 'solved',
                            solve_time, time.perf_counter() - t0, int(info.iter), tau_pred)
        if st in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
                  osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            return self._hold(n, StepCode.HELD_INFEASIBLE, str(info.status),
                              'infeasible: the tension bounds [{:g}, {:g}] N cannot hold within '
                              'the step and travel limits'.format(bounds.tau_min, bounds.tau_max),
                              t0, solve_time, int(info.iter), tau)
        return self._hold(n, StepCode.HELD_NOT_SOLVED, str(info.status),
                          f'not solved: OSQP {info.status} after {info.iter} iterations',
                          t0, solve_time, int(info.iter), tau)
