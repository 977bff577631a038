"""Reference paths of the paper (table 2): circle, regular pentagon, square.

All lie in the task plane ``[x_lat, x_ax]`` [m], centred on the home tip, run
counter-clockwise and are resampled at a constant spacing along the path, one point per
tracking step. The closed polyline is what the path deviation is measured against.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable, Mapping

import numpy as np


class PathError(ValueError):
    """A path that cannot be built (unknown shape, bad size or spacing)."""


@dataclass(frozen=True)
class ReferencePath:
    """A reference path.

    points:   (N, 2) reference tip per tracking step [m]
    polyline: (M, 2) closed outline, first point repeated at the end [m]
    vertices: (V, 2) corners (empty for the circle) [m]
    """

    shape: str
    size: float
    spacing: float
    points: np.ndarray
    polyline: np.ndarray
    vertices: np.ndarray

    @property
    def length(self) -> float:
        """One lap [m]."""
        return float(np.sum(np.linalg.norm(np.diff(self.polyline, axis=0), axis=1)))

    def deviation(self, x: np.ndarray) -> np.ndarray:
        """Distance [m] from each point of ``x`` (N, 2) to the path (exact for the circle)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if self.shape == 'circle':
            return np.abs(np.linalg.norm(x, axis=1) - self.size)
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
    """Distance [m] from each point of ``x`` (N, 2) to a polyline (M, 2)."""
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
    """A circle of radius ``size`` [m] from (size, 0), counter-clockwise."""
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
    """A polygon of :func:`polygon_vertices`, resampled along its edges."""
    vertices = polygon_vertices(shape, size)
    polyline = np.vstack([vertices, vertices[:1]])
    lap = float(np.sum(np.linalg.norm(np.diff(polyline, axis=0), axis=1)))
    points = _resample_closed(polyline, spacing, laps * lap)
    return ReferencePath(shape, size, spacing, points, polyline, vertices)


#: every reference path, by its ``path`` parameter value: builder(size, spacing, laps).
#: The parameter table's choices, the command lines' ``--path`` and :func:`make_path`
#: read this; a new path is a builder and one entry here.
PATHS: dict[str, Callable[[float, float, float], ReferencePath]] = {
    'circle': circle_path,
    'pentagon': partial(polygon_path, 'pentagon'),
    'square': partial(polygon_path, 'square'),
}

#: the path names, in the order ``--path all`` runs them
SHAPES: tuple[str, ...] = tuple(PATHS)


def make_path(shape: str, size: float, spacing: float, laps: float = 1.0) -> ReferencePath:
    """Build a reference path.

    shape: a name of :data:`PATHS` (circle | pentagon | square); size: radius, circumradius
    or side [m]; spacing: distance between consecutive references [m]; laps: passes (may be
    fractional).
    """
    if shape not in PATHS:
        raise PathError(f'unknown path {shape!r}: choose one of {", ".join(PATHS)}')
    if not (size > 0 and spacing > 0 and laps > 0):
        raise PathError(f'path needs size, spacing and laps > 0 (got {size}, {spacing}, {laps})')
    return PATHS[shape](size, spacing, laps)


def path_for(cfg: Mapping) -> ReferencePath:
    """The reference path a validated config asks for."""
    return make_path(cfg['path'], float(cfg['path_size']), float(cfg['ref_spacing']),
                     float(cfg['laps']))
