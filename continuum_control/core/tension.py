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
A tension estimate for noisy load cells (docs/METHOD.md section 8, "Noisy tensions").

Each tension is modelled as an affine function of the actuators' (effective) positions,

    tau_i = a_i + K_i . (e - e_ref) + v_i,      v_i ~ N(0, R_i),  R_i = sigma_tau_i^2

with ``e`` (n,) [m] the positions the measurement answers (the outputs behind the dead
bands, ``d`` steps back with a measurement delay), ``e_ref`` the home position. Its
parameters ``theta_i = [a_i, K_i]`` are estimated by a Kalman filter (a random walk,
i.e. recursive least squares with a bounded forgetting): every reading corrects them,
and the estimate of the present tension is ``a + K (e_now - e_ref)``, predicted from the
increments since (``e_now``) and the stiffness the filter itself measures. Because the
positions range over millimetres while the increments are micrometres, this stiffness is
far better known than one from differences of noisy readings, and the estimate of the
present tension averages many readings: its standard deviation, not the sensor's, sets
the QP's tension margin.

- The probe's measurements are the filter's first data (a least-squares fit of K over the
  whole probe, from a wide prior around the probe's own K): "K kept honest".
- The sensor noise ``R`` itself is learned from the innovations (``R_GAIN``), from the
  probe's value.
- A change of the robot (a gain or stiffness step) shows as innovations larger than their
  predicted spread: the mean normalised innovation square (``nis``) above ``NIS_ALARM``
  widens the parameter covariance again (``changes`` counts it), so K is re-learnt in a
  few dozen steps, and the excess enters the uncertainty meanwhile. A reading whose model
  has a known error beyond the filter's (``update(..., extra_var=...)``: the dead band's
  uncertainty, a few um of output at tens of N/mm) is judged against it too: the alarm
  follows the innovations normalised by ``R s + extra_var`` (its own running mean), so the
  band's errors do not pass for a change of the robot.

