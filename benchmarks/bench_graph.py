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
Benchmark of the node graph: lockstep steps per second, realtime late cycles.

    python3 dev.py exec python benchmarks/bench_graph.py        (about 2 min on 2 cores)
    python3 dev.py exec python benchmarks/bench_graph.py --rates 250 500 1000
    python3 dev.py exec python benchmarks/bench_graph.py --quick  (the ceiling table only)

The figure of merit, first: under each ``--executors`` (rclpy.experimental.EventsExecutor,
the nodes' default, and the SingleThreadedExecutor; the nodes take it from
``CONTINUUM_EXECUTOR``), the minimal ring (``ring.py``: plant -> estimator -> controller
-> plant, one ``sensor_msgs/JointState`` per hop, three processes) alone and with a fourth
process subscribing raw to its three topics, and the real graph in lockstep with and without the
recorder, all in the same run; the table prints steps/s and the ratio to the ceiling, the
ring with the raw recorder under the same executor, and the graph's start-up (``up``: the
first process started to the first step answered). Absolute rates drift with the machine
and its load; the ratio is what to compare.

Lockstep: the surrogate plant on the circle with the surrogate Jacobian (no probe), the
nodes started as ``bringup`` starts them (one process each, exactly as ``ros2 run``), with
and without the recorder, and the four nodes in one process (one executor). Steps/s is
measured from the controller's run state (``controller/phase``, what the bringup follows:
its first answer, about once a second, DONE): the steps those messages carry over their
receive times, from step 0 answered to the DONE (start-up excluded).

First, what one received message costs a subscriber process here (a trivial callback):
every node pays it for every message it takes, and in lockstep the graph takes about two
dozen messages per step (the recorder alone 13), which bounds steps/s on 2 cores.

Realtime: the same graph (with the recorder, the default executor; ``--single-executor``:
both) at each ``--rates`` for ``--seconds`` of simulated time each. ``late`` is the
controller's ``late_cycles`` (cycles in which the plant did not apply the answer to the
previous measurement, plus measurements skipped) over the steps; ``plant late ticks`` are
the plant's timer ticks that started more than half a period late (from its log).

The domain is ``ROS_DOMAIN_ID`` if set, else 97; discovery is localhost only.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault('ROS_DOMAIN_ID', '97')
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from continuum_control import bringup  # noqa: E402
from continuum_control.core import params  # noqa: E402
from continuum_control.core.loop import total_steps, tracking_steps  # noqa: E402
from continuum_control.core.paths import path_for  # noqa: E402
import yaml  # noqa: E402


def _start(name, pfile, logs, events: bool):
    """
    Start one node as the bringup starts it, under the executor ``events`` chooses.

    The executor is chosen by ``CONTINUUM_EXECUTOR``, read by the nodes' common main
    ``run_node``.
    """
    env = dict(os.environ, CONTINUUM_EXECUTOR='events' if events else 'single')
    return bringup.start_process(name, pfile, logs, 'auto', env)


RING = Path(__file__).resolve().parent / 'ring.py'


def ring(steps: int, record: bool, events: bool) -> tuple[float, float]:
    """
    Run the ceiling, ``ring.py``, and return (steps/s, plant CPU [us] per step).

    The ring is plant -> estimator -> controller -> plant, one JointState per hop; with
    ``record``, a fourth process subscribes raw to all three topics. Each role runs under the
    executor ``events`` chooses.
    """
    import subprocess

    kind = 'events' if events else 'single'
    prefix = f'ring_{os.getpid()}_{int(record)}_{kind}'
    roles = ['estimator', 'controller'] + (['recorder'] if record else [])
    base = [sys.executable, str(RING)]
    opts = ['--executor', kind, '--prefix', prefix]
    others = [subprocess.Popen(base + [r] + opts, cwd=ROOT) for r in roles]
    try:
        out = subprocess.run(base + ['plant'] + opts + ['--steps', str(steps)]
                             + (['--record'] if record else []), cwd=ROOT, text=True,
                             stdout=subprocess.PIPE, timeout=120 + steps / 50).stdout
        fields = out.split()
        if len(fields) < 3 or fields[0] != 'ring':
            raise RuntimeError(f'ring did not finish: {out!r}')
        return float(fields[1]), float(fields[2])
    finally:
        for p in others:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


#: one entry per graph started in this process (the runs' directory names count them)
_RUNS: list = []


