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
The robot's layout: how many actuators, which task space, the tendons' directions.

Pure functions on plain values (no parameter table, no ROS): :class:`~.params.Config`
exposes them as properties (``cfg.task_names``, ``cfg.tendon_dirs`` ...), the plants,
paths, nodes and the analysis take n and m from there. Conventions (docs/METHOD.md,
section 9):

- actuators ``y = [y_i, y_1 .. y_nt]``: the insertion stage, then the ``nt`` tendons in
  the order of ``tendon_angles``; with two tendons they are called ``tendon_left`` and
  ``tendon_right`` (the planar robot), otherwise ``tendon_1`` .. ``tendon_nt``;
- tendon ``j`` runs at offset r in the cross-section direction
  ``d_j = (cos phi_j, sin phi_j)`` (x toward phi = 0, y toward phi = 90 degrees); pulling
  it bends the tip toward ``+d_j``. The planar pair is ``phi = (180, 0)``: left on -x,
  right on +x;
- the task frame is the home tip with z along the straight backbone. ``planar``: the tip
  ``x = [x_lat, x_ax]`` = its (x, z) components (m = 2); ``spatial``: ``x = [x, y, z]``
  (m = 3).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

PLANAR = 'planar'
SPATIAL = 'spatial'
#: the ``task_space`` choices
TASK_SPACES = (PLANAR, SPATIAL)
PLANAR_TASK_NAMES = ('x_lat', 'x_ax')
SPATIAL_TASK_NAMES = ('x', 'y', 'z')
#: the planar robot's tendons: left at 180 degrees (-x), right at 0 degrees (+x)
PLANAR_PAIR = (180.0, 0.0)
PLANAR_ACTUATOR_NAMES = ('insertion', 'tendon_left', 'tendon_right')


def task_names(task_space: str) -> tuple[str, ...]:
    """Return the task coordinates' names: (x_lat, x_ax) or (x, y, z)."""
    return SPATIAL_TASK_NAMES if task_space == SPATIAL else PLANAR_TASK_NAMES


def task_dim(task_space: str) -> int:
    """m: 2 (planar) or 3 (spatial)."""
    return len(task_names(task_space))


def actuator_names(n_act: int) -> tuple[str, ...]:
    """
    Return ``insertion`` and the tendons.

    ``tendon_left, tendon_right`` for two, else ``tendon_1`` ..

    ``tendon_{n_act - 1}``.
    """
    if n_act == 3:
        return PLANAR_ACTUATOR_NAMES
    return ('insertion', *(f'tendon_{j + 1}' for j in range(n_act - 1)))


def _cos_sin(deg: float) -> tuple[float, float]:
    """
    Return cos and sin of ``deg`` degrees, exact at multiples of 90.

    So the planar pair's directions are exactly (-1, 0) and (1, 0).
    """
    q, rem = divmod(float(deg), 90.0)
    if rem == 0.0:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(q) % 4]
    a = np.deg2rad(deg)
    return float(np.cos(a)), float(np.sin(a))


def tendon_directions(angles_deg: Sequence[float]) -> np.ndarray:
    """(nt, 2) unit directions ``d_j`` of the tendons in the cross-section."""
    return np.array([_cos_sin(a) for a in angles_deg], dtype=float).reshape(-1, 2)


def to_xyz(x: np.ndarray, task_space: str) -> np.ndarray:
    """
    Task coordinates (..., m) as points (..., 3) of the task frame.

    Planar: ``[x_lat, 0, x_ax]``.
    """
    x = np.asarray(x, dtype=float)
    if task_space == SPATIAL:
        return x.copy()
    out = np.zeros(x.shape[:-1] + (3,))
    out[..., 0] = x[..., 0]
    out[..., 2] = x[..., 1]
    return out


def from_xyz(p: np.ndarray, task_space: str) -> np.ndarray:
    """
    Points (..., 3) of the task frame as task coordinates (..., m).

    Planar: x and z; the y a planar robot never leaves is dropped.
    """
    p = np.asarray(p, dtype=float)
    if task_space == SPATIAL:
        return p.copy()
    return p[..., [0, 2]].copy()


def layout_problems(angles_deg: Sequence[float], task_space: str) -> list[str]:
    """
    Why these tendons cannot steer the tip in ``task_space`` ([] when they can).

    A tendon only pulls, so the bending directions the tendons reach are the cone of
    their ``d_j``: planar needs a tendon on each side of x (some ``d_x > 0`` and some
    ``d_x < 0``), every one in the bending plane (``d_y = 0``); spatial needs three or
    more tendons whose directions leave no gap of 180 degrees or more around the backbone
    (else a half-plane of bending is out of reach).
    """
    d = tendon_directions(angles_deg)
    if task_space == SPATIAL:
        if len(d) < 3:
            return [f'task_space = spatial needs 3 or more tendons (tendon_angles has '
                    f'{len(d)}): two tendons bend the rod in one plane only']
        ang = np.sort(np.mod(np.arctan2(d[:, 1], d[:, 0]), 2.0 * np.pi))
        gaps = np.diff(np.concatenate([ang, ang[:1] + 2.0 * np.pi]))
        if float(gaps.max()) >= np.pi - 1e-9:
            return [f'tendon_angles = {tuple(float(a) for a in angles_deg)}: leave a gap of '
                    f'{np.rad2deg(gaps.max()):.0f} degrees around the backbone (needs less '
                    'than 180, so that every bending direction is reachable by pulling)']
        return []
    if not (np.any(d[:, 0] > 1e-9) and np.any(d[:, 0] < -1e-9)):
        return [f'tendon_angles = {tuple(float(a) for a in angles_deg)}: task_space = planar '
                "needs a tendon on each side of the bending plane's x axis (cos phi > 0 and "
                'cos phi < 0)']
    off = [j + 1 for j in range(len(d)) if abs(d[j, 1]) > 1e-9]
    if off:
        return [f'tendon_angles = {tuple(float(a) for a in angles_deg)}: task_space = planar '
                f'tracks the bending plane x-z only, and tendon(s) {off} would bend the rod out '
                'of it, where nothing is measured (phi must be 0 or 180 degrees; use '
                'task_space = spatial)']
    return []
