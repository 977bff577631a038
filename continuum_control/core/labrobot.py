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
A simulated lab robot behind a lab robot's standard interfaces (issue #23, item 6).

And the whole hardware chain in one process on a clock of its own.

:class:`LabRobot` is what the ``robot_sim`` node runs: one of the simulated plants
(``sim_plant``: surrogate, mechanics or mujoco) stepped once per servo tick at
``joint_rate``, behind

- a position servo: absolute joint positions [joint units] in the order of
  ``hw_joint_names``; each tick the actuators move toward the newest target by at most
  ``actuator_step_max`` x (control rate / joint rate) (the servo's speed);
- joint states each tick: position [joint units, / ``hw_position_scale``] and effort
  [/ ``hw_effort_scale``] by joint name, in the reverse of the actuators' order plus an
  unrelated joint (a driver lists joints its own way);
- a tracker at ``tracker_rate``: the position of a body whose tip (``tip_offset``) is the
  plant's measured tip, seen through the inverse of the configured tracker transform,
  sent ``tracker_latency`` +- up to ``tracker_jitter`` [s] after it was taken.

It has no clock: the node ticks it on wall-clock timers, :class:`SimulatedHardware` on a
virtual one. :class:`SimulatedHardware` is the plant interface of ``core.plants`` over
``core.hardware.HardwarePlant`` sampling a :class:`LabRobot`, with the events (servo
ticks, tracker samples, their late deliveries) in time order between two control ticks:
``run_closed_loop(cfg, plant=SimulatedHardware(cfg, ...))`` is the graph's
``plant: hardware`` + ``robot_sim`` with no ROS, deterministic and as fast as the plant
(``benchmarks/bench_hardware.py``). Its measurements carry the simulated plant's true tip
and tensions as ``x_true`` / ``tau_true`` (a real robot has none), for scoring.
"""
from __future__ import annotations

from dataclasses import dataclass
import heapq
from typing import Mapping

import numpy as np

from . import params
from .hardware import HardwarePlant, joint_names, TrackerTransform
from .plants import make_plant
from .quasistatic import Measurement

#: the unrelated joint the simulated driver lists too
OTHER_JOINT = 'gripper_joint'
#: the identity orientation (x, y, z, w) of the tracked body
IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class LabRobotRates:
    """
    The simulated robot's own timing.

    Servo / joint state ``joint_rate`` [Hz], tracker ``tracker_rate`` [Hz], tracker ``latency`` [s]
    +- ``jitter`` [s] (uniform).
    """

    joint_rate: float = 200.0
    tracker_rate: float = 120.0
    latency: float = 0.005
    jitter: float = 0.001


class LabRobot:
    """
    The simulated lab robot (see the module docstring).

    ``cfg``: the plant's configuration (the ``hw_*`` and tracker parameters, ``rate`` the
    controller's); ``sim_plant``: the plant simulated behind the interfaces.
    """

    def __init__(self, cfg: params.Config | Mapping, sim_plant: str = 'surrogate',
                 rates: LabRobotRates = LabRobotRates()):
        cfg = cfg if isinstance(cfg, params.Config) else params.validate(dict(cfg))
        self.rates = rates
        values = dict(cfg)
        # the simulated plant steps once per servo tick: its time step is the tick's
        values.update(plant=sim_plant, rate=rates.joint_rate, timing='realtime')
        self.sim_cfg = params.validate(values)
        self.plant = make_plant(self.sim_cfg)
        self.meas = self.plant.reset()
        self.n = self.plant.n_act
        self.names = joint_names(cfg)
        self.pos_scale = np.asarray(cfg['hw_position_scale'], dtype=float)
        self.eff_scale = np.asarray(cfg['hw_effort_scale'], dtype=float)
        self.step_max = cfg.arr('actuator_step_max') * (float(cfg['rate']) / rates.joint_rate)
        self.transform = TrackerTransform.from_cfg(cfg)
        self.rng = np.random.default_rng(int(cfg['seed']) + 1)
        self.target: np.ndarray | None = None
        self.commands = 0
        #: True: the tracker sees nothing (occluded: no pose goes out)
        self.occluded = False

    def command(self, q) -> str | None:
        """
        Return a forward command controller's absolute joint positions ``q`` (n,) [joint units].

        The servo's new target; the reason when refused (kept the old one).
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,) or not np.isfinite(q).all():
            return f'command of {q.size} values ignored: needs {self.n} finite joint positions'
        self.target = q * self.pos_scale
        self.commands += 1
        return None

    def tick(self) -> tuple[list[str], list[float], list[float]]:
        """
        One servo tick: the actuators toward the target, the plant one step.

        Its joint states (names, positions [joint units], efforts [effort units]) as the driver
        lists them.
        """
        dy = np.zeros(self.n)
        if self.target is not None:
            dy = np.clip(self.target - self.plant.y, -self.step_max, self.step_max)
        self.meas = self.plant.step(dy)
        return ([*reversed(self.names), OTHER_JOINT],
                [*(float(v) for v in (self.meas.y / self.pos_scale)[::-1]), 0.0],
                [*(float(v) for v in (self.meas.tau / self.eff_scale)[::-1]), 0.0])

    def pose(self) -> np.ndarray | None:
        """
        Return the tracked body's position (3,) [m] in the tracker frame now.

        None: occluded.
        """
        if self.occluded:
            return None
        x = np.asarray(self.meas.x, dtype=float)
        return self.transform.inverse(x if len(x) == 3 else np.array([x[0], 0.0, x[1]]))

    def late(self) -> float:
        """How long [s] the tracker's sample now takes to arrive (latency +- jitter)."""
        r = self.rates
        return max(0.0, r.latency + (self.rng.uniform(-r.jitter, r.jitter) if r.jitter
                                     else 0.0))


