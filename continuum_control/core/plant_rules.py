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
What the parameter table knows of the plants, below them.

The plants' names (the ``plant`` parameter's choices; :data:`.plants.PLANTS` maps each to its
class) and the rules of a MuJoCo configuration that the parameter ranges cannot say (the MuJoCo
robot, :mod:`.mujoco_plant`, reads the same stability margins). Pure Python and numpy: no
``mujoco`` here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

#: every simulated plant's name, in the order of :data:`.plants.PLANTS`
SIMULATED_PLANTS = ('surrogate', 'mechanics', 'mujoco')
#: a real robot behind its standard topics (``core/hardware.py``: only the plant node
#: drives it)
HARDWARE = 'hardware'
#: the ``plant`` parameter's choices
PLANT_NAMES = (*SIMULATED_PLANTS, HARDWARE)

#: the stage servo: stiffness [N/m] (the stage is far stiffer than the tendons)
STAGE_SERVO_STIFFNESS = 1.0e5


@dataclass(frozen=True)
class Rod:
    """
    The MuJoCo robot's rod, read once from a configuration (:meth:`from_cfg`).

    ``disks`` bodies of ``m`` [kg] and radius ``R`` [m] spaced ``ds`` = ``L`` / ``disks`` [m],
    tendons at ``r`` [m] (``tendons`` of them), bending and torsional stiffness ``EI``, ``GJ`` [N
    m^2], damping ``eta`` [N m^2 s], tendon servos ``ks`` [N/m], ``kv`` [N s/m] and time constant
    ``tc`` [s], the stage's mass ``m_stage`` [kg], the time step ``h`` [s].
    """

    disks: int
    L: float
    m: float
    R: float
    r: float
    tendons: int
    EI: float
    GJ: float
    eta: float
    ks: float
    kv: float
    tc: float
    m_stage: float
    h: float

    @classmethod
    def from_cfg(cls, c: Mapping) -> 'Rod':
        return cls(int(c['disks']), float(c['backbone_length']), float(c['disk_mass']),
                   float(c['disk_radius']), float(c['tendon_offset']),
                   len(c['tendon_angles']), float(c['bending_stiffness']),
                   float(c['torsional_stiffness']), float(c['bending_damping']),
                   float(c['servo_stiffness']), float(c['servo_damping']),
                   float(c['servo_time_constant']), float(c['stage_mass']),
                   float(c['sim_timestep']))

    @property
    def ds(self) -> float:
        """Disk spacing [m]."""
        return self.L / self.disks

    @property
    def m_all(self) -> float:
        """The moving mass of the stage and the rod [kg]."""
        return self.m_stage + self.disks * self.m


def stability_margins(cfg: Mapping) -> dict[str, float]:
    """
    For each stiff element, ``h^2 k / I`` over its limit ``4 + 2 h c / I`` (stable below 1).

    The semi-implicit Euler of MuJoCo with the damping implicit (implicitfast) and the springs
    explicit is stable for a mode of stiffness k, damping c and inertia I while ``h^2 k / I < 4 + 2
    h c / I``. The elements, each its stiffest mode (neighbouring joints in opposition: 4 times one
    joint's spring) and smallest inertia: a tip disk bending about its joint (``m (ds^2 + R^2) /
    4``) with every tendon servo's ``k_s r^2``; a disk twisting (``m R^2 / 2``, spatial); the stage
    on its servo (the whole robot's mass).
    """
    rod = Rod.from_cfg(cfg)
    ds, m, R, r, nt = rod.ds, rod.m, rod.R, rod.r, rod.tendons
    EI, GJ, eta, ks, kv, m_all = rod.EI, rod.GJ, rod.eta, rod.ks, rod.kv, rod.m_all
    h = rod.h
    els = {'bending': (4.0 * EI / ds + nt * ks * r * r, 4.0 * eta / ds + nt * kv * r * r,
                       0.25 * m * (ds * ds + R * R)),
           'torsion': (4.0 * GJ / ds, 4.0 * eta * GJ / EI / ds, 0.5 * m * R * R),
           'stage': (STAGE_SERVO_STIFFNESS, 2.0 * np.sqrt(STAGE_SERVO_STIFFNESS * m_all),
                     m_all)}
    return {name: h * h * k / I / (4.0 + 2.0 * h * c / I) for name, (k, c, I) in els.items()}


#: largest stability ratio accepted (:func:`stability_margins`; a factor 2 of margin for
#: the rough inertia and stiffness estimates)
STABLE_RATIO = 0.5


def config_problems(c: Mapping) -> list[str]:
    """
    Return the rules of a MuJoCo configuration that the parameter ranges cannot say.

    One line each; :func:`~.params.validate` adds them.
    """
    errs = []
    dt = 1.0 / float(c['rate'])
    h = float(c['sim_timestep'])
    n = dt / h
    if h > dt * (1.0 + 1e-9):
        errs.append(f'sim_timestep = {h:g} s, rate = {c["rate"]:g} Hz: rule sim_timestep <= '
                    '1 / rate')
    elif abs(n - round(n)) > 1e-6 * n:
        errs.append(f'sim_timestep = {h:g} s: rule 1 / rate = {dt:g} s is a whole number of '
                    'time steps')
    worst = max(stability_margins(c).items(), key=lambda kv: kv[1])
    if worst[1] > STABLE_RATIO:
        errs.append(f'sim_timestep = {h:g} s: unstable for this robot (its {worst[0]} mode '
                    f'needs sim_timestep <= {h * np.sqrt(STABLE_RATIO / worst[1]):.2g} s)')
    if not float(c['disk_radius']) > float(c['tendon_offset']):
        errs.append(f'disk_radius = {c["disk_radius"]:g} m, tendon_offset = '
                    f'{c["tendon_offset"]:g} m: rule disk_radius > tendon_offset (the '
                    'tendons run through the disks)')
    if c['gravity'] and float(np.linalg.norm(c['gravity_direction'])) < 1e-9:
        errs.append(f'gravity_direction = {c["gravity_direction"]}: rule '
                    '||gravity_direction|| > 0')
    return errs