def _graph_processes(cfg, out: Path, record: bool, events: bool = True):
    """
    Start the graph as the bringup does.

    Returns (processes, observer, log dir, :class:`StatusClock`); the clock is on before the
    first process starts, so it sees the run's first answer whenever it comes.
    """
    obs = bringup.Observer()
    obs.reset(total_steps(cfg, path_for(cfg)), tracking_steps(cfg, path_for(cfg)))
    clock = StatusClock(obs)
    _RUNS.append(None)   # every run its own directory (the recorder refuses an existing bag)
    name = (f'bench_{cfg["timing"]}_{int(cfg["rate"])}_{"rec" if record else "norec"}'
            f'_{"events" if events else "single"}_{len(_RUNS)}')
    others = [n for n in bringup.START_ORDER if n != 'plant' and (record or n != 'recorder')]
    run_dir = out / name  # a run is one directory, as the bringup makes it
    run_dir.mkdir(parents=True, exist_ok=True)
    pfile = run_dir / 'params.yaml'
    pfile.write_text(yaml.safe_dump(bringup.params_document(cfg, out, name, others)))
    procs = {}
    prog = bringup.Progress(stream=open(os.devnull, 'w'))
    clock.t_launch = time.perf_counter()
    for n in bringup.START_ORDER:
        if n == 'recorder' and not record:
            continue
        procs[n] = _start(n, pfile, run_dir / 'logs', events)
        bringup._wait_started(procs[n], obs, 60.0, prog, cfg['path'])
    return procs, obs, run_dir / 'logs', clock


class StatusClock:
    """
    Times the controller's run state (the observer's ``controller/phase``).

    Its rate is the steps/s between the first trusted message and the first DONE, from the steps
    they carry (the step each answers) and their receive times.
    """

    def __init__(self, obs):
        from continuum_control.nodes import protocol

        self.obs = obs
        self.t_first = self.t_last = None
        self.k_first = self.k_last = None
        orig = obs._on_status

        def hook(msg):
            was_done = obs.done
            orig(msg)
            now = time.perf_counter()
            try:
                st = protocol.parse_controller_status(msg)
            except Exception:
                return
            if was_done or st.phase == 'hold' or obs.trust(st) is not None:
                return
            if self.t_first is None:
                self.t_first, self.k_first = now, st.step
            self.t_last, self.k_last = now, st.step
        obs.sub.callback = hook

    @property
    def rate(self) -> float:
        """Return the steps/s between the first answer and DONE (an error before both came)."""
        if self.t_first is None or self.t_last <= self.t_first or self.k_last <= self.k_first:
            raise RuntimeError(
                'the run state was not seen from the first answer to DONE (first: '
                f'step {self.k_first}, last: step {self.k_last}): no rate to measure')
        return (self.k_last - self.k_first) / (self.t_last - self.t_first)

    @property
    def up(self) -> float:
        """Return the time [s] from the first process started to the run's first answer."""
        if self.t_launch is None or self.t_first is None:
            raise RuntimeError('the graph never answered: no start-up time')
        return self.t_first - self.t_launch


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] of a process (and its finished children)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return sum(int(v) for v in fields[11:15]) / os.sysconf('SC_CLK_TCK')


def lockstep_processes(steps: int, record: bool, out: Path, events: bool = True,
                       cpu: dict | None = None, up: list | None = None) -> float:
    """
    Steps/s of the multi-process lockstep graph.

    ``cpu`` gets CPU [us] per step and process over the run (start-up excluded).
    """
    cfg = params.validate({'path': 'circle', 'jacobian_init': 'surrogate', 'max_steps': steps})
    procs, obs, _, clock = _graph_processes(cfg, out, record, events)
    try:
        c0 = {n: _cpu_seconds(p.popen.pid) for n, p in procs.items()}
        t0 = os.times()
        deadline = time.monotonic() + 60 + steps / 20.0
        while not obs.done and time.monotonic() < deadline:
            obs.spin(0.1)
        if not obs.done:
            raise RuntimeError(f'lockstep run did not finish (step {obs.step})')
        if cpu is not None:
            for n, p in procs.items():
                cpu[n] = (_cpu_seconds(p.popen.pid) - c0[n]) / steps * 1e6
            t1 = os.times()
            cpu['bringup (status observer)'] = ((t1.user + t1.system) -
                                                (t0.user + t0.system)) / steps * 1e6
        if up is not None:
            up.append(clock.up)
        return clock.rate
    finally:
        bringup.stop_all(procs)
        obs.close()


