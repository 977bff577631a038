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
The bringup's command line.

Its options, and :func:`main`, which runs every path one after the other (the next run's processes
started while the previous one stops), prints the score table and returns the exit code.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys
import time
from typing import Sequence

from continuum_control import quiet
from continuum_control.bringup.config import build_configs, normalise_namespace, unique_run_name
from continuum_control.bringup.observer import Observer
from continuum_control.bringup.processes import BringupError, prepare_run, PreparedRun
from continuum_control.bringup.supervision import (
    DEFAULT_MAX_RESTARTS,
    MIN_STALL,
    observer_error,
    Progress,
    run_one,
    RunResult,
)
from continuum_control.cli import config as cli_config
from continuum_control.core.params import Config, ConfigError
from continuum_control.core.paths import PATHS
from continuum_control.core.plant_rules import PLANT_NAMES
from continuum_control.core.plants import PLANTS

EXIT_OK, EXIT_FAILED, EXIT_CONFIG, EXIT_INTERRUPTED = 0, 1, 2, 130

#: wall time [s] the bringup looks for another graph in its namespace before starting
IN_USE_WAIT = 2.0


class Interrupted(BaseException):
    """Ctrl-C or SIGTERM: stop the graph, keep the bag, exit 130."""


EPILOG = """\
examples:
  ros2 run continuum_control bringup                   the three paths, lockstep, surrogate
  ros2 run continuum_control bringup --path circle --plant mechanics --estimate-stiffness
  ros2 run continuum_control bringup --path square --max-steps 300 --tip-noise 0.0002
  ros2 run continuum_control bringup --timing realtime --rate 250 --path pentagon
  ros2 run continuum_control bringup --set tau_max=2.5 --set lambda_t=0.05
  (pip / venv checkout: python3 dev.py run runs the three paths; any of the above
   works as python -m continuum_control.bringup OPTIONS)

what you get, per run, in --out (default bags/):
  <run>/                  one directory per run:
  <run>/metadata.yaml, <run>/<run>_0.mcap
                          the rosbag2 (MCAP) of every topic, readable with rosbags or ros2 bag
  <run>/params.yaml       the parameters every node started with (ros2 run ... --params-file)
  <run>/logs/             one log per node
and, at the end, the score table of every run, computed from the bags.

parameters: every tunable is in continuum_control/core/params.py (units SI: m, N, s; the
per-step ones are per control step). Look at config/defaults.yaml for names and defaults.
"""


