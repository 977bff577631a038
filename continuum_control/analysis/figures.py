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
Figures of one run (the paper's figures 2-5 and the loop's internals), PNG and SVG.

Every function takes a :class:`~continuum_control.analysis.runs.Run` or a bare
:class:`~continuum_control.core.loop.RunLog` (in-process or from a bag: the same
fields) and returns a :class:`Plot`: the matplotlib ``Figure`` and ``lines``, label ->
(x, y) arrays exactly as drawn, so a caller (or a test) can check what was plotted. Each
drawn series is a ``Line2D`` with that label (``ax.get_lines()``). Figures are built with
the object API (``matplotlib.figure.Figure``, no pyplot state) and rendered by Agg.

Units for people: positions and errors in mm, increments in mm/step, tensions in N,
times in s, QP solve times in ms. Data stay SI in the RunLog.

- :func:`tip_path`           fig. 2: tracked tip vs the reference, in the task plane (a
  spatial run: in 3-D, with the path deviation over time below);
- :func:`tensions`           fig. 3: tendon tensions and T_bb over time, tau_min/tau_max
  (one line per tendon, named as the configuration's actuators);
- :func:`error_vs_distance`  fig. 4: tracking error e_k and path deviation d_k against
  the distance travelled along the reference (log scale, 2 mm convergence line);
- :func:`backbone_snapshots` fig. 5: 3-D backbone centre lines (``backbone_shape``) at
  several moments. The paper draws the reference "projected at a height of 150 mm";
  here it is drawn where the tip must follow it: in the bending plane (y = 0) around the
  home tip, i.e. at height z = L + x_ax (x = x_lat), L = ``backbone_length`` (a spatial
  run: the 3-D reference at its place, (x, y, L + z));
- :func:`jacobian`           the entries of the J used by the controller over time;
- :func:`solver`             QP solve time and the controller / estimator status codes;
- :func:`commands`           the commanded increments dy with their bounds.

:func:`save_all` writes them all; :data:`FIGURES` lists them by name.

n and m come from the run's configuration (``cfg.actuator_names``, ``cfg.task_names``):
a planar run draws exactly the planar figures; a spatial run (``task_space = spatial``,
tips (x, y, z)) draws its tip path and backbone in 3-D. In ``Plot.lines`` a line of a
3-D axes is ``(x, y, z)``; a line of a 2-D axes ``(x, y)``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, NullFormatter
import numpy as np

from ..core.status import EstimatorCode, StepCode

MM = 1e3
_COLORS = {'insertion': 'tab:green', 'tendon_left': 'tab:blue', 'tendon_right': 'tab:red',
           't_bb': 'black'}
#: the colours of ``tendon_1`` .. (cycled): none the insertion, T_bb or the bounds use
_TENDON_COLORS = ('tab:blue', 'tab:red', 'tab:orange', 'tab:cyan', 'tab:brown', 'tab:pink',
                  'tab:olive', 'tab:gray')


def _color(name: str, i: int) -> str | None:
    """Return the colour of actuator ``i`` named ``name`` (the planar names keep theirs)."""
    if name in _COLORS:
        return _COLORS[name]
    return _TENDON_COLORS[(i - 1) % len(_TENDON_COLORS)] if i >= 1 else None


def _names(log, n: int) -> list[str]:
    """
    Return the actuators' names of the run (``cfg.actuator_names``) for ``n`` columns.

    A column beyond them is named by its index.
    """
    names = tuple(log.cfg.actuator_names)
    return [names[i] if i < len(names) else str(i) for i in range(n)]


def _spatial(log) -> bool:
    return bool(getattr(log.cfg, 'spatial', False))


@dataclass
class Plot:
    """
    One figure: its ``name`` (file stem suffix), the ``Figure`` and the plotted series.

    ``lines`` maps each series' label to its (x, y), in the plotted units.
    """

    name: str
    fig: Figure
    lines: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    caption: str = ''

    def save(self, stem: Path | str, formats: Iterable[str] = ('png', 'svg'),
             dpi: int = 110) -> list[Path]:
        """Write ``<stem>.<fmt>`` for each format; returns the paths."""
        out = []
        for fmt in formats:
            p = Path(f'{stem}.{fmt}')
            p.parent.mkdir(parents=True, exist_ok=True)
            self.fig.savefig(p, format=fmt, dpi=dpi)
            out.append(p)
        return out


#: a plotted value beyond this magnitude (SI units) is no physical value: not drawn (the
#: unit conversions of the figures would overflow it to inf)
DRAW_LIMIT = 1e12


def finite_log(log):
    """
    Return ``log`` with every value that is not finite or beyond :data:`DRAW_LIMIT` set NaN.

    Matplotlib leaves NaN out, while inf or an overflow breaks the axis limits. Also returns how
    many values that was. The log itself is not changed.
    """
    import dataclasses

    if not dataclasses.is_dataclass(log):
        return log, 0
    changes, n = {}, 0
    for f in dataclasses.fields(log):
        v = getattr(log, f.name)
        if isinstance(v, np.ndarray) and v.dtype.kind == 'f' and v.size:
            with np.errstate(invalid='ignore'):
                bad = np.isinf(v) | (np.abs(v) > DRAW_LIMIT)
            if bad.any():
                changes[f.name] = np.where(bad, np.nan, v)
                n += int(bad.sum())
    if not changes:
        return log, 0
    new = dataclasses.replace(log, **changes) if all(
        f.init for f in dataclasses.fields(log) if f.name in changes) else log
    return new, n


_FINITE: dict[int, tuple] = {}


def _log(run):
    log = getattr(run, 'log', run)
    hit = _FINITE.get(id(log))
    if hit is None or hit[0] is not log:
        _FINITE.clear()
        hit = _FINITE[id(log)] = (log, *finite_log(log))
    return hit[1]


def not_drawn(run) -> int:
    """
    Return how many values of a run the figures leave out.

    Those are the values that are not finite, or beyond :data:`DRAW_LIMIT`.
    """
    _log(run)
    return _FINITE[id(getattr(run, 'log', run))][2]


def _title(run, what: str) -> str:
    name = getattr(run, 'name', None)
    log = _log(run)
    shape = getattr(log.path, 'shape', '')
    return f'{what} - {name} ({shape})' if name else f'{what} ({shape})'


def _line(ax, lines: dict, label: str, x: np.ndarray, y: np.ndarray, legend: str = '',
          **kw):
    """
    Plot ``y`` over ``x`` as series ``label`` (its key in ``lines``).

    ``legend``: the text the legend shows, if not the label.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    (ln,) = ax.plot(x, y, label=label, **kw)   # the line's label is the series' name
    if legend:
        ln._cc_legend = legend                 # what the legend says of it
    lines[label] = (x, y)


def _plain_log_ticks(ax) -> None:
    """Make a log y axis read as numbers (0.05, 0.1, 1), not as "6x10^-1"; no minor labels."""
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f'{v:g}'))
    ax.yaxis.set_minor_formatter(NullFormatter())


def _legend_entries(ax) -> tuple[list, list]:
    handles, labels = ax.get_legend_handles_labels()
    return handles, [getattr(h, '_cc_legend', lab) for h, lab in zip(handles, labels)]


def _legend_below(ax, fontsize: int = 8, **kw) -> None:
    """Put the legend under the axes (long entries): never over the data."""
    ax.legend(*_legend_entries(ax), loc='upper center', bbox_to_anchor=(0.5, -0.14),
              borderaxespad=0.0, fontsize=fontsize, frameon=False, **kw)


def _legend_outside(ax, fontsize: int = 8, **kw) -> None:
    """Put the legend to the right of the axes: never over the data."""
    ax.legend(*_legend_entries(ax), loc='upper left', bbox_to_anchor=(1.01, 1.0),
              borderaxespad=0.0, fontsize=fontsize, frameon=False, **kw)


def _tracking(log) -> np.ndarray:
    return np.asarray(log.phase) == 1


def _shade_probe(ax, log, labelled: bool = True) -> None:
    """Shade the probe's time grey (in the legend as the probe when ``labelled``)."""
    probe = np.asarray(log.phase) == 0
    if probe.any():
        t = np.asarray(log.t)
        ax.axvspan(float(t[probe][0]), float(t[probe][-1]), color='0.9', zorder=0,
                   label='probe (J, K measured)' if labelled else '_probe')


# --------------------------------------------------------------------------------------
# paper figures
# --------------------------------------------------------------------------------------

def _fig_ax(ax, figsize: tuple[float, float]):
    """Return a new figure and its axes, or (``ax``'s figure, ``ax``): a panel of a larger one."""
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=figsize, layout='constrained')
    return fig, fig.add_subplot()


