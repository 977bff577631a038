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
The simulated plants as a lab's robot (issue #23, item 6).

``plant: hardware`` sampling a robot behind a position servo, ``/joint_states`` with effort at 200
Hz and a 120 Hz tracker 5 +- 1 ms late in a rotated, shifted frame, at controller rates 50, 100 and
200 Hz.

    python3 dev.py exec python benchmarks/bench_hardware.py [--plants surrogate,mechanics,mujoco]
        [--rates 50,100,200] [--path circle] [--joint-rate 200] [--tracker-rate 120]
        [--latency 0.005] [--jitter 0.001] [--sample-age 0]

The chain runs in one process on a virtual clock (``core.labrobot.SimulatedHardware``:
the ``robot_sim`` node's robot, the plant node's ``HardwarePlant``, the in-process loop's
probe, estimator and controller session), so a row is deterministic and does not depend
on the machine's load; the graph runs the same chain with ``bringup --robot-sim PLANT``.
Per row: the true deviation from the path (steady state, mean / max [mm]), the held
steps, the steps outside the tension bounds, the probe's measured delay [steps] and the
verdict. Target (issue #23): <= 0.5 mm mean at 100 Hz on the MuJoCo plant, 0 steps out of
bounds.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from continuum_control.core.labrobot import LabRobotRates, SimulatedHardware  # noqa: E402
from continuum_control.core.loop import run_closed_loop  # noqa: E402
from continuum_control.core.params import validate  # noqa: E402
from continuum_control.core.plants import PlantFailure  # noqa: E402
from continuum_control.core.scoring import score_log  # noqa: E402

#: the tracker frame of the rows: 90 degrees about z, shifted (any frame: the transform
#: is the configured one; a frame equal to the task frame would hide a mistake in it)
TRACKER = {'tracker_rotation': (0.0, 0.0, 0.7071067811865476, 0.7071067811865476),
           'tracker_translation': (0.1, -0.2, 0.05)}


def one(plant: str, rate: float, path: str, rates: LabRobotRates, seed: int = 0,
        sample_age: float = 0.0) -> dict:
    values = dict(plant='hardware', timing='realtime', rate=rate, path=path, seed=seed,
                  hw_sample_age=sample_age, **TRACKER)
    if plant != 'surrogate':
        values['estimate_stiffness'] = True   # measured K (as bench_mujoco)
    cfg = validate(values)
    t0 = time.perf_counter()
    try:
        log = run_closed_loop(cfg, plant=SimulatedHardware(cfg, plant, rates))
    except PlantFailure as e:
        return {'plant': plant, 'rate': rate, 'failed': f'plant failed: {e}'[:60],
                'seconds': time.perf_counter() - t0}
    s = score_log(log, rate)
    return {'plant': plant, 'rate': rate, 'dev_mean': s.deviation.mean, 'dev_max': s.deviation.max,
            'held': s.held_steps, 'oob': s.tension_violations, 'steps': s.steps,
            'delay': log.meta.get('delay'),
            'failed': '; '.join(s.fail_reasons)[:60] if s.failed else '',
            'seconds': time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--plants', default='surrogate,mechanics,mujoco')
    ap.add_argument('--rates', default='50,100,200')
    ap.add_argument('--path', default='circle')
    ap.add_argument('--joint-rate', type=float, default=200.0)
    ap.add_argument('--tracker-rate', type=float, default=120.0)
    ap.add_argument('--latency', type=float, default=0.005)
    ap.add_argument('--jitter', type=float, default=0.001)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--sample-age', type=float, default=0.0,
                    help='hw_sample_age [s]: tip and tensions both of this long ago')
    a = ap.parse_args(argv)
    rates = LabRobotRates(a.joint_rate, a.tracker_rate, a.latency, a.jitter)
    print(f'robot: joints {rates.joint_rate:g} Hz, tracker {rates.tracker_rate:g} Hz, '
          f'{1e3 * rates.latency:g} +- {1e3 * rates.jitter:g} ms late; path {a.path}; '
          f'hw_sample_age {a.sample_age:g} s')
    head = (f'{"plant":<10} {"rate":>5} {"dev mean":>9} {"dev max":>8} {"held":>5} '
            f'{"oob":>5} {"delay":>5} {"s":>5}  verdict')
    print(head)
    print('-' * len(head))
    for plant in a.plants.split(','):
        for rate in (float(r) for r in a.rates.split(',')):
            r = one(plant, rate, a.path, rates, a.seed, a.sample_age)
            if 'dev_mean' not in r:
                print(f'{plant:<10} {rate:>5g} {"-":>9} {"-":>8} {"-":>5} {"-":>5} {"-":>5} '
                      f'{r["seconds"]:>5.1f}  {r["failed"]}')
                continue
            print(f'{plant:<10} {rate:>5g} {r["dev_mean"]:>9.3f} {r["dev_max"]:>8.2f} '
                  f'{r["held"]:>5d} {r["oob"]:>5d} {r["delay"]!s:>5} {r["seconds"]:>5.1f}  '
                  f'{r["failed"] or "ok"}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
