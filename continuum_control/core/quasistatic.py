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
The plant interface and the two quasi-static simulated plants.

The plants are those of spec section 5 (and 9 for n tendons in 3-D): the paper's surrogate and a
mechanics model (:mod:`.plants` is the registry of every plant, the MuJoCo robot included).

Both take actuator increments ``dy`` (n,) [m] (the insertion stage, then the tendons in
the order of ``tendon_angles``) and report a :class:`Measurement`: the tip ``x`` (m,) [m]
relative to the home tip (``[x_lat, x_ax]`` planar, ``[x, y, z]`` spatial), the tensions
``tau`` (n,) [N] and the backbone load ``T_bb``, the mean tendon tension [N] (the planar
``(tau_l + tau_r) / 2``). Disturbances (each off by default): tip and tension noise per
coordinate, measurement delay, backlash per tendon, a wall (a line in the task plane, a
plane in 3-D), a step change of the gains.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import functools
import itertools
from typing import Mapping

import numpy as np

from .params import Config, validate


def _config(cfg: Config | Mapping | None) -> Config:
    """``cfg`` validated (a :class:`Config` is taken as it is)."""
    return cfg if isinstance(cfg, Config) else validate(cfg or {})


class PlantInputError(ValueError):
    """An increment that is not a finite vector of the actuator count."""


class PlantFailure(RuntimeError):
    """
    The plant cannot go on (a simulation that became unstable).

    The run stops, with this message as its reason; no measurement of it is reported.
    """


@dataclass(frozen=True)
class Measurement:
    """
    What the plant reports after step ``k`` (time ``t`` [s]).

    x (m,) measured tip [m]; tau (n,) measured tensions [N]; y (n,) actuator positions [m];
    t_bb measured backbone load [N]; x_true / tau_true without noise and delay;
    dy_applied (n,) the increment applied in the step that led here [m].
    """

    k: int
    t: float
    x: np.ndarray
    tau: np.ndarray
    y: np.ndarray
    t_bb: float
    x_true: np.ndarray
    tau_true: np.ndarray
    dy_applied: np.ndarray


def backbone_load(tau: np.ndarray) -> float:
    """T_bb [N]: the mean tendon tension, ``tau[1:]`` (eq. 6: (tau_l + tau_r) / 2)."""
    if len(tau) == 3:
        return float(0.5 * (tau[1] + tau[2]))
    return float(np.sum(tau[1:]) / (len(tau) - 1))


def arc_points(base_z: float, tip_lat: float, tip_z: float, n: int = 21,
               tip_y: float = 0.0) -> np.ndarray:
    """
    Return a constant-curvature arc from the base (0, 0, base_z) to the tip, tangent to z.

    The tip is (tip_lat, tip_y, tip_z) [m]; the arc lies in the plane of z and the tip's lateral
    direction.

    Returns (n, 3) points [x, y, z] in frame base [m].
    """
    if tip_y != 0.0:
        lat = float(np.hypot(tip_lat, tip_y))
        pts = arc_points(base_z, lat, tip_z, n)
        c, s_ = (tip_lat / lat, tip_y / lat) if lat > 0 else (1.0, 0.0)
        return np.column_stack([pts[:, 0] * c, pts[:, 0] * s_, pts[:, 2]])
    a, b = tip_lat, tip_z - base_z
    c2 = a * a + b * b
    s = np.linspace(0.0, 1.0, n)
    if abs(a) < 1e-12 or c2 < 1e-18:
        return np.column_stack([np.zeros(n), np.zeros(n), base_z + s * b])
    kappa = 2.0 * a / c2
    theta = 2.0 * np.arctan2(a, b)
    th = s * theta
    return np.column_stack([(1.0 - np.cos(th)) / kappa, np.zeros(n), base_z + np.sin(th) / kappa])


def surrogate_map(y: np.ndarray, kx: float, ky: float, L: float, dirs: np.ndarray,
                  spatial: bool, gain: float = 1.0) -> np.ndarray:
    """
    Return the surrogate tip (eq. 3, for n tendons) [m].

    Lateral ``k_x (2/nt) sum_j (y_j - L) d_j``, axial ``-k_y (mean_j y_j - L) + y_i``.

    y (n,) actuators [m]; dirs (nt, 2) tendon directions; returns (3,) ``[x, y, z]``
    (spatial) or (2,) ``[x_lat, x_ax]``. With the planar pair it is eq. 3 to the bit.
    """
    nt = len(dirs)
    if nt == 2 and not spatial and dirs[0, 0] == -1.0 and dirs[1, 0] == 1.0:
        # the planar pair: eq. 3 as the paper writes it (and as every planar result has it)
        return np.array([gain * kx * (y[2] - y[1]),
                         -gain * ky * (0.5 * (y[1] + y[2]) - L) + y[0]])
    yt = np.asarray(y[1:], dtype=float)
    lat = (2.0 / nt) * (yt @ dirs - L * dirs.sum(axis=0))
    ax = -gain * ky * (float(np.sum(yt)) / nt - L) + y[0]
    if spatial:
        return np.array([gain * kx * lat[0], gain * kx * lat[1], ax])
    return np.array([gain * kx * lat[0], ax])


