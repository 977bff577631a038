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
Online secant estimation of the Jacobian J and the tension stiffness K (eq. 11-13).

The estimator keeps the normalised matrix ``Jh = J W^-1`` with the column norms ``W``
fixed at initialisation (eq. 5). For an increment ``dy`` (n,) [m] and the motion it
caused ``d_meas`` (m,) (tip [m] for J, tensions [N] for K):

    v = W dy
    dJ* = (d_meas - Jh v) v^T / (v^T v)            minimum-norm, satisfies the secant
    dJ_clip = sign(dJ*) min(|dJ*|, d_max)          elementwise
    Jh <- Jh + alpha dJ_clip ;  J = Jh W

The update is skipped when ``||v||`` is below the noise floor. Any number of actuators
(columns) and task dimensions (rows).

Plausibility (``core/gates.py``): ``ModelEstimator`` refuses (REJECTED, the reason names
the gate, counted in ``rejections``) an update whose result would leave the bounds of
``gates.check_jacobian`` / ``gates.check_stiffness`` (gain, condition number, positive
stiffness diagonal, within ``model_scale_factor`` of the J0 / K0 it was initialised
with), keeping the last good matrix; ``initialise`` refuses an implausible J0 / K0 with
:class:`gates.Implausible`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import gates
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
    """
    Return the minimum-Frobenius-norm dJ with ``d_meas = (Jh + dJ) v`` (eq. 11, closed form).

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
    """
    Secant (Broyden-like) estimator of a matrix mapping increments to measured changes.

    J0 (m, n): initial matrix; alpha: smoothing gain; d_max: clip of the normalised
    increment; noise_floor: skip when ||W dy|| is below it (units of the measurement).
    """

    def __init__(self, J0: np.ndarray, alpha: float, d_max: float, noise_floor: float):
        J0 = np.asarray(J0, dtype=float)
        if J0.ndim != 2 or not np.isfinite(J0).all():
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
    def J(self) -> np.ndarray:
        """Current estimate (m, n) = Jh W."""
        return self.Jh * self.w

    def update(self, dy: np.ndarray, d_meas: np.ndarray, accept=None,
               detector: 'ChangeDetector | None' = None) -> EstimatorResult:
        """
        One update from an increment ``dy`` (n,) and the change it caused (m,).

        ``accept(M)``, when given, sees the updated matrix (m, n) before it is taken and
        may raise :class:`gates.Implausible`: the update is then refused (REJECTED, the
        reason names the gate) and the matrix stays as it was. ``detector``: checks the
        residual for a change of the robot; while it re-learns, the update is the full
        secant step (``RELEARN_ALPHA``, clip ``RELEARN_CLIP``).
        """
        m, n = self.Jh.shape
        dy = np.asarray(dy, dtype=float)
        d_meas = np.asarray(d_meas, dtype=float)
        if dy.shape != (n,) or d_meas.shape != (m,):
            return EstimatorResult(EstimatorCode.REJECTED,
                                   f'wrong size: dy {dy.shape}, change {d_meas.shape}; '
                                   f'need ({n},), ({m},)')
        if not (np.isfinite(dy).all() and np.isfinite(d_meas).all()):
            return EstimatorResult(EstimatorCode.REJECTED, 'non-finite increment or change')
        v = self.w * dy
        nv = float(np.linalg.norm(v))
        if nv < self.noise_floor or nv == 0.0:
            return EstimatorResult(EstimatorCode.SKIPPED,
                                   f'||W dy|| = {nv:.3g} below the noise floor '
                                   f'{self.noise_floor:.3g}', None, nv)
        alpha, d_max, note = self.alpha, self.d_max, ''
        if detector is not None:
            pred = self.Jh @ v
            if detector.check(d_meas - pred, pred):
                note = '; change detected: re-learning'
            if detector.relearn > 0:
                alpha, d_max = max(self.alpha, RELEARN_ALPHA), max(self.d_max, RELEARN_CLIP)
        with np.errstate(all='ignore'):
            dJ = clip_update(min_norm_update(self.Jh, v, d_meas), d_max)
            Jh = self.Jh + alpha * dJ
        if not np.isfinite(Jh).all():
            return EstimatorResult(EstimatorCode.REJECTED, 'update not finite (increment or '
                                   'change out of range)', None, nv)
        if accept is not None:
            try:
                accept(Jh * self.w)
            except gates.Implausible as e:
                return EstimatorResult(EstimatorCode.REJECTED,
                                       f'update refused by the gate {e}', None, nv)
        self.Jh = Jh
        self.revision += 1
        return EstimatorResult(EstimatorCode.UPDATED, 'updated' + note, dJ, nv)


#: the K update is skipped below this many sigmas of the measured tension noise
K_NOISE_Z = 3.0
#: change detection (a gain or stiffness step): the residual of the secant model,
#: ``||d_meas - M dy||^2`` over its expected size (the noise of a difference, ``2 m
#: sigma^2``, plus ``CHANGE_REL`` of the predicted change squared), smoothed with gain
#: ``CHANGE_GAIN``; above ``CHANGE_ALARM`` the change is reported (the update's reason,
#: ``ModelEstimator.changes``) and the matrix may be re-learnt: ``RELEARN_STEPS`` updates
#: with a larger secant step (``RELEARN_ALPHA``, clip ``RELEARN_CLIP``). Off (0 steps):
#: measured on the gain steps of bench_robustness it settled later (surrogate x2 circle
#: 91 steps with alpha 0.5 / clip 0.1, 74 with 0.3 / 0.05, 60 without), because the
#: first residual after a step change carries the jump itself
CHANGE_REL, CHANGE_GAIN, CHANGE_ALARM = 0.25, 0.3, 4.0
RELEARN_STEPS, RELEARN_ALPHA, RELEARN_CLIP = 0, 0.5, 0.1
#: a noisy tip (the probe's sigma_x above this [m], the controller's NOISY_TIP): the J
#: update pairs the sum of the last N increments with the tip motion over them (``x_k -
#: x_{k-N}``: the noise of one difference, N times the motion), N the fewest steps of
#: ``s_max`` whose motion makes the noise of a difference (sqrt(2) sigma_x) at most
#: ``TIP_NOISE_SHARE`` of it, at most ``TIP_WINDOW`` (0.05 mm: 1, 0.2 mm: 4, 0.5 mm: 5)
NOISY_TIP, TIP_NOISE_SHARE, TIP_WINDOW = 1e-6, 0.08, 5


class ChangeDetector:
    """
    A persistent secant residual well above its expected size: the robot changed.

    ``sigma`` [units of the measurement] per-coordinate noise (per sample).
    ``check(resid, pred)`` with the residual (m,) and the predicted change (m,) of one
    update returns True when the smoothed ratio crosses ``CHANGE_ALARM`` (then it is reset,
    so one change sounds once); ``relearn`` counts the re-learning updates left.
    """

    def __init__(self, sigma: float = 0.0):
        self.sigma = float(sigma)
        self.level = 0.0
        self.relearn = 0
        self.changes = 0

    def check(self, resid: np.ndarray, pred: np.ndarray) -> bool:
        m = len(resid)
        expected = 2.0 * m * self.sigma ** 2 + CHANGE_REL ** 2 * float(pred @ pred) + 1e-30
        ratio = float(resid @ resid) / expected
        self.level = (1.0 - CHANGE_GAIN) * self.level + CHANGE_GAIN * min(ratio, 1e6)
        if self.relearn > 0:
            self.relearn -= 1
        if self.level > CHANGE_ALARM and self.relearn == 0:
            self.level = 0.0
            self.relearn = RELEARN_STEPS
            self.changes += 1
            return True
        return False


class ModelEstimator:
    """
    J (and, with ``estimate_stiffness``, K) estimated online, as the estimator node runs it.

    ``initialise(J0, K0)`` takes the probe's (or the surrogate's) matrices;
    ``set_probe(delay, sigma_tau, deadband)`` what the probe measured. ``update(dy, dx,
    dtau)`` is called once per step with the increment ``dy`` sent in the previous step and
    the tip motion dx [m] and tension change dtau [N] between the last two measurements;
    it pairs that motion with the increment that caused it, ``delay`` steps earlier.

    - Delay: the increments of the last ``delay`` steps are kept; the first ``delay``
      updates after initialisation have nothing to pair (NO_PAIR).
    - Dead band: after an actuator with a measured dead band reverses, its increments go
      into the band until it has moved ``deadband`` again; those steps skip the update
      (SKIPPED, the reason names the actuator) so J is not shrunk by motion that never
      reached the tip.
    - Noisy tensions: the K update is skipped while ``||W_K dy||`` is below
      ``K_NOISE_Z * sqrt(2) * max(sigma_tau)`` (besides its configured noise floor).
    - Noisy tip (the probe's ``sigma_x`` above ``NOISY_TIP``): the J update pairs the sum
      of the last ``tip_window`` paired increments with the tip motion over them (a
      skipped or refused pair empties the window); K's stays the single step's.

    Without ``estimate_stiffness``, ``K`` is the configured diag(stiffness).
    """

    def __init__(self, cfg):
        self.cfg = cfg
        self.estimate_stiffness = bool(cfg['estimate_stiffness'])
        self.K_fixed = np.diag(np.asarray(cfg['stiffness'], dtype=float))
        self.j_est: SecantEstimator | None = None
        self.k_est: SecantEstimator | None = None
        self.delay = max(0, int(cfg.get('measurement_delay', 0)))
        self.sigma_tau = 0.0
        self.deadband = np.zeros(len(cfg['tau0']))
        self._hist: list[np.ndarray] = []
        self._dir = np.zeros(len(cfg['tau0']))
        self._since = np.full(len(cfg['tau0']), np.inf)
        self.gate_bounds = gates.Bounds.from_cfg(cfg)
        self.J0: np.ndarray | None = None
        self.K0: np.ndarray | None = None
        self.rejections = gates.Rejections()
        self.j_change = ChangeDetector()
        self.k_change = ChangeDetector()
        self.sigma_x = 0.0
        self._win: list[tuple[np.ndarray, np.ndarray]] = []

    @property
    def changes(self) -> int:
        """Changes of the robot detected so far (J's and K's residuals)."""
        return self.j_change.changes + self.k_change.changes

    def set_probe(self, delay: int, sigma_tau=None, deadband=None, sigma_x=None) -> None:
        """
        Take what the probe measured.

        Delay [steps], tension noise [N], dead band (n,) [m], tip noise (m,) [m] (the change
        detection's noise floor).
        """
        self.delay = max(0, int(delay))
        if sigma_x is not None:
            self.j_change.sigma = float(np.max(np.asarray(sigma_x, dtype=float)))
            self.sigma_x = self.j_change.sigma
        if sigma_tau is not None:
            self.sigma_tau = float(np.max(np.asarray(sigma_tau, dtype=float)))
            self.k_change.sigma = self.sigma_tau
        if deadband is not None:
            self.deadband = np.asarray(deadband, dtype=float).copy()
        self.configure(self.cfg)

    @property
    def tip_window(self) -> int:
        """Increments the J update is paired over (1: each alone; see ``TIP_WINDOW``)."""
        if not self.sigma_x > NOISY_TIP:
            return 1
        n = np.sqrt(2.0) * self.sigma_x / (TIP_NOISE_SHARE * float(self.cfg['s_max']))
        return int(min(TIP_WINDOW, max(1, np.ceil(n))))

    def _k_floor(self, cfg) -> float:
        return max(float(cfg['stiffness_noise_floor']),
                   K_NOISE_Z * np.sqrt(2.0) * self.sigma_tau)

    def configure(self, cfg) -> None:
        """Take new live gains (alpha, clip, noise floor)."""
        self.cfg = cfg
        self.gate_bounds = gates.Bounds.from_cfg(cfg)
        if self.j_est is not None:
            self.j_est.alpha, self.j_est.d_max, self.j_est.noise_floor = (
                float(cfg['alpha_j']), float(cfg['dj_max']), float(cfg['noise_floor']))
        if self.k_est is not None:
            self.k_est.alpha, self.k_est.d_max = float(cfg['alpha_k']), float(cfg['dk_max'])
            self.k_est.noise_floor = self._k_floor(cfg)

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

    def check_initial(self, J0: np.ndarray, K0: np.ndarray | None = None) -> None:
        """
        Raise :class:`gates.Implausible` for a J0 (or K0) outside the gates.

        The K0 is checked with ``estimate_stiffness``. Once initialised, a J0 / K0 outside
        ``model_scale_factor`` of the ones in use is refused too (a stray mid-run J0 does not
        re-initialise the model).
        """
        b = self.gate_bounds
        gates.check_jacobian(J0, b, self.J0, 'J0')
        if self.estimate_stiffness and K0 is not None:
            gates.check_stiffness(K0, b, self.K0, 'K0')

    def _check_J(self, J: np.ndarray) -> None:
        gates.check_jacobian(J, self.gate_bounds, self.J0, 'updated J')

    def _check_K(self, K: np.ndarray) -> None:
        gates.check_stiffness(K, self.gate_bounds, self.K0, 'updated K')

    def initialise(self, J0: np.ndarray, K0: np.ndarray | None = None) -> EstimatorResult:
        """
        Take the initial J0 (and K0).

        Raises :class:`gates.Implausible` when it fails :meth:`check_initial` against the gates
        alone (not a previous J0: a new run).
        """
        c = self.cfg
        self.J0 = self.K0 = None
        self.check_initial(J0, K0)
        self.J0 = np.asarray(J0, dtype=float).copy()
        K_init = self.K_fixed if K0 is None else np.asarray(K0, dtype=float)
        self.K0 = K_init.copy() if self.estimate_stiffness else None
        self.j_est = SecantEstimator(J0, float(c['alpha_j']), float(c['dj_max']),
                                     float(c['noise_floor']))
        if self.estimate_stiffness:
            self.k_est = SecantEstimator(self.K_fixed if K0 is None else K0,
                                         float(c['alpha_k']), float(c['dk_max']),
                                         self._k_floor(c))
        self._hist = []
        self._win = []
        self._dir = np.zeros(len(self.deadband))
        self._since = np.full(len(self.deadband), np.inf)
        return EstimatorResult(EstimatorCode.INITIALISED, 'initial Jacobian taken')

    def _in_band(self, dy: np.ndarray) -> int | None:
        """
        Track reversals of the paired increments.

        The actuator whose increment went (partly) into its dead band, or None.
        """
        hit = None
        for i in np.flatnonzero(self.deadband > 0):
            v = float(dy[i])
            if v == 0.0:
                continue
            sgn = 1.0 if v > 0 else -1.0
            if sgn != self._dir[i]:
                before = 0.0 if self._dir[i] != 0 else np.inf  # the first move: unknown
                self._dir[i] = sgn
                self._since[i] = before
            if self._since[i] < self.deadband[i] and hit is None:
                hit = int(i)
            self._since[i] += abs(v)
        return hit

    def update(self, dy: np.ndarray, dx: np.ndarray, dtau: np.ndarray) -> EstimatorResult:
        if self.j_est is None:
            return EstimatorResult(EstimatorCode.WAITING, 'no initial Jacobian yet')
        dy = np.asarray(dy, dtype=float)
        if self.delay > 0:
            self._hist.append(dy.copy())
            if len(self._hist) <= self.delay:
                return EstimatorResult(EstimatorCode.NO_PAIR,
                                       f'increment in flight (delay {self.delay} steps)')
            dy = self._hist.pop(0)
        if dy.shape == (len(self.deadband),) and np.isfinite(dy).all():
            try:
                gates.check_increment(dy, self.gate_bounds.workspace)
            except gates.Implausible as e:
                self.rejections.add(e.gate, str(e))
                self._win = []
                return EstimatorResult(EstimatorCode.REJECTED,
                                       f'update refused by the gate {e}')
            i = self._in_band(dy)
            if i is not None:
                self._win = []
                return EstimatorResult(
                    EstimatorCode.SKIPPED,
                    f'actuator {i} reversed {self._since[i] * 1e3:.3f} mm ago, inside its '
                    f'dead band of {self.deadband[i] * 1e3:.3f} mm: no update')
        dy_j, dx_j = dy, dx
        if self.tip_window > 1:
            dx_a = np.asarray(dx, dtype=float)
            if dy.shape == (len(self.deadband),) and np.isfinite(dy).all() \
                    and np.isfinite(dx_a).all():
                self._win.append((dy.copy(), dx_a.copy()))
                del self._win[:-self.tip_window]
                dy_j = np.sum([w[0] for w in self._win], axis=0)
                dx_j = np.sum([w[1] for w in self._win], axis=0)
            else:
                self._win = []
        res = self.j_est.update(dy_j, dx_j, self._check_J, self.j_change)
        self._count(res)
        if self.k_est is not None and res.code != EstimatorCode.REJECTED:
            kres = self.k_est.update(dy, dtau, self._check_K)
            self._count(kres)
            if kres.code == EstimatorCode.REJECTED:
                return kres
        return res

    def _count(self, res: EstimatorResult) -> None:
        if res.code == EstimatorCode.REJECTED and res.reason.startswith('update refused'):
            gate = res.reason.split('gate ', 1)[1].split(':', 1)[0]
            self.rejections.add(gate, res.reason)
