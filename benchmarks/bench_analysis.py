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
Benchmark: analysis of a 10-minute realtime run (100 Hz, ~60 000 steps, every topic).

1. Builds a synthetic RunLog with numpy (no controller is run): probe, then laps of the
   circle with a converging, noisy tip, tensions from the surrogate map, a drifting
   Jacobian, QP times and status codes, a 21-point backbone per step; recording times
   jitter by up to 2 ms around the stamps as a realtime recorder would.
2. Writes it into a temporary rosbag2 MCAP with the recorder's topics and types
   (``bag.export.write_run_bag``, the recorder's BagSink) -- setup, not timed in the target.
3. In a fresh child process (so the setup does not count): times loading the bag
   (``bagio.load``), building the RunLog and score (``runs.run_from_bag``) and writing
   every figure (PNG + SVG), and reports that process's peak memory (max RSS from
   getrusage; tracemalloc is not used: it slows allocation-heavy code several times).

4. The MCAP record layer, compared (load only, same batched decoder, each in a fresh
   process): ``reader='fast'`` (the mcap library's StreamReader for the file's records,
   chunks split into messages with numpy: what ``load`` uses), ``reader='mcap'`` (the
   library's StreamReader message by message) and ``reader='rosbags'`` (rosbags' Reader).

``--spatial``: instead of the synthetic planar log, an in-process closed-loop run of the
4-tendon spatial surrogate (tip (x, y, z), 5 actuators, J 3 x 5) on the square 20 mm
below the home tip, ``--steps`` rows (the loop itself is setup, not timed): the analysis
of a spatial bag, 3-D figures included.

Target: load + score + figures under 10 s and under 500 MB.

    .venv/bin/python benchmarks/bench_analysis.py [--steps 60000] [--keep DIR] [--no-svg]
        [--spatial]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import resource
import shutil
import sys
import tempfile
import time

import numpy as np

os.environ.setdefault('MPLBACKEND', 'Agg')

from continuum_control.core.loop import PROBE, RunLog, TRACK  # noqa: E402, I100
from continuum_control.core.params import validate  # noqa: E402
from continuum_control.core.paths import make_path  # noqa: E402
from continuum_control.core.probe import probe_step_count, surrogate_jacobian  # noqa: E402
from continuum_control.core.status import EstimatorCode, StepCode  # noqa: E402


def synthetic_log(steps: int = 60_000, shape: str = 'circle', seed: int = 1) -> RunLog:
    """Return a plausible RunLog of ``steps`` rows at 100 Hz (SI units), made with numpy."""
    rng = np.random.default_rng(seed)
    cfg0 = validate({'path': shape, 'timing': 'realtime'})
    P = probe_step_count(cfg0)
    lap = make_path(shape, cfg0['path_size'], cfg0['ref_spacing']).length
    laps = (steps - P) * float(cfg0['ref_spacing']) / lap
    cfg = cfg0.with_(laps=laps)
    path = make_path(shape, cfg['path_size'], cfg['ref_spacing'], laps)
    n_track = min(len(path.points), steps - P)
    N = P + n_track
    k = np.arange(N)
    t = k / float(cfg['rate'])
    phase = np.where(k < P, PROBE, TRACK).astype(np.int8)

    x_d = np.full((N, 2), np.nan)
    x_d[P:] = path.points[:n_track]
    # tip: closes the initial offset at s_max per step, then tracks with a small lag
    x = np.zeros((N, 2))
    s_max = float(cfg['s_max'])
    for j in range(P, N):  # 60k small steps: fine for a benchmark setup
        d = x_d[j] - x[j - 1]
        nd = np.hypot(d[0], d[1])
        x[j] = x[j - 1] + (d if nd <= s_max else d * (s_max / nd)) * 0.9
    x_true = x.copy()
    x = x + rng.normal(0.0, 5e-5, x.shape)
    J0, K0 = surrogate_jacobian(cfg)
    kx, ky, L = cfg['surrogate_kx'], cfg['surrogate_ky'], cfg['backbone_length']
    # actuators from the surrogate map: x_lat = kx (y_r - y_l), x_ax = -ky (mean - L) + y_i
    diff = x_true[:, 0] / kx
    y_i = 0.3 * x_true[:, 1]
    mean = L - (x_true[:, 1] - y_i) / ky
    y = np.column_stack([y_i, mean - diff / 2, mean + diff / 2])
    tau = np.asarray(cfg['tau0']) + (y - cfg.y0) * np.asarray(cfg['stiffness'])
    tau = tau + rng.normal(0.0, 2e-3, tau.shape)
    t_bb = 0.5 * (tau[:, 1] + tau[:, 2])
    dy = np.vstack([np.diff(y, axis=0), np.zeros((1, 3))])
    dx_cmd = np.full((N, 2), np.nan)
    dx_cmd[P:] = np.diff(np.vstack([x_true[P - 1:P], x_true[P:]]), axis=0)
    drift = 1.0 + 0.05 * np.sin(2 * np.pi * t / 60.0)
    J = np.full((N, 2, 3), np.nan)
    J[P:] = J0[None] * drift[P:, None, None]
    K = np.full((N, 3, 3), np.nan)
    K[P:] = K0[None]
    qp_code = np.where(k < P, StepCode.PROBING, StepCode.SOLVED).astype(np.int16)
    held = rng.random(N) < 0.002
    qp_code[held & (k >= P)] = StepCode.HELD_INFEASIBLE
    qp_time = np.full(N, np.nan)
    qp_time[P:] = rng.lognormal(np.log(6e-5), 0.3, n_track)
    est_code = np.where(k < P, EstimatorCode.NO_PAIR, EstimatorCode.UPDATED).astype(np.int16)
    est_code[(rng.random(N) < 0.05) & (k >= P)] = EstimatorCode.SKIPPED
    # backbone: constant-curvature arcs reaching the true tip, 21 points, frame base
    s = np.linspace(0.0, 1.0, 21)
    curv = np.clip(2 * x_true[:, 0] / (L ** 2), -1e3, 1e3)
    curv = np.where(np.abs(curv) < 1e-9, 1e-9, curv)
    arc = s[None, :] * L
    bx = (1 - np.cos(curv[:, None] * arc)) / curv[:, None]
    bz = np.sin(curv[:, None] * arc) / curv[:, None] + y_i[:, None]
    backbone = np.stack([bx, np.zeros_like(bx), bz], axis=2)
    return RunLog(cfg=cfg, path=path, t=t, k=k, phase=phase, x=x, x_true=x_true, x_d=x_d,
                  y=y, tau=tau, t_bb=t_bb, dy=dy, dx_cmd=dx_cmd, qp_code=qp_code,
                  qp_time=qp_time, step_time=np.full(N, np.nan), tau_pred=tau.copy(),
                  J=J, K=K, est_code=est_code, backbone=backbone, probe_steps=P,
                  reason='path complete', wall_time=N / 100.0)