def surrogate_jacobian_of(kx: float, ky: float, dirs: np.ndarray, spatial: bool,
                          gain: float = 1.0) -> np.ndarray:
    """Return the surrogate's analytic J (m, n) [m/m]."""
    nt = len(dirs)
    lat = (2.0 * gain * kx / nt) * dirs          # (nt, 2)
    rows = [np.concatenate([[0.0], lat[:, 0]])]
    if spatial:
        rows.append(np.concatenate([[0.0], lat[:, 1]]))
    rows.append(np.concatenate([[1.0], np.full(nt, -gain * ky / nt)]))
    return np.array(rows)


def _arc_tip(kappa: float, length: float) -> tuple[float, float]:
    """Tip of an arc of curvature ``kappa`` [1/m] and ``length`` [m]: (lateral, axial)."""
    u = kappa * length
    if abs(u) < 1e-6:
        return 0.5 * kappa * length * length, length * (1.0 - u * u / 6.0)
    return (1.0 - np.cos(u)) / kappa, np.sin(u) / kappa


class Plant:
    """
    Common machinery: state, disturbances, delay, noise.

    Subclasses give ``_model``.

    ``n_act`` actuators and ``dim`` task coordinates, both from the configuration.
    """

    def __init__(self, cfg: Config | Mapping | None = None):
        self.cfg = _config(cfg)
        c = self.cfg
        self.n_act = c.n_act
        self.dim = c.m
        self.spatial = c.spatial
        self.dirs = c.tendon_dirs
        self.L = float(c['backbone_length'])
        self.tau0 = c.arr('tau0')
        self.y0 = c.y0
        self.dt = c.dt
        self.rng = np.random.default_rng(int(c['seed']))
        self.tip_noise = float(c['tip_noise'])
        self.tension_noise = float(c['tension_noise'])
        self.delay = int(c['delay_steps'])
        self.backlash = float(c['backlash'])
        self.wall = bool(c['wall_enabled'])
        n = np.asarray(c['wall_normal'], dtype=float)
        self.wall_normal = n / np.linalg.norm(n)
        self.wall_point = np.asarray(c['wall_point'], dtype=float)
        self.gain_step_time = float(c['gain_step_time'])
        self.gain_step_factor = float(c['gain_step_factor'])
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self) -> Measurement:
        """Back to home; returns the measurement at step 0."""
        self.k = 0
        self.y = self.y0.copy()
        self.y_eff = self.y0.copy()  # actuator positions after the backlash dead band
        self._history: deque = deque(maxlen=self.delay + 1)
        self._last = self._measure(np.zeros(self.n_act))
        return self._last

    @property
    def t(self) -> float:
        return self.k * self.dt

    @property
    def gain(self) -> float:
        """Current gain factor (1 before the gain step)."""
        if 0.0 <= self.gain_step_time <= self.t + 1e-12:
            return self.gain_step_factor
        return 1.0

    def step(self, dy: np.ndarray) -> Measurement:
        """Apply the increment ``dy`` (n,) [m], advance one step, return the measurement."""
        dy = np.asarray(dy, dtype=float)
        if dy.shape != (self.n_act,) or not np.all(np.isfinite(dy)):
            raise PlantInputError(f'increment must be {self.n_act} finite values [m], got {dy!r}')
        self.y = self.y + dy
        if self.backlash > 0.0:
            h = 0.5 * self.backlash
            self.y_eff[0] = self.y[0]
            self.y_eff[1:] = np.clip(self.y_eff[1:], self.y[1:] - h, self.y[1:] + h)
        else:
            self.y_eff = self.y.copy()
        self.k += 1
        self._last = self._measure(dy)
        return self._last

    @property
    def last(self) -> Measurement:
        return self._last

    def save_state(self) -> dict:
        """
        Return everything a restarted plant needs to continue (``core.resume``).

        That is its attributes, all but its configuration.
        """
        return {n: v for n, v in vars(self).items() if n != 'cfg'}

    def load_state(self, state: dict) -> None:
        """
        Continue from :meth:`save_state`'s ``state``.

        The plant must be built from the same configuration.
        """
        self.__dict__.update(state)

    @staticmethod
    def run_files(cfg) -> dict[str, str]:
        """Files a run directory keeps of this plant, {file name: text} (none here)."""
        return {}

    def _measure(self, dy: np.ndarray) -> Measurement:
        x, tau = self._model(self.y_eff)
        x = self._apply_wall(x)
        self._history.append((x, tau))
        xd, taud = self._history[0]  # the oldest kept: `delay` steps ago
        xm = xd + (self.rng.normal(0.0, self.tip_noise, self.dim) if self.tip_noise > 0 else 0.0)
        taum = taud + (self.rng.normal(0.0, self.tension_noise, self.n_act)
                       if self.tension_noise > 0 else 0.0)
        return Measurement(self.k, self.t, np.asarray(xm, float), np.asarray(taum, float),
                           self.y.copy(), backbone_load(taum), x.copy(), tau.copy(),
                           dy.copy())

    def _apply_wall(self, x: np.ndarray) -> np.ndarray:
        if not self.wall:
            return x
        s = float(self.wall_normal @ (x - self.wall_point))
        return x - s * self.wall_normal if s < 0.0 else x

    def _model(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    # ---------------------------------------------------------------- drawing
    def backbone(self, n: int = 21) -> np.ndarray:
        """
        Return the backbone centre line (n, 3) in frame base [m].

        Its x (and y) are lateral, z along the backbone.
        """
        x = self._last.x_true
        if self.spatial:
            return arc_points(float(self.y[0]), float(x[0]), self.L + float(x[2]), n,
                              tip_y=float(x[1]))
        return arc_points(float(self.y[0]), float(x[0]), self.L + float(x[1]), n)


class SurrogatePlant(Plant):
    """
    The paper's plant (eq. 3): linear, so its Jacobian never changes.

    x_lat = k_x (y_r - y_l); x_ax = -k_y ((y_l + y_r)/2 - L) + y_i; tau = tau0 + K (y - y0).
    For n tendons (:func:`surrogate_map`): lateral ``k_x (2/nt) sum_j (y_j - L) d_j``.
    """

    def __init__(self, cfg=None):
        c = _config(cfg)
        self.kx = float(c['surrogate_kx'])
        self.ky = float(c['surrogate_ky'])
        self.K = np.diag(c.arr('plant_stiffness'))
        super().__init__(c)

    def _model(self, y):
        x = surrogate_map(y, self.kx, self.ky, self.L, self.dirs, self.spatial, self.gain)
        tau = self.tau0 + self.K @ (y - self.y0)
        return x, tau

    def jacobian(self) -> np.ndarray:
        """Return the analytic J (m, n) [m/m] (at the current gain)."""
        return surrogate_jacobian_of(self.kx, self.ky, self.dirs, self.spatial, self.gain)


@functools.lru_cache(maxsize=None)
def _taut_sets(nt: int) -> tuple[tuple[bool, ...], ...]:
    """
    Return the active sets of the tendon equations, in the order the plant tries them.

    Fewest slack tendons first, then ``itertools.product`` order (True: taut). For two tendons: (T,
    T), (T, F), (F, T), (F, F), the planar plant's order.
    """
    sets = list(itertools.product((True, False), repeat=nt))
    return tuple(sorted(sets, key=lambda s: s.count(False)))


def tendon_solve(p: np.ndarray, tau0: np.ndarray, dirs: np.ndarray, kt: float, L: float,
                 r: float, EI: float, EA: float
                 ) -> tuple[np.ndarray, np.ndarray, float, tuple[bool, ...]]:
    """
    Solve the tendon equations of the mechanics plant for ``nt`` tendons (METHOD.md section 9).

    p (nt,) tendon pulls ``y_j - L`` [m]; tau0 (nt,) pre-tensions [N]; dirs (nt, 2) the
    tendons' directions ``d_j`` in the cross-section; kt [N/m], L [m], r [m], EI [N m^2],
    EA [N]. With ``S`` the taut set::

        (I + (kt L / EA) 1 1^T + (kt L r^2 / EI) D D^T)_SS tau_S
            = tau0_S + kt (p_S + L c_eps - r L D_S c_kappa)

    tried in the order of :func:`_taut_sets`; the first set whose taut tensions are all
    ``>= 0`` and whose slack tendons would be ``<= 0`` is taken. Returns the tensions
    (nt,) [N], the curvature vector kappa (2,) [1/m] (``EI kappa = r sum_j (tau_j - tau0_j)
    d_j``), the axial strain eps (``EA eps = -sum_j (tau_j - tau0_j)``) and the slack flags
    (nt,).
    """
    p = np.asarray(p, dtype=float)
    tau0 = np.asarray(tau0, dtype=float)
    D = np.asarray(dirs, dtype=float)
    nt = len(p)
    c_eps = float(np.sum(tau0)) / EA
    c_kap = -(r / EI) * (tau0 @ D)
    A_all = (np.eye(nt) + (kt * L / EA) * np.ones((nt, nt))
             + (kt * L * r * r / EI) * (D @ D.T))
    b_all = tau0 + kt * (p + L * c_eps - r * L * (D @ c_kap))
    for taut in _taut_sets(nt):
        S = np.flatnonzero(taut)
        tau = np.zeros(nt)
        if len(S):
            tau[S] = np.linalg.solve(A_all[np.ix_(S, S)], b_all[S])
        eps = c_eps - float(np.sum(tau)) / EA
        kap = c_kap + (r / EI) * (tau @ D)
        would = tau0 + kt * (p + L * eps - r * L * (D @ kap))
        if all((tau[j] >= -1e-12) if taut[j] else (would[j] <= 1e-12) for j in range(nt)):
            return np.maximum(tau, 0.0), kap, eps, tuple(not t for t in taut)
    # numerically borderline: no set is consistent; all slack
    return np.zeros(nt), c_kap, c_eps, (True,) * nt


def arc_tip_3d(kappa: np.ndarray, length: float) -> np.ndarray:
    """
    Return the tip (3,) [m] of a constant-curvature arc from the origin, tangent to z.

    The arc has the curvature vector ``kappa`` (2,) [1/m] (bending toward ``kappa / |kappa|``, the
    plane at azimuth ``psi``) and ``length`` [m]: the tip is ``(rho cos psi, rho sin psi, a)`` with
    ``rho = (1 - cos(|kappa| l)) / |kappa|``, ``a = sin(|kappa| l) / |kappa|`` (``kappa -> 0``:
    ``(0, 0, l)``).
    """
    kx, ky = float(kappa[0]), float(kappa[1])
    kn = float(np.hypot(kx, ky))
    rho, a = _arc_tip(kn, length)
    if kn == 0.0:
        return np.array([0.0, 0.0, a])
    return np.array([rho * kx / kn, rho * ky / kn, a])


class MechanicsPlant(Plant):
    """
    Tendon-driven rod on an insertion stage (spec section 5; section 9 for n tendons).

    Tendons at offset r in the directions of ``tendon_angles``, stiffness k_t,
    pre-tensioned to tau0; backbone EI, EA. The tensions' moment gives a curvature vector,
    their sum compresses the backbone; a tendon that would go below zero tension is slack
    (tension 0) and the others are solved without it (:func:`tendon_solve`). Tip: the end
    of a constant-curvature arc of length L (1 + eps) in the bending plane, carried by the
    stage. The planar pair in the planar task is computed by section 5's equations
    (:meth:`tendon_state`), exactly as before; any other layout by the general form.

    After each step: ``slack`` (nt,) flags; ``kappa`` the signed planar curvature [1/m]
    (planar pair) or ``|kappa|`` (general); ``kappa_vec`` (2,) the curvature vector;
    ``eps`` the axial strain.
    """

    def __init__(self, cfg=None):
        c = _config(cfg)
        self.r = float(c['tendon_offset'])
        self.EI = float(c['bending_stiffness'])
        self.EA = float(c['axial_stiffness'])
        self.kt = float(c['tendon_stiffness'])
        self.ki = float(c['stage_stiffness'])
        d = c.tendon_dirs
        #: the planar pair in the planar task: section 5's code path, bit for bit
        self.planar_pair = (not c.spatial and len(d) == 2 and d[0, 0] == -1.0
                            and d[1, 0] == 1.0)
        self.kappa = 0.0
        self.kappa_vec = np.zeros(2)
        self.eps = 0.0
        self.slack = (False,) * len(d)
        super().__init__(c)

    def tendon_state(self, y: np.ndarray) -> tuple[np.ndarray, float, float, tuple[bool, bool]]:
        """
        Solve the planar pair's tendon equations: (tau_lr (2,), kappa [1/m], eps, slack flags).

        Planar pair only (see :func:`tendon_solve` for any layout).
        """
        if not self.planar_pair:
            raise ValueError("tendon_state is the planar pair's; this plant has "
                             f'{len(self.dirs)} tendons in the {self.cfg["task_space"]} task '
                             '(use tendon_solve)')
        L, r, kt, EA = self.L, self.r, self.kt, self.EA
        EI = self.EI / self.gain  # a gain step makes the rod more (or less) compliant
        t0 = self.tau0[1:3]
        p = np.array([y[1] - L, y[2] - L])
        side = np.array([1.0, -1.0])  # left tendon lengthens, right shortens, as kappa > 0
        # tension_j = t0_j + kt (p_j + L eps + side_j r L kappa),
        # eps = -(tau_l + tau_r - t0_l - t0_r) / EA, kappa = r (tau_r - tau_l - (t0_r - t0_l)) / EI
        d_eps = -np.ones(2) / EA                       # d eps / d tau
        d_kap = np.array([-r / EI, r / EI])            # d kappa / d tau
        c_eps = (t0[0] + t0[1]) / EA
        c_kap = -r * (t0[1] - t0[0]) / EI
        best = None
        for taut in ((True, True), (True, False), (False, True), (False, False)):
            A = np.eye(2)
            b = np.zeros(2)
            for j in range(2):
                if taut[j]:
                    A[j] -= kt * (L * d_eps + side[j] * r * L * d_kap)
                    b[j] = t0[j] + kt * (p[j] + L * c_eps + side[j] * r * L * c_kap)
            tau = np.linalg.solve(A, b)
            for j in range(2):
                if not taut[j]:
                    tau[j] = 0.0
            eps = float(d_eps @ tau + c_eps)
            kap = float(d_kap @ tau + c_kap)
            would = t0 + kt * (p + L * eps + side * r * L * kap)
            ok = all((tau[j] >= -1e-12) if taut[j] else (would[j] <= 1e-12) for j in range(2))
            if ok:
                best = (np.maximum(tau, 0.0), kap, eps, (not taut[0], not taut[1]))
                break
        if best is None:  # numerically borderline: no set is consistent; both slack
            best = (np.zeros(2), c_kap, c_eps, (True, True))
        return best

    def solve(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, tuple[bool, ...]]:
        """
        Solve the general tendon equations at actuators ``y`` (n,) [m].

        Any layout, with the gain step applied. Returns (tendon tensions (nt,) [N], kappa (2,)
        [1/m], eps, slack (nt,)).
        """
        return tendon_solve(np.asarray(y[1:], dtype=float) - self.L, self.tau0[1:],
                            self.dirs, self.kt, self.L, self.r, self.EI / self.gain, self.EA)

    def _model(self, y):
        if self.planar_pair:
            tau_lr, kap, eps, slack = self.tendon_state(y)
            self.kappa, self.slack = kap, slack
            self.kappa_vec, self.eps = np.array([kap, 0.0]), eps
            lat, ax = _arc_tip(kap, self.L * (1.0 + eps))
            x = np.array([lat, y[0] + ax - self.L])
            tau = np.array([self.tau0[0] + self.ki * y[0], tau_lr[0], tau_lr[1]])
            return x, tau
        tau_t, kap, eps, slack = self.solve(y)
        self.kappa_vec, self.eps, self.slack = kap, eps, slack
        self.kappa = float(np.hypot(kap[0], kap[1]))
        tip = arc_tip_3d(kap, self.L * (1.0 + eps))
        tip[2] += y[0] - self.L
        x = tip if self.spatial else tip[[0, 2]]
        tau = np.concatenate([[self.tau0[0] + self.ki * y[0]], tau_t])
        return x, tau

    def backbone(self, n: int = 21) -> np.ndarray:
        if self.wall:
            return super().backbone(n)
        if self.planar_pair:
            tau_lr, kap, eps, _ = self.tendon_state(self.y_eff)
            length = self.L * (1.0 + eps)
            s = np.linspace(0.0, length, n)
            if abs(kap) < 1e-9:
                lat = np.zeros(n)
                ax = s
            else:
                lat = (1.0 - np.cos(kap * s)) / kap
                ax = np.sin(kap * s) / kap
            return np.column_stack([lat, np.zeros(n), float(self.y_eff[0]) + ax])
        _, kap, eps, _ = self.solve(self.y_eff)
        length = self.L * (1.0 + eps)
        pts = np.array([arc_tip_3d(kap, s) for s in np.linspace(0.0, length, n)])
        pts[:, 2] += float(self.y_eff[0])
        return pts