_FLOOR_SUB = r"""
import os, sys, rclpy
from rclpy.node import Node
from std_msgs.msg import Float64
from continuum_control.nodes.common import qos_for
rclpy.init()
node = Node('bench_floor_sub')
state = {'n': 0, 't0': None}
def cb(msg):
    if state['t0'] is None:
        t = os.times(); state['t0'] = t.user + t.system
        return
    state['n'] += 1
    if msg.data < 0:
        t = os.times()
        print('floor', (t.user + t.system - state['t0']) / state['n'] * 1e6, flush=True)
        raise SystemExit
node.create_subscription(Float64, 'bench_floor', cb, qos_for('state'))
try:
    rclpy.spin(node)
except SystemExit:
    pass
"""


def reception_floor(rate: float = 500.0, seconds: float = 3.0) -> float:
    """
    Measure the CPU [us] a subscriber process spends per received message.

    The subscriber has a trivial callback (rclpy.spin, the table's state QoS): this is what every
    message of the graph costs here.
    """
    import subprocess

    from continuum_control.nodes.common import qos_for
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Float64

    child = subprocess.Popen([sys.executable, '-c', _FLOOR_SUB], stdout=subprocess.PIPE,
                             text=True, cwd=ROOT)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = Node('bench_floor_pub', context=ctx)
    pub = node.create_publisher(Float64, 'bench_floor', qos_for('state'))
    try:
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        pub.publish(Float64(data=0.0))
        n = int(rate * seconds)
        t_next = time.monotonic()
        for i in range(n):
            t_next += 1.0 / rate
            pub.publish(Float64(data=float(i)))
            time.sleep(max(0.0, t_next - time.monotonic()))
        pub.publish(Float64(data=-1.0))
        out, _ = child.communicate(timeout=30)
        return float(out.split()[1])
    finally:
        if child.poll() is None:
            child.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def lockstep_in_process(steps: int) -> float:
    from continuum_control.nodes.graph import InProcessGraph
    import rclpy

    cfg = params.validate({'path': 'circle', 'jacobian_init': 'surrogate', 'max_steps': steps})
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        with InProcessGraph(cfg, ctx) as g:
            mon = g.monitor
            if not g.spin_until(lambda: mon.last_step >= 1, 30.0):
                raise RuntimeError('in-process graph did not start')
            t0, k0 = time.perf_counter(), mon.last_step
            if not g.run(60 + steps / 20.0):
                raise RuntimeError('in-process run did not finish')
            return (mon.last_step - 1 - k0) / (time.perf_counter() - t0)
    finally:
        rclpy.try_shutdown(context=ctx)


def realtime(rate: float, seconds: float, out: Path, events: bool = True
             ) -> tuple[float, int, int, str]:
    steps = max(10, int(round(rate * seconds)))
    cfg = params.validate({'path': 'circle', 'jacobian_init': 'surrogate', 'timing': 'realtime',
                           'rate': float(rate), 'max_steps': steps})
    procs, obs, logs, _ = _graph_processes(cfg, out, True, events)
    try:
        deadline = time.monotonic() + seconds + 30.0
        while not obs.done and time.monotonic() < deadline:
            obs.spin(0.1)
        answered = obs.step + 1
        late = obs.late_cycles
    finally:
        bringup.stop_all(procs)
        obs.close()
    text = (logs / 'plant.log').read_text(errors='replace')
    m = re.findall(r'(\d+) of (\d+) ticks were late', text)
    plant = f'{m[-1][0]}/{m[-1][1]}' if m else '?'
    return late / max(answered, 1), late, answered, plant


