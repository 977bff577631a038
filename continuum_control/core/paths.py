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
Reference paths: the paper's (table 2) circle, regular pentagon and square, a figure-eight.

Beside them, two 3-D paths: a helix and a tilted circle (docs/METHOD.md, sections 4 and 9).

Planar task: every path lies in the task plane ``[x_lat, x_ax]`` [m], centred on the home
tip plus ``path_center``. Spatial task: the same shapes are drawn in a plane of the task
frame ``[x, y, z]`` (by default the cross-section plane x-y through ``path_center``,
turned by ``path_rotation``); the helix rises along that plane's normal and the tilted
circle is turned about the plane's first axis by ``path_tilt``. Each runs
counter-clockwise in its plane and is resampled at a constant spacing along the path, one
point per tracking step. The polyline (closed, except for the helix) is what the path
deviation is measured against; the circle's deviation is exact.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable, Mapping

import numpy as np

from .robot import _cos_sin


class PathError(ValueError):
    """A path that cannot be built (unknown shape, bad size or spacing)."""


@dataclass(frozen=True)
class ReferencePath:
    """
    A reference path in m task coordinates (m = 2 planar, 3 spatial).

    points:   (N, m) reference tip per tracking step [m]
    polyline: (M, m) outline, closed (first point repeated at the end) except the helix [m]
    vertices: (V, m) corners (empty for the smooth paths) [m]
    center:   (m,) centre of the path [m]; rotation: (3, 3) the path's local frame
    (columns: its plane's two axes and normal) in the task frame (planar: None); a circle's
    exact deviation is taken in it.
    """

    shape: str
    size: float
    spacing: float
    points: np.ndarray
    polyline: np.ndarray
    vertices: np.ndarray
    center: np.ndarray | None = None
    rotation: np.ndarray | None = None

    @property
    def dim(self) -> int:
        """m: the task coordinates."""
        return int(self.points.shape[1])

    @property
    def length(self) -> float:
        """One lap [m]."""
        return float(np.sum(np.linalg.norm(np.diff(self.polyline, axis=0), axis=1)))

    def deviation(self, x: np.ndarray) -> np.ndarray:
        """
        Distance [m] from each point of ``x`` (N, m) to the path.

        Exact for the circle (in 3-D, ``sqrt((rho - R)^2 + h^2)`` with rho the in-plane radius, h
        the height off its plane), the distance to the polyline (the edges of a polygon) otherwise.
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if self.shape in ('circle', 'tilted_circle'):
            if self.rotation is None:
                if self.center is not None and np.any(self.center != 0.0):
                    x = x - self.center
                return np.abs(np.linalg.norm(x, axis=1) - self.size)
            q = (x - self.center) @ self.rotation   # local coordinates (u, v, w)
            rho = np.linalg.norm(q[:, :2], axis=1)
            return np.hypot(rho - self.size, q[:, 2])
        return deviation(x, self.polyline)

    def vertex_distance(self, x: np.ndarray) -> np.ndarray:
        """Distance [m] from each point to the nearest vertex (inf for the circle)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if len(self.vertices) == 0:
            return np.full(len(x), np.inf)
        d = np.linalg.norm(x[:, None, :] - self.vertices[None, :, :], axis=2)
        return d.min(axis=1)

    def distance_along(self, n: int | None = None) -> np.ndarray:
        """Arc length [m] travelled along the reference at each point (N,)."""
        pts = self.points if n is None else self.points[:n]
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(seg)])