class SimulatedHardware:
    """
    ``plant: hardware`` over a :class:`LabRobot` on a virtual clock.

    The plant interface (``reset``, ``step``, ``n_act``, ``dim``, ``y``) for ``run_closed_loop``.

    ``step(dy)`` is one control tick: the robot's events of the last 1 / ``rate`` s in
    time order (servo ticks, each feeding its joint states to the sampler; tracker
    samples; their deliveries ``late()`` s after), then the sampler's tick (the command
    sent, the newest samples measured). Stale samples (older than ``max_age``: only an
    occluded tracker here) are named in :attr:`stale` (``HardwarePlant``'s).
    """

    def __init__(self, cfg: params.Config | Mapping, sim_plant: str = 'surrogate',
                 rates: LabRobotRates = LabRobotRates()):
        cfg = cfg if isinstance(cfg, params.Config) else params.validate(dict(cfg))
        self.cfg = cfg
        self.robot = LabRobot(cfg, sim_plant, rates)
        self.t = 0.0
        self.hw = HardwarePlant(cfg, send=self.robot.command, clock=lambda: self.t)
        self.n_act, self.dim, self.dt = cfg.n_act, cfg.m, cfg.dt
        self._next_joint = 0.0
        self._next_track = 0.0
        self._poses: list[tuple[float, int, float, np.ndarray]] = []
        self._seq = 0

    def _run_until(self, t_end: float) -> None:
        """Run the robot's events up to ``t_end`` [s], in time order."""
        rates = self.robot.rates
        while True:
            t_pose = self._poses[0][0] if self._poses else np.inf
            t = min(self._next_joint, self._next_track, t_pose)
            if t > t_end + 1e-12:
                break
            self.t = t
            if t == t_pose:
                _, _, stamp, body = heapq.heappop(self._poses)
                self.hw.tracker(stamp, body, IDENTITY)
            elif t == self._next_joint:
                self.hw.joints(t, *self.robot.tick())
                self._next_joint += 1.0 / rates.joint_rate
            else:
                body = self.robot.pose()
                if body is not None:
                    self._seq += 1
                    heapq.heappush(self._poses, (t + self.robot.late(), self._seq, t, body))
                self._next_track += 1.0 / rates.tracker_rate
        self.t = t_end

    @property
    def y(self) -> np.ndarray:
        """The commanded actuator positions (n,) [m] (what the measurements carry)."""
        return self.hw.y

    @property
    def stale(self) -> str:
        return self.hw.stale

    def reset(self) -> Measurement:
        """Measurement 0: once every sensor has sent (the plant node's start waits so)."""
        r = self.robot.rates
        self._run_until(2.0 / min(r.joint_rate, r.tracker_rate) + r.latency + r.jitter)
        return self._truth(self.hw.reset())

    def step(self, dy: np.ndarray) -> Measurement:
        """One control tick (see the class docstring), the increment ``dy`` (n,) [m]."""
        self._run_until(self.t + self.dt)
        return self._truth(self.hw.step(dy))

    def backbone(self, n: int) -> np.ndarray:
        """Return the simulated plant's backbone points (n, 3) [m]; a real robot's are unknown."""
        return self.robot.plant.backbone(n)

    def _truth(self, m: Measurement) -> Measurement:
        """``m`` with the simulated plant's true tip and tensions now (for scoring)."""
        truth = self.robot.meas
        return Measurement(m.k, m.t, m.x, m.tau, m.y, m.t_bb, truth.x_true.copy(),
                           truth.tau_true.copy(), m.dy_applied)


__all__ = ['IDENTITY', 'LabRobot', 'LabRobotRates', 'OTHER_JOINT', 'SimulatedHardware']
