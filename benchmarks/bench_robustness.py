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
Robustness suite: a grid of disturbances on both plants and all three paths, in process.

    python benchmarks/bench_robustness.py              # the whole grid (a few minutes)
    python benchmarks/bench_robustness.py --only delay --plant mechanics --path circle
    python benchmarks/bench_robustness.py --json out.json
    python benchmarks/bench_robustness.py --seed 3      # another noise realisation

    python benchmarks/bench_robustness.py --only '+' --seeds 0,1,2,3   # issue 21's cases

Each case is the in-process closed loop (``core.loop.run_closed_loop``) with the spec
defaults plus the case's disturbance; the mechanics plant runs with
``estimate_stiffness`` (the paper's diagonal K is its own case). One table row per case:
the verdict of ``core.scoring`` (ok / degraded / failed), true steady-state deviation
mean / max [mm], true tension out-of-bounds steps (a tendon outside [tau_min, tau_max]
in force, as a count and a percentage of tracking steps), the largest true tension [N],
slack steps, held and recovering steps, converged, and whether the case meets the
targets of issue 7 (the "target" column; '-' where the case has none) and of issue 21
(the "t21" column: tension noise alone and combined, gain steps during tracking, the
spatial robots with backlash and tension noise). A gain-step row also shows the steps
the change took to settle (the first step after it from which the deviation stays
below 2 mm for 20 steps) and the mean / max deviation after that. A case whose verdict
names a physical limit (a tension bound or the travel: the path is out of reach) shows
``limit`` in t21 instead of a miss. Figures are measured in this run; nothing is
asserted. Exit status 0; 1 when a run failed or a target is missed with ``--strict``.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
from continuum_control.core.paramsfile import config_from_yaml
from continuum_control.core.paths import SHAPES as PATHS
from continuum_control.core.scoring import (
    convergence_step,
    longest_true_run,
    score_log,
    TENSION_TOL,
)
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: the quasi-static plants of this grid (the MuJoCo robot has its own benchmark,
#: bench_mujoco.py: its probe settles and its defaults differ)
PLANTS = ('surrogate', 'mechanics')

#: (name, overrides, targets) -- targets: dev_mean [mm], oob_pct, held_pct, converged,
#: max_viol_run (steps in a row outside the bounds)
CASES: list[tuple[str, dict, dict]] = [
    ('nominal', {}, {'dev_mean': 0.1}),
    ('tip noise 0.05 mm', {'tip_noise': 5e-5}, {'dev_mean': 0.1}),
    ('tip noise 0.5 mm', {'tip_noise': 5e-4}, {'dev_mean': 0.3}),
    ('delay 1', {'delay_steps': 1}, {'dev_mean': 0.5, 'oob_pct': 1.0, 'held_pct': 2.0}),
    ('delay 2', {'delay_steps': 2}, {'dev_mean': 0.5, 'oob_pct': 1.0, 'held_pct': 2.0}),
    ('delay 3', {'delay_steps': 3}, {'dev_mean': 0.5, 'oob_pct': 1.0, 'held_pct': 2.0}),
    ('backlash 0.1 mm', {'backlash': 1e-4}, {'dev_mean': 0.5, 'converged': True}),
    ('backlash 0.2 mm', {'backlash': 2e-4}, {'dev_mean': 0.5, 'converged': True}),
    ('tension noise 0.02 N', {'tension_noise': 0.02}, {'oob_pct': 1.0}),
    ('tension noise 0.05 N', {'tension_noise': 0.05}, {'oob_pct': 1.0}),
    ('gain x0.5 mid-run', {'gain_step_factor': 0.5, 'gain_step_time': 'mid'}, {'oob_pct': 1.0}),
    ('gain x2 mid-run', {'gain_step_factor': 2.0, 'gain_step_time': 'mid'}, {'oob_pct': 1.0}),
    ('wall', {'wall_enabled': True}, {'no_iter_holds': True}),
    ('paper diagonal K', {'estimate_stiffness': False}, {'max_viol_run': 5}),
]

#: issue 21's targets: strict ones for the load cells at 0.02-0.05 N (no step out of
#: bounds, no slack step, mean deviation <= 0.2 mm), looser at 0.1 N (<= 0.5 % of steps
#: out of bounds, never more than 10 % of tau_max beyond a bound, mean <= 0.5 mm); after a
#: gain step: mean <= 0.1 mm and no excursion above 2 mm once the change settled, no
#: tendon out of bounds after the change step
STRICT = {'oob': 0, 'slack': 0, 'dev_mean': 0.2}
LOOSE = {'oob_pct': 0.5, 'excess_pct': 10.0, 'dev_mean': 0.5}
GAIN = {'post_mean': 0.1, 'post_max': 2.0, 'post_oob': 0}
T21: dict[str, dict] = {
    'tension noise 0.02 N': STRICT,
    'tension noise 0.05 N': STRICT,
    'gain x0.5 mid-run': GAIN,
    'gain x2 mid-run': GAIN,
}
#: issue 21's new planar cases (every name has a '+', for ``--only +``): (name, overrides,
#: targets)
CASES21: list[tuple[str, dict, dict]] = [
    ('+ tension noise 0.1 N', {'tension_noise': 0.1}, LOOSE),
    ('+ tn 0.05 N, delay 1', {'tension_noise': 0.05, 'delay_steps': 1}, STRICT),
    ('+ tn 0.05 N, delay 5', {'tension_noise': 0.05, 'delay_steps': 5}, STRICT),
    ('+ tn 0.05 N, tip 0.5 mm', {'tension_noise': 0.05, 'tip_noise': 5e-4},
     {**STRICT, 'dev_mean': 0.3}),
    ('+ tn 0.05 N, backlash 0.1', {'tension_noise': 0.05, 'backlash': 1e-4}, STRICT),
    ('+ tn 0.02 N, d2, tip 0.2',
     {'tension_noise': 0.02, 'delay_steps': 2, 'tip_noise': 2e-4}, STRICT),
    ('+ tn 0.1 N, d3, tip 0.5',
     {'tension_noise': 0.1, 'delay_steps': 3, 'tip_noise': 5e-4}, LOOSE),
]
#: issue 21's spatial cases: the spatial robots (mechanics plant, measured K) with
#: backlash and tension noise, on the square and the tilted circle of bench_spatial
ROBOTS = {'spatial 3': ROOT / 'config' / 'spatial_3tendon.yaml',
          'spatial 4': ROOT / 'config' / 'spatial_4tendon.yaml'}
SPATIAL21: list[tuple[str, dict, dict]] = [
    ('+ sp backlash 0.1, tn 0.02', {'backlash': 1e-4, 'tension_noise': 0.02}, STRICT),
    ('+ sp backlash 0.1, tn 0.05', {'backlash': 1e-4, 'tension_noise': 0.05}, STRICT),
    ('+ sp backlash 0.2, tn 0.01', {'backlash': 2e-4, 'tension_noise': 0.01}, STRICT),
]
SPATIAL_PATHS = {'square': {}, 'tilted_circle': {'path': 'tilted_circle'}}


def _case_cfg(plant: str, path: str, over: dict) -> dict:
    cfg = {'plant': plant, 'path': path}
    if plant == 'mechanics':
        cfg['estimate_stiffness'] = True
    cfg.update(over)
    if cfg.get('gain_step_time') == 'mid':
        c = validate({k: v for k, v in cfg.items() if k != 'gain_step_time'})
        from continuum_control.core.paths import path_for
        # half way through the tracking phase (the probe adds well under a second)
        cfg['gain_step_time'] = 0.5 * len(path_for(c).points) / float(c['rate'])
    return cfg


def measure(plant: str, path: str, over: dict, config: Path | None = None) -> dict:
    """
    Measure one case: the in-process run scored by ``core.scoring.score_log``.

    The run is scored on the true tip and tensions; the case adds the longest stretch of steps in
    a row outside the tension bounds and, with a gain step, its settling. ``config``: a params
    file under the overrides (the spatial robots; ``plant`` and ``path`` then as the file and
    ``over`` say).
    """
    if config is None:
        cfg = validate(_case_cfg(plant, path, over))
    else:
        cfg = config_from_yaml(config, over)
    t0 = time.perf_counter()
    log = run_closed_loop(cfg)
    wall = time.perf_counter() - t0
    s = score_log(log)
    m = log.tracking
    n_track = int(m.sum())
    tau = log.tau_true[m] if log.tau_true is not None else log.tau[m]
    lo, hi = float(cfg['tau_min']), float(cfg['tau_max'])
    tt = tau[:, 1:]
    out = np.any((tt < lo - TENSION_TOL) | (tt > hi + TENSION_TOL), axis=1)
    row = {
        'plant': str(cfg['plant']), 'path': str(cfg['path']), 'steps': n_track,
        'verdict': s.verdict, 'physical_limit': s.physical_limit,
        'dev_mean': s.deviation.mean, 'dev_max': s.deviation.max,
        'oob': s.tension_violations, 'oob_pct': 100.0 * s.tension_violations / max(n_track, 1),
        'excess_pct': 100.0 * s.tension_excess / hi,
        'tau_max': float(tt.max()) if len(tt) else float('nan'),
        'tau_min': float(tt.min()) if len(tt) else float('nan'),
        'slack': s.slack_steps,
        'max_viol_run': longest_true_run(out),
        'held': s.held_steps, 'held_pct': 100.0 * s.held_steps / max(n_track, 1),
        'recovering': s.recovering_steps,
        'not_solved': int(s.status_counts.get('HELD_NOT_SOLVED', 0)),
        'frozen': s.longest_frozen, 'converged': bool(s.converged) and not s.probe_failed,
        'probe_failed': bool(s.probe_failed), 'reason': log.reason, 'wall_s': wall,
        'probe_steps': int(log.probe_steps), 'delay': log.meta.get('delay'),
        'settle': None, 'post_mean': float('nan'), 'post_max': float('nan'), 'post_oob': None,
    }
    t_step = float(cfg['gain_step_time'])
    if t_step >= 0 and n_track:
        d = log.path.deviation(log.x_true[m] if log.x_true is not None else log.x[m])
        k0 = int(np.searchsorted(log.t[m], t_step - 1e-9))
        if k0 < n_track:
            c = convergence_step(d[k0:])
            row['post_oob'] = int(out[k0 + 1:].sum())
            row['settle'] = c
            if c >= 0:
                after = d[k0 + c + 1:] * 1e3
                row['post_mean'] = float(after.mean()) if len(after) else float('nan')
                row['post_max'] = float(after.max()) if len(after) else float('nan')
    return row


def meets(row: dict, targets: dict) -> str:
    if not targets:
        return '-'
    ok = row['converged'] or 'converged' not in targets and 'max_viol_run' in targets
    ok = ok and not row['probe_failed']
    if 'dev_mean' in targets:
        ok = ok and np.isfinite(row['dev_mean']) and row['dev_mean'] <= targets['dev_mean']
    if 'oob_pct' in targets:
        ok = ok and row['oob_pct'] <= targets['oob_pct']
    if 'held_pct' in targets:
        ok = ok and row['held_pct'] <= targets['held_pct']
    if 'max_viol_run' in targets:
        ok = ok and row['max_viol_run'] <= targets['max_viol_run']
    if targets.get('no_iter_holds'):
        ok = ok and row['not_solved'] == 0
    return 'yes' if ok else 'NO'


def meets21(row: dict, targets: dict | None) -> str:
    """
    Return whether ``row`` meets issue 21's targets: 'yes', 'NO', 'limit' or '-'.

    'limit': missed, and the verdict names a physical limit (the path is out of reach of this
    robot, the target does not apply); '-': no targets.
    """
    if not targets:
        return '-'
    ok = row['converged'] and not row['probe_failed']
    for key, lim in targets.items():
        v = row.get(key)
        if key == 'post_oob':
            ok = ok and v is not None and v <= lim
        elif key.startswith('post_'):
            ok = ok and row['settle'] is not None and row['settle'] >= 0 and \
                np.isfinite(v) and v <= lim
        else:
            ok = ok and v is not None and np.isfinite(v) and v <= lim
    if not ok and row['physical_limit'] and row['verdict'] != 'ok':
        return 'limit'
    return 'yes' if ok else 'NO'


def _fmt(v, nd=3):
    return '-' if v is None or (isinstance(v, float) and not np.isfinite(v)) else f'{v:.{nd}f}'


def _line(r: dict) -> str:
    post = ''
    if r['settle'] is not None:
        post = (f' settle {r["settle"]} post {_fmt(r["post_mean"])}/{_fmt(r["post_max"], 2)}'
                if r['settle'] >= 0 else ' settle never')
    return (f'{r["case"]:<27} {r["plant"]:<10} {r["path"]:<13} {r["seed"]:>4} '
            f'{r["verdict"]:<8} {_fmt(r["dev_mean"]):>8} {_fmt(r["dev_max"], 2):>8} '
            f'{r["oob"]:>4} {r["oob_pct"]:>4.1f}% {_fmt(r["tau_max"], 2):>6} {r["slack"]:>5} '
            f'{r["held"]:>4} {r["recovering"]:>5} {"yes" if r["converged"] else "no":>4} '
            f'{r["target"]:>6} {r["t21"]:>5}{post}')


def cases(a) -> list[tuple[str, str, str, dict, dict, dict | None, Path | None]]:
    """(name, plant, path, overrides, targets, issue-21 targets, params file) of the grid."""
    out = []
    for name, over, targets in CASES + CASES21:
        for plant in PLANTS:
            if name == 'paper diagonal K' and plant == 'surrogate':
                continue  # the surrogate's K is the paper's: nothing to show
            for path in PATHS:
                t21 = T21.get(name, targets if name.startswith('+') else None)
                out.append((name, plant, path, over,
                            {} if name.startswith('+') else targets, t21, None))
    for name, over, targets in SPATIAL21:
        for robot, f in ROBOTS.items():
            for path, p_over in SPATIAL_PATHS.items():
                out.append((f'{name} ({robot[-1]})', 'mechanics', path, {**over, **p_over},
                            {}, targets, f))
    return [c for c in out if (not a.only or a.only in c[0])
            and (not a.plant or c[1] == a.plant) and (not a.path or c[2] == a.path)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().split('\n\n')[0])
    ap.add_argument('--only', help='cases whose name contains this text')
    ap.add_argument('--plant', choices=PLANTS)
    ap.add_argument('--path', choices=PATHS + tuple(SPATIAL_PATHS))
    ap.add_argument('--json', help='also write the rows to this file')
    ap.add_argument('--seed', type=int, default=0, help='noise seed of every case')
    ap.add_argument('--seeds', help='several noise seeds, e.g. 0,1,2,3 (instead of --seed)')
    ap.add_argument('--strict', action='store_true',
                    help='exit 1 on a missed target (t21 NO) or a degraded run too')
    a = ap.parse_args(argv)
    seeds = [int(v) for v in a.seeds.split(',')] if a.seeds else [a.seed]
    rows = []
    head = (f'{"case":<27} {"plant":<10} {"path":<13} {"seed":>4} {"verdict":<8} '
            f'{"dev mean":>8} {"dev max":>8} {"oob":>10} {"tau max":>6} {"slack":>5} '
            f'{"held":>4} {"recov":>5} {"conv":>4} {"target":>6} {"t21":>5}')
    print(head)
    print('-' * len(head))
    t_all = time.perf_counter()
    for name, plant, path, over, targets, t21, f in cases(a):
        for seed in seeds:
            r = measure(plant, path, {**over, 'seed': seed}, f)
            r.update(case=name, seed=seed, target=meets(r, targets), t21=meets21(r, t21))
            rows.append(r)
            print(_line(r), flush=True)
    n_t = sum(1 for r in rows if r['target'] != '-')
    n_ok = sum(1 for r in rows if r['target'] == 'yes')
    n21 = sum(1 for r in rows if r['t21'] != '-')
    ok21 = sum(1 for r in rows if r['t21'] == 'yes')
    lim21 = sum(1 for r in rows if r['t21'] == 'limit')
    print(f'\n{len(rows)} cases in {time.perf_counter() - t_all:.0f} s; '
          f'{n_ok} of {n_t} with a target meet it; issue 21: {ok21} of {n21} meet theirs, '
          f'{lim21} out of reach (a physical limit named)')
    for r in rows:
        if r['t21'] == 'NO':
            print(f'MISSED: {r["case"]}: {r["plant"]} {r["path"]} seed {r["seed"]}')
        if r['verdict'] == 'degraded':
            print(f'DEGRADED: {r["case"]}: {r["plant"]} {r["path"]} seed {r["seed"]}')
        elif r['verdict'] == 'failed':
            print(f'FAILED: {r["case"]}: {r["plant"]} {r["path"]} seed {r["seed"]}')
    if a.json:
        with open(a.json, 'w', encoding='utf-8') as fh:
            json.dump(rows, fh, indent=1, default=float)
    bad = any(r['verdict'] == 'failed' for r in rows if r['target'] != '-' or r['t21'] != '-')
    if a.strict:
        bad = bad or any(r['t21'] == 'NO' or r['target'] == 'NO' or r['verdict'] == 'degraded'
                         for r in rows)
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
