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
The initial Jacobian (eq. 4, 5): a measured probe, or the surrogate map.

``probe`` measures, in this order, with the robot at home unless it says otherwise:

1. **Noise.** ``probe_noise_samples`` measurements at rest: the standard deviation of each
   tip axis ``sigma_x`` (m,) [m] and each tension ``sigma_tau`` (n,) [N] (floors
   ``SIGMA_X_FLOOR``, ``SIGMA_TAU_FLOOR`` for noise-free sensors).
2. **Delay** (unless ``measurement_delay`` >= 0 gives it). The first actuator is moved
   by ``probe_delta[0]`` and held for ``probe_max_delay + probe_samples + 1``
   measurements; the delay ``d`` [steps] is the change point of that window (the split
   into "before" and "after" with the least squared residual, in units of the measured
   noise). A jump that does not rise clearly above the noise (``CLEAR_Z`` sigma) grows the
   move, as in 3.
3. **Each actuator i**, every sample being the mean of ``probe_samples`` measurements taken
   ``settle = max(probe_settle, d)`` steps after a move:

   - take-up (+): push +delta_i until the answer (tip or tensions, against the last
     sample) rises clearly above the noise; each further push is ``probe_growth`` times
     the last. This crosses a dead band (backlash) and a weak answer;
   - measure (+): push +delta_i (grown the same way until clear) and take the change;
   - take-up (-) and measure (-): the same in the other direction (crossing the dead
     band again after the reversal);
   - ``J[:, i]`` is the mean of the two measured changes over their pushes (the dead band,
     taken up beforehand, is in neither), ``K[:, i]`` likewise from the tensions; the dead
     band ``deadband[i]`` [m] is the reverse take-up push minus the motion it produced.
     A reverse take-up that ended "clear" on a tension's noise with the tip not moved
     (under its noise) stopped inside the band: the measuring push crossed the rest, so
     the band is both pushes minus what the measuring one produced (along the + column),
     and the (-) column is its change over that motion.

   A push is never grown past ``probe_delta_max[i]`` (cumulative) nor when the tensions
   it would give (predicted from the answers so far, at least the configured stiffness)
   leave [tau_min, tau_max]: then the probe stops and names the actuator. No column
   without a clear answer is ever accepted.
4. **Home**: the robot returns to home in steps within ``dy_min``/``dy_max``.

The probe stops, returns home and says so whenever a measured tension leaves
[tau_min, tau_max]. Its length depends on what it measures; ``Probe.steps_taken`` is the
count, and the first tracking step is the step after the one that brings it home.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Generator, Mapping

import numpy as np

from .params import Config, validate
from .quasistatic import surrogate_map

#: an answer is clear when it exceeds this many standard deviations of its noise
CLEAR_Z = 4.0
#: noise floors (a noise-free simulated sensor still has rounding) [m], [N]
SIGMA_X_FLOOR = 1e-7
SIGMA_TAU_FLOOR = 1e-5
#: sensors noisier than this (per sample) make the probe average ``probe_samples_noisy``
NOISY_X = 1e-6     # [m]
NOISY_TAU = 1e-4   # [N]
#: a dead band below this fraction of the probe push is reported as none
DEADBAND_FRACTION = 0.1
#: a push is kept to this fraction of the tension room left (the answer may be stiffer)
GROWTH_SAFETY = 0.5
#: the delay's change point is taken once the jump exceeds this many sigmas of one sample
DELAY_SHARP_Z = 6.0
#: a sample whose first and last measurement differ by more than this many sigma of the
#: noise is still settling (far above any noise: a quasi-static robot never trips it)
SETTLE_Z = 10.0
#: longest settling the probe waits for after a move [steps]
MAX_SETTLE = 200


