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
The actuation QP (eq. 10), solved with OSQP set up once and updated in place.

    minimise   l_x ||(J dy - dx) / s_max||^2 + l_t ||(tau + K dy) / tau_max||^2
             + l_y ||(dy - dy_prev) / dy_max||^2
    subject to tau_lo <= tau + K dy <= tau_hi
               dy_min <= dy <= dy_max,   y_min <= y + dy <= y_max

``[tau_lo, tau_hi]`` is ``[tau_min, tau_max]`` tightened by a margin (``QPBounds.margin``,
a multiple of the measured tension noise).

Recovery stage. While the tensions are inside their bounds and every actuator inside its
travel, ``dy = 0`` is feasible, so the QP above is feasible and is solved as written.
Otherwise (a tension outside its bounds: a live ``tau_max`` below a present tension, a
model error, a disturbance) the hard QP may be infeasible, and holding ``dy = 0`` would
pose the same QP next step: a deadlock. Then a second problem with soft tension bounds is
solved instead:

    minimise   (the same three terms) + w_s (||s||^2 + sum(s))
    subject to tau_lo - s tau_max <= tau + K dy <= tau_hi + s tau_max,   s >= 0
               (the same step and travel box)

with one slack ``s_i >= 0`` per tension (in units of ``tau_max``) weighted far above
every other term: the step that brings the predicted tensions back toward
``[tau_lo, tau_hi]`` as far as the step limits allow, tracking only with what is left.
It is reported as code ``RECOVERING`` with ``violation``, the predicted violation after
the step [N]. An actuator outside its travel by more than one step is stepped back
toward it at its step limit (also ``RECOVERING``).

The decision variable is scaled, ``u = dy / dy_max`` (dimensionless, about [-1, 1]), and
the tension rows are divided by ``tau_max``, so OSQP's tolerances mean the same in any
unit. The sparsity pattern of P and A is fixed at set-up, so an entry of J or K passing
through zero never changes it.

