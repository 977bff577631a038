"""The initial Jacobian (eq. 4, 5): a measured probe, or the surrogate map.

``probe``: each actuator alone is moved +delta, sampled, moved to -delta, sampled, and
returned home; each side is the mean of ``probe_samples`` measurements (after
``probe_settle`` steps), and J[:, i] = (x+ - x-) / (2 delta_i), K[:, i] likewise from the
tensions. The probe stops, returns home and says so when a measured tension leaves
[tau_min, tau_max].
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from .params import Config, validate


def probe_step_count(cfg: Mapping) -> int:
    """Steps the probe takes (0 when the Jacobian comes from the surrogate)."""
    if cfg['jacobian_init'] != 'probe':
        return 0
    n = len(cfg['probe_delta'])
    return n * (2 * (int(cfg['probe_settle']) + int(cfg['probe_samples'])) + 1)


def surrogate_jacobian(cfg: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """J (2, 3) by central differences of the surrogate map (eq. 3) with its nominal gains,
    and K = diag(stiffness) [N/m]."""
    c = cfg if isinstance(cfg, Config) else validate(cfg)
    kx, ky, L = float(c['surrogate_kx']), float(c['surrogate_ky']), float(c['backbone_length'])

    def f(y):
        return np.array([kx * (y[2] - y[1]), -ky * (0.5 * (y[1] + y[2]) - L) + y[0]])

    y0 = c.y0
    delta = c.arr('probe_delta')
    J = np.zeros((2, len(y0)))
    for i, d in enumerate(delta):
        e = np.zeros(len(y0))
        e[i] = d
        J[:, i] = (f(y0 + e) - f(y0 - e)) / (2.0 * d)
    return J, np.diag(c.arr('stiffness'))


class Probe:
    """Probe state machine: feed each measurement, get the next increment.

    ``command(x, tau)`` is called with the measurement of every step (the first one at
    home) and returns the increment to apply (n,) [m]. After the call that consumes the
    last sample, ``done`` is True and ``J`` (m, n), ``K`` (n, n) hold the result (the
    increment returned by that call brings the robot home). ``failed``/``reason`` say
    why it stopped early.
    """

    def __init__(self, cfg: Mapping):
        c = cfg if isinstance(cfg, Config) else validate(cfg)
        self.delta = c.arr('probe_delta')
        self.n = len(self.delta)
        self.samples = int(c['probe_samples'])
        self.settle = int(c['probe_settle'])
        self.tau_min = float(c['tau_min'])
        self.tau_max = float(c['tau_max'])
        self.plan: list[tuple[np.ndarray, tuple[int, int] | None]] = []
        for i in range(self.n):
            e = np.zeros(self.n)
            e[i] = self.delta[i]
            for move, sign in ((e, +1), (-2.0 * e, -1)):
                for j in range(self.settle + self.samples):
                    dy = move if j == 0 else np.zeros(self.n)
                    self.plan.append((dy, (i, sign) if j >= self.settle else None))
            self.plan.append((e.copy(), None))
        self.step = 0
        self.offset = np.zeros(self.n)
        self._x: dict[tuple[int, int], list[np.ndarray]] = {}
        self._tau: dict[tuple[int, int], list[np.ndarray]] = {}
        self.done = False
        self.failed = False
        self.reason = 'probing'
        self.J: np.ndarray | None = None
        self.K: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.plan)

    def command(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Record the measurement answering the previous move; return the next move [m]."""
        if self.done or self.failed:
            return np.zeros(self.n)
        tau = np.asarray(tau, dtype=float)
        if self.step > 0:
            tag = self.plan[self.step - 1][1]
            if tag is not None:
                self._x.setdefault(tag, []).append(np.asarray(x, dtype=float))
                self._tau.setdefault(tag, []).append(tau)
        bad = np.flatnonzero((tau < self.tau_min) | (tau > self.tau_max))
        if len(bad):
            self.failed = True
            i = int(bad[0])
            self.reason = (f'probe stopped: tension {i} = {tau[i]:.3f} N left '
                           f'[{self.tau_min:g}, {self.tau_max:g}] N; returned home')
            back = -self.offset
            self.offset = np.zeros(self.n)
            return back
        dy = self.plan[self.step][0].copy()
        self.step += 1
        self.offset = self.offset + dy
        if self.step == len(self.plan):
            self._finish()
        return dy

    def _finish(self) -> None:
        m = len(next(iter(self._x.values()))[0])
        J = np.zeros((m, self.n))
        K = np.zeros((self.n, self.n))
        for i in range(self.n):
            xp, xm = np.mean(self._x[(i, 1)], axis=0), np.mean(self._x[(i, -1)], axis=0)
            tp, tm = np.mean(self._tau[(i, 1)], axis=0), np.mean(self._tau[(i, -1)], axis=0)
            J[:, i] = (xp - xm) / (2.0 * self.delta[i])
            K[:, i] = (tp - tm) / (2.0 * self.delta[i])
        self.J, self.K = J, K
        self.done = True
        self.reason = 'probe complete'