def tip_path(run, ax=None) -> Plot:
    """
    Fig. 2: tracked tip (every row, probe included) and the reference path [mm].

    Lines: ``reference`` (the closed polyline), ``tracked tip`` (measured x),
    ``true tip`` (ground truth, when recorded and different from the measurement). A
    spatial run: :func:`tip_path_3d`. ``ax``: draw into it (a panel, no legend of its own).
    """
    log = _log(run)
    if _spatial(log):
        return tip_path_3d(run)
    fig, ax = _fig_ax(ax, (6.0, 6.0))
    panel = len(fig.axes) > 1
    lines: dict = {}
    poly = np.asarray(log.path.polyline)
    _line(ax, lines, 'reference', poly[:, 0] * MM, poly[:, 1] * MM, color='0.4', ls='--',
          lw=1.2)
    x = np.asarray(log.x, dtype=float)
    _line(ax, lines, 'tracked tip', x[:, 0] * MM, x[:, 1] * MM, color='tab:blue', lw=0.9)
    xt = np.asarray(log.x_true, dtype=float)
    if np.isfinite(xt).any() and not np.array_equal(xt, x, equal_nan=True):
        _line(ax, lines, 'true tip', xt[:, 0] * MM, xt[:, 1] * MM, color='tab:orange',
              lw=0.6, alpha=0.8)
    if len(log.path.vertices):
        v = np.asarray(log.path.vertices) * MM
        ax.plot(v[:, 0], v[:, 1], 'k^', ms=5, label='vertices')
    good = np.isfinite(x).all(axis=1)
    if good.any():
        s = x[good][0] * MM
        ax.plot([s[0]], [s[1]], 'o', color='tab:green', ms=6, label='start (home)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x_lat [mm]')
    ax.set_ylabel('x_ax [mm]')
    ax.grid(True, lw=0.3)
    if not panel:
        _legend_below(ax, ncols=3)
    ax.set_title(_title(run, 'Tip path'), fontsize=10)
    return Plot('tip_path', fig, lines, 'tracked vs reference tip path (paper fig. 2)')