Data gate and reset (issue #9): OSQP is never given data that can break it. Before every
update the scaled data are checked (:func:`check_data`): every entry finite, P, q and A
below :data:`DATA_MAX` in magnitude, and P positive definite with a margin (its smallest
eigenvalue at least :data:`PD_MARGIN` times its largest; a P below that, e.g. with
``l_y = 0``, gets the difference added to its diagonal). Data that fail hold the step
(HELD_NOT_SOLVED, reason ``QP data rejected: ...``) without touching OSQP. Should OSQP
still raise, report a non-convex problem, or leave :data:`RESET_AFTER` steps in a row
unsolved, both problems are set up again from scratch (``resets`` counts it,
``last_reset`` says why; the controller's status carries ``qp_resets``).

OSQP on merit: a result that is ``solved inaccurate`` or stopped at the iteration or time
limit is used when its iterate is finite and its primal and dual residuals are within
``ACCEPT_PRIM`` / ``ACCEPT_DUAL`` (it is then clipped to the step and travel box);
otherwise the step holds. A hard QP that OSQP still reports infeasible goes to the
recovery stage.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time
from types import SimpleNamespace

import numpy as np
import osqp
import scipy.sparse as sp

from .status import StepCode

#: slack weight of the recovery stage (quadratic and linear, per unit of tau_max)
SLACK_WEIGHT = 1e4
#: iteration limit of the recovery stage (polished; it runs only while out of bounds)
RECOVERY_MAX_ITER = 20000
#: predicted violation [N] below which a step is not called recovering (solver tolerance)
VIOLATION_TOL = 1e-4
#: residuals (scaled problem units) below which a not-fully-converged OSQP iterate is used
ACCEPT_PRIM = 1e-3
ACCEPT_DUAL = 1e-1

#: largest magnitude of a scaled QP entry (q, A) handed to OSQP
DATA_MAX = 1e12
#: an objective whose P has a larger eigenvalue is divided down to this (same argmin)
P_NORM = 1e8
#: P must have its smallest eigenvalue at least this times its largest
PD_MARGIN = 1e-10
#: consecutive unsolved steps after which the solver is set up again from scratch
RESET_AFTER = 3

_S = osqp.SolverStatus
#: the fields of OSQP's info that ActuationQP.solve reads
_INFO_KEYS = ('status_val', 'status', 'iter', 'solve_time', 'update_time', 'prim_res',
              'dual_res')
_USABLE_IF_SMALL = (_S.OSQP_SOLVED_INACCURATE, _S.OSQP_MAX_ITER_REACHED,
                    _S.OSQP_TIME_LIMIT_REACHED)


class QPSetupError(RuntimeError):
    """OSQP refused the problem structure (a bug, not bad data)."""


@dataclass(frozen=True)
class QPResult:
    """
    One solve.

    solved: an increment was found and is returned in ``dy`` (n,) [m] (code SOLVED, or
    RECOVERING when the tension bounds could not hold this step); otherwise ``dy`` is zero
    (hold) and ``reason`` says why. ``solve_time`` [s] is OSQP's own time, ``wall_time``
    [s] the whole call (update + solve). ``tau_pred`` (n,) [N] = tau + K dy.
    ``violation`` [N]: largest predicted distance of a tension outside [tau_lo, tau_hi]
    after the step (0 when the bounds hold). ``accepted`` names the OSQP status of an
    inaccurate iterate that was used on its residuals ('' otherwise).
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
    violation: float = 0.0
    accepted: str = ''


@dataclass(frozen=True)
class QPBounds:
    """
    Constraint data: tensions [N], per-step increments [m], absolute travel [m].

    ``margin`` [N] tightens the tension bounds to [tau_min + margin, tau_max - margin]
    (a multiple of the measured tension noise; see ``controller``); scalar or (n,).
    """

    tau_min: float
    tau_max: float
    dy_min: np.ndarray
    dy_max: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray
    margin: float | np.ndarray = 0.0
    #: a tension within this [N] of its (tightened) bound counts as on it: the tracking QP
    #: then holds it there (scalar or (n,); the controller widens it for an estimated
    #: tension whose estimate jitters by a part of its margin)
    inside_tol: float | np.ndarray = 1e-4

    def tension_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(tau_lo, tau_hi) (n,) [N] after the margin; never crossed (lo <= hi)."""
        n = len(self.dy_max)
        m = np.broadcast_to(np.asarray(self.margin, float), (n,))
        mid = 0.5 * (self.tau_min + self.tau_max)
        lo = np.minimum(self.tau_min + m, mid)
        hi = np.maximum(self.tau_max - m, mid)
        return lo, hi


@dataclass(frozen=True)
class QPWeights:
    """Weights (dimensionless) and the step cap s_max [m] that normalises tracking."""

    l_x: float
    l_t: float
    l_y: float
    s_max: float


def step_box(y: np.ndarray, bounds: QPBounds) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """
    Per-actuator increment box [lo, hi] (n,) [m] from the step and travel limits.

    An actuator outside its travel by more than one step gets a box of one point: the
    largest step back toward its travel. Returns (lo, hi, indices of those actuators).
    """
    lo = np.maximum(bounds.dy_min, bounds.y_min - y)
    hi = np.minimum(bounds.dy_max, bounds.y_max - y)
    out = [int(i) for i in np.flatnonzero(lo > hi)]
    for i in out:
        if y[i] < bounds.y_min[i]:
            lo[i] = hi[i] = bounds.dy_max[i]
        else:
            lo[i] = hi[i] = bounds.dy_min[i]
    return lo, hi, out


class QPDataError(ValueError):
    """QP data that OSQP must not be given (not finite, out of range)."""


def check_data(P: np.ndarray, q: np.ndarray, A_vals: np.ndarray, lo: np.ndarray,
               hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """
    Check the scaled QP data before OSQP sees them; returns (P, q, factor).

    P (n, n) symmetric, q (n,), A_vals (the constraint matrix entries), lo/hi the
    constraint bounds. Raises :class:`QPDataError` naming the offending part when an entry
    is not finite, A or q (after the objective's scaling) above :data:`DATA_MAX` in
    magnitude, or the bounds crossed. An objective whose largest eigenvalue is above
    :data:`P_NORM` is divided by ``1 / factor`` (P and q alike: the same minimiser); P
    with its smallest eigenvalue below :data:`PD_MARGIN` times its largest gets the
    difference added to its diagonal (positive definite with a margin).
    """
    for name, a in (('P', P), ('q', q), ('A', A_vals)):
        if not np.isfinite(a).all():
            raise QPDataError(f'{name} has a non-finite entry')
    if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo <= hi).all()):
        raise QPDataError('constraint bounds not finite or crossed')
    lam = np.linalg.eigvalsh(0.5 * (P + P.T))
    if not np.isfinite(lam).all():  # pragma: no cover - finite P has finite eigenvalues
        raise QPDataError('P has non-finite eigenvalues')
    factor = 1.0
    if lam[-1] > P_NORM:
        factor = P_NORM / float(lam[-1])
        P, q, lam = P * factor, q * factor, lam * factor
    for name, a in (('q', q), ('A', A_vals)):
        big = float(np.abs(a).max()) if a.size else 0.0
        if big > DATA_MAX:
            raise QPDataError(f'{name} has an entry of {big:.3g}, above {DATA_MAX:g}')
    floor = PD_MARGIN * max(float(lam[-1]), 1e-300)
    if lam[0] < floor:
        P = P + (floor - float(lam[0])) * np.eye(len(P))
    return P, q, factor


def _csc_order(M: sp.csc_matrix, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Positions in CSC data order of the entries given as (rows, cols)."""
    M = M.tocsc()
    M.sort_indices()
    key = {}
    for j in range(M.shape[1]):
        for p in range(M.indptr[j], M.indptr[j + 1]):
            key[(int(M.indices[p]), j)] = p
    return np.array([key[(int(r), int(c))] for r, c in zip(rows, cols)], dtype=int)


class _Problem:
    """One OSQP problem of fixed sparsity: values given per (row, col) entry lists."""

    def __init__(self, p_rc, a_rc, a_init, n_var, n_con, eps, max_iter, polish):
        self.p_rows, self.p_cols = (np.array(v, dtype=int) for v in zip(*p_rc))
        self.a_rows, self.a_cols = (np.array(v, dtype=int) for v in zip(*a_rc))
        P0 = sp.csc_matrix((np.ones(len(self.p_rows)), (self.p_rows, self.p_cols)),
                           shape=(n_var, n_var))
        A0 = sp.csc_matrix((np.asarray(a_init, float), (self.a_rows, self.a_cols)),
                           shape=(n_con, n_var))
        self.p_order = _csc_order(P0, self.p_rows, self.p_cols)
        self.a_order = _csc_order(A0, self.a_rows, self.a_cols)
        self.n_var, self.n_con = n_var, n_con
        self.osqp = osqp.OSQP()
        try:
            self.osqp.setup(P0, np.zeros(n_var), A0, -np.ones(n_con), np.ones(n_con),
                            verbose=False, eps_abs=eps, eps_rel=eps, max_iter=max_iter,
                            polishing=polish, warm_starting=True)
        except Exception as e:  # pragma: no cover - the structure is fixed
            raise QPSetupError(f'OSQP set-up failed: {e}') from e
        # osqp 1.x: its solver object, called directly (see solve); None: the public API
        self._solver = getattr(self.osqp, '_solver', None) if str(
            getattr(osqp, '__version__', '')).startswith('1.') else None
        self._inf = float(self.osqp.constant('OSQP_INFTY'))

    def solve(self, q, lo, hi, Pv, Av):
        Px = np.empty(len(Pv))
        Px[self.p_order] = Pv
        Ax = np.empty(len(Av))
        Ax[self.a_order] = Av
        solver = self._solver
        if solver is None:
            self.osqp.update(q=q, l=lo, u=hi, Px=Px, Ax=Ax)
            return self.osqp.solve(raise_error=False)
        # what osqp.OSQP.update and .solve do, without their bookkeeping for derivatives
        # (the same calls into OSQP). A is updated even when unchanged (K and the trust
        # factor rarely change): leaving it out changes OSQP's iterates (not bit-identical)
        solver.update_data_vec(q=q, l=np.maximum(lo, -self._inf), u=np.minimum(hi, self._inf))
        solver.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
        solver.solve()
        info = solver.info
        return SimpleNamespace(x=solver.solution.x, info=SimpleNamespace(
            **{k: getattr(info, k) for k in _INFO_KEYS}))

    def cold(self) -> None:
        """Make the next solve start cold: a bad iterate must not persist."""
        try:
            self.osqp.warm_start(x=np.zeros(self.n_var), y=np.zeros(self.n_con))
        except Exception:  # pragma: no cover
            pass


class ActuationQP:
    """
    OSQP problems for ``n`` actuators and an ``m``-dimensional task.

    The tracking problem has variables ``u`` (n,) and rows ``[K u; u]`` (tensions, box);
    the recovery problem ``z = [u, s]`` and rows ``[K u + s; K u - s; u; s]``. ``solve``
    updates q, l, u, P and A in place and warm-starts from the last solution.
    """

    def __init__(self, n: int, m: int, *, eps: float = 1e-7, max_iter: int = 4000,
                 polish: bool = False):
        self.n, self.m = n, m
        self._opts = (eps, max_iter, polish)
        self._eye = np.eye(n)
        self.resets = 0
        self.last_reset = ''
        self._unsolved = 0
        self._build()
        self.solves = 0

    def _build(self) -> None:
        """Set up both OSQP problems from scratch."""
        n = self.n
        eps, max_iter, polish = self._opts
        upper = [(i, j) for j in range(n) for i in range(j + 1)]
        # tracking: A = [K; I]
        a_rc = [(i, j) for j in range(n) for i in range(n)] + [(n + j, j) for j in range(n)]
        self._hard = _Problem(upper, a_rc, np.ones(len(a_rc)), n, 2 * n, eps, max_iter, polish)
        self._kidx = np.array([i * n + j for j in range(n) for i in range(n)])  # K.ravel() order
        # recovery: A = [[K, I]; [K, -I]; [I, 0]; [0, I]]
        a_rc = ([(i, j) for j in range(n) for i in range(n)]
                + [(n + i, j) for j in range(n) for i in range(n)]
                + [(2 * n + j, j) for j in range(n)]
                + [(i, n + i) for i in range(n)] + [(n + i, n + i) for i in range(n)]
                + [(3 * n + i, n + i) for i in range(n)])
        a_init = np.concatenate([np.ones(2 * n * n + n), np.ones(n), -np.ones(n), np.ones(n)])
        self._a_soft = a_init
        self._soft = _Problem(upper + [(n + i, n + i) for i in range(n)], a_rc, a_init,
                              2 * n, 4 * n, eps, max(max_iter, RECOVERY_MAX_ITER), True)

    def reset(self, why: str) -> None:
        """
        Set the solver up again from scratch.

        Counted in ``resets``; ``why`` kept in ``last_reset``.
        """
        self._build()
        self.resets += 1
        self.last_reset = why
        self._unsolved = 0

    def _failed(self, why: str, now: bool = False) -> str:
        """
        One more unsolved step; set up again when ``now`` or after RESET_AFTER in a row.

        Returns the text to add to the reason.
        """
        self._unsolved += 1
        if now or self._unsolved >= RESET_AFTER:
            self.reset(why)
            return f'; OSQP set up again from scratch (reset {self.resets})'
        return ''

    @staticmethod
    def _hold(n: int, code: StepCode, status: str, reason: str, t0: float,
              solve_time: float = 0.0, iters: int = 0, tau=None) -> QPResult:
        return QPResult(False, np.zeros(n), code, status, reason, solve_time,
                        time.perf_counter() - t0, iters,
                        np.zeros(n) if tau is None else np.asarray(tau, float).copy())

    def solve(self, J: np.ndarray, K: np.ndarray, dx: np.ndarray, tau: np.ndarray,
              y: np.ndarray, dy_prev: np.ndarray, bounds: QPBounds,
              weights: QPWeights) -> QPResult:
        """
        Solve for the increment.

        J (m, n) [m/m]; K (n, n) [N/m]; dx (m,) commanded tip motion [m]; tau (n,) tensions
        [N] (measured, or predicted for the present); y (n,) actuator positions [m];
        dy_prev (n,) last increment [m].
        """
        t0 = time.perf_counter()
        n = self.n
        S = np.asarray(bounds.dy_max, dtype=float)
        tm = float(bounds.tau_max)
        with np.errstate(all='ignore'):  # overflow is caught by check_data below
            Ju = J * S                       # (m, n): tip per unit u
            Ku = (K * S) / tm                # (n, n): normalised tension per unit u
            tau_n = tau / tm
            a = weights.l_x / weights.s_max ** 2
            Puu = a * (Ju.T @ Ju) + weights.l_t * (Ku.T @ Ku) + weights.l_y * self._eye
            qu = (-a * (Ju.T @ dx) + weights.l_t * (Ku.T @ tau_n)
                  - weights.l_y * (dy_prev / S))
        lo_dy, hi_dy, outside = step_box(y, bounds)
        t_lo, t_hi = bounds.tension_limits()
        try:
            Puu, qu, f_obj = check_data(Puu, qu, Ku, np.concatenate([lo_dy, t_lo - tau]),
                                        np.concatenate([hi_dy, t_hi - tau]))
        except QPDataError as e:
            return self._hold(n, StepCode.HELD_NOT_SOLVED, 'rejected',
                              f'not solved: QP data rejected ({e}); OSQP not called', t0,
                              tau=tau)
        Pv = Puu[self._hard.p_rows, self._hard.p_cols]
        Kv = Ku.reshape(-1)[self._kidx]
        tol = np.maximum(VIOLATION_TOL, np.asarray(bounds.inside_tol, dtype=float))
        inside = bool((tau >= t_lo - tol).all() and (tau <= t_hi + tol).all()
                      and (lo_dy <= 0.0).all() and (hi_dy >= 0.0).all()) and not outside
        res = None
        if inside:  # dy = 0 is feasible (a tension within tol of its bound counts as on it)
            try:
                res = self._hard.solve(qu, np.concatenate([np.minimum(t_lo - tau, 0.0) / tm,
                                                           lo_dy / S]),
                                       np.concatenate([np.maximum(t_hi - tau, 0.0) / tm,
                                                       hi_dy / S]),
                                       Pv, np.concatenate([Kv, np.ones(n)]))
            except Exception as e:  # OSQP refused the data
                more = self._failed(f'OSQP raised: {e}', now=True)
                return self._hold(n, StepCode.HELD_NOT_SOLVED, 'error',
                                  f'not solved: OSQP refused the data ({e}){more}', t0,
                                  tau=tau)
            if res.info.status_val in (_S.OSQP_PRIMAL_INFEASIBLE,
                                       _S.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
                self._hard.cold()
                res = None  # numerically infeasible at the boundary: recover
        prob = self._hard if res is not None else self._soft
        if res is None:
            big = 1e20
            Av = self._a_soft.copy()
            Av[:2 * n * n] = np.concatenate([Kv, Kv])
            Pv_s = np.concatenate([Pv, np.full(n, 2.0 * SLACK_WEIGHT * f_obj)])
            q = np.concatenate([qu, np.full(n, SLACK_WEIGHT * f_obj)])
            # aim as far inside as the tension is outside now: a step that delivers only
            # part of what K predicts (a stiffness that changed) still ends inside
            mid = 0.5 * (t_lo + t_hi)
            r_lo = np.minimum(t_lo + np.maximum(t_lo - tau, 0.0), mid)
            r_hi = np.maximum(t_hi - np.maximum(tau - t_hi, 0.0), mid)
            lo_s = np.concatenate([(r_lo - tau) / tm, np.full(n, -big), lo_dy / S, np.zeros(n)])
            hi_s = np.concatenate([np.full(n, big), (r_hi - tau) / tm, hi_dy / S,
                                   np.full(n, big)])
            try:
                res = self._soft.solve(q, lo_s, hi_s, Pv_s, Av)
            except Exception as e:
                more = self._failed(f'OSQP raised: {e}', now=True)
                return self._hold(n, StepCode.HELD_NOT_SOLVED, 'error',
                                  f'not solved: OSQP refused the data ({e}){more}', t0,
                                  tau=tau)
        self.solves += 1
        info = res.info
        st = info.status_val
        solve_time = float(info.solve_time) + float(getattr(info, 'update_time', 0.0) or 0.0)
        x = res.x
        finite = x is not None and np.isfinite(x).all()
        accepted = ''
        if finite and st in _USABLE_IF_SMALL:
            prim, dual = float(info.prim_res), float(info.dual_res)
            if np.isfinite(prim) and np.isfinite(dual) and prim <= ACCEPT_PRIM \
                    and dual <= ACCEPT_DUAL:
                accepted = str(info.status)
            else:
                prob.cold()
                more = self._failed(f'OSQP {info.status} {self._unsolved + 1} steps in a row')
                return self._hold(n, StepCode.HELD_NOT_SOLVED, str(info.status),
                                  f'not solved: OSQP {info.status} after {info.iter} '
                                  f'iterations (residuals primal {prim:.2g}, dual {dual:.2g})'
                                  + more, t0, solve_time, int(info.iter), tau)
        elif not (finite and st == _S.OSQP_SOLVED):
            prob.cold()
            more = self._failed(f'OSQP {info.status}' + (
                '' if st == _S.OSQP_NON_CVX else f' {self._unsolved + 1} steps in a row'),
                now=st == _S.OSQP_NON_CVX)
            return self._hold(n, StepCode.HELD_NOT_SOLVED, str(info.status),
                              f'not solved: OSQP {info.status} after {info.iter} iterations'
                              + more, t0, solve_time, int(info.iter), tau)
        self._unsolved = 0
        dy = np.clip(x[:n] * S, lo_dy, hi_dy)
        tau_pred = tau + K @ dy
        over = np.maximum(t_lo - tau_pred, tau_pred - t_hi)
        viol = float(max(0.0, over.max()))
        if prob is self._soft or outside:
            parts = []
            if not ((tau >= t_lo) & (tau <= t_hi)).all():
                i = int(np.argmax(np.maximum(t_lo - tau, tau - t_hi)))
                now = float(max(t_lo[i] - tau[i], tau[i] - t_hi[i]))
                parts.append(f'tension {i} = {tau[i]:.3f} N is {now:.3f} N outside '
                             f'[{t_lo[i]:.3f}, {t_hi[i]:.3f}] N, predicted '
                             f'{tau_pred[i]:.3f} N after this step')
            for i in outside:
                parts.append(f'actuator {i} at {y[i]:.6g} m is outside its travel '
                             f'[{bounds.y_min[i]:.6g}, {bounds.y_max[i]:.6g}] m')
            if not parts:
                parts.append('the tension bounds cannot hold within the step and travel '
                             'limits')
            reason = ('recovering: ' + '; '.join(parts)
                      + f' (violation after the step {viol:.3f} N)')
            code = StepCode.RECOVERING
        else:
            reason = 'solved' if not accepted else f'solved ({accepted}, residuals usable)'
            code = StepCode.SOLVED
        return QPResult(True, dy, code, str(info.status), reason, solve_time,
                        time.perf_counter() - t0, int(info.iter), tau_pred, viol, accepted)
