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
One controller step (eq. 8-10 and the tension bookkeeping of eq. 6-7).

``ControllerCore.step`` turns a measurement, a reference and the current J and K into
an increment: clip the tip error to ``s_max`` (eq. 9), solve the QP, predict the
tensions. On any bad input or an unsolved QP it holds (``dy = 0``) and says why.

Robustness (docs/METHOD.md, "Robust control"):

- **Delay.** With a measurement delay of ``d`` steps (measured by the probe or given),
  the measurement answers the actuators as they were ``d`` steps ago. The step predicts
  the present tip and tensions, ``x + J s`` and ``tau + K s`` with ``s`` the sum of the
  last ``d`` increments (not yet seen), and solves the QP from there.
- **Noisy tensions, model error.** The tension bounds are tightened by
  ``tension_margin`` times the uncertainty of a predicted tension: the tension noise the
  probe measured and the model error seen online (the running mean square of the
  tension prediction error beyond the noise), so that the true tensions stay inside
  when the measured ones sit on a bound.
- **Noisy load cells.** When the probe measured a tension noise above
  ``tension.NOISY_TAU`` (per sample), the tensions are estimated (``tension.TensionFilter``:
  an affine model of the tensions in the effective positions, fitted over the probe's
  measurements and corrected by every reading): the QP starts from the estimate of the
  present tensions, with the stiffness the filter measured, and its tension margin is
  ``tension_margin`` times the estimate's standard deviation (not the sensor's). Below
  that noise nothing changes, bit for bit.
- **Noisy tip.** With a noisy tip sensor (the probe's ``sigma_x``), the tip is
  estimated: the last estimate plus J times the increment that arrived, corrected by the
  steady-state gain of the innovation (``_filter_tip``).
- **Tension mismatch.** Each step compares the measured tension change with the one K
  predicted for the increment that caused it; when the tensions answer ``c > 1`` times
  more strongly than K says, the QP's tension rows use ``c K`` (a trust factor, raised at
  once, relaxed slowly) and the status names the mismatch. With the tension filter the
  probe's K does not start the factor (the QP's K is then the filter's own).