def _line3(ax, lines: dict, label: str, p: np.ndarray, **kw) -> None:
    """Draw a 3-D line of the points ``p`` (N, 3), recorded in ``lines`` as (x, y, z)."""
    p = np.asarray(p, dtype=float).reshape(-1, 3)
    ax.plot(p[:, 0], p[:, 1], p[:, 2], label=label, **kw)
    lines[label] = (p[:, 0], p[:, 1], p[:, 2])


def _draw_snapshots(ax, log, bb, n: int) -> list[tuple[str, np.ndarray]]:
    """
    Draw the recorded backbone centre lines ``bb`` (N, P, 3) [m] of ``n`` moments on 3-D axes.

    The moments are chosen by :func:`snapshot_rows` and :func:`shape_rows`; the lines are coloured
    by time, each with its tip, or a note says that none was recorded. Returns
    ``[(label, points (P, 3) [mm])]`` as drawn (label ``backbone t=<t>s``).
    """
    if bb is None or not np.isfinite(bb).any():
        ax.text2D(0.05, 0.92, 'no backbone_shape recorded', transform=ax.transAxes)
        return []
    rows = shape_rows(bb, snapshot_rows(log, n))
    cmap = __import__('matplotlib').colormaps['viridis']
    t = np.asarray(log.t, dtype=float)
    out = []
    for j, r in enumerate(rows):
        p = np.asarray(bb[r], dtype=float) * MM
        c = cmap(j / max(len(rows) - 1, 1))
        label = f'backbone t={t[r]:.2f}s'
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=c, lw=2.0, label=label)
        ax.plot([p[-1, 0]], [p[-1, 1]], [p[-1, 2]], 'o', ms=3, color=c, label='_tip')
        out.append((label, p))
    return out


def _equal_3d(ax, pts: np.ndarray, floor: float = 1.0) -> None:
    """
    Set equal scales on the three axes around the finite points ``pts`` (K, 3) [mm].

    The axes are at least ``floor`` mm wide.
    """
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = 0.5 * (lo + hi), max(0.5 * float(np.max(hi - lo)), 0.5 * floor)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def tip_path_3d(run) -> Plot:
    """
    Fig. 2 of a spatial run.

    The tracked tip (every row) and the reference in 3-D [mm] (task frame: the home tip at the
    origin, z along the straight backbone), and below it the path deviation d_k [mm] (the distance
    to the 3-D reference) over time [s], on a log scale.

    Lines: ``reference``, ``tracked tip``, ``true tip`` (when recorded and different from
    the measurement): (x, y, z) [mm]; ``path deviation``, ``true path deviation`` (when
    the truth differs): (t [s], d [mm]) of the rows with a tip (the probe's too: the
    tracking rows are not shaded).
    """
    # start-up cost: mplot3d only for a 3-D figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401 - registers the 3-D projection

    log = _log(run)
    fig = Figure(figsize=(7.0, 8.0), layout='constrained')
    gs = fig.add_gridspec(2, 1, height_ratios=(3.0, 1.0))
    ax = fig.add_subplot(gs[0], projection='3d')
    ax_d = fig.add_subplot(gs[1])
    lines: dict = {}
    poly = np.asarray(log.path.polyline, dtype=float)
    _line3(ax, lines, 'reference', poly * MM, color='0.4', ls='--', lw=1.2)
    x = np.asarray(log.x, dtype=float)
    _line3(ax, lines, 'tracked tip', x * MM, color='tab:blue', lw=0.9)
    xt = np.asarray(log.x_true, dtype=float)
    truth = np.isfinite(xt).any() and not np.array_equal(xt, x, equal_nan=True)
    if truth:
        _line3(ax, lines, 'true tip', xt * MM, color='tab:orange', lw=0.6, alpha=0.8)
    if len(log.path.vertices):
        v = np.asarray(log.path.vertices) * MM
        ax.plot(v[:, 0], v[:, 1], v[:, 2], 'k^', ms=5, label='_vertices')
    good = np.isfinite(x).all(axis=1)
    if good.any():
        s = x[good][0] * MM
        ax.plot([s[0]], [s[1]], [s[2]], 'o', color='tab:green', ms=6, label='_start')
    _equal_3d(ax, np.vstack([poly, x[good]]) * MM)
    ax.set_xlabel('x [mm]')
    ax.set_ylabel('y [mm]')
    ax.set_zlabel('z [mm]')
    ax.view_init(elev=25, azim=-60)
    ax.legend(loc='upper left', fontsize=8)
    ax.set_title(_title(run, 'Tip path (3-D)'), fontsize=10)
    t = np.asarray(log.t, dtype=float)
    for label, p, kw in (('path deviation', x, {'color': 'tab:blue', 'lw': 0.8}),
                         ('true path deviation', xt, {'color': 'tab:orange', 'lw': 0.6})):
        if label.startswith('true') and not truth:
            continue
        ok = np.isfinite(p).all(axis=1)
        d = np.asarray(log.path.deviation(p[ok])) * MM if ok.any() else np.zeros(0)
        _line(ax_d, lines, label, t[ok], d, **kw)
    _shade_probe(ax_d, log)
    devs = [v[1] for k, v in lines.items() if k.endswith('path deviation')]
    positive = np.concatenate(devs) if devs else np.zeros(0)
    positive = positive[np.isfinite(positive) & (positive > 0)]
    if len(positive):   # log scale: the probe's offset and the sub-mm tracking both show
        ax_d.set_yscale('log')
        ax_d.set_ylim(max(float(positive.min()) * 0.5, 1e-4), float(positive.max()) * 2.0)
        _plain_log_ticks(ax_d)
    ax_d.set_xlabel('time [s]')
    ax_d.set_ylabel('deviation [mm]')
    ax_d.grid(True, which='major', lw=0.3)
    _legend_outside(ax_d)
    return Plot('tip_path', fig, lines,
                'tracked vs reference tip path in 3-D, and the path deviation over time')


