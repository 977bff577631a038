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
``paper_compare``: the paper's three paths with the paper's parameters, beside its claims.

Runs circle, pentagon and square with the defaults of spec section 3 (the paper's
table 1 plus the stated choices) and prints, per path, what the paper reports
(spec section 7) and what this run measured: steady-state error, edge error on the
polygons, tension bounds. By default the runs go through the node graph and are scored
from their bags (``--bags`` scores bags already recorded; ``--in-process`` runs the
closed loop in one process instead, no ROS needed).

    paper_compare                       # graph, lockstep, recorded to bags/
    paper_compare --in-process --plant mechanics --estimate-stiffness
    paper_compare --bags bags/run_circle bags/run_pentagon bags/run_square
    paper_compare --in-process --set tau_max=2.5     # any parameter, as bringup and loop

The paper's figures are of the planar robot (a 2-D tip in the bending plane). A spatial
run (``task_space = spatial``: a bag recorded so, or ``--set task_space=spatial``) is
scored and listed as ``<path> (spatial)``, but its rows say the paper's figures are planar
and compare nothing (verdict ``not compared``).

A run that fails the scoring rule (spec section 7: never converged, held for more than
5 % of its tracking steps, or its probe failed) has the verdict FAILED on every row
whatever its deviation, a ``FAILED: <run>: <reason>`` line on stderr, and the command
exits 1 (also 1 when a run cannot be made or read; 2 for a bad configuration). A degraded
run (converged, but past a verdict limit, docs/METHOD.md section 7) prints
``DEGRADED: <run>: <reason>`` and exits 0, or 1 with ``--strict``.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import math
from pathlib import Path
import subprocess
import sys
import time
from typing import Collection, Mapping

from .runs import load_run
from ..cli import config as cli_config
from ..core.loop import run_closed_loop
from ..core.params import Config, ConfigError
from ..core.paths import SHAPES
from ..core.plants import PLANTS
from ..core.scoring import (
    degraded_lines,
    failure_lines,
    format_table,
    Score,
    score_log,
    verdict_exit,
)


@dataclass(frozen=True)
class Claim:
    """One statement of the paper: path, what, and the range it gives [mm or N]."""

    path: str
    what: str
    low: float
    high: float
    source: str


# spec section 7 (paper section 4.1 / 4.2)
CLAIMS: tuple[Claim, ...] = (
    Claim('circle', 'steady-state deviation', 1.0, 3.0,
          '"steady-state deviations of approximately 1-3 mm"'),
    Claim('pentagon', 'edge deviation', 1.0, 3.0, '"within 1-3 mm of the corresponding segment"'),
    Claim('square', 'edge deviation', 0.3, 0.4,
          '"long straight edges ... approx. 0.3-0.4 mm error"'),
)
SUB_MM = '"sub-millimeter steady-state accuracy"'
TAU_FLOOR = 0.3  # [N] "all tendons satisfy the non-slack constraint tau >= 0.3 N"
#: the paper's set-up (its section 4: simulations of the affine map, eq. 3)
PAPER_SETUP = ('simulation of the affine surrogate map (eq. 3); sensor noise, delay and '
               'disturbances not stated')
#: a lower figure on a set-up that is not at least as hard as the paper's
LOWER = 'lower (easier set-up)'
#: sub-mm in mean and p95, not in every step (the max is 1 mm or more)
SUB_MM_P95 = 'as the paper in mean and p95 (not its max)'


def _disturbances(cfg: Config) -> list[str]:
    """Each sensor noise and disturbance a run had, in words (none: [])."""
    parts = []
    for name, unit, scale in (('tip_noise', 'mm tip noise', 1e3),
                              ('tension_noise', 'N tension noise', 1.0),
                              ('backlash', 'mm backlash', 1e3)):
        if float(cfg[name]) > 0.0:
            parts.append(f'{float(cfg[name]) * scale:g} {unit}')
    if int(cfg['delay_steps']) > 0:
        parts.append(f'{int(cfg["delay_steps"])} steps delay')
    if float(cfg['gain_step_time']) >= 0.0:
        parts.append(f'gains x{float(cfg["gain_step_factor"]):g} at '
                     f'{float(cfg["gain_step_time"]):g} s')
    if cfg['wall_enabled']:
        parts.append('a wall')
    return parts


def setup_of(cfg: Config) -> str:
    """Return the set-up of a run in words: its plant and each disturbance it had."""
    return ', '.join([f'{cfg["plant"]} plant']
                     + (_disturbances(cfg) or ['no noise, no delay, no disturbance']))


def at_least_as_hard(cfg: Config | None) -> bool:
    """
    Return whether a run's set-up is at least as hard as the paper's (:data:`PAPER_SETUP`).

    It is when the plant is not the affine surrogate, or when there is any sensor noise or
    disturbance (:func:`_disturbances`). A noiseless surrogate run is the paper's map without
    whatever made its figures; unknown (None): not claimed.
    """
    return cfg is not None and (cfg['plant'] != 'surrogate' or bool(_disturbances(cfg)))


