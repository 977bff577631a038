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
A robot we did not write, behind its standard interfaces.

The sampler the plant node runs as ``plant: hardware`` (issue #23).

A lab's tendon robot has its motors behind ros2_control (a forward command controller takes
absolute positions; a joint state broadcaster publishes ``/joint_states``, position and
effort, at its own rate), load cells (the effort of ``/joint_states``, or a topic of their
own) and a tracker (motion capture, an electromagnetic sensor: ``PoseStamped`` in its own
frame, at its own rate, a few milliseconds late). Nothing is stamped together and nothing
waits for the controller. :class:`HardwarePlant` keeps the newest sample of each sensor
(with the time it was taken), and on each tick of the plant node's realtime timer makes the
graph's measurement of them (the graph's protocol, stamped on the step grid as the
simulated plants' are) and sends the command as absolute actuator positions.

Frames: the tracker's pose ``(p, q)`` (position [m], quaternion x, y, z, w) of the tracked
body in the tracker frame becomes the tip in the task frame by a fixed transform
(:class:`TrackerTransform`: ``R_t``, ``t_t`` from the parameters) and the tip's offset
``o`` from the tracked body (in the body's frame): ``x = R_t (p + R(q) o) + t_t``. Planar
robots keep (x, z) of it.

Units: actuator positions [m] of the controller are ``position_scale`` [m per joint unit]
times the joints' (a motor in radians: the drum radius); efforts are ``effort_scale`` [N
per unit] times the joints'.

Pure numpy, no ROS: the plant node feeds the samples in and publishes what it sends out.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from .quasistatic import backbone_load, Measurement

#: the plant's report key naming the stale sensors (``<plant>/config``; the controller's
#: HELD_STALE status names them)
STALE_KEY = 'sensors_stale'
#: samples kept per sensor (``hw_sample_age``: an instant this many samples back is found)
HISTORY = 64


def value_at(samples, t: float) -> np.ndarray:
    """
    Return the value at time ``t`` [s] of ``samples`` (:class:`Sample`, oldest first, not empty).

    Interpolated between the two around ``t``; the oldest before them, the newest after them.
    """
    if t >= samples[-1].t:
        return samples[-1].value.copy()
    if t <= samples[0].t:
        return samples[0].value.copy()
    later = samples[-1]
    for s in reversed(samples):
        if s.t <= t:
            w = (t - s.t) / (later.t - s.t) if later.t > s.t else 1.0
            return (1.0 - w) * s.value + w * later.value
        later = s
    return samples[0].value.copy()


def joint_names(cfg) -> list[str]:
    """
    Return the driver's joint names, one per actuator in the actuators' order.

    ``hw_joint_names``, comma separated; empty: the actuator names.
    """
    names = [n.strip() for n in str(cfg['hw_joint_names']).split(',') if n.strip()]
    return names or list(cfg.actuator_names)


class HardwareError(ValueError):
    """A hardware profile that cannot work (one line, for the user)."""


def quat_matrix(q: Sequence[float]) -> np.ndarray:
    """
    Return the rotation (3, 3) of a quaternion ``q`` = (x, y, z, w).

    Normalised here; a zero or non-finite one is a :class:`HardwareError`.
    """
    q = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(q)) if q.shape == (4,) else 0.0
    if not np.isfinite(n) or n < 1e-9:
        raise HardwareError(f'quaternion {q.tolist()} is not a rotation (x, y, z, w)')
    x, y, z, w = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@dataclass(frozen=True)
class TrackerTransform:
    """Tracker frame -> task frame: ``x = R (p + R(q) offset) + translation`` [m]."""

    rotation: np.ndarray        # (3, 3)
    translation: np.ndarray     # (3,) [m]
    offset: np.ndarray          # (3,) [m], in the tracked body's frame

    @classmethod
    def from_cfg(cls, cfg: Mapping) -> 'TrackerTransform':
        return cls(quat_matrix(cfg['tracker_rotation']),
                   np.asarray(cfg['tracker_translation'], dtype=float),
                   np.asarray(cfg['tip_offset'], dtype=float))

    def tip(self, p: Sequence[float], q: Sequence[float]) -> np.ndarray:
        """
        Return the tip's position (3,) [m] in the task frame of a tracked pose.

        The tracked pose is ``p`` (3,), ``q`` (4,).
        """
        body = np.asarray(p, dtype=float)
        if self.offset.any():
            body = body + quat_matrix(q) @ self.offset
        return self.rotation @ body + self.translation

    def inverse(self, x: Sequence[float], q: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
                ) -> np.ndarray:
        """
        Return the tracked body's position (3,) [m] in the tracker frame for the tip ``x``.

        ``x`` (3,) [m] is in the task frame (a simulated tracker's).
        """
        body = self.rotation.T @ (np.asarray(x, dtype=float) - self.translation)
        if self.offset.any():
            body = body - quat_matrix(q) @ self.offset
        return body