def tensions(run, ax=None) -> Plot:
    """
    Fig. 3: tendon tensions tau_l, tau_r and the backbone load T_bb [N] against time [s].

    The bounds tau_min and tau_max are drawn with them; the probe is shaded.

    Lines: ``tendon_left``, ``tendon_right`` (n tendons: ``tendon_1`` .., the configuration's
    names), ``T_bb``, ``tau_min``, ``tau_max``.
    """
    log = _log(run)
    cfg = log.cfg
    fig, ax = _fig_ax(ax, (9.0, 4.0))
    panel = len(fig.axes) > 1
    lines: dict = {}
    t = np.asarray(log.t, dtype=float)
    tau = np.asarray(log.tau, dtype=float)
    for i, name in enumerate(_names(log, tau.shape[1])):
        if i == 0:
            continue
        _line(ax, lines, name, t, tau[:, i], color=_color(name, i), lw=0.9)
    _line(ax, lines, 'T_bb', t, np.asarray(log.t_bb, dtype=float), color='black', lw=1.0,
          ls='-.')
    lo, hi = float(cfg['tau_min']), float(cfg['tau_max'])
    t_ends = np.array([t[0], t[-1]]) if len(t) else np.zeros(2)
    _line(ax, lines, 'tau_min', t_ends, np.array([lo, lo]), color='tab:purple', ls=':',
          lw=1.2)
    _line(ax, lines, 'tau_max', t_ends, np.array([hi, hi]), color='tab:purple', ls='--',
          lw=1.2)
    _shade_probe(ax, log)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('tension [N]')
    ax.grid(True, lw=0.3)
    if not panel:
        _legend_outside(ax)
    ax.set_title(_title(run, 'Tendon tensions and backbone load'), fontsize=10)
    return Plot('tensions', fig, lines, 'tendon tensions and T_bb over time (paper fig. 3)')


def distance_travelled(log) -> np.ndarray:
    """
    Return the (T,) distance [m] travelled along the reference at each tracking row.

    It is the cumulative length of the recorded reference x_d (0 at the first tracking row).
    """
    xd = np.asarray(log.x_d, dtype=float)[_tracking(log)]
    if len(xd) == 0:
        return np.zeros(0)
    step = np.linalg.norm(np.diff(xd, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(np.nan_to_num(step))])