def spatial_log(steps: int = 60_000, n: int = 4) -> RunLog:
    """
    Return an in-process closed-loop run of the ``n``-tendon spatial surrogate.

    The run has ``steps`` rows (probe included) and a backbone per step.
    """
    from continuum_control.core.loop import run_closed_loop

    na = n + 1
    cfg = validate({
        'task_space': 'spatial', 'tendon_angles': [360.0 * j / n for j in range(n)],
        'tau0': [1.65] * na, 'plant_stiffness': [90.0] + [400.0] * n,
        'stiffness': [90.0] + [400.0] * n, 'dy_max': [1e-3] * na, 'dy_min': [-1e-3] * na,
        'travel_min': [-0.1] + [-0.02] * n, 'travel_max': [0.1] + [0.02] * n,
        'probe_delta': [5e-4] + [2e-5] * n, 'probe_delta_max': [1e-2] + [2e-3] * n,
        'actuator_step_max': [1e-2] + [2e-3] * n, 'path': 'square',
        'path_center': [0.0, 0.0, -0.02], 'tip_noise': 5e-5, 'timing': 'realtime'})
    P = probe_step_count(cfg)
    lap = make_path('square', cfg['path_size'], cfg['ref_spacing']).length
    laps = max(steps - P, 1) * float(cfg['ref_spacing']) / lap + 1.0
    return run_closed_loop(cfg.with_(laps=laps, max_steps=max(steps - P, 1)),
                           record_backbone=True)


def analyse(bag_dir: Path, fig_dir: Path, formats: tuple[str, ...]) -> dict:
    """Load + RunLog/score + figures of one bag, timed; peak RSS of this process [MB]."""
    from continuum_control.analysis import bagio, figures, runs

    a = time.perf_counter()
    bag = bagio.load(bag_dir, topics=[t.name for t in runs.topic_table.TOPICS],
                     fields=runs.RUN_FIELDS)
    b = time.perf_counter()
    run = runs.run_from_bag(bag)
    c = time.perf_counter()
    made = figures.save_all(run, fig_dir, formats=formats)
    d = time.perf_counter()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB -> MB (Linux)
    from continuum_control.core.scoring import format_table
    return {'load_s': b - a, 'score_s': c - b, 'figures_s': d - c, 'total_s': d - a,
            'files': len(made), 'messages': sum(len(s) for s in bag.topics.values()),
            'topics': len(bag.topics), 'rows': len(run.log), 'max_rss_mb': rss,
            'table': format_table({run.name: run.score})}