@dataclass(frozen=True)
class Sample:
    """
    One sensor reading: its ``value`` and the time ``t`` [s] it was taken.

    ``t`` is the sender's stamp, or the time it came when that is not usable.
    """

    t: float
    value: np.ndarray


class HardwarePlant:
    """
    The plant interface of ``core.plants`` over a real robot's sensors and motors.

    ``cfg``: the configuration (``n_act``, ``m``, the ``tracker_*``, ``tip_offset``,
    ``hw_*`` parameters, ``max_age``); ``send(positions)``: sends the joints' absolute
    positions (n,) [joint units] in the configured order; ``clock()``: now [s] on the
    sensors' time base (wall clock, as trackers stamp).

    Feed :meth:`tracker` and :meth:`joints` (and :meth:`tensions` when the load cells have
    a topic of their own) with every message; :meth:`step` is one tick: it sends the
    targets, then measures. ``stale`` names the sensors older than ``max_age`` [s] at the
    last measurement ('' when all are fresh); :meth:`ready` says whether each has come.
    """

    def __init__(self, cfg, send: Callable[[np.ndarray], None],
                 clock: Callable[[], float]):
        self.cfg = cfg
        self.n_act = cfg.n_act
        self.dim = cfg.m
        self.send = send
        self.clock = clock
        self.transform = TrackerTransform.from_cfg(cfg)
        self.joint_names = joint_names(cfg)
        if len(self.joint_names) != self.n_act:
            raise HardwareError(f'hw_joint_names has {len(self.joint_names)} names, the robot '
                                f'{self.n_act} actuators')
        self.pos_scale = np.asarray(cfg['hw_position_scale'], dtype=float)
        self.eff_scale = np.asarray(cfg['hw_effort_scale'], dtype=float)
        self.max_age = float(cfg['max_age'])
        self.own_tensions = bool(cfg['hw_tension_topic'])
        self._tip: Sample | None = None
        self._joints: Sample | None = None
        self._tau: Sample | None = None
        #: ``hw_sample_age`` [s] > 0: every measurement is of the instant this long before
        #: the tick (tip and tensions interpolated in their recent samples)
        self.sample_age = float(cfg['hw_sample_age'])
        self._recent = {'tip': deque(maxlen=HISTORY), 'tau': deque(maxlen=HISTORY)}
        #: the commanded actuator positions (n,) [m] (None before the start)
        self._cmd: np.ndarray | None = None
        self.k = 0
        self.stale = ''
        self.ages: dict[str, float] = {}
        self._prev_y: np.ndarray | None = None

    # -- samples ---------------------------------------------------------------------------
    def tracker(self, t: float, p: Sequence[float], q: Sequence[float]) -> None:
        """Store a tracker pose taken at ``t`` [s]: position ``p`` (3,) [m], quaternion ``q``."""
        x = self.transform.tip(p, q)
        if not np.isfinite(x).all():
            raise HardwareError('tracker pose not finite')
        self._tip = Sample(float(t), x)
        self._recent['tip'].append(self._tip)

    def joints(self, t: float, names: Sequence[str], position: Sequence[float],
               effort: Sequence[float]) -> None:
        """
        Take a ``/joint_states`` of the driver at ``t`` [s].

        Mapped by joint name (joints of other names are ignored; a missing one is a
        :class:`HardwareError`).
        """
        index = {n: i for i, n in enumerate(names)}
        missing = [n for n in self.joint_names if n not in index]
        if missing:
            raise HardwareError(f'joint_states lacks {", ".join(missing)} (has '
                                f'{", ".join(list(names)[:8])})')
        idx = [index[n] for n in self.joint_names]
        pos = np.asarray(position, dtype=float)
        if len(pos) < len(names):
            raise HardwareError(f'joint_states has {len(pos)} positions for {len(names)} names')
        y = pos[idx] * self.pos_scale
        eff = np.asarray(effort, dtype=float)
        tau = eff[idx] * self.eff_scale if len(eff) >= len(names) else None
        if not np.isfinite(y).all() or (tau is not None and not np.isfinite(tau).all()):
            raise HardwareError('joint_states not finite')
        self._joints = Sample(float(t), y)
        if not self.own_tensions:
            if tau is None:
                raise HardwareError('joint_states has no effort (tensions): give '
                                    'hw_tension_topic')
            self._tau = Sample(float(t), tau)
            self._recent['tau'].append(self._tau)

    def tensions(self, t: float, values: Sequence[float]) -> None:
        """Take the load cells' own message at ``t`` [s]: one tension per actuator [N]."""
        tau = np.asarray(values, dtype=float)
        if tau.shape != (self.n_act,) or not np.isfinite(tau).all():
            raise HardwareError(f'tensions: {self.n_act} finite values needed')
        self._tau = Sample(float(t), tau)
        self._recent['tau'].append(self._tau)

    def ready(self) -> dict[str, bool]:
        """Which sensors have sent at least once (the start waits for all)."""
        return {'tracker': self._tip is not None, 'joint_states': self._joints is not None,
                'tensions': self._tau is not None}

    # -- the plant interface ---------------------------------------------------------------
    @property
    def measured_y(self) -> np.ndarray:
        """The actuator positions the driver measured last (n,) [m] (home before any)."""
        return (self._joints.value.copy() if self._joints is not None
                else np.asarray(self.cfg.y0, dtype=float))

    @property
    def y(self) -> np.ndarray:
        """
        The commanded actuator positions (n,) [m].

        They are what the graph's measurements carry, as the simulated plants' (the positions the
        commands took the actuators to). The servo's lag behind them shows in the tip and the
        tensions, which the probe measures as the delay; the driver's own positions are
        :attr:`measured_y`.
        """
        return self._cmd.copy() if self._cmd is not None else self.measured_y

    def reset(self) -> Measurement:
        """Start at step 0; return its measurement: the robot where its driver says it is."""
        self.k = 0
        self._cmd = self.measured_y
        self._prev_y = None
        return self._measure()

    def step(self, dy: np.ndarray) -> Measurement:
        """
        Command the actuators to the commanded positions + ``dy`` (n,) [m], then measure.

        This is one tick. The command is sent every tick: a forward command controller holds the
        last.
        """
        dy = np.asarray(dy, dtype=float)
        self._cmd = self.y + dy
        self.send(self._cmd / self.pos_scale)
        self.k += 1
        return self._measure()

    def backbone(self, n: int) -> np.ndarray:
        """No shape sensor: a straight line from the base to the tip (n, 3) [m]."""
        tip = self._tip.value if self._tip is not None else np.zeros(3)
        return np.linspace(np.zeros(3), tip, n)

    def staleness(self) -> tuple[dict[str, float], str]:
        """
        Return each sensor's sample age [s] now and the text naming the stale ones.

        An age is inf when no sample came; the text names the ones older than ``max_age`` ('' when
        all are fresh).
        """
        now = self.clock()
        ages = {name: float('inf') if s is None else now - s.t
                for name, s in (('tracker', self._tip), ('joint_states', self._joints),
                                ('tensions', self._tau))}
        return ages, ', '.join(f'{n} {a:.3f} s old' if np.isfinite(a) else f'{n} never came'
                               for n, a in ages.items() if a > self.max_age)

    def stale_names(self) -> str:
        """
        Return the sensors older than ``max_age`` [s] now.

        Named for a status ('' when all are fresh): e.g. ``tracker older than max_age 0.05 s``.
        """
        ages, _ = self.staleness()
        old = [n for n, a in ages.items() if a > self.max_age]
        return (f'{", ".join(old)} older than max_age {self.max_age:g} s' if old else '')

    def _sampled(self) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the tip (3,) [m] and the tensions (n,) [N] this tick measures.

        The newest samples, or with ``hw_sample_age`` both at that long before now (NaN: none
        came).

        The newest tip is a tracker latency and up to a tracker period older than the
        newest tensions (they come with the joint states), by an amount that changes from
        tick to tick; the controller's one measurement delay cannot answer both (a stiff
        tendon turns a step's error into newtons: benchmarks/bench_hardware.py). At one
        fixed age, at least the tracker's latency, jitter and period, both are late by the
        same, constant time.
        """
        if self.sample_age > 0.0 and self._tip is not None and self._tau is not None:
            t = self.clock() - self.sample_age
            return value_at(self._recent['tip'], t), value_at(self._recent['tau'], t)
        tip = self._tip.value.copy() if self._tip is not None else np.full(3, np.nan)
        tau = (self._tau.value.copy() if self._tau is not None
               else np.full(self.n_act, np.nan))
        return tip, tau

    def _measure(self) -> Measurement:
        ages, self.stale = self.staleness()
        self.ages = ages
        #: only the tracker is stale: the joint states can go out without the tip
        self.tracker_only = bool(self.stale) and ages['tracker'] > self.max_age and \
            ages['joint_states'] <= self.max_age and ages['tensions'] <= self.max_age and \
            self._tip is not None
        x3, tau = self._sampled()
        x = x3 if self.dim == 3 else x3[[0, 2]]
        y = self.y
        moved = np.zeros(self.n_act) if self._prev_y is None else y - self._prev_y
        self._prev_y = y
        t_bb = backbone_load(tau)
        return Measurement(self.k, self.k * self.cfg.dt, x.copy(), tau, y, t_bb, x.copy(),
                           tau.copy(), moved)


__all__ = ['HISTORY', 'STALE_KEY', 'HardwareError', 'HardwarePlant', 'Sample',
           'TrackerTransform', 'joint_names', 'quat_matrix', 'value_at']