def make_parser() -> argparse.ArgumentParser:
    num = cli_config.number
    p = cli_config.Parser(
        prog='bringup',
        description='Run the continuum robot control graph (plant, trajectory, Jacobian '
                    'estimator, controller, recorder), each node its own process, on one or '
                    'all reference paths; record each run to a bag and score it.',
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group('what to run')
    g.add_argument('--plant', choices=PLANT_NAMES,
                   help="simulated robot: surrogate (the paper's linear model) or mechanics "
                        '(tendon-driven rod); default from the config (surrogate)')
    g.add_argument('--path', choices=(*PATHS, 'all'), default='all',
                   help='reference path (helix and tilted_circle need a spatial --config); '
                        "all = the paper's circle, pentagon and square one after the other "
                        '(default)')
    g.add_argument('--timing', choices=('lockstep', 'realtime'),
                   help='lockstep: one plant step per command, deterministic (default); '
                        'realtime: the plant steps at --rate whatever the controller does')
    g.add_argument('--rate', type=num(0.0, low_open=True), metavar='HZ',
                   help='control step rate [Hz] (100)')
    length = g.add_mutually_exclusive_group()
    length.add_argument('--duration', type=num(0.0, 1e6, low_open=True),
                        metavar='S',
                        help='tracking time [s of simulated time] (default: one lap)')
    length.add_argument('--max-steps', type=num(0, integer=True), metavar='N',
                        help='tracking steps (default: one lap)')
    g.add_argument('--estimate-stiffness', action='store_true',
                   help='measure the tension stiffness K too (needed on the mechanics plant)')
    d = p.add_argument_group('disturbances (all off by default)')
    d.add_argument('--tip-noise', type=num(0.0), metavar='M', help='tip noise sigma [m]')
    d.add_argument('--tension-noise', type=num(0.0), metavar='N', help='tension noise sigma [N]')
    d.add_argument('--delay', type=num(0, integer=True), metavar='STEPS',
                   help='measurement delay [steps]')
    d.add_argument('--backlash', type=num(0.0), metavar='M', help='tendon backlash [m]')
    d.add_argument('--wall', action='store_true',
                   help='a wall the tip cannot cross (where: --set wall_point=[x,z], '
                        'wall_normal=[x,z])')
    d.add_argument('--gain-step', nargs=2, type=num(), metavar=('TIME', 'FACTOR'),
                   help='at TIME [s] multiply the plant gains by FACTOR')
    c = p.add_argument_group('configuration and output')
    cli_config.add_arguments(c, config_help='params file (node: ros__parameters: ...); '
                                            "default the package's config/defaults.yaml")
    c.add_argument('--out', default='bags', metavar='DIR',
                   help='directory of the bags, params files and logs (default bags)')
    c.add_argument('--no-record', action='store_true',
                   help='do not start the recorder (no bag, so no score)')
    c.add_argument('--strict', action='store_true',
                   help='exit 1 on a degraded run too (converged, but past a verdict limit; '
                        'it always prints DEGRADED: <run>: <reason>)')
    c.add_argument('--timeout', type=num(0.0, 1e6, low_open=True),
                   metavar='S',
                   help='wall-clock limit per run [s] (default: from the step count)')
    c.add_argument('--start-timeout', type=num(0.0, 3600.0, low_open=True),
                   default=60.0, metavar='S',
                   help='wall-clock limit for each node to come up [s] (default 60)')
    c.add_argument('--stall', type=num(0.0, 3600.0, low_open=True), default=30.0, metavar='S',
                   help='stop a run when the controller says nothing for this long [s] '
                        f'(default 30; at least {MIN_STALL:g}: its run state comes about once '
                        'a second while the graph steps)')
    c.add_argument('--max-restarts', type=int, default=DEFAULT_MAX_RESTARTS, metavar='N',
                   help='start a node that dies mid-run again, at most N times per node and '
                        f'run (0: never; the run then fails) (default {DEFAULT_MAX_RESTARTS})')
    c.add_argument('--robot-sim', nargs='?', const='surrogate', default=None,
                   choices=tuple(PLANTS), metavar='PLANT',
                   help='plant = hardware without a robot: also start robot_sim (a simulated '
                        'robot behind the hardware topics, PLANT behind its servo, default '
                        "surrogate) in the root namespace, with the plant's parameters")
    c.add_argument('--enable', action='store_true',
                   help="call the controller's ~/enable once the graph is up (a run with "
                        'require_enable, a real robot: it moves only after that call)')
    c.add_argument('--namespace', default='', metavar='NS',
                   help='run the graph in this ROS namespace (two runs at once on one domain '
                        'need two namespaces; the bringup refuses to start where another '
                        'graph already uses the names; default the root)')
    c.add_argument('--launcher', choices=('auto', 'ros2', 'exe', 'module'), default='auto',
                   help='how to start nodes: auto = ros2 run if ros2 is on the PATH, else the '
                        'installed executable, else python -m (default auto)')
    return p


def _on_signal(signum, frame):
    raise Interrupted(signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (0 ok, 1 a run failed, 2 config, 130 Ctrl-C)."""
    args = make_parser().parse_args(argv)
    try:
        configs, notes = build_configs(args)
        out = cli_config.check_out_dir(args.out)
    except ConfigError as e:
        print(cli_config.error_line('bringup', e), file=sys.stderr)
        return EXIT_CONFIG
    try:
        namespace = normalise_namespace(args.namespace)
    except ValueError as e:
        print(f'bringup: --namespace: {e}', file=sys.stderr)
        return EXIT_CONFIG
    for n in notes:
        print(f'[bringup] {n}')
    env = dict(os.environ)
    env.setdefault('PYTHONUNBUFFERED', '1')
    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    results: list[RunResult] = []
    observer = None
    code = EXIT_OK
    stamp = time.strftime('%Y%m%d-%H%M%S')
    pending: list[PreparedRun] = []   # the next run's processes, held (at most one)

    def prepare(cfg: Config) -> PreparedRun:
        """Return the run of ``cfg``: its processes started held (they import meanwhile)."""
        name = unique_run_name(out, f'{stamp}_{cfg["plant"]}_{cfg["timing"]}_{cfg["path"]}')
        return prepare_run(cfg, out, name, record=not args.no_record, launcher=args.launcher,
                           env=env, namespace=namespace, hold=True)

    try:
        # (the first run's processes start after the look: started during it, their
        # imports would load the machine of the graph that may be running there)
        observer = Observer(namespace)
        busy = observer.graph_in_use(IN_USE_WAIT)
        if busy:
            print(f'bringup: {busy}', file=sys.stderr, flush=True)
            return EXIT_CONFIG
        progress = Progress()
        for i, cfg in enumerate(configs):
            if observer is None:
                observer = Observer(namespace)
            prep = pending.pop() if pending else prepare(cfg)
            name = prep.name

            def before_stop(i: int = i) -> None:
                # the run is over: the next one's processes start (held) while this one
                # stops and is scored
                if i + 1 < len(configs) and not pending:
                    pending.append(prepare(configs[i + 1]))
            print(f'[bringup] run {name}: {cfg["path"]} on the {cfg["plant"]} plant, '
                  f'{cfg["timing"]} at {cfg["rate"]:g} Hz'
                  + (f', bag {out / name}' if not args.no_record else ', not recorded'),
                  flush=True)
            try:
                res = run_one(cfg, observer, out, name, record=not args.no_record,
                              launcher=args.launcher, timeout=args.timeout,
                              start_timeout=args.start_timeout, stall=args.stall,
                              progress=progress, env=env,
                              max_restarts=max(0, args.max_restarts), namespace=namespace,
                              prepared=prep, before_stop=before_stop,
                              enable=bool(getattr(args, 'enable', False)),
                              robot_sim=getattr(args, 'robot_sim', None))
            except BringupError as e:
                res = RunResult(name, cfg['path'], None, False, str(e), 0, 0, 0.0)
            results.append(res)
            state = 'done' if res.ok else 'FAILED'
            print(f'[bringup] {res.path}: {state} ({res.reason.splitlines()[0]}) after '
                  f'{res.steps}/{res.total} steps, {res.wall:.1f} s', flush=True)
            if not res.ok:
                print(res.reason, file=sys.stderr)
                code = EXIT_FAILED
            if res.observer_failed:
                print(f'FAILED: {res.path}: {res.reason.splitlines()[0]}', file=sys.stderr,
                      flush=True)
                # its context may be unusable: the next run gets a new one
                try:
                    observer.close()
                except Exception:
                    pass
                observer = None
            for n in res.notes:
                print(f'[bringup] {res.path}: {n}')
    except Interrupted:
        print('\n[bringup] interrupted: graph stopped, bag finalised', file=sys.stderr)
        code = EXIT_INTERRUPTED
    except Exception as e:  # the observer outside a run (its start): no run to stop
        print(f'FAILED: bringup: {observer_error(e)}', file=sys.stderr, flush=True)
        code = EXIT_FAILED
    finally:
        for prep in pending:   # a next run that will not run (interrupted, an error)
            prep.discard()
            shutil.rmtree(prep.run_dir, ignore_errors=True)   # ours, never used
        if observer is not None:
            try:
                observer.close()
            except Exception:
                pass
        for s, h in old.items():
            signal.signal(s, h)
    if args.no_record and results:
        print('[bringup] --no-record: no bags, so no scores')
    scored = {r.path if sum(x.path == r.path for x in results) == 1 else r.name: r.score
              for r in results if r.score is not None}
    if scored:
        # start-up cost: only when a run is scored
        from continuum_control.core.scoring import degraded_lines, failure_lines, format_table

        print('\nscores (read back from the bags):')
        print(format_table(scored))
        for r in results:
            if r.bag is not None:
                print(f'  {r.path}: {r.bag}')
        failed = failure_lines(scored)
        degraded = degraded_lines(scored)
        sys.stdout.flush()
        for line in failed + degraded:
            print(line, file=sys.stderr, flush=True)
        if (failed or (degraded and args.strict)) and code == EXIT_OK:
            code = EXIT_FAILED
    sys.stdout.flush()
    # the work is done and its exit code decided: in the bringup's own process a late
    # Ctrl-C / SIGTERM must not turn it into a signal death while the interpreter exits
    # (it resets the handlers then); a program that called main() keeps its handlers
    if quiet.started_as_command() == 'bringup':
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
    return code
