"""Online secant estimation of the Jacobian J and the tension stiffness K (eq. 11-13).

The estimator keeps the normalised matrix ``Jh = J W^-1`` with the column norms ``W``
fixed at initialisation (eq. 5). For an increment ``dy`` (n,) [m] and the motion it
caused ``d_meas`` (m,) (tip [m] for J, tensions [N] for K):

    v = W dy
    dJ* = (d_meas - Jh v) v^T / (v^T v)            minimum-norm, satisfies the secant
    dJ_clip = sign(dJ*) min(|dJ*|, d_max)          elementwise
    Jh <- Jh + alpha dJ_clip ;  J = Jh W

The update is skipped when ``||v||`` is below the noise floor. Any number of actuators
(columns) and task dimensions (rows).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .status import EstimatorCode


class EstimatorError(ValueError):
    """An initial matrix that cannot be used (not finite, wrong shape)."""


@dataclass(frozen=True)
class EstimatorResult:
    """Outcome of one update: code, human reason, the applied increment of Jh, ||v||."""

    code: EstimatorCode
    reason: str
    dJ: np.ndarray | None = None
    norm_v: float = 0.0


def min_norm_update(Jh: np.ndarray, v: np.ndarray, d_meas: np.ndarray) -> np.ndarray:
    """The minimum-Frobenius-norm dJ with ``d_meas = (Jh + dJ) v`` (eq. 11, closed form).

    Jh (m, n), v (n,), d_meas (m,) -> dJ (m, n). ``v`` must be non-zero.
    """
    v = np.asarray(v, dtype=float)
    return np.outer(np.asarray(d_meas, float) - Jh @ v, v) / float(v @ v)


def clip_update(dJ: np.ndarray, d_max: float) -> np.ndarray:
    """Elementwise clip (eq. 12): sign(dJ) * min(|dJ|, d_max)."""
    return np.sign(dJ) * np.minimum(np.abs(dJ), d_max)


def column_norms(J: np.ndarray) -> np.ndarray:
    """w_i = ||J[:, i]|| (eq. 5); a zero column gets 1 so that W stays invertible."""
    w = np.linalg.norm(J, axis=0)
    return np.where(w > 1e-300, w, 1.0)


class SecantEstimator:
    """Secant (Broyden-like) estimator of a matrix mapping increments to measured changes.

    J0 (m, n): initial matrix; alpha: smoothing gain; d_max: clip of the normalised
    increment; noise_floor: skip when ||W dy|| is below it (units of the measurement).
    """

    def __init__(self, J0: np.ndarray, alpha: float, d_max: float, noise_floor: float):
        J0 = np.asarray(J0, dtype=float)
        if J0.ndim != 2 or not np.all(np.isfinite(J0)):
            raise EstimatorError(f'initial matrix must be a finite 2-D array, got {J0!r}')
        self.w = column_norms(J0)
        self.Jh = J0 / self.w
        self.alpha = float(alpha)
        self.d_max = float(d_max)
        self.noise_floor = float(noise_floor)
        self.revision = 0

    @property
    def shape(self) -> tuple[int, int]:
        return self.Jh.shape

    @property
    def W(self) -> np.ndarray:
        return np.diag(self.w)

    @property
    def J(self) -> np.ndarray:
        """Current estimate (m, n) = Jh W."""
        return self.Jh * self.w

    def update(self, dy: np.ndarray, d_meas: np.ndarray) -> EstimatorResult:
        """One update from an increment ``dy`` (n,) and the change it caused (m,)."""
        m, n = self.Jh.shape
        dy = np.asarray(dy, dtype=float)
        d_meas = np.asarray(d_meas, dtype=float)
        if dy.shape != (n,) or d_meas.shape != (m,):
            return EstimatorResult(EstimatorCode.REJECTED,
                                   f'wrong size: dy {dy.shape}, change {d_meas.shape}; '
                                   f'need ({n},), ({m},)')
        if not (np.all(np.isfinite(dy)) and np.all(np.isfinite(d_meas))):
            return EstimatorResult(EstimatorCode.REJECTED, 'non-finite increment or change')
        v = self.w * dy
        nv = float(np.linalg.norm(v))
        if nv < self.noise_floor or nv == 0.0:
            return EstimatorResult(EstimatorCode.SKIPPED,
                                   f'||W dy|| = {nv:.3g} below the noise floor '
                                   f'{self.noise_floor:.3g}', None, nv)
        dJ = clip_update(min_norm_update(self.Jh, v, d_meas), self.d_max)
        self.Jh = self.Jh + self.alpha * dJ
        self.revision += 1
        return EstimatorResult(EstimatorCode.UPDATED, 'updated', dJ, nv)


class ModelEstimator:
    """J (and, with ``estimate_stiffness``, K) estimated online, as the estimator node runs it.

    ``initialise(J0, K0)`` takes the probe's (or the surrogate's) matrices; ``update(dy,
    dx, dtau)`` pairs one increment with the tip motion dx [m] and tension change dtau [N]
    it caused. Without ``estimate_stiffness``, ``K`` is the configured diag(stiffness).
    """

    def __init__(self, cfg):
        self.cfg = cfg
        self.estimate_stiffness = bool(cfg['estimate_stiffness'])
        self.K_fixed = np.diag(np.asarray(cfg['stiffness'], dtype=float))
        self.j_est: SecantEstimator | None = None
        self.k_est: SecantEstimator | None = None

    def configure(self, cfg) -> None:
        """Take new live gains (alpha, clip, noise floor)."""
        self.cfg = cfg
        for est, a, d, f in ((self.j_est, 'alpha_j', 'dj_max', 'noise_floor'),
                             (self.k_est, 'alpha_k', 'dk_max', 'stiffness_noise_floor')):
            if est is not None:
                est.alpha, est.d_max, est.noise_floor = (float(cfg[a]), float(cfg[d]),
                                                         float(cfg[f]))

    @property
    def ready(self) -> bool:
        return self.j_est is not None

    @property
    def revision(self) -> int:
        return 0 if self.j_est is None else self.j_est.revision

    @property
    def J(self) -> np.ndarray | None:
        return None if self.j_est is None else self.j_est.J

    @property
    def K(self) -> np.ndarray:
        return self.k_est.J if self.k_est is not None else self.K_fixed

    def initialise(self, J0: np.ndarray, K0: np.ndarray | None = None) -> EstimatorResult:
        c = self.cfg
        self.j_est = SecantEstimator(J0, float(c['alpha_j']), float(c['dj_max']),
                                     float(c['noise_floor']))
        if self.estimate_stiffness:
            self.k_est = SecantEstimator(self.K_fixed if K0 is None else K0,
                                         float(c['alpha_k']), float(c['dk_max']),
                                         float(c['stiffness_noise_floor']))
        return EstimatorResult(EstimatorCode.INITIALISED, 'initial Jacobian taken')

    def update(self, dy: np.ndarray, dx: np.ndarray, dtau: np.ndarray) -> EstimatorResult:
        if self.j_est is None:
            return EstimatorResult(EstimatorCode.WAITING, 'no initial Jacobian yet')
        res = self.j_est.update(dy, dx)
        if self.k_est is not None and res.code != EstimatorCode.REJECTED:
            kres = self.k_est.update(dy, dtau)
            if kres.code == EstimatorCode.REJECTED:
                return kres
        return res
