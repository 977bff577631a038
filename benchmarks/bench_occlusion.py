#!/usr/bin/env python3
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
The tracker lost (issue #23, item 3).

How far the controller's predicted tip drifts from the true one after 0.5 s and 2 s without a tip,
on the simulated plants (the in-process loop: probe, estimator, controller; the tip hidden from a
tracking step on).

    python3 dev.py exec python benchmarks/bench_occlusion.py [--plants mechanics,mujoco]

Per plant and loss: the drift |x_predicted - x_true| at the end of the loss [mm], its
largest value over the loss, and the mean true deviation from the reference over the
loss and over the same steps of a run that saw every tip [mm]. Target (issue #23): at
most 1 mm after 0.5 s on the MuJoCo plant.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from continuum_control.core.loop import run_closed_loop  # noqa: E402, I100
from continuum_control.core.params import validate  # noqa: E402


def _cfg(plant: str, seed: int):
    values = {'plant': plant, 'path': 'circle', 'seed': seed, 'occlusion_max': 10.0}
    if plant != 'surrogate':
        values['estimate_stiffness'] = True
    return validate(values)


def one(plant: str, seconds: float, seed: int, start_after: int = 300) -> dict:
    cfg = _cfg(plant, seed)
    rate = float(cfg['rate'])
    n = int(round(seconds * rate))
    seen = run_closed_loop(cfg)
    t0 = seen.probe_steps + start_after
    lost = set(range(t0, t0 + n))
    log = run_closed_loop(cfg, occluded=lambda k: k in lost)
    pred = log.meta['x_predicted']
    drift = {k: float(np.linalg.norm(pred[k] - log.x_true[k])) for k in pred}
    last = max(pred) if pred else None
    ks = np.array(sorted(lost))
    dev_lost = float(np.mean(np.linalg.norm(log.x_true[ks] - log.x_d[ks], axis=1)))
    dev_seen = float(np.mean(np.linalg.norm(seen.x_true[ks] - seen.x_d[ks], axis=1)))
    return {'plant': plant, 'seconds': seconds, 'steps': n, 'predicted': len(pred),
            'drift_end': 1e3 * drift[last] if last is not None else float('nan'),
            'drift_max': 1e3 * max(drift.values()) if drift else float('nan'),
            'dev_lost': 1e3 * dev_lost, 'dev_seen': 1e3 * dev_seen}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--plants', default='mechanics,mujoco')
    ap.add_argument('--seconds', default='0.5,2')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--start', type=int, default=300,
                    help='tracking steps before the tip is lost (default 300)')
    args = ap.parse_args(argv)
    t = time.time()
    print('| plant | tip lost [s] | predicted steps | drift at the end [mm] | largest drift '
          '[mm] | mean deviation lost / seen [mm] |')
    print('|---|---|---|---|---|---|')
    for plant in args.plants.split(','):
        for s in (float(v) for v in args.seconds.split(',')):
            r = one(plant, s, args.seed, args.start)
            print(f'| {plant} | {s:g} | {r["predicted"]} of {r["steps"]} | '
                  f'{r["drift_end"]:.3f} | {r["drift_max"]:.3f} | {r["dev_lost"]:.3f} / '
                  f'{r["dev_seen"]:.3f} |', flush=True)
    print(f'({time.time() - t:.0f} s, seed {args.seed}, lost after {args.start} tracking '
          'steps)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