def load_only(bag_dir: Path, reader: str) -> dict:
    """One ``bag.load`` with one reader, timed; peak RSS of this process [MB]."""
    from continuum_control import bag as bagpkg
    from continuum_control.analysis import runs

    a = time.perf_counter()
    b = bagpkg.load(bag_dir, topics=[t.name for t in runs.topic_table.TOPICS],
                    fields=runs.RUN_FIELDS, reader=reader)
    s = time.perf_counter() - a
    return {'reader': reader, 'load_s': s, 'messages': sum(len(x) for x in b.topics.values()),
            'max_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


READERS = (('fast', 'mcap StreamReader records + numpy chunk split (load default)'),
           ('mcap', 'mcap StreamReader message by message'),
           ('rosbags', 'rosbags Reader message by message'))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--steps', type=int, default=60_000)
    ap.add_argument('--keep', type=Path, help='keep the bag and figures in this directory')
    ap.add_argument('--no-svg', action='store_true', help='PNG only')
    ap.add_argument('--spatial', action='store_true',
                    help='a closed-loop run of the 4-tendon spatial surrogate instead of the '
                    'synthetic planar log')
    ap.add_argument('--no-compare', action='store_true', help='skip the reader comparison')
    ap.add_argument('--repeat', type=int, default=3,
                    help='runs per reader in the comparison (the best is shown)')
    ap.add_argument('--analyse', type=Path, help=argparse.SUPPRESS)  # child process
    ap.add_argument('--load-only', help=argparse.SUPPRESS)  # child process: one reader
    args = ap.parse_args(argv)
    formats = ('png',) if args.no_svg else ('png', 'svg')
    if args.analyse is not None:  # the measured part, in a fresh process
        import json

        if args.load_only:
            print(json.dumps(load_only(args.analyse, args.load_only)))
            return 0
        print(json.dumps(analyse(args.analyse, args.analyse.parent / 'figures', formats)))
        return 0

    from continuum_control.analysis import runs

    work = Path(tempfile.mkdtemp(prefix='bench_analysis_')) if args.keep is None else args.keep
    work.mkdir(parents=True, exist_ok=True)
    bag_dir = work / 'synthetic_10min'
    if bag_dir.exists():
        shutil.rmtree(bag_dir)
    try:
        t0 = time.perf_counter()
        log = spatial_log(args.steps) if args.spatial else synthetic_log(args.steps)
        t1 = time.perf_counter()
        rng = np.random.default_rng(2)
        stamps = np.rint(log.k * 1e9 / float(log.cfg['rate'])).astype(np.int64)
        log_time = stamps + rng.integers(100_000, 2_000_000, len(stamps))
        runs.write_run_bag(bag_dir, log, log_time_ns=log_time)
        t2 = time.perf_counter()
        size = sum(f.stat().st_size for f in bag_dir.iterdir())
        what = 'spatial closed-loop log' if args.spatial else 'synthetic log'
        print(f'setup: {what} {len(log)} rows in {t1 - t0:.2f} s, bag written in '
              f'{t2 - t1:.2f} s ({size / 1e6:.1f} MB)')
        del log
        import json
        import subprocess

        cmd = [sys.executable, __file__, '--analyse', str(bag_dir)] + \
            (['--no-svg'] if args.no_svg else [])
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            print(res.stdout + res.stderr, file=sys.stderr)
            return 2
        r = json.loads(res.stdout.strip().splitlines()[-1])
        print(f'messages: {r["messages"]} on {r["topics"]} topics; rows {r["rows"]}')
        print(f'load          {r["load_s"]:6.2f} s  ({r["messages"] / r["load_s"] / 1e3:.0f} '
              'k msg/s)')
        print(f'runlog+score  {r["score_s"]:6.2f} s')
        print(f'figures       {r["figures_s"]:6.2f} s  ({r["files"]} files: '
              f'{", ".join(formats)})')
        print(f'total         {r["total_s"]:6.2f} s  (target < 10 s)')
        print(f'peak memory   {r["max_rss_mb"]:6.0f} MB max RSS of the analysing process '
              '(target < 500 MB)')
        print(r['table'])
        if not args.no_compare:
            print(f'MCAP record layer, load only (same batched decoder; best of '
                  f'{args.repeat} fresh processes each):')
            for reader, what in READERS:
                best = None
                for _ in range(args.repeat):
                    res = subprocess.run([sys.executable, __file__, '--analyse', str(bag_dir),
                                          '--load-only', reader], capture_output=True,
                                         text=True)
                    if res.returncode != 0:
                        print(f'  {reader:<8} failed: {res.stderr.strip().splitlines()[-1:]}')
                        break
                    q = json.loads(res.stdout.strip().splitlines()[-1])
                    best = q if best is None or q['load_s'] < best['load_s'] else best
                if best is not None:
                    print(f'  {reader:<8} {best["load_s"]:6.2f} s  {best["max_rss_mb"]:5.0f} MB'
                          f'  {best["messages"]} msgs  {what}')
        ok = r['total_s'] < 10.0 and r['max_rss_mb'] < 500.0
        print('PASS' if ok else 'OVER TARGET')
        return 0 if ok else 1
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    sys.exit(main())