def _ours(score: Score, what: str) -> tuple[float, float]:
    """(mean, p95) [mm] of the quantity a claim is about."""
    edge = score.edge_deviation or score.deviation
    st = score.deviation if what == 'steady-state deviation' else edge
    return st.mean, st.p95


def _verdict(value: float, low: float, high: float, harder: bool = True) -> str:
    """
    Return the verdict of ``value`` against the paper's range [low, high].

    Below it is 'better' only on a set-up at least as hard as the paper's (``harder``), else
    :data:`LOWER`.
    """
    if not math.isfinite(value):
        return 'not converged'
    if value < low:
        return 'better' if harder else LOWER
    if value <= high:
        return 'as the paper'
    return 'worse'


FAILED = 'FAILED'
NOT_COMPARED = 'not compared'
PLANAR_ONLY = ("the paper's figures are planar (2-D tip in the bending plane): "
               'no comparison for a spatial (3-D) run')


def _judged(s: Score, verdict: str) -> str:
    """Return the verdict of a row, or FAILED when the run fails the scoring rule."""
    return FAILED if s.failed else verdict


def spatial_name(path: str) -> str:
    """Return the label of a spatial run of ``path`` (kept apart from a planar run of it)."""
    return f'{path} (spatial)'


def comparison_rows(scores: Mapping[str, Score], spatial: Collection[str] = (),
                    setups: Mapping[str, Config] | None = None) -> list[tuple[str, ...]]:
    """
    Return the (path, quantity, paper, ours, verdict) rows of the comparison.

    Every row of a failed run (``Score.failed``) has the verdict FAILED. ``spatial``: the names of
    spatial runs in ``scores``: one row each saying the paper's figures are planar (verdict
    :data:`NOT_COMPARED`, FAILED for a failed run), no comparison. ``setups``: each run's
    configuration; a figure below the paper's is 'better' only where :func:`at_least_as_hard` (a
    run without one: :data:`LOWER`). The steady-state error is sub-mm as the paper's when its p95
    is below 1 mm (its max is shown beside).
    """
    spatial = set(spatial)
    setups = setups or {}
    rows = []
    for c in CLAIMS:
        s = scores.get(c.path)
        if s is None or c.path in spatial:
            continue
        mean, p95 = _ours(s, c.what)
        rows.append((c.path, f'{c.what} [mm]', f'{c.low:g}-{c.high:g}',
                     f'mean {mean:.3f}, p95 {p95:.3f}',
                     _judged(s, _verdict(mean, c.low, c.high,
                                         at_least_as_hard(setups.get(c.path))))))
    for path, s in scores.items():
        if path in spatial:
            rows.append((path, "the paper's figures", 'planar (x_lat, x_ax)',
                         'spatial run (x, y, z)', _judged(s, NOT_COMPARED)))
            continue
        sub_mm = s.error.mean < 1.0 and s.error.p95 < 1.0
        verdict = ('worse' if not sub_mm else 'as the paper' if s.error.max < 1.0
                   else SUB_MM_P95)
        rows.append((path, 'steady-state error e [mm]', 'sub-mm (' + SUB_MM + ')',
                     f'mean {s.error.mean:.3f}, p95 {s.error.p95:.3f}, max '
                     f'{s.error.max:.3f}', _judged(s, verdict)))
        tmin = min(s.tension_min)
        rows.append((path, 'lowest tendon tension [N]', f'>= {TAU_FLOOR:g}',
                     f'{tmin:.3f} ({s.tension_violations} steps outside bounds)',
                     _judged(s, 'as the paper' if tmin >= TAU_FLOOR - 1e-4 else 'worse')))
    return rows


def format_comparison(scores: Mapping[str, Score], spatial: Collection[str] = (),
                      setups: Mapping[str, Config] | None = None) -> str:
    """
    Return the set-ups of both sides, then the comparison table (:func:`comparison_rows`).

    With spatial runs, a last line says why they are not compared.
    """
    setups = setups or {}
    rows = [('path', 'quantity', 'paper', 'this run', 'verdict')] + comparison_rows(
        scores, spatial, setups)
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = ['  '.join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, '  '.join('-' * w for w in widths))
    head = [f'set-up, the paper: {PAPER_SETUP}']
    for name in scores:
        head.append(f'set-up, this run ({name}): '
                    + (setup_of(setups[name]) if name in setups else 'not known'))
    if any(r[4] == LOWER for r in rows):
        head.append(f'"{LOWER}": below the paper\'s figure, on a set-up that is not at least '
                    "as hard as the paper's (its noise is not stated): not a claim of better")
    lines = head + [''] + lines
    names = [n for n in scores if n in set(spatial)]
    if names:
        lines.append(f'{", ".join(names)}: {PLANAR_ONLY}')
    return '\n'.join(lines)