def error_vs_distance(run, ax=None) -> Plot:
    """
    Fig. 4: tracking error e_k and path deviation d_k [mm] against the distance travelled [mm].

    The error is e_k = ||x_k - x_d(k)||; the distance is the one travelled along the reference
    (tracking rows). A linear axis shows the steady state (the approach from home above it is
    clipped, its largest value said), with the score's steady-state means in the legend and the
    convergence step marked. The caption says why e is about one step of the reference: the
    controller answers measurement k with the reference of step k (the one-step lag).

    Lines: ``tracking error``, ``path deviation``, ``2 mm``.
    """
    log = _log(run)
    m = _tracking(log)
    x = np.asarray(log.x, dtype=float)[m]
    xd = np.asarray(log.x_d, dtype=float)[m]
    s = distance_travelled(log) * MM
    e = np.linalg.norm(x - xd, axis=1) * MM
    d = np.asarray(log.path.deviation(x)) * MM if len(x) else np.zeros(0)
    score = getattr(run, 'score', None)
    conv = int(score.convergence_step) if score is not None and score.converged else -1
    fig, ax = _fig_ax(ax, (8.0, 4.6))
    panel = len(fig.axes) > 1
    lines: dict = {}

    def stat(st):
        return f' (steady state: mean {st.mean:.3f}, p95 {st.p95:.3f})' if st else ''

    _line(ax, lines, 'tracking error', s, e, color='tab:blue', lw=0.9,
          legend='tracking error e' + stat(score.error if score else None))
    _line(ax, lines, 'path deviation', s, d, color='tab:orange', lw=0.8, alpha=0.9,
          legend='path deviation d' + stat(score.deviation if score else None))
    if len(s):
        _line(ax, lines, '2 mm', np.array([s[0], s[-1]]), np.array([2.0, 2.0]), color='0.3',
              ls=':', lw=1.0, legend='2 mm (convergence: d below it for 21 steps)')
    if 0 <= conv < len(s):
        ax.axvline(s[conv], color='tab:green', lw=0.8, ls='--',
                   label=f'converged (step {conv})')
    lap = float(getattr(log.path, 'length', 0.0)) * MM
    if lap > 0 and len(s) and s[-1] > lap:
        for j in range(1, int(s[-1] // lap) + 1):
            ax.axvline(j * lap, color='0.8', lw=0.6, zorder=0)
    steady = slice(max(conv, 0), None)
    finite = np.concatenate([e[steady], d[steady]])
    finite = finite[np.isfinite(finite)]
    top = max(2.5, 1.25 * float(np.percentile(finite, 99))) if len(finite) else 2.5
    allv = np.concatenate([e, d])
    allv = allv[np.isfinite(allv)]
    ax.set_ylim(0.0, top)
    if len(allv) and float(allv.max()) > top:
        ax.text(0.45 if panel else 0.99, 0.97,
                f'approach from home off the axis (up to {allv.max():.1f} mm)',
                transform=ax.transAxes, va='top', ha='center' if panel else 'right',
                fontsize=7 if panel else 8, color='0.3')
    ax.set_xlabel('distance along the reference [mm]')
    ax.set_ylabel('error [mm]')
    ax.grid(True, lw=0.3)
    if panel:   # each panel's own numbers: its legend inside, small
        ax.legend(*_legend_entries(ax), loc='upper right', fontsize=6, frameon=True,
                  framealpha=0.85)
    else:
        _legend_below(ax, ncols=2)
    ax.set_title(_title(run, 'Tracking error vs distance'), fontsize=10)
    adv = np.linalg.norm(np.diff(xd, axis=0), axis=1) * MM if len(xd) > 1 else np.zeros(0)
    adv = float(np.nanmedian(adv)) if len(adv) and np.isfinite(adv).any() else float('nan')
    lag = (f'; e is about {adv:.2f} mm, one step of the reference: the controller answers '
           'measurement k with the reference of step k (the one-step lag), while d is the '
           'distance to the path itself') if np.isfinite(adv) else ''
    return Plot('error_vs_distance', fig, lines,
                'tracking error and path deviation vs distance travelled (paper fig. 4)'
                + lag)


def snapshot_rows(log, n: int = 6) -> np.ndarray:
    """Row indices of ``n`` moments: the first probe row, then evenly over tracking."""
    rows = np.flatnonzero(_tracking(log))
    if len(rows) == 0:
        rows = np.arange(len(log))
    if len(rows) == 0:
        return np.zeros(0, dtype=int)
    pick = np.unique(np.rint(np.linspace(0, len(rows) - 1, max(n - 1, 1))).astype(int))
    out = np.concatenate([[0], rows[pick]])
    return np.unique(out)


def shape_rows(bb: np.ndarray, want: np.ndarray) -> list[int]:
    """
    Return, for each row of ``want``, the nearest row with a recorded shape in ``bb`` (N, P, 3).

    On a tie the earlier row is taken; the rows come in order, each once. The plant publishes the
    shape every ``shape_period`` steps only: a recording with a shape on every row draws exactly
    the rows of ``want``.
    """
    have = np.flatnonzero(np.isfinite(np.asarray(bb, dtype=float)).reshape(len(bb), -1)
                          .all(axis=1))
    if not len(have):
        return []
    out: list[int] = []
    for r in np.asarray(want, dtype=int):
        i = int(np.searchsorted(have, r))
        cands = have[max(i - 1, 0):i + 1]
        best = int(cands[np.argmin(np.abs(cands - r))])
        if best not in out:
            out.append(best)
    return out


def backbone_snapshots(run, n: int = 6) -> Plot:
    """
    Fig. 5: backbone centre lines [mm] at ``n`` moments, in 3-D.

    The frame is the base's (x lateral, y out of the bending plane, z along the straight backbone),
    with the base at the origin.

    The reference is drawn as the paper draws it (Fig. 5: "the reference trajectory projected at
    height of 150 mm", its robot's tip height): the planar path (x_lat, x_ax) laid flat at the home
    tip's height, (x_lat, x_ax, L), and the tip's path with it, so the two are compared in one view
    while the backbones stand in the bending plane (y = 0). Each moment of :func:`snapshot_rows`
    draws the recorded shape nearest it (:func:`shape_rows`; the plant publishes one every
    ``shape_period`` steps). Lines: ``backbone t=<t>s`` per snapshot, ``reference``, ``tip`` (x, z)
    [mm]. A spatial run: :func:`backbone_snapshots_3d`.
    """
    # start-up cost: mplot3d only for a 3-D figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401 - registers the 3-D projection

    log = _log(run)
    if _spatial(log):
        return backbone_snapshots_3d(run, n)
    L = float(log.cfg['backbone_length'])
    fig = Figure(figsize=(7.0, 6.5), layout='constrained')
    ax = fig.add_subplot(projection='3d')
    lines: dict = {}
    bb = getattr(log, 'backbone', None)
    poly = np.asarray(log.path.polyline)
    ref = np.column_stack([poly[:, 0], poly[:, 1], np.full(len(poly), L)]) * MM
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], color='0.4', ls='--', lw=1.0,
            label='reference (laid flat at the tip height, as the paper)')
    lines['reference'] = (ref[:, 0], ref[:, 1])
    x = np.asarray(log.x, dtype=float)
    good = np.isfinite(x).all(axis=1)
    tip = np.column_stack([x[good, 0], x[good, 1], np.full(good.sum(), L)]) * MM
    ax.plot(tip[:, 0], tip[:, 1], tip[:, 2], color='tab:blue', lw=0.5, alpha=0.6,
            label='tip path (the same way)')
    lines['tip'] = (tip[:, 0], tip[:, 1])
    for label, p in _draw_snapshots(ax, log, bb, n):
        lines[label] = (p[:, 0], p[:, 2])
    ax.plot([0.0], [0.0], [0.0], 'ks', ms=6, label='_base')
    ax.set_xlabel('x (lateral) [mm]')
    ax.set_ylabel('y [mm] (the path: x_ax)')
    ax.set_zlabel('z (axial) [mm]')
    span = max(float(np.nanmax(np.abs(ref[:, :2]))) if len(ref) else 0.0, 50.0)
    ax.set_ylim(-span, span)
    ax.view_init(elev=22, azim=-60)
    _legend_below(ax, fontsize=7, ncols=2)
    ax.set_title(_title(run, 'Backbone snapshots') +
                 f'\nthe path laid flat at the tip height z = L = {L * MM:.0f} mm',
                 fontsize=9)
    return Plot('backbone', fig, lines, 'backbone snapshots in 3-D (paper fig. 5)')


