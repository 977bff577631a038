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
The MuJoCo robot's targets (issue 19), in process.

The planar pair and the 3- and 4-tendon spatial robots on the ``mujoco`` plant, every path, then
the disturbances.

    python benchmarks/bench_mujoco.py                       # nominal, then every set
    python benchmarks/bench_mujoco.py --sets nominal        # one set
    python benchmarks/bench_mujoco.py --only helix --seeds 0 --json out.json

Each case: the planar defaults (``estimate_stiffness`` on) or ``config/spatial_<n>tendon.yaml``
with ``plant: mujoco`` and the path (the spatial circle, pentagon and square in the
cross-section plane 20 mm below the home tip, as the file has it; the helix and the tilted
circle about that centre), run by ``core.loop.run_closed_loop`` and scored by
``core.scoring.score_log`` on the true tip and tensions. Columns: steady-state mean and
95th percentile of the path deviation [mm], steps with a tendon outside [tau_min,
tau_max] and with a slack tendon, the convergence step, held steps, the probe's length
and the settling it measured, and the in-process rate [steps/s] (plant, probe,
controller, estimator: the whole loop).

Sets (:data:`SETS`): ``nominal`` (targets: mean <= 0.3 mm, p95 <= 1 mm, no step out of
the tension bounds; >= 250 steps/s for the 4-tendon robot), then ``gravity`` (along -z,
the robot standing on its base; sideways, along -x, its 20 g hold a moment of 0.027 N m
at the base, 5.5 N of tension difference at 5 mm: outside [tau_min, tau_max] at home, the
probe stops),
``delay`` (2 steps), ``tension_noise`` (0.01 N), ``wall`` (the default wall, 60 mm to +x:
part of every 80 mm path lies behind it): each with the target mean <= 0.5 mm. A case
without randomness (no noise) is the same at every seed: it runs at the first seed only.
Exit code 1 if a case misses its target.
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
from continuum_control.core.scoring import score_log
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: robot -> (params file or None for the planar defaults, paths)
ROBOTS = {
    'planar': (None, ('circle', 'pentagon', 'square')),
    '3 tendons': (ROOT / 'config' / 'spatial_3tendon.yaml',
                  ('circle', 'pentagon', 'square', 'helix', 'tilted_circle')),
    '4 tendons': (ROOT / 'config' / 'spatial_4tendon.yaml',
                  ('circle', 'pentagon', 'square', 'helix', 'tilted_circle')),
}
#: set -> (overrides, mean deviation target [mm], p95 target [mm] or None)
SETS = {
    'nominal': ({}, 0.3, 1.0),
    'gravity': ({'gravity': True}, 0.5, None),
    'delay': ({'delay_steps': 2}, 0.5, None),
    'tension_noise': ({'tension_noise': 0.01}, 0.5, None),
    'wall': ({'wall_enabled': True}, 0.5, None),
}
RATE_MIN = 250.0          # [steps/s], the 4-tendon robot in process


def case_cfg(robot: str, path: str, over: dict, seed: int):
    f, _ = ROBOTS[robot]
    values = {'plant': 'mujoco', 'path': path, 'seed': seed, **over}
    if f is None:
        return validate({'estimate_stiffness': True, **values})
    return config_from_yaml(f, values)


def measure(cfg) -> dict:
    t0 = time.perf_counter()
    log = run_closed_loop(cfg)
    wall = time.perf_counter() - t0
    s = score_log(log)
    return {'dev_mean': s.deviation.mean, 'dev_p95': s.deviation.p95,
            'dev_max': s.deviation.max, 'viol': s.tension_violations, 'slack': s.slack_steps,
            'held': s.held_steps, 'converged': bool(s.converged),
            'conv_step': s.convergence_step, 'steps': len(log),
            'probe_steps': int(log.probe_steps), 'settle': int(log.meta.get('settle', 0)),
            'reason': log.reason, 'wall_s': wall, 'rate': len(log) / wall}


def meets(r: dict, robot: str, mean_max: float, p95_max: float | None) -> str:
    ok = (r['converged'] and r['reason'] == 'path complete' and np.isfinite(r['dev_mean'])
          and r['dev_mean'] <= mean_max and r['viol'] == 0)
    if p95_max is not None:
        ok = ok and r['dev_p95'] <= p95_max
        if robot == '4 tendons':
            ok = ok and r['rate'] >= RATE_MIN
    return 'yes' if ok else 'NO'


def _f(v, nd=3) -> str:
    return '-' if v is None or not np.isfinite(v) else f'{v:.{nd}f}'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().split('\n\n')[0])
    ap.add_argument('--sets', default=','.join(SETS), help='comma-separated sets to run')
    ap.add_argument('--only', help='cases whose robot or path name contains this text')
    ap.add_argument('--seeds', default='0,1,2,3', help='comma-separated noise seeds')
    ap.add_argument('--json', help='also write the rows to this file')
    a = ap.parse_args(argv)
    seeds = [int(s) for s in a.seeds.split(',') if s.strip()]
    head = (f'{"set":<13} {"robot":<9} {"path":<13} {"seed":>4} {"mean":>6} {"p95":>6} '
            f'{"max":>6} {"oob":>4} {"slack":>5} {"conv@":>5} {"held":>4} {"probe":>5} '
            f'{"settle":>6} {"steps/s":>7} {"target":>6}')
    print('deviation in mm (true tip, steady state); oob: steps with a tendon outside '
          '[tau_min, tau_max] (true)')
    print(head)
    print('-' * len(head))
    rows, missed = [], 0
    for set_name in a.sets.split(','):
        over, mean_max, p95_max = SETS[set_name]
        random = any(float(over.get(k, 0.0)) > 0 for k in ('tension_noise', 'tip_noise'))
        for robot, (_, paths) in ROBOTS.items():
            for path in paths:
                if a.only and a.only not in robot and a.only not in path:
                    continue
                for seed in (seeds if random else seeds[:1]):
                    r = measure(case_cfg(robot, path, over, seed))
                    r.update(set=set_name, robot=robot, path=path, seed=seed,
                             target=meets(r, robot, mean_max, p95_max))
                    missed += r['target'] != 'yes'
                    rows.append(r)
                    print(f'{set_name:<13} {robot:<9} {path:<13} {seed:>4} '
                          f'{_f(r["dev_mean"]):>6} {_f(r["dev_p95"]):>6} '
                          f'{_f(r["dev_max"], 2):>6} {r["viol"]:>4} {r["slack"]:>5} '
                          f'{r["conv_step"]:>5} {r["held"]:>4} {r["probe_steps"]:>5} '
                          f'{r["settle"]:>6} {r["rate"]:>7.0f} {r["target"]:>6}', flush=True)
    print(f'\n{len(rows) - missed} of {len(rows)} cases meet their targets')
    if a.json:
        with open(a.json, 'w', encoding='utf-8') as f:
            json.dump(rows, f, indent=1, default=float)
    return 1 if missed else 0


if __name__ == '__main__':
    sys.exit(main())
