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
Plausibility gates on every input (issue #9).

Physical bounds beside the finiteness and shape checks. No ROS; plain functions on numpy arrays.

A value that is finite but cannot be physical (a tip a kilometre away, a tendon that
pushes, a Jacobian 1e300 times the probed one, a command beyond the actuator's step) is
refused with :class:`Implausible`, which names the gate (a short machine-readable name,
:data:`GATES`) and says why in SI units. The nodes drop such a message like a NaN one
(counted per gate, a throttled warning naming topic and reason) and carry on with the
last good data; the estimator refuses its own update that would leave the bounds; the
plant refuses a command outside its step and travel limits and holds.

Bounds (parameters in ``core/params.py``; docs/METHOD.md section 8, "Plausibility gates"):

- tip and reference within ``workspace_factor * backbone_length`` [m] of the home tip
  (:func:`workspace_radius`); actuator positions within the same distance of home;
- a tip that moved more than ``tip_jump_max`` [m] per step since the last accepted one
  (:class:`TipJumpGate`);
- tensions within ``[tension_sensor_min, tension_sensor_max]`` [N] (the sensor range);
- J: spectral norm at most ``jacobian_gain_max`` [m/m], condition number at most
  ``jacobian_cond_max``, and within ``model_scale_factor`` of the probed J0 (spectral
  norms); K: positive diagonal, spectral norm at most ``stiffness_gain_max`` [N/m] and
  within ``model_scale_factor`` of K0;
- a command: ``|dy_i| <= actuator_step_max_i`` [m] and, where it ends outside the travel
  ``[y_min, y_max]`` (by more than :data:`TRAVEL_TOL`), not further outside than before.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Mapping

import numpy as np

#: every gate name (the keys of the ``rejected`` counts in the statuses)
GATES = ('tip_workspace', 'tip_jump', 'reference_workspace', 'position_range',
         'tension_range', 'jacobian_gain', 'jacobian_condition', 'jacobian_scale',
         'stiffness_gain', 'stiffness_diagonal', 'stiffness_scale', 'command_step',
         'command_travel', 'frame')
#: a command may end this far [m] outside the travel (rounding of y + (y_max - y))
TRAVEL_TOL = 1e-9


class Implausible(ValueError):
    """
    A finite value outside its physical bounds.

    ``gate`` is its name (:data:`GATES`), ``reason`` the human text (``str(e)`` is ``'<gate>:
    <reason>'``).
    """

    def __init__(self, gate: str, reason: str):
        super().__init__(f'{gate}: {reason}')
        self.gate = gate
        self.reason = reason


@dataclass(frozen=True)
class Bounds:
    """
    The input bounds of one node (from its configuration, :meth:`from_cfg`).

    workspace [m]: radius around the home tip (and home positions); tip_jump [m/step];
    tau_lo, tau_hi [N]: tension sensor range; j_gain [m/m], j_cond, k_gain [N/m], scale
    (a factor >= 1).
    """

    workspace: float
    tip_jump: float
    tau_lo: float
    tau_hi: float
    j_gain: float
    j_cond: float
    k_gain: float
    scale: float

    @classmethod
    def from_cfg(cls, cfg: Mapping) -> 'Bounds':
        return cls(workspace_radius(cfg), float(cfg['tip_jump_max']),
                   float(cfg['tension_sensor_min']), float(cfg['tension_sensor_max']),
                   float(cfg['jacobian_gain_max']), float(cfg['jacobian_cond_max']),
                   float(cfg['stiffness_gain_max']), float(cfg['model_scale_factor']))


def workspace_radius(cfg: Mapping) -> float:
    """
    Return the workspace bound [m]: ``workspace_factor * backbone_length``.

    A rod of length L on a stage reaches about 2 L plus the insertion travel from its home tip; the
    linear surrogate of the paper farther (its tendon travel of +-20 mm moves the tip 0.8 m).
    """
    return float(cfg['workspace_factor']) * float(cfg['backbone_length'])


def _arr(a) -> np.ndarray:
    return np.asarray(a, dtype=float)


def check_point(x, radius: float, gate: str, what: str) -> np.ndarray:
    """``x`` (m,) [m] (a tip or a reference, relative to the home tip) within ``radius``."""
    x = _arr(x)
    with np.errstate(over='ignore'):
        r = _norm(x)
    if not r <= radius:
        raise Implausible(gate, f'{what} {np.array2string(x, precision=4)} m is {r:.4g} m '
                          f'from home, outside the workspace bound {radius:.4g} m')
    return x


def check_tip(x, b: Bounds) -> np.ndarray:
    """Return a measured tip (m,) [m] within the workspace."""
    return check_point(x, b.workspace, 'tip_workspace', 'tip')


def check_reference(x_d, b: Bounds) -> np.ndarray:
    """Return a reference (m,) [m] within the workspace (the controller cannot reach past it)."""
    return check_point(x_d, b.workspace, 'reference_workspace', 'reference')


def check_positions(y, y0, b: Bounds) -> np.ndarray:
    """Actuator positions (n,) [m] within the workspace bound of home ``y0``."""
    y = _arr(y)
    d = np.abs(y - _arr(y0))
    if not (d <= b.workspace).all():
        i = int(np.argmax(d))
        raise Implausible('position_range', f'actuator {i} at {y[i]:.4g} m is {d[i]:.4g} m '
                          f'from home, beyond {b.workspace:.4g} m')
    return y


def check_tensions(tau, b: Bounds) -> np.ndarray:
    """
    Measured tensions (n,) [N] within the sensor range ``[tau_lo, tau_hi]``.

    A tendon cannot push (below 0 by more than the sensor's noise), nor carry far above ``tau_max``
    without breaking.
    """
    tau = _arr(tau)
    ok = (tau >= b.tau_lo) & (tau <= b.tau_hi)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        i = int(bad[0])
        raise Implausible('tension_range', f'tension {i} = {tau[i]:.4g} N outside the sensor '
                          f'range [{b.tau_lo:g}, {b.tau_hi:g}] N')
    return tau


class TipJumpGate:
    """
    Refuses a tip that moved too far from the last accepted tip.

    Too far: more than ``jump * (k - k_last)`` [m] from the last accepted tip (step ``k_last``). A
    single outlier is dropped, and a real jump is accepted once enough steps have passed for the
    bound to cover it (no permanent lock-out).
    """

    def __init__(self, jump: float):
        self.jump = float(jump)
        self.last: tuple[int, np.ndarray] | None = None

    def check(self, k: int, x) -> np.ndarray:
        x = _arr(x)
        if self.last is not None and k > self.last[0]:
            k0, x0 = self.last
            with np.errstate(over='ignore'):
                d = _norm(x - x0)
            allowed = self.jump * (k - k0)
            if not d <= allowed:
                raise Implausible('tip_jump', f'tip moved {d:.4g} m in {k - k0} step(s) '
                                  f'since step {k0}, more than {allowed:.4g} m '
                                  f'(tip_jump_max {self.jump:g} m/step)')
        return x

    def accept(self, k: int, x) -> None:
        """Remember ``x`` as the tip of step ``k`` (call for tips that passed every gate)."""
        if self.last is None or k >= self.last[0]:
            self.last = (int(k), _arr(x).copy())


def singular_values(M) -> np.ndarray:
    """Singular values of ``M``, largest first."""
    return np.linalg.svd(_arr(M), compute_uv=False)


#: spectral norms of the reference matrices (J0, K0) by value: they rarely change, and
#: every check of a J against J0 needed J0's SVD again
_REF_NORMS: dict[tuple, float] = {}


def _ref_norm(M) -> float:
    """``float(singular_values(M)[0])``, remembered by the exact value of ``M``."""
    M = _arr(M)
    key = (M.shape, M.tobytes())
    s = _REF_NORMS.get(key)
    if s is None:
        s = float(singular_values(M)[0])
        if len(_REF_NORMS) >= 32:
            _REF_NORMS.clear()
        _REF_NORMS[key] = s
    return s


def _norm(x: np.ndarray) -> float:
    """
    Return ``float(np.linalg.norm(x))`` of a float array, without numpy's dispatch.

    It is the same computation: the square root of ``x.dot(x)`` over the flattened elements.
    """
    v = x.ravel()
    return math.sqrt(v.dot(v))


def check_jacobian(J, b: Bounds, J0=None, what: str = 'J') -> np.ndarray:
    """
    Return J (m, n) [m/m] once checked against the Jacobian gates.

    Its spectral norm is at most ``j_gain``, its condition number at most ``j_cond`` (QP data OSQP
    can always take), and, with the probed ``J0``, its spectral norm within a factor ``scale`` of
    J0's.
    """
    J = _arr(J)
    if not np.isfinite(J).all():
        raise Implausible('jacobian_gain', f'{what} has a non-finite entry')
    s = singular_values(J)
    smax = float(s[0]) if s.size else 0.0
    if not smax <= b.j_gain:
        raise Implausible('jacobian_gain', f'{what} has spectral norm {smax:.4g} m/m, above '
                          f'jacobian_gain_max {b.j_gain:g}')
    smin = float(s[-1]) if s.size else 0.0
    if not smin * b.j_cond >= smax or smax == 0.0:
        cond = smax / smin if smin > 0 else float('inf')
        raise Implausible('jacobian_condition', f'{what} has condition number {cond:.4g} '
                          f'(singular values {smax:.4g}, {smin:.4g}), above '
                          f'jacobian_cond_max {b.j_cond:g}')
    if J0 is not None:
        _check_scale(smax, _ref_norm(J0), b.scale, 'jacobian_scale', what, 'J0', 'm/m')
    return J


def check_stiffness(K, b: Bounds, K0=None, what: str = 'K') -> np.ndarray:
    """
    Return K (n, n) [N/m] once checked against the stiffness gates.

    Its diagonal is positive (pulling a tendon raises its tension), its spectral norm at most
    ``k_gain`` and within a factor ``scale`` of the probed ``K0``'s.
    """
    K = _arr(K)
    if not np.isfinite(K).all():
        raise Implausible('stiffness_gain', f'{what} has a non-finite entry')
    d = np.diag(K)
    if not np.all(d > 0):
        i = int(np.argmin(d))
        raise Implausible('stiffness_diagonal', f'{what}[{i},{i}] = {d[i]:.4g} N/m: a '
                          'stiffness diagonal must be positive')
    smax = float(singular_values(K)[0])
    if not smax <= b.k_gain:
        raise Implausible('stiffness_gain', f'{what} has spectral norm {smax:.4g} N/m, above '
                          f'stiffness_gain_max {b.k_gain:g} N/m')
    if K0 is not None:
        _check_scale(smax, _ref_norm(K0), b.scale, 'stiffness_scale', what, 'K0', 'N/m')
    return K


def _check_scale(s: float, s0: float, f: float, gate: str, what: str, ref: str,
                 unit: str) -> None:
    if s0 > 0 and not (s0 / f <= s <= s0 * f):
        raise Implausible(gate, f'{what} has spectral norm {s:.4g} {unit}, {s / s0:.3g} x '
                          f'that of {ref} ({s0:.4g}): outside model_scale_factor {f:g}')


def check_increment(dy, limit: float) -> np.ndarray:
    """
    Return an increment ``dy`` (n,) [m] that an estimator pairs with a motion.

    No element beyond ``limit`` [m] (the workspace bound: no actuator moves that far in one step).
    """
    dy = _arr(dy)
    over = np.flatnonzero(~(np.abs(dy) <= limit))
    if len(over):
        i = int(over[0])
        raise Implausible('command_step', f'increment dy[{i}] = {dy[i]:.4g} m beyond '
                          f'{limit:.4g} m')
    return dy


def check_command(dy, y, step_max, y_min, y_max) -> np.ndarray:
    """
    Return a commanded increment ``dy`` (n,) [m] at positions ``y`` (n,) [m].

    Each ``|dy_i| <= step_max_i`` [m] exactly, and ``y + dy`` inside ``[y_min, y_max]`` (within
    :data:`TRAVEL_TOL`) or, for an actuator already outside, no further outside than now (a step
    back toward the travel is allowed).
    """
    dy, y = _arr(dy), _arr(y)
    step_max, y_min, y_max = _arr(step_max), _arr(y_min), _arr(y_max)
    if _command_passes(dy, y, step_max, y_min, y_max):
        return dy
    over = np.flatnonzero(~(np.abs(dy) <= step_max))
    if len(over):
        i = int(over[0])
        raise Implausible('command_step', f'dy[{i}] = {float(dy[i])!r} m beyond the step '
                          f'limit {float(step_max[i])!r} m')   # exact (one ulp shows)
    out_now = np.maximum(np.maximum(y_min - y, y - y_max), 0.0)
    y1 = y + dy
    out_new = np.maximum(y_min - y1, y1 - y_max)
    bad = np.flatnonzero((out_new > TRAVEL_TOL) & (out_new > out_now))
    if len(bad):
        i = int(bad[0])
        raise Implausible('command_travel', f'actuator {i} would move to {y1[i]:.6g} m, '
                          f'outside its travel [{y_min[i]:.6g}, {y_max[i]:.6g}] m')
    return dy


def _command_passes(dy, y, step_max, y_min, y_max) -> bool:
    """
    Return True when :func:`check_command` passes ``dy``.

    Decided with the same float operations on Python floats (cheaper than numpy for a few
    actuators); False: not decided here (not all finite 1-D arrays of one length, or a limit
    broken), the numpy check decides and says why.
    """
    arrays = (dy, y, step_max, y_min, y_max)
    if any(a.ndim != 1 for a in arrays) or any(len(a) != len(dy) for a in arrays):
        return False
    for d, yi, s, lo, hi in zip(*(a.tolist() for a in arrays)):
        if not (math.isfinite(d) and math.isfinite(yi) and math.isfinite(s)
                and math.isfinite(lo) and math.isfinite(hi)) or not abs(d) <= s:
            return False
        out_now = max(max(lo - yi, yi - hi), 0.0)
        y1 = yi + d
        out_new = max(lo - y1, y1 - hi)
        if out_new > TRAVEL_TOL and out_new > out_now:
            return False
    return True


class Rejections:
    """Rejections counted per gate name, and the last one (``topic: gate: reason``)."""

    def __init__(self):
        self.counts: dict[str, int] = {}
        self.last = ''

    def add(self, gate: str, reason: str, topic: str = '') -> None:
        self.counts[gate] = self.counts.get(gate, 0) + 1
        self.last = f'{topic}: {reason}' if topic else reason

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def text(self) -> str:
        """``gate=count,...`` sorted by gate (the ``rejected`` status value; '' for none)."""
        return encode_counts(self.counts)


def encode_counts(counts: Mapping[str, int]) -> str:
    """``{'tip_jump': 2, 'qp_data': 1}`` -> ``'qp_data=1,tip_jump=2'``."""
    return ','.join(f'{k}={int(v)}' for k, v in sorted(counts.items()))


def decode_counts(text: str) -> dict[str, int]:
    """Return the inverse of :func:`encode_counts` (ValueError on a malformed part)."""
    out: dict[str, int] = {}
    for part in (text or '').split(','):
        if not part.strip():
            continue
        k, sep, v = part.partition('=')
        if not sep or not k.strip():
            raise ValueError(f'not gate=count: {part!r}')
        out[k.strip()] = int(v)
    return out


def lockout_steps(cfg: Mapping) -> int:
    """
    Return the number of consecutive refused measurements [steps] that make a lock-out.

    That is ``measurement_timeout`` [s] at ``rate`` [Hz] in steps (at least 1). Counted in steps,
    not wall time, so a lockstep run trips at the same step every time.
    """
    return max(1, math.ceil(float(cfg['measurement_timeout']) * float(cfg['rate']) - 1e-9))


class RefusalStreak:
    """
    Consecutive measurements refused (by a plausibility gate, or as NaN / wrong size).

    A gate that refuses every measurement because the plant itself is out of its range (a tendon
    the surrogate drove to -2 N) would otherwise hold the loop for ever, silently.

    :meth:`refused` for each measurement step answered without a usable measurement,
    :meth:`accepted` for each one used; :attr:`tripped` once the refused steps span
    ``limit`` steps (:func:`lockout_steps`) with no accepted one between. ``first``,
    ``last``: the steps of the streak; ``why``: the last refusal (``topic: gate: reason``).
    """

    def __init__(self, limit: int):
        self.limit = max(1, int(limit))
        self.first: int | None = None
        self.last: int | None = None
        self.count = 0
        self.why = ''

    def accepted(self) -> None:
        self.first, self.last, self.count, self.why = None, None, 0, ''

    def refused(self, k: int, why: str) -> bool:
        """Step ``k`` had no usable measurement (``why``); True when the streak trips."""
        if self.first is None:
            self.first = int(k)
        self.last = max(int(k), self.last if self.last is not None else int(k))
        self.count += 1
        self.why = why
        return self.tripped

    @property
    def span(self) -> int:
        """Steps from the first refused measurement to the last, both included."""
        return 0 if self.first is None else self.last - self.first + 1

    @property
    def tripped(self) -> bool:
        return self.span >= self.limit

    def reason(self) -> str:
        """Return the fault sentence: which measurement, which gate and value, since when."""
        return (f'every measurement refused for {self.span} steps (steps {self.first}..'
                f'{self.last}, {self.count} answered; limit {self.limit} = '
                f'measurement_timeout x rate): {self.why}; the plant is outside what the '
                'gates accept: holding, run failed')