def backbone_snapshots_3d(run, n: int = 6) -> Plot:
    """
    Fig. 5 of a spatial run.

    The recorded backbone centre lines [mm] (frame base, the base at the origin) at ``n`` moments
    (:func:`snapshot_rows`, :func:`shape_rows`), the 3-D reference and the tip where they are in
    frame base: the task point (x, y, z) at (x, y, L + z), L = ``backbone_length``.

    Lines (x, y, z) [mm]: ``backbone t=<t>s`` per snapshot, ``reference``, ``tip``.
    """
    # start-up cost: mplot3d only for a 3-D figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401 - registers the 3-D projection

    log = _log(run)
    L = float(log.cfg['backbone_length'])
    lift = np.array([0.0, 0.0, L])
    fig = Figure(figsize=(7.0, 6.5), layout='constrained')
    ax = fig.add_subplot(projection='3d')
    lines: dict = {}
    bb = getattr(log, 'backbone', None)
    ref = (np.asarray(log.path.polyline, dtype=float) + lift) * MM
    _line3(ax, lines, 'reference', ref, color='0.4', ls='--', lw=1.0)
    x = np.asarray(log.x, dtype=float)
    good = np.isfinite(x).all(axis=1)
    tip = (x[good] + lift) * MM
    _line3(ax, lines, 'tip', tip, color='tab:blue', lw=0.5, alpha=0.6)
    drawn = [ref, tip, np.zeros((1, 3))]
    for label, p in _draw_snapshots(ax, log, bb, n):
        lines[label] = (p[:, 0], p[:, 1], p[:, 2])
        drawn.append(p)
    ax.plot([0.0], [0.0], [0.0], 'ks', ms=6, label='_base')
    _equal_3d(ax, np.vstack(drawn), floor=50.0)
    ax.set_xlabel('x [mm]')
    ax.set_ylabel('y [mm]')
    ax.set_zlabel('z (axial) [mm]')
    ax.view_init(elev=18, azim=-60)
    ax.legend(loc='upper left', fontsize=7)
    ax.set_title(_title(run, 'Backbone snapshots') +
                 f'\nreference at (x, y, L + z) (L = {L * MM:.0f} mm), '
                 f'{log.cfg.n_tendons} tendons', fontsize=9)
    return Plot('backbone', fig, lines, 'backbone snapshots in 3-D (paper fig. 5)')


