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
Command ``analyze``: score recorded runs from their bags (no ROS install needed).

    analyze BAG... [--figures DIR] [--formats png,svg] [--json]
    analyze info BAG...

``analyze BAG...`` loads each bag (a rosbag2 directory, or a bare ``.mcap``), takes the
run's parameters from its ``run_config``, scores the tracking phase with
``core.scoring`` and prints one score table per bag (then all runs side by side when
there are several), with what was missing or degraded and the live parameter changes
recorded on ``/parameter_events`` (step it took effect, node, name, old -> new; a live
change of the controller's ``tau_min`` / ``tau_max`` makes the tension violations count
against the bounds in force at each step). ``--figures DIR`` also writes
every figure of each run into DIR (``<run>_<figure>.png`` / ``.svg``). ``--json`` prints
one JSON document instead: a list of runs with their scores (NaN as null).

What the nodes dropped (issue #9) is in the notes, one line per node that dropped
something, from the last statuses and ``<node>/config`` reports recorded: the gate counts
(``controller rejected 3 input(s): tip_jump=2, ...``, ``plant refused 1 command(s):
command_step=1``), every drop (plant, trajectory), OSQP's resets and the intruders seen on
the inputs; in ``--json`` under ``rejections`` (per node: ``rejected``, ``rejected_last``,
``dropped``, ``qp_resets``, ``intruders``). A clean run has none.

``analyze info BAG...`` prints the topics, types and message counts of each bag and the
topics of the topic table it lacks, without decoding the messages.

A run that fails the scoring rule (spec section 7: never converged, held for more than
5 % of its tracking steps, or its probe failed) says so: ``result FAILED`` in its table
and a ``FAILED: <run>: <reason>`` line under it; in ``--json``, ``score.failed`` and
``score.fail_reasons``. A run the bringup itself ended failed (its result, kept in the
bag's ``metadata.yaml``, see :mod:`continuum_control.bag.supervisor`) is failed here
too, with the bringup's reason.

Exit status: 0 when every run is ok or degraded (``--strict``: ok); 1 when a run failed
(so that whoever reads a bag later is not told a failed run was fine) or a path is not a
readable bag (the one-line reason goes to stderr); 2 for a usage error, or a path that is
not a file a bag can be read from (a FIFO, a device, a directory named ``.mcap``, an empty
or a huge file: refused before it is opened).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Any, Sequence
import warnings

from . import bagio
from ..bag.locate import beside_a_bag
from ..cli import config as cli_config


def _jsonable(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if hasattr(v, 'item') and callable(v.item):  # numpy scalars
        return _jsonable(v.item())
    return v


def run_summary(run) -> dict:
    """
    One run as plain data.

    Name, source, path, task_space, task_names and actuator_names (the columns of the tip and of
    the tensions, from the run's configuration), rows, score (``Score.as_dict``), missing topics,
    notes, truncated, partial (the bag was not read whole: the notes say why), rejections (per
    node: what it dropped, :func:`.rejections.node_rejections`).
    """
    info = getattr(run, 'info', None)
    cfg = run.cfg
    return _jsonable({
        'name': run.name,
        'source': str(run.source) if run.source is not None else None,
        'path': run.log.path.shape,
        'task_space': str(cfg['task_space']),
        'task_names': list(cfg.task_names),
        'actuator_names': list(cfg.actuator_names),
        'rows': len(run.log),
        'score': run.score.as_dict(),
        'missing': list(run.missing),
        'notes': list(run.notes),
        'truncated': bool(getattr(info, 'truncated', False)),
        'partial': bool(getattr(info, 'partial', False)),
        'run': run.meta.get('run', {}) if isinstance(run.meta.get('run'), dict) else {},
        'rejections': dict(getattr(run, 'rejections', None) or {}),
        'param_changes': [{'log_time': c.log_time, 'step': c.step, 'node': c.node, 'name': c.name,
                           'old': c.old, 'new': c.new}
                          for c in getattr(run, 'param_changes', None) or []],
    })


def _parser() -> argparse.ArgumentParser:
    ap = cli_config.Parser(
        prog='analyze', description='Score recorded runs (bags) and draw their figures. '
        '"analyze info BAG..." lists what a bag holds.')
    ap.add_argument('bags', nargs='+', metavar='BAG', help='rosbag2 directory or .mcap file')
    ap.add_argument('--figures', type=Path, metavar='DIR',
                    help='write every figure of each run into DIR')
    ap.add_argument('--formats', default='png,svg',
                    help='figure formats, comma-separated (default: png,svg)')
    ap.add_argument('--csv', type=Path, metavar='DIR',
                    help="write each run's signals as CSV, one file per signal, into "
                    'DIR/<run>/ (tip.csv, tensions.csv, ...: analysis/tables.py)')
    ap.add_argument('--json', action='store_true', help='print the scores as JSON')
    ap.add_argument('--strict', action='store_true',
                    help='exit 1 on a degraded run too (converged, past a verdict limit)')
    return ap


def _info_main(paths: Sequence[str]) -> int:
    if not paths:
        print('usage: analyze info BAG...', file=sys.stderr)
        return 2
    status = 0
    paths = [p for p in paths if not beside_a_bag(p)]
    for i, p in enumerate(paths):
        try:
            info = bagio.inspect(p)
        except bagio.BagError as exc:
            print(f'analyze: {exc}', file=sys.stderr)
            status = max(status, getattr(exc, 'exit_status', 1))
            continue
        if i:
            print()
        print(info.format())
    return status


def main(argv: Sequence[str] | None = None) -> int:
    """
    Entry point of ``analyze``; returns the exit status (the console script exits with it).

    A reader that goes away (``analyze BAG | head``) ends it quietly.
    """
    try:
        return _main(argv)
    except BrokenPipeError:
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes stdout
        return 1


def _main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == 'info' and not Path('info').exists():
        return _info_main(argv[1:])
    args = _parser().parse_args(argv)
    formats = tuple(f.strip().lower() for f in args.formats.split(',') if f.strip())
    bad = [f for f in formats if f not in ('png', 'svg', 'pdf')]
    if bad:
        print(f'analyze: --formats {",".join(bad)}: choose png, svg or pdf', file=sys.stderr)
        return 2
    for out, flag in ((args.figures, '--figures'), (args.csv, '--csv')):
        if out is not None:
            try:
                cli_config.check_out_dir(out, flag)
            except cli_config.ConfigError as e:
                print(cli_config.error_line('analyze', e), file=sys.stderr)
                return 2

    # start-up cost: only when a run is scored
    from . import runs  # start-up cost: the bag analysis only when a run is read
    from ..core.scoring import degraded_lines, failure_lines, format_table, verdict_exit

    status = 0
    loaded = []
    for p in args.bags:
        if beside_a_bag(p):  # an older run's params file or logs (``analyze bags/*``)
            continue
        if len(args.bags) > 1 or args.figures is not None:   # (a long job: say where it is)
            print(f'analyze: reading {p}', file=sys.stderr, flush=True)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', bagio.BagWarning)
                run = runs.load_run(p, warn=False)
        except (bagio.BagError, runs.RunError) as exc:
            print(f'analyze: {exc}', file=sys.stderr)
            status = max(status, getattr(exc, 'exit_status', 1))
            continue
        loaded.append(run)
        if args.csv is not None:
            from .tables import write_csv  # start-up cost: only with --csv
            files = write_csv(run, args.csv / run.name)
            if not args.json:
                print(f'{run.name}: {len(files)} CSV files in {args.csv / run.name}')
        if args.figures is not None:
            print(f'analyze: drawing the figures of {run.name}', file=sys.stderr, flush=True)
            files = _figures(run, args.figures, formats)
            if not args.json:
                print(f'{run.name}: {len(files)} figure files in {args.figures}')
            from .figures import not_drawn  # start-up cost: matplotlib only when figures are drawn
            left = not_drawn(run)
            if left:
                run.notes.append(f'figures: drawn from the finite data ({left} values not '
                                 'finite or beyond any physical range left out)')
        if not args.json:
            print(f'== {run.name}  ({run.source})')
            from .report import spatial_facts  # start-up cost: only for a spatial run
            for fact in spatial_facts(run.cfg):
                print(fact)
            for note in run.notes:
                print(f'note: {note}')
            print(format_table({run.name: run.score}))
            for line in (failure_lines({run.name: run.score})
                         + degraded_lines({run.name: run.score})):
                print(line)
            if run.param_changes:
                print(f'live parameter changes ({len(run.param_changes)}):')
                for c in run.param_changes:
                    print(f'  {c.format(run.cfg["rate"])}')
            print()
    if args.figures is not None and len(loaded) > 1:
        from . import figures  # start-up cost: matplotlib only when figures are drawn
        print("analyze: drawing the paper's figures of every run as panels", file=sys.stderr,
              flush=True)
        files = []
        for plot in figures.paper_panels(loaded):
            files += plot.save(args.figures / plot.name, formats)
        if files and not args.json:
            print(f'all runs: {len(files)} panel figure files (a), (b), ... in '
                  f'{args.figures} (panels_*)')
    if args.json:
        print(json.dumps([run_summary(r) for r in loaded], indent=2))
    elif len(loaded) > 1:
        print('== all runs')
        print(format_table({_unique(r.name, i, loaded): r.score
                            for i, r in enumerate(loaded)}))
    verdicts = verdict_exit({_unique(r.name, i, loaded): r.score
                             for i, r in enumerate(loaded)}, strict=args.strict)
    return max(status, verdicts)


def _unique(name: str, i: int, runs_: list) -> str:
    names = [r.name for r in runs_]
    return name if names.count(name) == 1 else f'{name}#{i + 1}'


def _figures(run, out: Path, formats: tuple[str, ...]) -> list[Path]:
    from . import figures  # start-up cost: matplotlib only when figures are drawn

    return figures.save_all(run, out, formats=formats)


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
