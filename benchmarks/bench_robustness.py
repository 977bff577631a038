"""Robustness suite: a grid of disturbances on both plants and all three paths, in process.

    python benchmarks/bench_robustness.py              # the whole grid (a few minutes)
    python benchmarks/bench_robustness.py --only delay --plant mechanics --path circle
    python benchmarks/bench_robustness.py --json out.json
    python benchmarks/bench_robustness.py --seed 3      # another noise realisation

Each case is the in-process closed loop (``core.loop.run_closed_loop``) with the spec
defaults plus the case's disturbance; the mechanics plant runs with
``estimate_stiffness`` (the paper's diagonal K is its own case). One table row per case:
true steady-state deviation mean / max [mm], true tension out-of-bounds steps (a tendon
outside [tau_min, tau_max] in force, as a count and a percentage of tracking steps),
held and recovering steps, the longest frozen stretch, converged, and whether the case
meets the targets of issue 7 (the "target" column; '-' where the case has none).
Figures are measured in this run; nothing is asserted.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
from continuum_control.core.paths import SHAPES as PATHS
from continuum_control.core.plants import PLANTS
from continuum_control.core.scoring import TENSION_TOL, longest_true_run, score_log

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


def measure(plant: str, path: str, over: dict) -> dict:
    """One case: the in-process run scored by ``core.scoring.score_log`` (true tip and
    tensions), plus the longest stretch of steps in a row outside the tension bounds."""
    cfg = validate(_case_cfg(plant, path, over))
    t0 = time.perf_counter()
    log = run_closed_loop(cfg)
    wall = time.perf_counter() - t0
    s = score_log(log)
    m = log.tracking
    n_track = int(m.sum())
    tau = log.tau_true[m] if log.tau_true is not None else log.tau[m]
    lo, hi = float(cfg['tau_min']), float(cfg['tau_max'])
    out = np.any((tau[:, 1:] < lo - TENSION_TOL) | (tau[:, 1:] > hi + TENSION_TOL), axis=1)
    return {
        'plant': plant, 'path': path, 'steps': n_track,
        'dev_mean': s.deviation.mean, 'dev_max': s.deviation.max,
        'oob': s.tension_violations, 'oob_pct': 100.0 * s.tension_violations / max(n_track, 1),
        'max_viol_run': longest_true_run(out),
        'held': s.held_steps, 'held_pct': 100.0 * s.held_steps / max(n_track, 1),
        'recovering': s.recovering_steps,
        'not_solved': int(s.status_counts.get('HELD_NOT_SOLVED', 0)),
        'frozen': s.longest_frozen, 'converged': bool(s.converged) and not s.probe_failed,
        'probe_failed': bool(s.probe_failed), 'reason': log.reason, 'wall_s': wall,
        'probe_steps': int(log.probe_steps), 'delay': log.meta.get('delay'),
    }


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


def _fmt(v, nd=3):
    return '-' if v is None or (isinstance(v, float) and not np.isfinite(v)) else f'{v:.{nd}f}'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--only', help='cases whose name contains this text')
    ap.add_argument('--plant', choices=PLANTS)
    ap.add_argument('--path', choices=PATHS)
    ap.add_argument('--json', help='also write the rows to this file')
    ap.add_argument('--seed', type=int, default=0, help='noise seed of every case')
    a = ap.parse_args(argv)
    rows = []
    head = (f'{"case":<22} {"plant":<10} {"path":<9} {"dev mean":>8} {"dev max":>8} '
            f'{"oob":>9} {"held":>9} {"recov":>5} {"frozen":>6} {"conv":>4} {"target":>6}')
    print(head)
    print('-' * len(head))
    t_all = time.perf_counter()
    for name, over, targets in CASES:
        if a.only and a.only not in name:
            continue
        for plant in PLANTS:
            if a.plant and plant != a.plant:
                continue
            if name == 'paper diagonal K' and plant == 'surrogate':
                continue  # the surrogate's K is the paper's: nothing to show
            for path in PATHS:
                if a.path and path != a.path:
                    continue
                r = measure(plant, path, {**over, 'seed': a.seed})
                r['case'] = name
                r['target'] = meets(r, targets)
                rows.append(r)
                print(f'{name:<22} {plant:<10} {path:<9} {_fmt(r["dev_mean"]):>8} '
                      f'{_fmt(r["dev_max"], 2):>8} {r["oob"]:>4} {r["oob_pct"]:>3.0f}% '
                      f'{r["held"]:>4} {r["held_pct"]:>3.0f}% {r["recovering"]:>5} '
                      f'{r["frozen"]:>6} {"yes" if r["converged"] else "no":>4} '
                      f'{r["target"]:>6}', flush=True)
    n_t = sum(1 for r in rows if r['target'] != '-')
    n_ok = sum(1 for r in rows if r['target'] == 'yes')
    print(f'\n{len(rows)} cases in {time.perf_counter() - t_all:.0f} s; '
          f'{n_ok} of {n_t} with a target meet it')
    if a.json:
        with open(a.json, 'w', encoding='utf-8') as f:
            json.dump(rows, f, indent=1, default=float)
    return 0


if __name__ == '__main__':
    sys.exit(main())