# --------------------------------------------------------------------------------------
# internals
# --------------------------------------------------------------------------------------

def jacobian(run) -> Plot:
    """
    Entries of the Jacobian the controller used [m/m] over time [s].

    One panel per task row (x_lat, x_ax; spatial x, y, z), one line per actuator (label ``J[r,c]
    <actuator>``).
    """
    log = _log(run)
    J = np.asarray(log.J, dtype=float)
    t = np.asarray(log.t, dtype=float)
    fig = Figure(figsize=(8.0, 5.0), layout='constrained')
    axes = fig.subplots(J.shape[1] if J.ndim == 3 else 1, 1, sharex=True, squeeze=False)
    lines: dict = {}
    names = _names(log, J.shape[2] if J.ndim == 3 else 0)
    task = tuple(log.cfg.task_names)
    for r in range(J.shape[1]):
        ax = axes[r, 0]
        for c in range(J.shape[2]):
            name = names[c]
            # one legend for all panels (the actuators): the first panel's, beside it
            _line(ax, lines, f'J[{r},{c}] {name}', t, J[:, r, c],
                  legend=name, color=_color(name, c), lw=0.9)
        _shade_probe(ax, log, labelled=r == 0)
        ax.set_ylabel(f'd {task[r] if r < len(task) else r} / dy [m/m]')
        ax.grid(True, lw=0.3)
        if r == 0:
            _legend_outside(ax, fontsize=7)
    axes[-1, 0].set_xlabel('time [s]')
    axes[0, 0].set_title(_title(run, 'Jacobian used by the controller'), fontsize=10)
    return Plot('jacobian', fig, lines, 'Jacobian entries over time')


def _code_axis(ax, enum) -> None:
    ticks = [int(c) for c in enum]
    ax.set_yticks(ticks)
    ax.set_yticklabels([c.name.lower() for c in enum], fontsize=6)


def solver(run) -> Plot:
    """
    QP solve time [ms] and the status codes over time [s].

    The codes are the controller's StepCode and the estimator's EstimatorCode. Lines:
    ``solve time``, ``step code``, ``estimator code``.
    """
    log = _log(run)
    t = np.asarray(log.t, dtype=float)
    fig = Figure(figsize=(8.0, 6.5), layout='constrained')
    a0, a1, a2 = fig.subplots(3, 1, sharex=True, height_ratios=(2, 1.3, 1.3))
    lines: dict = {}
    qt = np.asarray(log.qp_time, dtype=float) * MM
    # one dot per step: rasterised inside the SVG (60 000 vector markers would weigh MBs)
    _line(a0, lines, 'solve time', t, qt, color='tab:blue', lw=0.6, marker='.', ms=1.5,
          ls='none', rasterized=True)
    a0.set_ylabel('QP solve [ms]')
    if np.isfinite(qt).any() and (qt[np.isfinite(qt)] > 0).any():
        a0.set_yscale('log')
        _plain_log_ticks(a0)
    a0.grid(True, which='both', lw=0.3)
    _line(a1, lines, 'step code', t, np.asarray(log.qp_code, dtype=float),
          color='tab:red', lw=0.8, drawstyle='steps-post')
    _code_axis(a1, StepCode)
    a1.set_ylim(-0.5, max(StepCode) + 0.5)
    a1.grid(True, lw=0.3)
    _line(a2, lines, 'estimator code', t, np.asarray(log.est_code, dtype=float),
          color='tab:green', lw=0.8, drawstyle='steps-post')
    _code_axis(a2, EstimatorCode)
    a2.set_ylim(-0.5, max(EstimatorCode) + 0.5)
    a2.grid(True, lw=0.3)
    a2.set_xlabel('time [s]')
    a0.set_title(_title(run, 'QP solve time and status codes'), fontsize=10)
    return Plot('solver', fig, lines, 'QP solve time and status codes')