- **Recovery.** See ``qp``: out-of-bounds tensions or travel give a RECOVERING step.
- **Dead band (backlash inverse).** With a dead band ``b_i`` per actuator (the probe's,
  ``set_probe(..., deadband=b)``), the core keeps a model of where each actuator's output
  is: the play operator ``e_i <- clip(e_i, y_i - b_i/2, y_i + b_i/2)`` run on every
  observed position (replayed over the probe's moves when the band becomes known). The
  QP chooses the *effective* increment ``u`` (what reaches the robot: tip ``J u``,
  tensions ``tau + K u``); the command is ``u`` plus the take-up the band needs in that
  direction, ``b/2 - g`` moving up and ``b/2 + g`` moving down (``g = y - e`` the present
  gap), and the step box of ``u`` is shrunk by those take-ups, so the command stays in
  ``[dy_min, dy_max]`` and the travel. The increments not yet seen (delay) and the one
  that caused the newest measurement are the model's effective ones. At each reversal
  the tension change the model did not predict corrects the band (``_correct_band``);
  the band's remaining uncertainty widens the tension margin and is kept out of the
  model error and the trust factor; a reversal for a move under ``REVERSE_MIN`` of the
  band is not made, unless the step is a recovery that would track worse without it by
  more than ``REVERSE_KEEP_TRACK`` s_max. A band of 0 (the default: the probe reports
  none without backlash) changes nothing, bit for bit. docs/METHOD.md section 8, "Dead
  band during tracking".
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
import math
from typing import Mapping

import numpy as np

from .params import Config, validate
from .qp import ActuationQP, QPBounds, QPResult, QPWeights
from .status import StepCode
from .tension import NOISY_TAU, TensionFilter


class DeadbandError(ValueError):
    """A dead band that cannot be used (wrong size, not finite, negative)."""


@dataclass(frozen=True)
class StepResult:
    """
    What one step decided.

    Its code, reason, increment dy (n,) [m], the clipped tip motion dx_cmd (m,) [m] it asked for,
    and the QP result (None when the QP did not run).
    """

    code: StepCode
    reason: str
    dy: np.ndarray
    dx_cmd: np.ndarray
    qp: QPResult | None = None
    stiffness_factor: float = 1.0


def _norm(x: np.ndarray) -> float:
    """
    Return ``float(np.linalg.norm(x))`` of a 1-D float array, without numpy's dispatch.

    It is the same computation: the square root of ``x.dot(x)``.
    """
    return math.sqrt(x.dot(x))


def _median(values) -> float:
    """
    Return ``float(np.median(values))`` of a few floats, computed in Python.

    That is the middle one, or the mean of the two middle ones (``(a + b) / 2``, as numpy computes
    it); NaN if one is NaN.
    """
    v = sorted(values)
    if any(e != e for e in v):
        return float('nan')
    h = len(v) // 2
    return v[h] if len(v) % 2 else (v[h - 1] + v[h]) / 2.0


def clip_step(dx_d: np.ndarray, s_max: float) -> np.ndarray:
    """eq. 9: dx = min(1, s_max / ||dx_d||) dx_d."""
    nrm = _norm(dx_d)
    return dx_d if nrm <= s_max else dx_d * (s_max / nrm)


#: the tension trust factor rises at once toward a measured mismatch and relaxes slowly
TRUST_UP, TRUST_DOWN, TRUST_MAX = 1.0, 0.02, 1000.0
#: ratios of measured to predicted tension change whose median the factor follows
TRUST_WINDOW = 3
#: smoothing gain of the tension model-error variance (per step)
MODEL_ERR_GAIN = 0.05
#: the tip is filtered when its noise (per sample, the probe's) is above this [m]
NOISY_TIP = 1e-6
#: smoothing of the tip innovation variance, and the smallest correction gain
TIP_VAR_GAIN, TIP_GAIN_MIN = 0.05, 0.2
#: a tension change is measurable above this many noise sigmas (of a difference)
TRUST_Z = 4.0
#: the status names the mismatch above this factor
TRUST_REPORT = 1.5
#: positions kept to replay the dead-band model when the band is set (the probe's)
PLAY_HISTORY = 20000
#: a dead band is compensated only up to this fraction of the smaller step limit (a
#: larger band could not be taken up within one step, leaving the reversal impossible)
BAND_STEP_FRACTION = 0.5
#: a take-up of at least this fraction of the band counts as a whole one (it measures
#: the band); the learned band stays within this fraction of the probe's
BAND_FULL, BAND_LEARN_RANGE = 0.99, 0.25
#: a reversal that needs a take-up (above BAND_TOL of the half band) is not made for a
#: move below REVERSE_MIN of the band
REVERSE_MIN, BAND_TOL = 0.05, 1e-3
#: the band's uncertainty (a fraction of the probe's band) before a reversal measures it,
#: and the smoothing gain of its variance (per measured reversal)
BAND_SIGMA0, BAND_VAR_GAIN = 0.02, 0.3
_SQRT2 = float(np.sqrt(2.0))
#: sigmas added to ``tension_margin`` for the tension filter's estimate: its error is
#: correlated over many steps (a slowly varying bias, not white noise), and a tendon that
#: sits on a bound for hundreds of steps meets its 3-sigma tail
FILTER_MARGIN_EXTRA = 1.5
#: with a compensated dead band the filter runs only above this tension noise [N]: the
#: band's errors enter its fit (measured, 4-tendon square, 0.2 mm backlash, 0.01 N, seed
#: 0: 148 steps out of bounds with the filter, 3 without; at 0.02 N with 0.1 mm it is
#: the other way: 0.55 mm mean with it, 4.6 mm without)
FILTER_BAND_MIN = 0.015
#: an estimated tension within this many of its sigmas outside a bound counts as on it
#: (the QP holds it there rather than recovering: the estimate's own jitter)
FILTER_INSIDE_TOL = 0.25
#: the step is solved again when its own stiffness uncertainty raises a tension's variance
#: by more than this fraction over the one the margin assumed
RESOLVE_VAR = 0.1
#: a small reversal not made (REVERSE_MIN) is made after all when the step is a recovery
#: and not making it would cost more than this many ``s_max`` of tracking (the QP, that
#: side closed, reaches for the directions that barely load the tendon in question: full
#: steps of the stage or of the opposite pair)
REVERSE_KEEP_TRACK = 0.5


class ControllerCore:
    """
    The controller without ROS.

    It holds the QP, the previous increment, the increments not yet seen (delay) and the tension
    trust factor.

    ``set_probe(delay, sigma_tau)`` takes what the probe measured (or the configured
    delay). The actuator positions of every measurement go through ``observe(y)`` (``step``
    observes its own; the probe's measurements and holds must be observed too): the
    increments not yet seen in a delayed tip are ``y_k - y_{k-d}``, what the actuators
    really did, whatever the commands were (a command that missed a realtime tick is not
    counted as applied).
    """

    def __init__(self, cfg: Config | Mapping, m: int | None = None):
        self.cfg = cfg if isinstance(cfg, Config) else validate(cfg)
        self.n = self.cfg.n_act
        self.m = self.cfg.m if m is None else int(m)
        self.qp = ActuationQP(self.n, m, eps=float(self.cfg['qp_eps']),
                              max_iter=int(self.cfg['qp_max_iter']))
        self.dy_prev = np.zeros(self.n)
        self.delay = max(0, int(self.cfg['measurement_delay']))
        self.sigma_tau = np.zeros(self.n)
        self.model_var = np.zeros(self.n)
        self._err2 = np.zeros(self.n)
        self.sigma_x: np.ndarray | None = None
        self._x_hat: np.ndarray | None = None
        self._nu2: np.ndarray | None = None
        self.trust = 1.0
        self._y: deque = deque(maxlen=self.delay + 2)
        self._prev_tau: np.ndarray | None = None
        self._ratios: deque = deque(maxlen=TRUST_WINDOW)
        # dead band: half bands (n,) [m] (0: none), the modelled output positions, their
        # history (parallel to _y) and the positions seen before the band was known
        self._half = np.zeros(self.n)
        self._band = False
        self._band_var = np.zeros(self.n)
        self._e: np.ndarray | None = None
        self._ye: deque = deque(maxlen=self.delay + 2)
        self._seen: deque = deque(maxlen=PLAY_HISTORY)
        # tension filter (noisy load cells): the probe's measurements, kept until it is known
        self.tfilter: TensionFilter | None = None
        self._probe_meas: deque = deque(maxlen=PLAY_HISTORY)
        self._tf_var = np.zeros(self.n)
        #: realtime: the target of the last command (n,) [m] (None: none yet)
        self._target: np.ndarray | None = None
        self.configure(self.cfg)

    def set_tip_noise(self, sigma_x: np.ndarray | None) -> None:
        """
        Set the per-axis tip noise (m,) [m] (the probe's).

        Above ``NOISY_TIP`` the tip is filtered (see :meth:`_filter_tip`); below, it is used as
        measured.
        """
        self.sigma_x = None if sigma_x is None else np.asarray(sigma_x, dtype=float).copy()

    def _filter_tip(self, x: np.ndarray, J: np.ndarray) -> np.ndarray:
        """
        Return a tip estimate from the noisy measurement.

        The last estimate moved by J times the increment that arrived, corrected by a gain ``g = 1
        - r / E[nu^2]`` per axis (the steady-state Kalman gain of a random walk, with the
        innovation variance ``E[nu^2]`` measured online and ``r = sigma_x^2``; at least
        ``TIP_GAIN_MIN``): the noisier the sensor next to the model error, the more the prediction
        is trusted.
        """
        if self.sigma_x is None or not np.any(self.sigma_x > NOISY_TIP):
            return x
        r = self.sigma_x ** 2
        if self._x_hat is None:
            self._x_hat, self._nu2 = x.copy(), r.copy()
            return x
        pred = self._x_hat + J @ self.cause()
        nu = x - pred
        self._nu2 = (1.0 - TIP_VAR_GAIN) * self._nu2 + TIP_VAR_GAIN * nu * nu
        g = np.clip(1.0 - r / np.maximum(self._nu2, 1e-300), TIP_GAIN_MIN, 1.0)
        self._x_hat = pred + g * nu
        return self._x_hat

    def set_probe(self, delay: int, sigma_tau: np.ndarray | None = None,
                  K_probe: np.ndarray | None = None, K_used: np.ndarray | None = None,
                  deadband: np.ndarray | None = None) -> None:
        """
        Measurement delay [steps] and tension noise (n,) [N] (per-sample sigma).

        ``deadband`` (n,) [m], the dead band the probe measured per actuator: see
        :meth:`set_deadband` (None: keep the present one).

        ``K_probe`` (n, n) [N/m], the stiffness the probe measured, beside ``K_used``, the
        one the QP will be given (the configured diag(stiffness) when K is not estimated):
        a measured stiffness larger than the one used starts the trust factor at their
        ratio (spectral norms), so the first tracking steps already respect it; not when the
        tension filter runs (its own K is the one used).
        """
        self.delay = max(0, int(delay))
        self._y = deque(list(self._y)[-(self.delay + 2):], maxlen=self.delay + 2)
        self._ye = deque(list(self._ye)[-(self.delay + 2):], maxlen=self.delay + 2)
        if sigma_tau is not None:
            self.sigma_tau = np.asarray(sigma_tau, dtype=float).copy()
        if deadband is not None:
            self.set_deadband(deadband)
        filtering = self._start_filter(K_probe if K_probe is not None else K_used)
        # with the tension filter the QP's K is the filter's own (fitted from the probe's
        # K, corrected by every reading), not K_used: nothing to start the factor at, and
        # under that noise the probe's K is mostly noise (measured, surrogate at 0.1 N:
        # 2.1x and 5.7x the configured norm, a factor never relaxed after: 3.3 mm mean
        # deviation on the circle, seed 1)
        if K_probe is not None and K_used is not None and not filtering:
            kp = float(np.linalg.norm(np.asarray(K_probe, float), 2))
            ku = float(np.linalg.norm(np.asarray(K_used, float), 2))
            if ku > 0 and np.isfinite(kp) and kp / ku > TRUST_REPORT:
                self.trust = float(min(kp / ku, TRUST_MAX))
        self.configure(self.cfg)

    def _start_filter(self, K0: np.ndarray | None) -> bool:
        """
        Start the tension filter when the tension noise is significant.

        Its prior is the stiffness ``K0`` (n, n) [N/m] (None: the one of the first step), its first
        data the probe's measurements observed so far (replayed through the dead-band model, each
        reading paired with the positions ``delay`` steps before it). True when the filter runs (or
        will, from the first step's K).
        """
        self.tfilter = None
        if not np.any(self.sigma_tau > NOISY_TAU):
            return False
        if self._band and not np.any(self.sigma_tau > FILTER_BAND_MIN):
            return False  # a compensated dead band and quiet load cells: the band's margin
        self._tf_K0 = None if K0 is None else np.asarray(K0, dtype=float).copy()
        if self._tf_K0 is None or not np.isfinite(self._tf_K0).all():
            self._tf_K0 = None
            return True  # started by the first step
        self._new_filter(self._tf_K0)
        return True

    def _new_filter(self, K0: np.ndarray) -> None:
        y0 = self.cfg.y0
        scale = np.maximum(np.minimum(self.cfg.arr('dy_max'), -self.cfg.arr('dy_min')), 1e-9)
        f = TensionFilter(np.maximum(self.sigma_tau, NOISY_TAU), scale, y0, K0)
        meas = list(self._probe_meas)
        e = None
        es = []
        for y, _ in meas:
            e = y.copy() if e is None else np.clip(e, y - self._half, y + self._half)
            es.append(e.copy())
        d = self.delay
        for k in range(d, len(meas)):
            f.update(es[k - d], meas[k][1])
        self.tfilter = f
        self._probe_meas.clear()

    def set_deadband(self, deadband: np.ndarray) -> None:
        """
        Set the dead band (n,) [m] of each actuator (0: none).

        The model of the output positions is rebuilt by replaying every position observed so far
        (the probe crosses each band both ways, so its end state is known). A band above
        ``BAND_STEP_FRACTION`` of the actuator's smaller step limit is not compensated.
        """
        b = np.asarray(deadband, dtype=float)
        if b.shape != (self.n,) or not np.isfinite(b).all() or (b < 0.0).any():
            raise DeadbandError(f'deadband must be {self.n} finite values >= 0 [m], got {b!r}')
        lim = BAND_STEP_FRACTION * np.minimum(self.cfg.arr('dy_max'), -self.cfg.arr('dy_min'))
        self._half = np.where((b > 0.0) & (b <= lim), 0.5 * b, 0.0)
        self._half0 = self._half.copy()
        self._sig_b2 = (BAND_SIGMA0 * 2.0 * self._half) ** 2
        self._band = bool(np.any(self._half > 0.0))
        self._e = None
        self._ye = deque(maxlen=self.delay + 2)
        if self._band:
            for y in self._seen:
                self._play(y)
            for _ in range(min(len(self._y), self.delay + 2)):
                self._ye.append(self._e.copy())  # the recent past: as the model ends

    def _correct_band(self, meas: np.ndarray, K: np.ndarray) -> bool:
        """
        Correct the dead-band model from the tensions.

        ``meas`` (n,) [N] the measured tension change of the newest measurement, ``K`` (n, n) [N/m]
        the stiffness used.

        In the increment that caused it, the actuators whose band the model took up
        (``R``, the observed minus the modelled motion non-zero) moved their outputs by
        ``d`` (|R|,) [m] more than modelled, ``d`` the least-squares answer of
        ``K[:, R] d = meas - K du`` (``du`` the modelled output increment): every output
        from that step on is moved by ``d``. Where the model took up the whole band
        (``2 h``, from one side to the other), the band was ``2 h - s d`` (``s`` the
        direction): the half band becomes that (within ``BAND_LEARN_RANGE`` of the
        probe's), and the output is put where the new band drags it, ``y - s h``.
        True when the model took up any band in that increment (whole or in part).
        """
        d = self.delay
        ye, yy = self._ye, self._y
        du = ye[-(d + 1)] - ye[-(d + 2)]
        absorbed = (yy[-(d + 1)] - yy[-(d + 2)]) - du
        took_up = bool(np.any(np.abs(absorbed[self._half > 0.0]) > 1e-12))
        R = np.flatnonzero((self._half > 0.0)
                           & (np.abs(absorbed) >= BAND_FULL * 2.0 * self._half))
        if not len(R):
            return took_up
        cols = K[:, R]
        if not np.isfinite(cols).all() or np.linalg.norm(cols, axis=0).min() <= 0.0:
            return took_up
        delta = np.linalg.lstsq(cols, meas - K @ du, rcond=None)[0]
        if not np.isfinite(delta).all():
            return took_up
        # a large move's tension error is mostly K's (not the band's), and a band error
        # beyond BAND_LEARN_RANGE is not one: leave both to the model-error margin
        if _norm(du) > 2.0 * float(self._half.max()) or np.any(
                np.abs(delta) > 2.0 * BAND_LEARN_RANGE * self._half0[R]):
            return took_up
        # its noise (tension noise and model error through the columns' conditioning:
        # two opposite tendons reversing together are nearly one column): only the
        # actuators whose correction is known to BAND_SIGMA0 of their band take it
        var = 2.0 * float(self.sigma_tau.max()) ** 2 + float(self.model_var.max())
        with np.errstate(all='ignore'):
            sd = np.sqrt(var * np.diag(np.linalg.pinv(cols.T @ cols)))
        keep = np.isfinite(sd) & (sd <= BAND_SIGMA0 * 2.0 * self._half0[R])
        R, delta = R[keep], delta[keep]
        if not len(R):
            return took_up
        self._sig_b2[R] = (1.0 - BAND_VAR_GAIN) * self._sig_b2[R] + BAND_VAR_GAIN * delta ** 2
        y_now = yy[-1]
        for j, dj in zip(R, delta):
            for i in range(1, d + 2):
                ye[-i][j] += dj
            self._e[j] += dj
            sgn = 1.0 if absorbed[j] > 0 else -1.0
            h0 = self._half0[j]
            h = float(np.clip(self._half[j] - 0.5 * sgn * dj, (1.0 - BAND_LEARN_RANGE) * h0,
                              (1.0 + BAND_LEARN_RANGE) * h0))
            self._half[j] = h
            self._e[j] = min(max(self._e[j], y_now[j] - h), y_now[j] + h)
            if d == 0:
                ye[-1][j] = self._e[j]
        return took_up

    @property
    def deadband(self) -> np.ndarray:
        """
        The dead band compensated per actuator (n,) [m].

        It is the probe's, as learned at the reversals since (0 where none, or too large to
        compensate).
        """
        return 2.0 * self._half

    @property
    def outputs(self) -> np.ndarray | None:
        """
        The modelled output positions (n,) [m] behind the dead bands.

        None without a dead band, or before a position was observed.
        """
        return None if not self._band or self._e is None else self._e.copy()

    def _play(self, y: np.ndarray) -> np.ndarray:
        """One observed position (n,) [m] through the dead-band model; the output."""
        if self._e is None:
            self._e = y.copy()
        else:
            self._e = np.clip(self._e, y - self._half, y + self._half)
        return self._e

    def observe(self, y: np.ndarray, tau: np.ndarray | None = None) -> None:
        """
        Take the actuator positions (n,) [m] of a measurement (every step, probe included).

        ``tau`` (n,) [N], the measured tensions of a probe step (the tension filter's first data;
        ``step`` passes its own to the filter).
        """
        y = np.asarray(y, dtype=float).copy()
        if tau is not None and self.tfilter is None:
            tau = np.asarray(tau, dtype=float)
            if tau.shape == (self.n,) and y.shape == (self.n,):
                self._probe_meas.append((y.copy(), tau.copy()))
        self._y.append(y)
        if self._band:
            self._ye.append(self._play(y).copy())
        else:
            self._seen.append(y)

    def _hist(self) -> deque:
        """
        Return the positions the delay bookkeeping uses.

        The modelled outputs with a dead band, the observed positions without.
        """
        return self._ye if self._band else self._y

    def in_flight(self) -> np.ndarray:
        """
        Return what the actuators moved since the positions the delayed tip and tensions answer.

        ``y_k - y_{k-d}`` (n,) [m].
        """
        h = self._hist()
        if self.delay == 0 or not h:
            return np.zeros(self.n)
        ref = h[-(self.delay + 1)] if len(h) > self.delay else h[0]
        return h[-1] - ref

    def cause(self) -> np.ndarray:
        """
        Return the increment whose effect the newest measurement shows for the first time.

        ``y_{k-d} - y_{k-d-1}`` (n,) [m] (zeros until known).
        """
        d = self.delay
        h = self._hist()
        if len(h) < d + 2:
            return np.zeros(self.n)
        return h[-(d + 1)] - h[-(d + 2)]

    def tension_sigma(self) -> np.ndarray:
        """
        Uncertainty of a predicted tension (n,) [N]: sensor noise and model error.

        With the tension filter, the estimate's own (and the stiffness's for the last step).
        """
        if self.tfilter is not None:
            return np.sqrt(self._tf_var + (self._band_var if self._band else 0.0))
        if self._band:
            return np.sqrt(self.sigma_tau ** 2 + self.model_var + self._band_var)
        return np.sqrt(self.sigma_tau ** 2 + self.model_var)

    def _set_margin(self) -> None:
        z = float(self.cfg['tension_margin'])
        if self.tfilter is None:
            self.bounds = replace(self.bounds, margin=z * self.tension_sigma())
            return
        sd = self.tension_sigma()
        self.bounds = replace(self.bounds, margin=(z + FILTER_MARGIN_EXTRA) * sd,
                              inside_tol=FILTER_INSIDE_TOL * sd)

    def configure(self, cfg: Config) -> None:
        """Take new (validated) live parameters: bounds and weights."""
        self.cfg = cfg
        #: realtime: a command may come late, to a plant that takes it as its target
        #: (``core/actuation.py``): plan from where the last one goes (:meth:`pending`)
        self.realtime = cfg['timing'] == 'realtime'
        y0 = cfg.y0
        self.bounds = QPBounds(float(cfg['tau_min']), float(cfg['tau_max']),
                               cfg.arr('dy_min'), cfg.arr('dy_max'),
                               y0 + cfg.arr('travel_min'), y0 + cfg.arr('travel_max'))
        self._set_margin()
        self.weights = QPWeights(float(cfg['lambda_x']), float(cfg['lambda_t']),
                                 float(cfg['lambda_y']), float(cfg['s_max']))

    def hold(self, code: StepCode, reason: str, y: np.ndarray | None = None) -> StepResult:
        """
        Command nothing this step.

        ``y`` (n,) [m]: the step's actuator positions, when the measurement had them.
        """
        self.dy_prev = np.zeros(self.n)
        if y is not None:
            self.observe(y)
        return StepResult(code, reason, np.zeros(self.n), np.zeros(self.m),
                          stiffness_factor=self.trust)

    def check_inputs(self, **arrays: tuple[np.ndarray, tuple[int, ...]]) -> str | None:
        """None when every array has its shape and is finite, else the reason."""
        for name, (a, shape) in arrays.items():
            a = np.asarray(a, dtype=float)
            if a.shape != shape:
                return f'{name} has shape {a.shape}, needs {shape}'
            if not np.isfinite(a).all():
                return f'{name} is not finite'
        return None

    def _update_trust(self, tau: np.ndarray, K: np.ndarray) -> None:
        """
        Compare the measured tension change with K times the increment that caused it.

        Only steps whose predicted change is itself above the noise count; the factor
        follows the median of the last ``TRUST_WINDOW`` such ratios, so one disturbance
        (a tension jump with nothing commanded) does not move it, a consistent mismatch
        does.
        """
        prev, self._prev_tau = self._prev_tau, tau.copy()
        ready = prev is not None and len(self._hist()) >= self.delay + 2
        if self._band:
            Kt = K * self.trust
            took_up = ready and self._correct_band(tau - prev, Kt)
            self._band_var = (Kt * Kt) @ self._sig_b2
            if took_up or not ready:  # its error is the band's (band_var), not K's
                self._set_margin()
                return
        if not ready:
            return
        meas = tau - prev
        pred = K @ self.cause()
        floor = TRUST_Z * _SQRT2 * float(self.sigma_tau.max()) + 1e-6
        if self._band:  # the band's uncertainty is not a stiffness mismatch either
            floor += TRUST_Z * math.sqrt(float(self._band_var.max()))
        # prediction error of the tensions (noise of a difference is 2 sigma^2): its
        # excess over the noise is the model error the margin must also cover
        # (averaged before clipping at 0: clipping each sample would bias it upward)
        err2 = (meas - pred * self.trust) ** 2 - 2.0 * self.sigma_tau ** 2
        self._err2 = (1.0 - MODEL_ERR_GAIN) * self._err2 + MODEL_ERR_GAIN * err2
        self.model_var = np.maximum(self._err2, 0.0)
        self._set_margin()
        npred = _norm(pred)
        if npred <= floor:
            return
        self._ratios.append(_norm(meas) / npred)
        if len(self._ratios) < 2:
            return
        target = _median(self._ratios)
        beta = TRUST_UP if target > self.trust else TRUST_DOWN
        self.trust = float(min(max((1.0 - beta) * self.trust + beta * target, 1.0), TRUST_MAX))

    def step(self, x: np.ndarray, x_d: np.ndarray, tau: np.ndarray, y: np.ndarray,
             J: np.ndarray, K: np.ndarray) -> StepResult:
        """
        Run one control step.

        x, x_d (m,) measured and reference tip [m]; tau (n,) measured tensions [N];
        y (n,) actuator positions [m] (the present ones); J (m, n) [m/m]; K (n, n) [N/m].
        """
        n, m = self.n, self.m
        why = self.check_inputs(x=(x, (m,)), x_d=(x_d, (m,)), tau=(tau, (n,)), y=(y, (n,)),
                                J=(J, (m, n)), K=(K, (n, n)))
        if why is not None:
            return self.hold(StepCode.HELD_BAD_INPUT, 'bad input: ' + why)
        x, x_d = np.asarray(x, float), np.asarray(x_d, float)
        tau, J, K = np.asarray(tau, float), np.asarray(J, float), np.asarray(K, float)
        self.observe(y)
        pend = self.pending(y)
        if not pend.any():
            return self._step(x, x_d, tau, np.asarray(y, float), J, K, pend)
        res = self._step(x, x_d, tau, np.asarray(y, float) + pend, J, K, pend)
        if res.qp is None:
            return res
        # the increment from the positions measured: to the target planned from
        return replace(res, dy=pend + res.dy)

    def pending(self, y: np.ndarray) -> np.ndarray:
        """
        Return what the last command still has to move (n,) [m] (realtime).

        That is its target minus the positions ``y`` (n,) [m] measured now (zero once it arrived;
        at most one step, ``dy_min``..``dy_max``: a target the robot did not take is not chased).
        Lockstep: zero (every command is applied before the next measurement). Zero too when the
        probe measured a delay: it measured it from a command to its answer, so the lateness of the
        commands is in it already and ``in_flight`` covers it (both together predicted the motion
        twice: 62-86 mm instead of 1.2-38 mm on the circle with a one-step measurement delay under
        a load of 8).
        """
        if self._target is None or self.delay > 0:
            return np.zeros(self.n)
        return np.clip(self._target - np.asarray(y, float), self.bounds.dy_min,
                       self.bounds.dy_max)

    def _step(self, x: np.ndarray, x_d: np.ndarray, tau: np.ndarray, y: np.ndarray,
              J: np.ndarray, K: np.ndarray, pend: np.ndarray) -> StepResult:
        """
        Run :meth:`step` from the positions ``y`` (n,) [m] the last command goes to.

        It uses the tip and tensions predicted there (``pend`` (n,) [m] is still to move).
        """
        res = self._step_at(x, x_d, tau, y, J, K, pend)
        if self.realtime and res.qp is not None:
            self._target = y + res.dy
        return res

    def _step_at(self, x: np.ndarray, x_d: np.ndarray, tau: np.ndarray, y: np.ndarray,
                 J: np.ndarray, K: np.ndarray, pend: np.ndarray) -> StepResult:
        if self.tfilter is None and getattr(self, '_tf_K0', 1) is None:
            self._new_filter(K)   # a noisy start without the probe's K: from this K
        if self.tfilter is not None:
            K = self._filter_tensions(tau)
        self._update_trust(tau, K)
        if self.tfilter is not None:
            self._set_margin()
        K_eff = K * self.trust
        s = self.in_flight() + pend
        x_now = self._filter_tip(x, J) + J @ s
        if self.tfilter is not None:
            tau_now = self._tau_hat + self.tfilter.K @ s * (self.trust - 1.0)
            if pend.any():
                tau_now = tau_now + self.tfilter.K @ pend
        else:
            tau_now = tau + K_eff @ s
        dx = clip_step(x_d - x_now, self.weights.s_max)
        if self.tfilter is None:
            return self._solve(J, K_eff, dx, tau_now, np.asarray(y, float))
        # the stiffness's uncertainty for the step taken: when the step solved for is
        # less certain than the last one (a larger move in a less known direction), solve
        # again with the margin it needs
        dy_prev = self.dy_prev.copy()
        res = self._solve(J, K_eff, dx, tau_now, np.asarray(y, float))
        u = self.dy_prev
        var = self._tf_var - self.tfilter.step_variance(dy_prev) \
            + self.tfilter.step_variance(u)
        if np.any(var > self._tf_var * (1.0 + RESOLVE_VAR) + 1e-12):
            self._tf_var = var
            self._set_margin()
            self.dy_prev = dy_prev
            res = self._solve(J, K_eff, dx, tau_now, np.asarray(y, float))
        return res

    def _solve(self, J: np.ndarray, K: np.ndarray, dx: np.ndarray, tau: np.ndarray,
               y: np.ndarray) -> StepResult:
        """Return the QP of this step (with the dead-band inverse when there is a band)."""
        if self._band:
            return self._step_band(J, K, dx, tau, y)
        res = self.qp.solve(J, K, dx, tau, y, self.dy_prev, self.bounds, self.weights)
        res = self._mismatch(res)
        self.dy_prev = res.dy.copy()
        return StepResult(res.code, res.reason, res.dy, dx, res, self.trust)

    def _filter_tensions(self, tau: np.ndarray) -> np.ndarray:
        """
        Correct the tension filter with ``tau`` (n,) [N] and estimate the present tensions.

        The reading ``tau`` answers the positions ``delay`` steps back. The present tensions are
        estimated at the present positions (``_tau_hat`` (n,) [N], variance ``_tf_var``, the last
        step's stiffness uncertainty included). Returns the filter's stiffness (n, n) [N/m].
        """
        h = self._hist()
        d = self.delay
        e_meas = h[-(d + 1)] if len(h) > d else h[0]
        f = self.tfilter
        # with a compensated dead band its uncertainty (the margin's band_var, as of the
        # step this reading answers) is a known error of the reading's model: not a change
        f.update(e_meas, tau, self._band_var if self._band else None)
        self._tau_hat, var = f.predict(h[-1])
        self._tf_var = var + f.step_variance(self.dy_prev)
        return f.K

    def _mismatch(self, res: QPResult) -> QPResult:
        if self.trust > TRUST_REPORT:
            res = replace(res, reason=res.reason + (
                f'; tension mismatch: measured tension changes are {self.trust:.1f}x what '
                'K predicts, the tension bounds use the larger stiffness'))
        return res

    def _step_band(self, J: np.ndarray, K: np.ndarray, dx: np.ndarray, tau: np.ndarray,
                   y: np.ndarray) -> StepResult:
        """
        Return the QP in effective increments ``u`` (n,) [m] and the backlash inverse.

        The command adds the take-up of the band in the direction of ``u``.

        The present gap ``g = y - e`` (n,) [m] of the modelled output ``e``: moving up
        first takes up ``t_up = h - g``, moving down ``t_dn = h + g`` (``h`` the half
        band). The QP runs at ``e`` with the box ``[dy_min + t_dn, dy_max - t_up]`` and
        the travel of the output ``[y_min + h, y_max - h]``, both given as its travel
        bounds (its step limits stay the scale of its variables).
        """
        h, e = self._half, self._e
        g = y - e
        t_up, t_dn = h - g, h + g
        b = self.bounds
        bounds = replace(b, y_min=np.maximum(b.y_min + h, e + b.dy_min + t_dn),
                         y_max=np.minimum(b.y_max - h, e + b.dy_max - t_up))
        res = self.qp.solve(J, K, dx, tau, e, self.dy_prev, bounds, self.weights)
        u = res.dy
        # a reversal costs the band's uncertainty in every tension: not for a small move
        # (the QP again, that side closed)
        small = REVERSE_MIN * 2.0 * h
        up = (u > 0.0) & (t_up > BAND_TOL * h) & (u < small)
        dn = (u < 0.0) & (t_dn > BAND_TOL * h) & (-u < small)
        if up.any() or dn.any():
            bounds = replace(bounds, y_min=np.where(dn, e, bounds.y_min),
                             y_max=np.where(up, e, bounds.y_max))
            first = res
            res = self.qp.solve(J, K, dx, tau, e, self.dy_prev, bounds, self.weights)
            u = res.dy
            # ... unless that leaves a recovery only far-off ways (full steps of the
            # stage, of the opposite pair) that leave the path: then make the reversal
            if res.code == StepCode.RECOVERING and first.solved and _norm(J @ u - dx) > \
                    _norm(J @ first.dy - dx) + REVERSE_KEEP_TRACK * self.weights.s_max:
                res, u = first, first.dy
        res = self._mismatch(res)
        cmd = u + np.where(u > 0.0, t_up, np.where(u < 0.0, -t_dn, 0.0))
        cmd = np.clip(cmd, b.dy_min, b.dy_max)
        self.dy_prev = u.copy()
        res = replace(res, dy=cmd)
        return StepResult(res.code, res.reason, cmd, dx, res, self.trust)
