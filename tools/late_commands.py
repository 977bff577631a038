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
Realtime with every command late: tensions and tracking per lag (issue #22, item 15).

    python3 dev.py exec python tools/late_commands.py [--lags 1,2,3] [--rate 50]

One in-process realtime graph per lag (circle, surrogate plant): a relay holds every
command until the plant has published ``lag`` newer measurements. Prints per lag the
measured tension range, the steps more than 0.05 N outside [tau_min, tau_max], the mean
tracking error of the second half [mm] and the commands the plant took late.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'test'))
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--lags', default='1,2,3', help='ticks late, comma separated')
    ap.add_argument('--rate', type=float, default=50.0, help='control rate [Hz]')
    ap.add_argument('--steps', type=int, default=300, help='tracking steps')
    args = ap.parse_args(argv)
    from faults.gates import late_command_run

    print('| lag [ticks] | tensions [N] | steps outside | mean error [mm] | late commands |')
    print('|---|---|---|---|---|')
    for lag in (int(v) for v in args.lags.split(',')):
        r = late_command_run(lag=lag, rate=args.rate, steps=args.steps)
        print(f'| {lag} | {r["tau_min"]:.2f}-{r["tau_max"]:.2f} | {r["outside"]} of '
              f'{r["steps"]} | {r["error_mm"]:.2f} | {r["late"]} |'
              + ('' if r['done'] else ' (not done)'), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