def commands(run) -> Plot:
    """
    Commanded increments dy [mm/step] per actuator over time [s].

    The bounds dy_min/dy_max are drawn with them (per actuator, dotted). Lines: the actuator names,
    ``dy_max <name>``, ``dy_min <name>``.
    """
    log = _log(run)
    cfg = log.cfg
    t = np.asarray(log.t, dtype=float)
    dy = np.asarray(log.dy, dtype=float) * MM
    n = dy.shape[1]
    fig = Figure(figsize=(8.0, 6.0 if n <= 3 else 1.8 * n), layout='constrained')
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)
    lines: dict = {}
    t_ends = np.array([t[0], t[-1]]) if len(t) else np.zeros(2)
    hi = np.asarray(cfg['dy_max'], dtype=float) * MM
    lo = np.asarray(cfg['dy_min'], dtype=float) * MM
    names = _names(log, n)
    for i in range(n):
        ax = axes[i, 0]
        name = names[i]
        _line(ax, lines, name, t, dy[:, i],
              color=_color(name, i), lw=0.7)
        _line(ax, lines, f'dy_max {name}', t_ends, np.array([hi[i], hi[i]]), color='0.4',
              ls=':', lw=1.0)
        _line(ax, lines, f'dy_min {name}', t_ends, np.array([lo[i], lo[i]]), color='0.4',
              ls=':', lw=1.0)
        _shade_probe(ax, log)
        ax.set_ylabel(f'{name}\n[mm/step]', fontsize=8)
        ax.grid(True, lw=0.3)
    axes[-1, 0].set_xlabel('time [s]')
    axes[0, 0].set_title(_title(run, 'Commanded increments dy'), fontsize=10)
    return Plot('commands', fig, lines, 'commanded actuator increments')


#: the paper's figures drawn as (a), (b), (c) panels of a set of runs (Figs. 2-4)
PANEL_FIGURES = ('tip_path', 'tensions', 'error_vs_distance')


def paper_panels(runs: Sequence) -> list[Plot]:
    """
    Return each paper figure of :data:`PANEL_FIGURES` for planar runs, one panel per run.

    The panels are (a), (b), (c) ... in the order given (the paper's three paths side by side),
    with one legend for the figure. Spatial runs have no panel (the paper's figures are planar).
    Lines: ``(a) <label>`` for each run's series.
    """
    runs = [r for r in runs if not _spatial(_log(r))]
    if len(runs) < 2:
        return []
    out = []
    for name in PANEL_FIGURES:
        n = len(runs)
        if name == 'tip_path':
            fig = Figure(figsize=(4.2 * n, 5.0), layout='constrained')
            axes = list(fig.subplots(1, n, squeeze=False)[0])
        else:
            fig = Figure(figsize=(9.0, 2.9 * n), layout='constrained')
            axes = list(fig.subplots(n, 1, squeeze=False)[:, 0])
        lines: dict = {}
        for i, (run, ax) in enumerate(zip(runs, axes)):
            letter = f'({chr(ord("a") + i)})'
            p = FIGURES[name](run, ax=ax)
            lines.update({f'{letter} {k}': v for k, v in p.lines.items()})
            path = getattr(_log(run).path, 'shape', '')
            ax.set_title('')
            ax.set_title(f'{letter} {path} - {getattr(run, "name", "")}', fontsize=9,
                         loc='left')
            if i < n - 1 and name != 'tip_path':
                ax.set_xlabel('')
        handles, labels = [], []
        for ax in axes:   # every series any panel has (the vertices: polygons only)
            for h, lab in zip(*_legend_entries(ax)):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        if name != 'error_vs_distance':
            fig.legend(handles, labels, loc='outside lower center', ncols=min(6, len(labels)),
                       fontsize=8, frameon=False)
        title = {'tip_path': 'Tip path (paper Fig. 2)',
                 'tensions': 'Tendon tensions and backbone load (paper Fig. 3)',
                 'error_vs_distance': 'Tracking error and path deviation vs distance '
                                      '(paper Fig. 4)'}[name]
        fig.suptitle(title, fontsize=11)
        out.append(Plot(f'panels_{name}', fig, lines, title))
    return out


FIGURES: dict[str, Callable] = {
    'tip_path': tip_path,
    'tensions': tensions,
    'error_vs_distance': error_vs_distance,
    'backbone': backbone_snapshots,
    'jacobian': jacobian,
    'solver': solver,
    'commands': commands,
}
"""Figure name -> function, in the order of the report."""


def make_all(run, names: Iterable[str] | None = None) -> list[Plot]:
    """Every figure (or the named ones) of a run."""
    names = list(FIGURES) if names is None else list(names)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f'unknown figure(s) {", ".join(unknown)}: choose from '
                         f'{", ".join(FIGURES)}')
    return [FIGURES[n](run) for n in names]


def save_all(run, out_dir: str | Path, formats: Iterable[str] = ('png', 'svg'),
             names: Iterable[str] | None = None, dpi: int = 110,
             prefix: str | None = None) -> list[Path]:
    """
    Write every figure of a run as ``<out_dir>/<prefix>_<figure>.<fmt>``.

    ``prefix`` defaults to the run's name. Each figure is released after it is written. Returns the
    files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    prefix = prefix or getattr(run, 'name', None) or 'run'
    written: list[Path] = []
    names = list(FIGURES) if names is None else list(names)
    for name in names:
        plot = FIGURES[name](run)
        written += plot.save(out_dir / f'{_safe(prefix)}_{plot.name}', formats, dpi)
        plot.fig.clear()
        del plot
    return written


def _safe(name: str) -> str:
    return ''.join(c if c.isalnum() or c in '-_.' else '_' for c in str(name))
