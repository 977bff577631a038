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
The spatial robot's targets (issue 11), in process.

The mechanics plant with 3 and with 4 tendons, the measured K, 0.05 mm tip noise, on the helix, the
tilted circle and the square at a height.

    python benchmarks/bench_spatial.py                 # the 2 x 3 cases and the planar one
    python benchmarks/bench_spatial.py --seed 3        # another noise realisation
    python benchmarks/bench_spatial.py --only helix --json out.json
    python benchmarks/bench_spatial.py --set backlash=1e-4   # the same cases, a disturbance

Each case is ``config/spatial_<n>tendon.yaml`` (read by ``paramsfile.config_from_yaml``) with
the path's overrides of :data:`PATHS` and ``tip_noise``, run by
``core.loop.run_closed_loop`` and scored by ``core.scoring.score_log`` (the true tip and
tensions). Targets: steady-state mean deviation <= 0.1 mm, no step with a tendon outside
[tau_min, tau_max] (``tension_violations``), no step with a slack tendon. The planar
default on the mechanics plant (the circle, the same noise) is printed beside for
reference (not counted). Exit code 1 if a spatial case misses a target.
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
import yaml

ROOT = Path(__file__).resolve().parents[1]
#: the robots: name -> params file
ROBOTS = {'3 tendons': ROOT / 'config' / 'spatial_3tendon.yaml',
          '4 tendons': ROOT / 'config' / 'spatial_4tendon.yaml'}
#: the paths and their overrides of the file (which has the square, 80 mm wide, 20 mm
#: below the home tip): the helix of radius 80 mm rises from there by 20 mm in one turn,
#: the tilted circle (radius 80 mm) is turned 30 degrees about x, both about that centre
PATHS = {'helix': {'path': 'helix'},
         'tilted_circle': {'path': 'tilted_circle'},
         'square': {}}
TIP_NOISE = 5e-5          # [m]
DEV_MEAN_MAX = 0.1        # [mm]


def planar_reference() -> dict:
    """Return the planar default on the mechanics plant, as test_core_loop runs it."""
    return {'plant': 'mechanics', 'estimate_stiffness': True, 'path': 'circle'}


def measure(cfg) -> dict:
    t0 = time.perf_counter()
    log = run_closed_loop(cfg)
    wall = time.perf_counter() - t0
    s = score_log(log)
    tt = log.tau_true[log.tracking][:, 1:]
    return {'dev_mean': s.deviation.mean, 'dev_p95': s.deviation.p95,
            'dev_max': s.deviation.max, 'viol': s.tension_violations, 'slack': s.slack_steps,
            'held': s.held_steps, 'converged': bool(s.converged),
            'conv_step': s.convergence_step, 'steps': s.steps,
            'tau_min': float(tt.min()) if len(tt) else float('nan'),
            'tau_max': float(tt.max()) if len(tt) else float('nan'),
            'probe_steps': int(log.probe_steps), 'reason': log.reason, 'wall_s': wall}


def meets(r: dict) -> bool:
    return (r['converged'] and r['reason'] == 'path complete'
            and np.isfinite(r['dev_mean']) and r['dev_mean'] <= DEV_MEAN_MAX
            and r['viol'] == 0 and r['slack'] == 0)


def _f(v, nd=3) -> str:
    return '-' if v is None or not np.isfinite(v) else f'{v:.{nd}f}'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().split('\n\n')[0])
    ap.add_argument('--only', help='cases whose robot or path name contains this text')
    ap.add_argument('--seed', type=int, default=0, help='noise seed of every case')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='a parameter for every case (also the planar one), e.g. '
                    'backlash=1e-4; the targets stay the same')
    ap.add_argument('--no-planar', action='store_true', help='leave out the planar case')
    ap.add_argument('--json', help='also write the rows to this file')
    a = ap.parse_args(argv)
    extra = {}
    for item in a.set:
        name, sep, value = item.partition('=')
        if not sep:
            ap.error(f'--set {item}: expected NAME=VALUE')
        extra[name.strip()] = yaml.safe_load(value)
    common = {'tip_noise': TIP_NOISE, 'seed': a.seed, **extra}
    cases = [(robot, path, config_from_yaml(f, {**over, **common}))
             for robot, f in ROBOTS.items() for path, over in PATHS.items()]
    if not a.no_planar:
        cases.append(('planar (ref)', 'circle', validate({**planar_reference(), **common})))
    head = (f'{"robot":<13} {"path":<14} {"dev mean":>8} {"p95":>6} {"max":>6} {"viol":>5} '
            f'{"slack":>5} {"held":>5} {"tau min":>7} {"tau max":>7} {"conv@":>6} '
            f'{"wall s":>6} {"target":>6}')
    print(f'tip noise {TIP_NOISE * 1e3:g} mm, seed {a.seed}'
          + ''.join(f', {k} = {v}' for k, v in extra.items())
          + '; deviation in mm (true tip, steady state), tensions in N (true)')
    print(head)
    print('-' * len(head))
    rows, missed = [], 0
    for robot, path, cfg in cases:
        if a.only and a.only not in robot and a.only not in path:
            continue
        r = measure(cfg)
        ref = robot.startswith('planar')
        ok = meets(r)
        missed += 0 if (ok or ref) else 1
        r.update(robot=robot, path=path, target=('yes' if ok else 'NO') + (' ref' if ref else ''))
        rows.append(r)
        print(f'{robot:<13} {path:<14} {_f(r["dev_mean"]):>8} {_f(r["dev_p95"]):>6} '
              f'{_f(r["dev_max"], 2):>6} {r["viol"]:>5} {r["slack"]:>5} {r["held"]:>5} '
              f'{_f(r["tau_min"]):>7} {_f(r["tau_max"]):>7} {r["conv_step"]:>6} '
              f'{r["wall_s"]:>6.1f} {r["target"]:>6}', flush=True)
    n = sum(1 for r in rows if not r['robot'].startswith('planar'))
    print(f'\n{n - missed} of {n} spatial cases meet the targets (dev mean <= '
          f'{DEV_MEAN_MAX:g} mm, no tension violation, no slack step)')
    if a.json:
        with open(a.json, 'w', encoding='utf-8') as f:
            json.dump(rows, f, indent=1, default=float)
    return 1 if missed else 0


if __name__ == '__main__':
    sys.exit(main())