def figure_of_merit(steps: int, ring_steps: int, executors: list[str], out: Path,
                    rows: list) -> list[tuple]:
    """
    Run the ring and the real lockstep graph under each executor, in the same run.

    Returns the table rows (executor, configuration, steps/s, ratio to the ceiling, start-up
    time [s] or None): the ceiling is the ring with the raw recorder under the same executor.
    """
    table = []
    for kind in executors:
        events = kind == 'events'
        name = 'EventsExecutor' if events else 'SingleThreadedExecutor'
        alone, _ = ring(ring_steps, False, events)
        ceiling, _ = ring(ring_steps, True, events)
        print(f'  ring [{name}]: alone {alone:.0f}, with raw recorder {ceiling:.0f} steps/s',
              flush=True)
        up_rec: list = []
        up_norec: list = []
        g_rec = lockstep_processes(steps, True, out, events=events, up=up_rec)
        g_norec = lockstep_processes(steps, False, out, events=events, up=up_norec)
        for conf, r, up in (('ring alone', alone, None),
                            ('ring + raw recorder (ceiling)', ceiling, None),
                            ('graph lockstep, no recorder', g_norec, up_norec[0]),
                            ('graph lockstep, with recorder', g_rec, up_rec[0])):
            table.append((name, conf, r, r / ceiling, up))
            print(f'  {name:22s} {conf:32s} {r:7.0f} steps/s  {r / ceiling:5.2f} of ceiling'
                  + ('' if up is None else f'  up in {up:.1f} s'), flush=True)
    return table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().split('\n\n')[0])
    ap.add_argument('--steps', type=int, default=3000, help='lockstep tracking steps')
    ap.add_argument('--ring-steps', type=int, default=3000, help='steps of each ring run')
    ap.add_argument('--rates', type=float, nargs='+', default=[100.0, 250.0, 500.0],
                    help='realtime rates [Hz]')
    ap.add_argument('--seconds', type=float, default=4.0,
                    help='simulated seconds per realtime rate')
    ap.add_argument('--executors', nargs='+', choices=['events', 'single'],
                    default=['events', 'single'],
                    help='executors of the ceiling table (CONTINUUM_EXECUTOR of the nodes)')
    ap.add_argument('--quick', action='store_true',
                    help='only the ceiling table, short runs (under about a minute)')
    ap.add_argument('--skip-in-process', action='store_true')
    ap.add_argument('--single-executor', action='store_true',
                    help='also run the realtime rates with the nodes under the '
                         'SingleThreadedExecutor (CONTINUUM_EXECUTOR=single; the default is '
                         'the EventsExecutor)')
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.ring_steps = min(args.steps, 300), min(args.ring_steps, 600)
    out = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    print(f'domain {os.environ["ROS_DOMAIN_ID"]}, {os.cpu_count()} cores, logs/bags in {out}',
          flush=True)
    rows = []
    table = figure_of_merit(args.steps, args.ring_steps, args.executors, out, rows)
    if not args.quick:
        floor = reception_floor()
        rows.append(('one received message, trivial callback (rclpy.spin)',
                     f'{floor:.0f} us CPU in the subscriber'))
        print(rows[-1], flush=True)
        cpu: dict = {}
        r = lockstep_processes(args.steps, True, out, cpu=cpu)
        rows.append(('lockstep, 5 processes (bringup, with recorder)', f'{r:.0f} steps/s'))
        print(rows[-1], flush=True)
        print('  CPU per lockstep step [us]: '
              + ', '.join(f'{n} {v:.0f}' for n, v in cpu.items())
              + f'; total {sum(cpu.values()):.0f} on {os.cpu_count()} cores', flush=True)
        if not args.skip_in_process:
            r = lockstep_in_process(args.steps)
            rows.append(('lockstep, 4 nodes in one process / executor', f'{r:.0f} steps/s'))
            print(rows[-1], flush=True)
        for events in ([True, False] if args.single_executor else [True]):
            tag = '' if events else ' [SingleThreadedExecutor]'
            for rate in args.rates:
                frac, late, n, plant = realtime(rate, args.seconds, out, events=events)
                rows.append((f'realtime {rate:g} Hz, 5 processes' + tag,
                             f'late {100 * frac:.1f} % ({late}/{n} cycles), plant late ticks '
                             f'{plant}'))
                print(rows[-1], flush=True)
    print('\nfigure of merit: graph / ceiling (ceiling = ring + raw recorder, same executor, '
          'same run)')
    print(f'{"executor":22s}  {"configuration":32s}  {"steps/s":>8s}  {"/ ceiling":>9s}  '
          f'{"up [s]":>6s}')
    print('-' * 22 + '  ' + '-' * 32 + '  ' + '-' * 8 + '  ' + '-' * 9 + '  ' + '-' * 6)
    for name, conf, r, ratio, up in table:
        print(f'{name:22s}  {conf:32s}  {r:8.0f}  {ratio:9.2f}  '
              + ('     -' if up is None else f'{up:6.1f}'))
    if rows:
        w = max(len(a) for a, _ in rows)
        print('\n' + 'configuration'.ljust(w) + '  result')
        print('-' * w + '  ' + '-' * 40)
        for a, b in rows:
            print(a.ljust(w) + '  ' + b)
    return 0


if __name__ == '__main__':
    sys.exit(main())