def probe_step_count(cfg: Mapping) -> int:
    """
    Return the number of steps the probe takes on an ideal plant.

    The plant answers at once, without noise, delay or dead band, and the delay is given or
    measured 0; the count is 0 when the Jacobian comes from the surrogate. A real probe may take
    more: its end is announced, not computed.
    """
    c = cfg if isinstance(cfg, Config) else validate(cfg)
    if c['jacobian_init'] != 'probe':
        return 0
    n = len(c['probe_delta'])
    S, settle = int(c['probe_samples']), int(c['probe_settle'])
    per_move = settle + S
    steps = int(c['probe_noise_samples']) - 1 + 4 * n * per_move  # no return move needed
    if int(c['measurement_delay']) < 0:  # the delay window replaces actuator 0's take-up
        steps += int(c['probe_max_delay']) + S + 1 - per_move
    return steps + 1  # the last answer brings the robot home (no move needed: 0)


def surrogate_jacobian(cfg: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """
    Return J (m, n) by central differences of the surrogate map, and K = diag(stiffness) [N/m].

    The surrogate map is eq. 3, for n tendons (:func:`quasistatic.surrogate_map`), with its nominal
    gains.
    """
    c = cfg if isinstance(cfg, Config) else validate(cfg)
    kx, ky, L = float(c['surrogate_kx']), float(c['surrogate_ky']), float(c['backbone_length'])
    dirs, spatial = c.tendon_dirs, c.spatial

    def f(y):
        return surrogate_map(y, kx, ky, L, dirs, spatial)

    y0 = c.y0
    delta = c.arr('probe_delta')
    J = np.zeros((c.m, len(y0)))
    for i, d in enumerate(delta):
        e = np.zeros(len(y0))
        e[i] = d
        J[:, i] = (f(y0 + e) - f(y0 - e)) / (2.0 * d)
    return J, np.diag(c.arr('stiffness'))


def _along(dx: np.ndarray, col: np.ndarray) -> float:
    """
    Return the push [m] that moves the tip by ``dx`` (m,) [m] along the column ``col`` (m,) [m/m].

    Least squares; 0 for a zero column.
    """
    cn = float(col @ col)
    return float(dx @ col) / cn if cn > 0.0 else 0.0


def _line_slope(pts) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the least-squares slope of sample means against push position.

    The fit is weighted by sample counts and gives (tip slope (m,), tension slope (n,)). ``pts``:
    [(position [m], (x, tau, count))].
    """
    p = np.array([q for q, _ in pts])
    w = np.array([s[2] for _, s in pts], dtype=float)
    X = np.array([s[0] for _, s in pts])
    T = np.array([s[1] for _, s in pts])
    pm = float(w @ p / w.sum())
    d = p - pm
    sxx = float(w @ (d * d))
    return (w * d) @ X / sxx, (w * d) @ T / sxx


class ProbeFailed(Exception):
    """The probe cannot go on; the message says why (and names the actuator)."""


@dataclass(frozen=True)
class ProbeReport:
    """
    What the probe measured.

    J (m, n) [m/m]; K (n, n) [N/m]; delay [steps]; delay_measured (False: given by
    ``measurement_delay``); sigma_x (m,) [m] and sigma_tau (n,) [N] per-sample noise;
    deadband (n,) [m]; delta (n,) the measuring pushes used [m]; steps taken; settle
    [steps] the settling time it measured (0: the robot answers at once).
    """

    J: np.ndarray
    K: np.ndarray
    delay: int
    delay_measured: bool
    sigma_x: np.ndarray
    sigma_tau: np.ndarray
    deadband: np.ndarray
    delta: np.ndarray
    steps: int
    settle: int = 0

    def delay_s(self, rate: float) -> float:
        """
        Return the delay in seconds at the controller's ``rate`` [Hz].

        How long after a command its answer is in the measurement, the step's own period included.
        """
        return float(self.delay) / float(rate)


class Probe:
    """
    Probe state machine: feed each measurement, get the next increment.

    ``command(x, tau)`` is called with the measurement of every step (the first one at
    home) and returns the increment to apply (n,) [m]. After the call that returns the
    last move home, ``done`` is True and ``J`` (m, n), ``K`` (n, n) and ``report`` hold
    the result. ``failed``/``reason`` say why it stopped early (the increments returned
    after that bring the robot home, then zeros).
    """

    def __init__(self, cfg: Mapping):
        c = cfg if isinstance(cfg, Config) else validate(cfg)
        self.cfg = c
        self.delta = c.arr('probe_delta')
        self.delta_max = np.maximum(c.arr('probe_delta_max'), self.delta)
        self.n = len(self.delta)
        self.samples = int(c['probe_samples'])
        self.samples_noisy = max(self.samples, int(c['probe_samples_noisy']))
        self.settle0 = int(c['probe_settle'])
        self.noise_samples = int(c['probe_noise_samples'])
        self.max_delay = int(c['probe_max_delay'])
        self.given_delay = int(c['measurement_delay'])
        self.growth = float(c['probe_growth'])
        self.tau_min = float(c['tau_min'])
        self.tau_max = float(c['tau_max'])
        self.dy_min = c.arr('dy_min')
        self.dy_max = c.arr('dy_max')
        self.K_prior = np.diag(c.arr('stiffness'))
        self.names = c.actuator_names
        self.offset = np.zeros(self.n)
        self.done = False
        self.failed = False
        self.reason = 'probing'
        self.J: np.ndarray | None = None
        self.K: np.ndarray | None = None
        self.report: ProbeReport | None = None
        self.steps_taken = 0
        self.delay = 0
        #: the settling time measured so far [steps] (0: the robot answers at once)
        self.settle_seen = 0
        self._tau_now = None
        self._stiffest = 0.0
        # the scatter of every sample about its own mean (squared deviations of the tip
        # axes and the tensions, and their degrees of freedom): the noise, re-measured
        # from all the probe's readings at rest for the report
        self._ss_x: np.ndarray | float = 0.0
        self._ss_t: np.ndarray | float = 0.0
        self._dof = 0
        self._gen = self._run()
        next(self._gen)

    # ------------------------------------------------------------------ driving
    def command(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Record the measurement answering the previous move; return the next move [m]."""
        if self.done:
            return np.zeros(self.n)
        x = np.asarray(x, dtype=float)
        tau = np.asarray(tau, dtype=float)
        self.steps_taken += 1
        if self.failed:
            return self._home_step()
        bad = np.flatnonzero((tau < self.tau_min) | (tau > self.tau_max))
        if len(bad):
            i = int(bad[0])
            return self._fail(f'probe stopped: tension {i} = {tau[i]:.3f} N left '
                              f'[{self.tau_min:g}, {self.tau_max:g}] N; returned home')
        self._tau_now = tau
        try:
            dy = self._gen.send((x, tau))
        except ProbeFailed as e:
            return self._fail(f'{e}; returned home')
        except StopIteration:  # pragma: no cover - the generator ends by setting done
            dy = np.zeros(self.n)
        self.offset = self.offset + dy
        return dy

    def _fail(self, reason: str) -> np.ndarray:
        self.failed = True
        self.reason = reason
        return self._home_step()

    def _home_step(self) -> np.ndarray:
        """Return the next step toward home within the step limits (zeros once there)."""
        dy = np.clip(-self.offset, self.dy_min, self.dy_max)
        self.offset = self.offset + dy
        if np.all(np.abs(self.offset) < 1e-15):
            self.offset = np.zeros(self.n)
        return dy

    # ------------------------------------------------------------------ the plan
    def _run(self) -> Generator[np.ndarray, tuple, None]:
        n, zero = self.n, np.zeros(self.n)
        x, tau = yield zero  # primed; the first send is measurement 0
        rest = [(x, tau)]
        for _ in range(self.noise_samples - 1):
            x, tau = yield zero
            rest.append((x, tau))
        X = np.array([r[0] for r in rest])
        T = np.array([r[1] for r in rest])
        self._scatter(X, T)
        self.sigma_x = np.maximum(X.std(axis=0, ddof=1), SIGMA_X_FLOOR)
        # the tendon sensors are alike: their noise is pooled (a short sample of one
        # sensor alone under-estimates it too often); the stage's sensor stands alone
        st = T.std(axis=0, ddof=1)
        if len(st) > 2:
            st[1:] = np.sqrt(np.mean(st[1:] ** 2))
        self.sigma_tau = np.maximum(st, SIGMA_TAU_FLOOR)
        last = (X.mean(axis=0), T.mean(axis=0), len(rest))
        home = last
        self.noisy = bool(np.any(self.sigma_x > NOISY_X) or np.any(self.sigma_tau > NOISY_TAU))
        if self.noisy:
            # a column's error falls as 1/sqrt(samples); against noise it must be small
            # next to the noise margin (the differential stiffness is a small difference
            # of large, noisy entries): average more
            self.samples = self.samples_noisy
        J = np.zeros((len(x), n))
        K = np.zeros((n, n))
        band = np.zeros(n)
        used = self.delta.copy()
        first = 0
        if self.given_delay >= 0:
            self.delay = self.given_delay
            delay_measured = False
        else:
            self.delay, last = yield from self._measure_delay(last)
            delay_measured = True
            first = 1  # actuator 0 is already taken up in + by the delay move
        settle = max(self.settle0, self.delay)
        for i in range(n):
            e = np.zeros(n)
            e[i] = 1.0
            pts = [] if i < first else [(float(self.offset[i]), last)]
            if i >= first:
                last, _ = yield from self._take_up(i, +1, last, settle)
            else:
                pts.append((0.0, home))
            pts.append((float(self.offset[i]), last))
            start = last
            last, push_p = yield from self._measure(i, +1, last, settle)
            pts.append((float(self.offset[i]), last))
            col_p = ((last[0] - start[0]) / push_p, (last[1] - start[1]) / push_p)
            rev_from = last
            last, rev = yield from self._take_up(i, -1, last, settle)
            pts.append((float(self.offset[i]), last))
            start = last
            last, push_m = yield from self._measure(i, -1, last, settle)
            pts.append((float(self.offset[i]), last))
            col_m = ((start[0] - last[0]) / push_m, (start[1] - last[1]) / push_m)
            J[:, i] = 0.5 * (col_p[0] + col_m[0])
            K[:, i] = 0.5 * (col_p[1] + col_m[1])
            used[i] = 0.5 * (push_p + push_m)
            # dead band: the reverse push minus the motion it produced (along J[:, i]),
            # reported only where it exceeds its own noise
            jn = float(np.linalg.norm(J[:, i]))
            moved = float(-(start[0] - rev_from[0]) @ J[:, i] / jn ** 2) if jn > 0 else 0.0
            noise = CLEAR_Z * float(np.max(self.sigma_x)) * np.sqrt(2.0 / self.samples) / max(
                jn, 1e-300)
            b = max(0.0, rev - moved)
            if b > 0.0 and moved <= noise:
                # the reverse take-up stopped short: its answer was "clear" (a tension's
                # noise) while the tip did not move, so the measuring push crossed the
                # rest of the band. What it produced, along the + column, measures both
                eff = _along(start[0] - last[0], col_p[0])
                if noise < eff < push_m:
                    b = rev + push_m - eff
                    col_m = ((start[0] - last[0]) / eff, (start[1] - last[1]) / eff)
                    J[:, i] = 0.5 * (col_p[0] + col_m[0])
                    K[:, i] = 0.5 * (col_p[1] + col_m[1])
                    used[i] = 0.5 * (push_p + eff)
            band[i] = b if b > max(DEADBAND_FRACTION * self.delta[i], noise) else 0.0
            if band[i] == 0.0:  # no dead band: every sample lies on one line; fit it
                J[:, i], K[:, i] = _line_slope(pts)
            # back to where this actuator started, and a fresh sample there
            back = np.zeros(n)
            back[i] = -self.offset[i]
            while abs(back[i]) > 1e-15:
                step = np.clip(back, self.dy_min, self.dy_max)
                back = back - step
                if abs(back[i]) > 1e-15:
                    x, tau = yield step
                else:
                    last = yield from self._sample(step, settle)
        # home
        while np.any(np.abs(self.offset) > 1e-15):
            dy = np.clip(-self.offset, self.dy_min, self.dy_max)
            if np.all(np.abs(self.offset + dy) < 1e-15):
                self._finish(J, K, band, used, delay_measured)
                x, tau = yield dy
                return
            x, tau = yield dy
        self._finish(J, K, band, used, delay_measured)
        yield zero

    def _finish(self, J, K, band, used, delay_measured) -> None:
        # a stiffness matrix is symmetric (reciprocity of an elastic structure): its
        # symmetric part is the estimate, the antisymmetric part is measurement noise
        K = 0.5 * (K + K.T)
        # a stiffness diagonal the noise hid (not positive: a tension that falls when its
        # own actuator pulls is not a measurement): the configured one, said below
        hidden = [i for i in range(len(K)) if not K[i, i] > 0.0]
        for i in hidden:
            K[i, i] = float(self.cfg.arr('stiffness')[i])
        self.J, self.K = J, K
        self.done = True
        sigma_x, sigma_tau = self._noise_of_all()
        self.report = ProbeReport(J, K, int(self.delay), delay_measured, sigma_x,
                                  sigma_tau, band, used, self.steps_taken,
                                  int(self.settle_seen))
        parts = [f'probe complete: delay {self.delay} steps'
                 f' ({1e3 * self.report.delay_s(self.cfg["rate"]):.4g} ms, '
                 + ('measured)' if delay_measured else 'given)')]
        if self.settle_seen:
            parts.append(f'settling {self.settle_seen} steps')
        if hidden:
            parts.append('stiffness of ' + ', '.join(self.names[i] for i in hidden)
                         + ' not measurable above the tension noise: the configured one')
        if np.any(band > 0):
            parts.append('dead band ' + ', '.join(
                f'{self.names[i]} {band[i] * 1e3:.3f} mm' for i in np.flatnonzero(band)))
        self.reason = '; '.join(parts)

    def _z(self, a, b) -> tuple[float, float]:
        """Tip and tension change between two samples in units of their noise."""
        (xa, ta, na), (xb, tb, nb) = a, b
        f = np.sqrt(1.0 / na + 1.0 / nb)
        zx = float(np.max(np.abs(xb - xa) / (self.sigma_x * f)))
        zt = float(np.max(np.abs(tb - ta) / (self.sigma_tau * f)))
        return zx, zt

    def _sample(self, dy: np.ndarray, settle: int):
        """
        Send ``dy``, wait ``settle`` measurements (at least the settling time measured so far).

        Return the mean of the next samples. A robot still moving then (its answer drifting across
        the sample by more than ``SETTLE_Z`` sigma of the noise: inertia, a slow mode) is waited
        for, one sample at a time, up to ``MAX_SETTLE`` steps; the wait it took becomes the
        settling time of every later sample (``settle`` in the report). A quasi-static robot never
        drifts: nothing changes.
        """
        settle = max(settle, self.settle_seen)
        xs, ts = [], []
        for j in range(settle + self.samples):
            x, tau = yield dy
            dy = np.zeros(self.n)
            if j >= settle:
                xs.append(x)
                ts.append(tau)
        waited = settle
        while self._drifting(xs, ts) and waited < MAX_SETTLE:
            x, tau = yield dy
            xs = xs[1:] + [x]
            ts = ts[1:] + [tau]
            waited += 1
        if waited > self.settle_seen and waited > settle:
            self.settle_seen = waited
        self._scatter(np.array(xs), np.array(ts))
        return np.mean(xs, axis=0), np.mean(ts, axis=0), len(xs)

    def _scatter(self, X: np.ndarray, T: np.ndarray) -> None:
        """Add one sample's readings (at rest) to the scatter of the noise."""
        if len(X) < 2:
            return
        self._ss_x = self._ss_x + ((X - X.mean(axis=0)) ** 2).sum(axis=0)
        self._ss_t = self._ss_t + ((T - T.mean(axis=0)) ** 2).sum(axis=0)
        self._dof += len(X) - 1

    def _noise_of_all(self) -> tuple[np.ndarray, np.ndarray]:
        """
        Return (sigma_x, sigma_tau) for the report.

        With noisy sensors, they are the per-sample noise from the scatter of every sample the
        probe took (hundreds of readings; the noise phase's ``probe_noise_samples`` alone are a few
        dozen: measured, its tip noise came out 36 % low, its tension noise 23 % low), the tendons
        pooled as there; without, the noise phase's (nothing changes).
        """
        if not self.noisy or self._dof < 2:
            return self.sigma_x, self.sigma_tau
        sx = np.maximum(np.sqrt(self._ss_x / self._dof), SIGMA_X_FLOOR)
        vt = np.asarray(self._ss_t / self._dof, dtype=float)
        if len(vt) > 2:
            vt[1:] = np.mean(vt[1:])
        return sx, np.maximum(np.sqrt(vt), SIGMA_TAU_FLOOR)

    def _drifting(self, xs, ts) -> bool:
        """
        Return whether a sample shows the robot not yet at rest.

        True when the first and the last measurement of the sample differ by more than ``SETTLE_Z``
        sigma (tip or tensions): the robot has not come to rest.
        """
        if len(xs) < 2:
            return False
        f = np.sqrt(2.0)
        zx = np.max(np.abs(xs[-1] - xs[0]) / (self.sigma_x * f))
        zt = np.max(np.abs(ts[-1] - ts[0]) / (self.sigma_tau * f))
        return bool(max(zx, zt) > SETTLE_Z)

    def _allowed(self, i: int, sign: int, cum: float, push: float, last) -> float:
        """
        Return the push actually made.

        At most ``push``, within ``probe_delta_max`` and small enough that the tensions stay inside
        [tau_min, tau_max] even if all of it takes effect (predicted with the largest tension
        answer seen, at least the configured stiffness, and a safety factor). Raises
        :class:`ProbeFailed` when nothing is left.
        """
        if cum + push > self.delta_max[i] * (1 + 1e-9):
            push = self.delta_max[i] - cum
            if push <= 0.05 * self.delta[i]:
                raise ProbeFailed(
                    f'probe stopped: {self.names[i]} gave no answer above the noise after '
                    f'{cum * 1e3:.4f} mm (probe_delta_max {self.delta_max[i] * 1e3:.4f} mm; a '
                    f'dead band or a stiff joint larger than the probe may move)')
        tau = self._tau_now if self._tau_now is not None else last[1]
        # tension change per metre pushed: this column's prior, and for every tension at
        # least the stiffest answer seen so far (a coupling not measured yet), either sign
        col = sign * self.K_prior[:, i]
        known = np.abs(col) >= 0.5 * self._stiffest     # measured (or stiffer than seen)
        rate = np.where(known, np.abs(col), self._stiffest)
        room = np.where(known, np.where(col > 0, self.tau_max - tau, tau - self.tau_min),
                        np.minimum(self.tau_max - tau, tau - self.tau_min))
        with np.errstate(divide='ignore'):
            lim = np.where(rate > 0, GROWTH_SAFETY * np.maximum(room, 0.0) / rate, np.inf)
        j = int(np.argmin(lim))
        if lim[j] < push:
            if lim[j] <= 0.05 * self.delta[i]:
                raise ProbeFailed(
                    f'probe stopped: {self.names[i]} gave no answer above the noise after '
                    f'{cum * 1e3:.4f} mm, and a further push would take tension {j} '
                    f'(now {tau[j]:.2f} N) outside [{self.tau_min:g}, {self.tau_max:g}] N')
            push = float(lim[j])
        return push

    def _push_until_clear(self, i: int, sign: int, last, settle: int, grow_total: bool):
        """
        Push actuator i in ``sign`` until the answer (tip or tensions, against ``last``) is clear.

        Returns (sample, total push). Each further push grows: the push itself by ``probe_growth``
        (a take-up, crossing a dead band) or the total (``grow_total``: a measurement, the band
        already taken up).
        """
        push, cum = float(self.delta[i]), 0.0
        while True:
            push = self._allowed(i, sign, cum, push, last)
            dy = np.zeros(self.n)
            dy[i] = sign * push
            cum += push
            s = yield from self._sample(dy, settle)
            self._slope_seen(i, s, last, cum)
            if max(self._z(last, s)) > CLEAR_Z:
                return s, cum
            push = cum * (self.growth - 1.0) if grow_total else push * self.growth

    def _take_up(self, i: int, sign: int, last, settle: int):
        """Cross a dead band (and a weak answer) in ``sign``: (sample, total push)."""
        return (yield from self._push_until_clear(i, sign, last, settle, False))

    def _measure(self, i: int, sign: int, last, settle: int):
        """
        Yield a measuring push (the band taken up): (sample, total push).

        A clear tension answer counts (the actuator moved; a noisy tip column is refined online).
        """
        return (yield from self._push_until_clear(i, sign, last, settle, True))

    def _slope_seen(self, i, s, last, push) -> None:
        """Raise the tension prior of actuator i to what was seen (safer growth)."""
        dt = (s[1] - last[1]) / max(push, 1e-12)
        dt = np.where(np.abs(s[1] - last[1]) > CLEAR_Z * self.sigma_tau, dt, 0.0)
        self._stiffest = max(self._stiffest, float(np.max(np.abs(dt))))
        big = np.abs(dt) > np.abs(self.K_prior[:, i])
        self.K_prior[big, i] = dt[big]

    def _measure_delay(self, base):
        """Move actuator 0 and find the change point of the answer: (delay, sample)."""
        i, push, cum = 0, float(self.delta[0]), 0.0
        W = self.max_delay + self.samples + 1  # (probe_samples_noisy when noisy)
        base0 = base
        while True:
            try:
                push = self._allowed(i, +1, cum, push, base)
            except ProbeFailed as e:
                raise ProbeFailed(f'{e} (or the measurement delay is longer than '
                                  f'probe_max_delay = {self.max_delay} steps)') from None
            dy = np.zeros(self.n)
            dy[i] = push
            cum += push
            X, T = [], []
            for j in range(W):
                x, tau = yield dy
                dy = np.zeros(self.n)
                X.append(x)
                T.append(tau)
            Z = np.hstack([(np.array(X) - base[0]) / self.sigma_x,
                           (np.array(T) - base[1]) / self.sigma_tau])
            # before the change the answer is the base (0 in these units)
            best, d_best = np.inf, 0
            for d in range(W - 1):  # every split with an answer left after it
                pre, post = Z[:d], Z[d:]
                sse = float(np.sum(pre ** 2) + np.sum((post - post.mean(axis=0)) ** 2))
                if sse < best:
                    best, d_best = sse, d
            post = Z[d_best:]
            jump = np.abs(post.mean(axis=0)) * np.sqrt(len(post) / (1.0 + len(post) / base[2]))
            if float(np.max(jump)) > CLEAR_Z and d_best > self.max_delay:
                raise ProbeFailed(
                    f'probe stopped: the answer to the first move came {d_best} steps late, '
                    f'more than probe_max_delay = {self.max_delay} steps: raise '
                    'probe_max_delay or give measurement_delay')
            # the change point is only located when the jump is clear sample by sample
            # (noise of one sample, not of the mean): grow the push until it is, while it
            # can grow (a noisy tip put the change point 5 steps late at 1 sigma a sample)
            sharp = float(np.max(np.abs(post.mean(axis=0)))) >= DELAY_SHARP_Z
            can_grow = cum + push * self.growth <= self.delta_max[i] * (1 + 1e-9)
            S = self.samples
            if float(np.max(jump)) > CLEAR_Z and (sharp or not can_grow):
                after = np.array(X[d_best:]), np.array(T[d_best:])
                tail = (after[0][-S:].mean(axis=0), after[1][-S:].mean(axis=0), S)
                self._slope_seen(i, tail, base0, cum)
                return d_best, tail
            if float(np.max(jump)) > CLEAR_Z:
                # clear but not sharp: the next window starts from where this one ended (its
                # change is the next push alone)
                base = (np.mean(X[-S:], axis=0), np.mean(T[-S:], axis=0), S)
            push *= self.growth