def _in_process(cfg: Config) -> tuple[dict[str, Score], set[str], dict[str, Config]]:
    scores, spatial, setups = {}, set(), {}
    for path in SHAPES:
        t0 = time.perf_counter()
        log = run_closed_loop(cfg.with_(path=path))
        name = spatial_name(path) if cfg.spatial else path
        if cfg.spatial:
            spatial.add(name)
        scores[name] = score_log(log, rate=len(log) / (time.perf_counter() - t0))
        setups[name] = log.cfg
    return scores, spatial, setups


def _run_bringup(argv: list[str]) -> int:
    """
    Run ``bringup.main(argv)`` in a process of its own and return its exit status.

    The process has the same interpreter and environment, and this process's terminal: the bringup
    is the top of the package, which nothing imports but its command line. A Ctrl-C reaches the
    bringup too, which stops its graph and exits 130; this waits for it.
    """
    proc = subprocess.Popen([sys.executable, '-m', 'continuum_control.bringup', *argv])
    while True:
        try:
            return proc.wait()
        except KeyboardInterrupt:
            continue


def _graph(a) -> tuple[dict[str, Score], set[str], dict[str, Config]]:
    """Run the three paths through the node graph (bringup) and score the new bags."""
    out = Path(a.out)
    before = set(out.iterdir()) if out.is_dir() else set()
    argv = ['--path', 'all', '--out', str(out)]
    if a.plant:
        argv += ['--plant', a.plant]
    if a.estimate_stiffness:
        argv.append('--estimate-stiffness')
    if a.tip_noise:
        argv += ['--tip-noise', repr(a.tip_noise)]
    if a.config:
        argv += ['--config', a.config]
    for item in a.set:
        argv += ['--set', item]
    code = _run_bringup(argv)
    if code not in (0, 1):
        raise RuntimeError(f'bringup stopped with exit code {code}')
    new = sorted(p for p in set(out.iterdir()) - before if (p / 'metadata.yaml').exists())
    if not new:
        raise RuntimeError(f'bringup recorded no bag under {out}')
    print()
    return _from_bags([str(p) for p in new])


def _from_bags(bags: list[str]) -> tuple[dict[str, Score], set[str], dict[str, Config]]:
    """
    Return the score of each bag, the names of the spatial runs and each run's configuration.

    The scores are keyed by the run's path (a spatial run: :func:`spatial_name`).
    """
    scores, spatial, setups = {}, set(), {}
    for b in bags:
        run = load_run(b)
        name = str(run.cfg['path'])
        if run.cfg.spatial:
            name = spatial_name(name)
            spatial.add(name)
        scores[name] = run.score
        setups[name] = run.cfg
    return scores, spatial, setups


def main(argv=None) -> int:
    ap = cli_config.Parser(prog='paper_compare', description=__doc__.strip().split('\n\n')[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter,
                           epilog=__doc__.strip().split('\n\n', 2)[-1])
    ap.add_argument('--in-process', action='store_true', help='closed loop in one process')
    ap.add_argument('--bags', nargs='+', help='score these recorded runs instead of running')
    ap.add_argument('--plant', choices=tuple(PLANTS), help='simulated plant (surrogate)')
    ap.add_argument('--estimate-stiffness', action='store_true')
    ap.add_argument('--tip-noise', type=cli_config.number(0.0), help='tip noise sigma [m]')
    ap.add_argument('--out', default='bags', help='bag directory (graph runs)')
    ap.add_argument('--strict', action='store_true',
                    help='exit 1 on a degraded run too (not only on a failed one)')
    cli_config.add_arguments(ap)
    a = ap.parse_args(argv)
    over = {}
    if a.plant:
        over['plant'] = a.plant
    if a.estimate_stiffness:
        over['estimate_stiffness'] = True
    if a.tip_noise:
        over['tip_noise'] = a.tip_noise
    try:
        cfg = cli_config.build_config(a, over)  # checked before anything runs
        if not a.bags and not a.in_process:
            cli_config.check_out_dir(a.out)
    except ConfigError as e:
        print(cli_config.error_line('paper_compare', e), file=sys.stderr)
        return 2
    try:
        if a.bags:
            scores, spatial, setups = _from_bags(a.bags)
        elif a.in_process:
            scores, spatial, setups = _in_process(cfg)
        else:
            scores, spatial, setups = _graph(a)
    except Exception as e:  # noqa: BLE001 - one clear line for the user
        print(f'paper_compare: {e}', file=sys.stderr)
        return 1
    print(format_table(scores))
    print()
    print(format_comparison(scores, spatial, setups))
    sys.stdout.flush()
    for line in failure_lines(scores) + degraded_lines(scores):
        print(line, file=sys.stderr)
    return verdict_exit(scores, a.strict)


if __name__ == '__main__':
    sys.exit(main())
