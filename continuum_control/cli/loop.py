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
``loop``: the closed loop in one process, on one path or all three; prints the scores.

The quick way to see the method work (no ROS needed). The node graph (``bringup``) is
the main job and runs the same sequence of steps over DDS.

    loop                                  # surrogate plant, all three paths
    loop --plant mechanics --estimate-stiffness --tip-noise 5e-5
    loop --path square --set lambda_t=0.05 --set s_max=0.0005

Exit status: 0; 1 when a run failed (never converged, held for more than 5 % of its
tracking steps, its probe failed, a tendon slack or a tension far beyond a bound, a
verdict limit exceeded ten times over: one ``FAILED: <run>: <reason>`` line each, on
stderr); a degraded run (converged, but its steady-state deviation or its tension
violations pass a limit, docs/METHOD.md section 7) prints ``DEGRADED: <run>: <reason>``
and exits 0, or 1 with ``--strict``; 2 for a bad configuration.
"""
from __future__ import annotations

import argparse
import sys
import time

from . import config as cli_config
from ..core.loop import run_closed_loop
from ..core.params import ConfigError
from ..core.paths import PATHS, SHAPES
from ..core.plants import PLANTS
from ..core.scoring import degraded_lines, failure_lines, format_table, score_log, verdict_exit


def build_parser(prog='loop'):
    ap = cli_config.Parser(prog=prog, description=__doc__.strip().split('\n\n')[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter,
                           epilog=__doc__.strip().split('\n\n', 2)[-1])
    ap.add_argument('--plant', choices=tuple(PLANTS), help='simulated plant')
    ap.add_argument('--path', choices=PATHS + ('all',), default='all',
                    help='reference path (helix and tilted_circle need a spatial --config); '
                         "all = the paper's circle, pentagon and square (default)")
    ap.add_argument('--estimate-stiffness', action='store_true', help='measure K as well as J')
    ap.add_argument('--tip-noise', type=cli_config.number(0.0), help='tip noise sigma [m]')
    cli_config.add_arguments(ap)
    ap.add_argument('--quiet', action='store_true', help='no progress line')
    ap.add_argument('--strict', action='store_true',
                    help='exit 1 on a degraded run too (not only on a failed one)')
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    over = {}
    if a.plant:
        over['plant'] = a.plant
    if a.estimate_stiffness:
        over['estimate_stiffness'] = True
    if a.tip_noise is not None:
        over['tip_noise'] = a.tip_noise
    paths = SHAPES if a.path == 'all' else (a.path,)
    try:
        cfg = cli_config.build_config(a, over)
        # every path's configuration checked before the first runs (a 3-D path needs a
        # spatial configuration)
        configs = {name: cfg.with_(path=name) for name in paths}
    except (ConfigError, OSError) as e:
        print(cli_config.error_line('loop', e), file=sys.stderr)
        return 2
    scores = {}
    for name, c in configs.items():
        t0 = time.perf_counter()

        def progress(k, n, name=name, t0=t0):
            if not a.quiet and (k % 100 == 0 or k == n):
                rate = k / max(time.perf_counter() - t0, 1e-9)
                print(f'\r{name}: step {k}/{n} ({rate:.0f} steps/s)', end='', file=sys.stderr,
                      flush=True)
        log = run_closed_loop(c, progress=progress)
        dt = time.perf_counter() - t0
        if not a.quiet:
            print(file=sys.stderr)
        if log.reason != 'path complete':
            print(f'{name}: {log.reason}', file=sys.stderr)
        scores[name] = score_log(log, rate=len(log) / dt)
    kind = 'measured' if cfg['estimate_stiffness'] else 'fixed (paper)'
    print(f'plant {cfg["plant"]}, K {kind}, '
          f'tip noise {cfg["tip_noise"] * 1e3:g} mm')
    print(format_table(scores))
    for line in failure_lines(scores) + degraded_lines(scores):
        print(line, file=sys.stderr)
    return verdict_exit(scores, a.strict)


if __name__ == '__main__':
    sys.exit(main())