def deviation(x: np.ndarray, polyline: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Distance [m] from each point of ``x`` (N, m) to a polyline (M, m)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    a = polyline[:-1]
    ab = polyline[1:] - a
    ab2 = np.maximum(np.einsum('ij,ij->i', ab, ab), 1e-300)
    out = np.empty(len(x))
    for s in range(0, len(x), chunk):
        p = x[s:s + chunk, None, :] - a[None, :, :]
        t = np.clip(np.einsum('nmj,mj->nm', p, ab) / ab2, 0.0, 1.0)
        d = p - t[:, :, None] * ab[None, :, :]
        out[s:s + chunk] = np.sqrt(np.einsum('nmj,nmj->nm', d, d).min(axis=1))
    return out


def polygon_vertices(shape: str, size: float) -> np.ndarray:
    """Corners (V, 2) [m], counter-clockwise, from the first one."""
    if shape == 'pentagon':
        ang = np.deg2rad(90.0 + 72.0 * np.arange(5))
        return size * np.column_stack([np.cos(ang), np.sin(ang)])
    if shape == 'square':
        h = size / 2.0
        return np.array([[h, h], [-h, h], [-h, -h], [h, -h]])
    raise PathError(f'{shape!r} has no vertices')


def _resample_closed(outline: np.ndarray, spacing: float, length: float) -> np.ndarray:
    """Points every ``spacing`` [m] along a closed outline, for ``length`` [m]."""
    seg = np.linalg.norm(np.diff(outline, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    lap = cum[-1]
    n = max(1, int(round(length / spacing)))
    s = np.mod(np.arange(n) * spacing, lap)
    i = np.clip(np.searchsorted(cum, s, side='right') - 1, 0, len(seg) - 1)
    t = (s - cum[i]) / np.maximum(seg[i], 1e-300)
    return outline[i] + t[:, None] * (outline[i + 1] - outline[i])


def circle_path(size: float, spacing: float, laps: float) -> ReferencePath:
    """Return a circle of radius ``size`` [m] from (size, 0), counter-clockwise."""
    lap = 2.0 * np.pi * size
    n = max(1, int(round(laps * lap / spacing)))
    ang = np.arange(n) * spacing / size
    points = size * np.column_stack([np.cos(ang), np.sin(ang)])
    m = 2048
    a = np.linspace(0.0, 2.0 * np.pi, m + 1)
    polyline = size * np.column_stack([np.cos(a), np.sin(a)])
    polyline[-1] = polyline[0]
    return ReferencePath('circle', size, spacing, points, polyline, np.zeros((0, 2)))


def polygon_path(shape: str, size: float, spacing: float, laps: float) -> ReferencePath:
    """Return a polygon of :func:`polygon_vertices`, resampled along its edges."""
    vertices = polygon_vertices(shape, size)
    polyline = np.vstack([vertices, vertices[:1]])
    lap = float(np.sum(np.linalg.norm(np.diff(polyline, axis=0), axis=1)))
    points = _resample_closed(polyline, spacing, laps * lap)
    return ReferencePath(shape, size, spacing, points, polyline, vertices)


def figure_eight_path(size: float, spacing: float, laps: float) -> ReferencePath:
    """
    Return a figure-eight (Gerono's lemniscate) ``(a sin t, (a/2) sin 2t)``.

    Half width ``a = size`` [m], from its centre (the crossing), resampled at ``spacing``.
    """
    t = np.linspace(0.0, 2.0 * np.pi, 4096 + 1)
    polyline = size * np.column_stack([np.sin(t), 0.5 * np.sin(2.0 * t)])
    polyline[-1] = polyline[0]
    lap = float(np.sum(np.linalg.norm(np.diff(polyline, axis=0), axis=1)))
    points = _resample_closed(polyline, spacing, laps * lap)
    return ReferencePath('figure_eight', size, spacing, points, polyline, np.zeros((0, 2)))


def helix_points(size: float, pitch: float, ang: np.ndarray) -> np.ndarray:
    """Points (len(ang), 3) of the helix ``(R cos a, R sin a, pitch a / 2 pi)`` [m]."""
    return np.column_stack([size * np.cos(ang), size * np.sin(ang),
                            pitch * ang / (2.0 * np.pi)])


def helix_path(size: float, spacing: float, laps: float, pitch: float) -> ReferencePath:
    """
    Return a helix of radius ``size`` [m] rising ``pitch`` [m] per turn along the local w axis.

    From (size, 0, 0), ``laps`` turns, counter-clockwise seen from +w; ``spacing`` [m] is along the
    3-D curve. Its polyline is open: 2048 segments per turn.
    """
    turn = np.hypot(2.0 * np.pi * size, pitch)          # length of one turn [m]
    n = max(1, int(round(laps * turn / spacing)))
    ang = np.arange(n) * spacing * 2.0 * np.pi / turn
    m = max(2, int(np.ceil(2048 * laps)))
    dense = helix_points(size, pitch, np.linspace(0.0, 2.0 * np.pi * laps, m + 1))
    return ReferencePath('helix', size, spacing, helix_points(size, pitch, ang), dense,
                         np.zeros((0, 3)))


def _flat(path: ReferencePath) -> ReferencePath:
    """Return a planar path (u, v) as local 3-D coordinates (u, v, 0)."""
    def lift(a):
        return np.column_stack([a, np.zeros(len(a))])

    return ReferencePath(path.shape, path.size, path.spacing, lift(path.points),
                         lift(path.polyline), lift(path.vertices))


def rotation_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(3, 3) ``Rz(yaw) Ry(pitch) Rx(roll)``, angles in degrees (exact at multiples of 90)."""
    cr, sr = _cos_sin(roll)
    cp, sp = _cos_sin(pitch)
    cy, sy = _cos_sin(yaw)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def _placed(local: ReferencePath, R: np.ndarray, center: np.ndarray) -> ReferencePath:
    """``local`` (3-D, its own frame) turned by ``R`` and moved to ``center``."""
    def place(a):
        return a @ R.T + center if len(a) else np.zeros((0, 3))

    return ReferencePath(local.shape, local.size, local.spacing, place(local.points),
                         place(local.polyline), place(local.vertices), center.copy(), R)


#: every planar shape, by its ``path`` parameter value: builder(size, spacing, laps).
#: The parameter table's choices, the command lines' ``--path`` and :func:`make_path`
#: read this (with :data:`SPATIAL_PATHS`); a new path is a builder and one entry here.
PLANAR_PATHS: dict[str, Callable[[float, float, float], ReferencePath]] = {
    'circle': circle_path,
    'pentagon': partial(polygon_path, 'pentagon'),
    'square': partial(polygon_path, 'square'),
    'figure_eight': figure_eight_path,
}
#: the 3-D paths (task_space = spatial only)
SPATIAL_PATHS: tuple[str, ...] = ('helix', 'tilted_circle')
#: every path name
PATHS: tuple[str, ...] = (*PLANAR_PATHS, *SPATIAL_PATHS)

#: the path names, in the order ``--path all`` runs them (the paper's three)
SHAPES: tuple[str, ...] = ('circle', 'pentagon', 'square')


def make_path(shape: str, size: float, spacing: float, laps: float = 1.0, *,
              task_space: str = 'planar', center=None, rotation=(0.0, 0.0, 0.0),
              tilt: float = 30.0, pitch: float = 0.02) -> ReferencePath:
    """
    Build a reference path.

    shape: a name of :data:`PATHS`; size: radius, circumradius, side or half width [m];
    spacing: distance between consecutive references [m]; laps: passes (may be
    fractional; the helix's turns). task_space: planar (points (N, 2)) or spatial
    (points (N, 3)); center: (m,) [m] the path's centre (default the home tip);
    rotation: roll, pitch, yaw [deg] of the path plane (spatial); tilt [deg]: the tilted
    circle's turn about its plane's first axis; pitch [m]: the helix's rise per turn.
    """
    if shape not in PATHS:
        raise PathError(f'unknown path {shape!r}: choose one of {", ".join(PATHS)}')
    if not (size > 0 and spacing > 0 and laps > 0):
        raise PathError(f'path needs size, spacing and laps > 0 (got {size}, {spacing}, {laps})')
    spatial = task_space == 'spatial'
    m = 3 if spatial else 2
    c = np.zeros(m) if center is None else np.asarray(center, dtype=float)
    if c.shape != (m,) or not np.all(np.isfinite(c)):
        raise PathError(f'path center must be {m} finite values [m], got {center!r}')
    if not spatial:
        if shape in SPATIAL_PATHS:
            raise PathError(f'{shape} is a 3-D path: it needs task_space = spatial')
        if any(float(a) != 0.0 for a in rotation):
            raise PathError('a planar path lies in the bending plane: path rotation must be 0')
        path = PLANAR_PATHS[shape](size, spacing, laps)
        if not np.any(c != 0.0):
            return path
        return ReferencePath(path.shape, size, spacing, path.points + c, path.polyline + c,
                             path.vertices + c if len(path.vertices) else path.vertices, c)
    R = rotation_rpy(*(float(a) for a in rotation))
    if shape == 'helix':
        if pitch == 0.0:
            raise PathError('a helix needs a nonzero pitch (rise per turn)')
        return _placed(helix_path(size, spacing, laps, float(pitch)), R, c)
    if shape == 'tilted_circle':
        local = _flat(circle_path(size, spacing, laps))
        local = ReferencePath('tilted_circle', size, spacing, local.points, local.polyline,
                              local.vertices)
        return _placed(local, R @ rotation_rpy(float(tilt), 0.0, 0.0), c)
    return _placed(_flat(PLANAR_PATHS[shape](size, spacing, laps)), R, c)


def path_for(cfg: Mapping) -> ReferencePath:
    """Return the reference path a validated config asks for."""
    return make_path(cfg['path'], float(cfg['path_size']), float(cfg['ref_spacing']),
                     float(cfg['laps']), task_space=cfg.get('task_space', 'planar'),
                     center=cfg.get('path_center'),
                     rotation=cfg.get('path_rotation', (0.0, 0.0, 0.0)),
                     tilt=float(cfg.get('path_tilt', 30.0)),
                     pitch=float(cfg.get('helix_pitch', 0.02)))


def tracking_steps(cfg: Mapping, path: ReferencePath) -> int:
    """Tracking steps of a run: one per reference point, or ``max_steps``."""
    return len(path.points) if int(cfg['max_steps']) <= 0 else int(cfg['max_steps'])


def reference_at(path: ReferencePath, track_start: int | None, k: int) -> np.ndarray | None:
    """
    Return the reference for step k, or None while probing (``track_start`` None: not known yet).

    Past the end: the last point.
    """
    if track_start is None:
        return None
    j = k - int(track_start)
    if j < 0:
        return None
    return path.points[min(j, len(path.points) - 1)]