All rows share one regressor, so one normalised covariance ``Pn`` (n+1, n+1) serves every
row (the row's covariance is ``R_i Pn``). Positions are scaled by ``scale`` (n,) [m] (the
step limits) so that the parameters are of similar size.
"""
from __future__ import annotations

import numpy as np

#: the filter runs when the probe measured a tension noise above this (per sample) [N]
NOISY_TAU = 1e-4
#: prior of the parameters: offset variance (in units of R), and the stiffness's relative
#: standard deviation around the one given (at least PRIOR_K_ABS of the largest entry)
PRIOR_A, PRIOR_K_REL, PRIOR_K_ABS = 1e4, 1.0, 0.05
#: random walk of the parameters per step (normalised units: R per unit of scaled motion)
Q_A, Q_K = 1e-6, 1e-6
#: smoothing gain of the normalised innovation square, its alarm level, and the
#: covariance added (normalised, of the scaled stiffness) when it sounds
NIS_GAIN, NIS_ALARM, RELEARN = 0.1, 3.0, 1.0
#: the mean normalised innovation square counts as a model misfit above this (its spread
#: with no misfit, 3 tensions, gain 0.1: about 0.18)
MISFIT_FROM = 1.8
#: steps after an alarm before another one can sound
ALARM_HOLD = 10
#: smoothing gain of the sensor noise variance R learned from the innovations
#: (``nu^2 / S``, per tension; the probe's noise is its start): a noise the probe
#: under-estimated (measured: 23 % low from its 20 readings at rest at 0.1 N) otherwise
#: holds the normalised innovations near MISFIT_FROM, and the misfit they add to the
#: estimate's variance widens the margin in jumps, each a recovery step. R stays within
#: R_RANGE times the probe's (either way)
R_GAIN, R_RANGE = 0.01, 4.0


class TensionFilterError(ValueError):
    """Inputs of the wrong shape or not finite."""


class TensionFilter:
    """
    The tension estimate of ``n`` tensions (see the module docstring).

    ``sigma`` (n,) [N] per-sample sensor noise; ``scale`` (n,) [m] position scale;
    ``e_ref`` (n,) [m] the reference position (home); ``K0`` (n, n) [N/m] the prior
    stiffness, ``tau0`` (n,) [N] the prior tension at ``e_ref`` (or None: the first
    reading).
    """

    def __init__(self, sigma: np.ndarray, scale: np.ndarray, e_ref: np.ndarray,
                 K0: np.ndarray, tau0: np.ndarray | None = None):
        sigma = np.asarray(sigma, dtype=float)
        n = len(sigma)
        scale = np.asarray(scale, dtype=float)
        e_ref = np.asarray(e_ref, dtype=float)
        K0 = np.asarray(K0, dtype=float)
        if scale.shape != (n,) or e_ref.shape != (n,) or K0.shape != (n, n) or not (
                np.isfinite(sigma).all() and np.isfinite(scale).all() and (scale > 0).all()
                and np.isfinite(e_ref).all() and np.isfinite(K0).all() and (sigma > 0).all()):
            raise TensionFilterError(
                f'tension filter: sigma ({n},) > 0, scale ({n},) > 0, e_ref ({n},), K0 '
                f'({n}, {n}) finite; got {sigma.shape}, {scale.shape}, {e_ref.shape}, '
                f'{K0.shape}')
        self.n = n
        self.R = sigma ** 2
        self._R0 = self.R.copy()
        self.scale = scale
        self.e_ref = e_ref.copy()
        self.theta = np.zeros((n, n + 1))          # rows [a_i, K_i * scale] [N]
        self.theta[:, 1:] = K0 * scale
        self._started = tau0 is not None
        if tau0 is not None:
            self.theta[:, 0] = np.asarray(tau0, dtype=float)
        # prior, normalised by R: the stiffness entries' spread relative to the largest
        # R (the stage's sensor may be quieter; its row's prior is then wider, harmless)
        ks = np.abs(K0 * scale)
        k_sd = PRIOR_K_REL * np.maximum(ks.max(axis=0), PRIOR_K_ABS * max(ks.max(), 1e-12))
        self._P_k0 = (k_sd ** 2) / float(self.R.min())
        self.Pn = np.diag(np.concatenate([[PRIOR_A], self._P_k0]))
        self.nis = 1.0
        self.changes = 0
        self.updates = 0
        self._hold = 0
        self.misfit = np.zeros(n)
        #: the alarm's mean normalised innovation square when the readings carry a known
        #: extra variance (None until one is given: the alarm then follows ``nis``)
        self.nis_alarm: float | None = None

    def _phi(self, e: np.ndarray) -> np.ndarray:
        return np.concatenate([[1.0], (np.asarray(e, dtype=float) - self.e_ref) / self.scale])

    @property
    def K(self) -> np.ndarray:
        """The stiffness the filter has measured (n, n) [N/m]."""
        return self.theta[:, 1:] / self.scale

    def update(self, e: np.ndarray, tau: np.ndarray,
               extra_var: np.ndarray | None = None) -> None:
        """
        One reading ``tau`` (n,) [N] of the tensions at (effective) positions ``e`` (n,) [m].

        A non-finite reading is skipped. ``extra_var`` (n,) [N^2]: a known error of the model of
        this reading beyond the filter's own (the dead band's uncertainty); the change alarm
        normalises the innovations by it too (the fit, ``nis`` and the misfit do not use it).
        """
        tau = np.asarray(tau, dtype=float)
        e = np.asarray(e, dtype=float)
        if tau.shape != (self.n,) or e.shape != (self.n,):
            raise TensionFilterError(f'tension filter: tau and e must be ({self.n},), got '
                                     f'{tau.shape}, {e.shape}')
        if not (np.isfinite(tau).all() and np.isfinite(e).all()):
            return
        phi = self._phi(e)
        if not self._started:  # the first reading is the offset's prior
            self.theta[:, 0] = tau - self.theta[:, 1:] @ phi[1:]
            self.Pn[0, 0] = 1.0
            self._started = True
            return
        # random walk of the parameters
        self.Pn[0, 0] += Q_A
        self.Pn[1:, 1:] += Q_K * np.eye(self.n)
        Pphi = self.Pn @ phi
        s = float(phi @ Pphi) + 1.0                  # innovation variance / R
        nu = tau - self.theta @ phi                   # (n,) [N]
        nis = float(np.mean(nu * nu / (self.R * s)))
        self.R = np.clip((1.0 - R_GAIN) * self.R + R_GAIN * (nu * nu / s),
                         self._R0 / R_RANGE, self._R0 * R_RANGE)
        self.nis = (1.0 - NIS_GAIN) * self.nis + NIS_GAIN * nis
        # the model error beyond the noise and the estimate's spread (a change of the robot)
        self.misfit = np.maximum(0.0, self.nis - MISFIT_FROM) * self.R * s
        alarm = self.nis
        if extra_var is not None:
            xv = np.asarray(extra_var, dtype=float)
            nis_x = float(np.mean(nu * nu / (self.R * s + xv)))
            prev = self.nis if self.nis_alarm is None else self.nis_alarm
            self.nis_alarm = alarm = (1.0 - NIS_GAIN) * prev + NIS_GAIN * nis_x
        g = Pphi / s
        self.theta += np.outer(nu, g)
        self.Pn -= np.outer(g, Pphi)
        self.Pn = 0.5 * (self.Pn + self.Pn.T)
        self.updates += 1
        self._hold = max(0, self._hold - 1)
        if alarm > NIS_ALARM and self._hold == 0:
            # the robot changed: forget the stiffness (widen its covariance) and re-learn
            self.Pn[1:, 1:] += RELEARN * np.diag(self._P_k0)
            self.Pn[0, 0] += 1.0
            self.changes += 1
            self._hold = ALARM_HOLD

    def predict(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the present tensions at positions ``e`` (n,) [m]: the estimate and its variance.

        The estimate is (n,) [N], its variance (n,) [N^2], the model misfit included.
        """
        phi = self._phi(e)
        return self.theta @ phi, self.R * float(phi @ self.Pn @ phi) + self.misfit

    def step_variance(self, du: np.ndarray) -> np.ndarray:
        """
        Return the variance (n,) [N^2] of the predicted change ``K du`` for an increment ``du``.

        ``du`` is (n,) [m]; the variance is the stiffness's uncertainty.
        """
        v = np.asarray(du, dtype=float) / self.scale
        return self.R * float(v @ self.Pn[1:, 1:] @ v)
