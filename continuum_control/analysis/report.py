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
Command ``report``: one HTML page for one or more recorded runs.

    report BAG... [-o report.html] [--assets] [--dpi 110] [--title TEXT]

The page opens with a summary (one row per run: its result, when it converged, the
deviation, the tension bounds, held steps), then the full score table of every run side
by side (``core.scoring.score_rows``), then one section per run: where it came from, its
run metadata, what was missing or degraded, and every figure of :mod:`.figures` in a
grid. The command says on stderr what it reads and draws, run by run. A spatial run's
section also names its task space and tendons (:func:`spatial_facts`); its score table
has one tension row per tendon and 3-D errors and deviations. By default the page is
self-contained: the figures are PNG images embedded as data URIs. With ``--assets`` the figures are
written as PNG and SVG files into ``<report stem>_files/`` next to the page, which
links to them (the page shows the PNG, the SVG is one click away).

Exit status: 0; 1 when a path is not a readable bag (the others are still reported);
2 for a usage error.
"""
from __future__ import annotations

import base64
import html
import io
from pathlib import Path
import sys
import time
from typing import Iterable, Sequence
import warnings

from . import bagio
from ..bag.locate import beside_a_bag
from ..cli import config as cli_config

_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; max-width: 1400px; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table.scores { border-collapse: collapse; font-size: 0.9em; }
table.scores th, table.scores td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; }
table.scores th { background: #f0f0f0; }
table.scores td.metric { color: #555; }
.notes { font-size: 0.9em; color: #8a4b00; }
.meta { font-size: 0.85em; color: #555; }
.figures { display: grid; grid-template-columns: repeat(auto-fill, minmax(420px, 1fr));
           gap: 0.8em; }
figure { margin: 0; }
figure img { width: 100%; border: 1px solid #ddd; }
table.summary td.ok { color: #1a7f37; } table.summary td.bad { color: #b42318; }
details summary { cursor: pointer; color: #555; margin: 0.8em 0; }
.panels figure img { max-width: 100%; width: auto; }
figcaption { font-size: 0.85em; color: #555; }
"""


def score_table_html(runs_: Sequence) -> str:
    """
    Return the score table of the runs side by side, as an HTML ``<table class="scores">``.

    One column per run, one row per metric of ``core.scoring.score_rows``.
    """
    from ..core.scoring import score_rows  # start-up cost: only when a run is scored

    names = _unique_names(runs_)
    cols = [dict(score_rows(r.score)) for r in runs_]
    labels: list[str] = []
    for r in runs_:
        for lab, _ in score_rows(r.score):
            if lab not in labels:
                labels.append(lab)
    out = ['<table class="scores">', '<tr><th>metric</th>' +
           ''.join(f'<th>{html.escape(n)}</th>' for n in names) + '</tr>']
    for lab in labels:
        out.append(f'<tr><td class="metric">{html.escape(lab)}</td>' +
                   ''.join(f'<td>{html.escape(c.get(lab, "-"))}</td>' for c in cols) +
                   '</tr>')
    out.append('</table>')
    return '\n'.join(out)


def convergence_text() -> str:
    """Return the scoring's convergence rule in words (``core.scoring``: the one definition)."""
    from ..core.scoring import CONVERGED_BELOW, CONVERGED_FOR  # start-up cost: scoring

    return (f'converged: the first tracking step whose path deviation d stays below '
            f'{CONVERGED_BELOW * 1e3:g} mm for it and the next {CONVERGED_FOR} steps')


def summary_table_html(runs_: Sequence) -> str:
    """
    Return the summary table, one row per run.

    Each row gives the result, the convergence step, the deviation mean / p95 / max [mm], the steps
    outside the tension bounds and the held steps (the first thing a reader looks for).
    """
    head = ('run', 'result', 'converged at step', 'deviation mean / p95 / max [mm]',
            'steps outside tension bounds', 'held steps')
    out = ['<table class="scores summary">',
           '<tr>' + ''.join(f'<th>{h}</th>' for h in head) + '</tr>']
    for name, r in zip(_unique_names(runs_), runs_):
        s = r.score
        result = 'FAILED' if s.failed else ('degraded' if s.degraded else 'ok')
        d = s.deviation
        cells = (name, result, str(s.convergence_step) if s.converged else 'never',
                 f'{d.mean:.3f} / {d.p95:.3f} / {d.max:.3f}', str(s.tension_violations),
                 str(s.held_steps))
        cls = ['', 'ok' if result == 'ok' else 'bad', '', '', '', '']
        out.append('<tr>' + ''.join(f'<td class="{c}">{html.escape(v)}</td>'
                                    for c, v in zip(cls, cells)) + '</tr>')
    out.append('</table>')
    return '\n'.join(out)


def _unique_names(runs_: Sequence) -> list[str]:
    names = [r.name for r in runs_]
    return [n if names.count(n) == 1 else f'{n}#{i + 1}' for i, n in enumerate(names)]


def _png_data_uri(plot, dpi: int) -> str:
    buf = io.BytesIO()
    plot.fig.savefig(buf, format='png', dpi=dpi)
    return 'data:image/png;base64,' + base64.b64encode(buf.getvalue()).decode('ascii')


def run_section_html(run, label: str, *, assets: Path | None = None,
                     rel: str = '', dpi: int = 110) -> str:
    """
    Return one run's section: source, metadata, notes and its figures.

    The figures are embedded PNGs, or PNG + SVG files in ``assets`` referenced as ``rel/<file>``.
    """
    from . import figures  # start-up cost: matplotlib only when figures are drawn

    parts = [f'<h2 id="{html.escape(_anchor(label))}">{html.escape(label)}</h2>']
    src = getattr(run, 'source', None)
    meta = run.meta.get('run', {}) if isinstance(run.meta.get('run'), dict) else {}
    facts = [f'source: {src}' if src is not None else 'in-process run',
             f'path: {run.log.path.shape}', f'rows: {len(run.log)}',
             f'probe steps: {run.log.probe_steps}']
    facts += spatial_facts(run.cfg)
    for key in ('name', 'start_time', 'package_version', 'ros_distro', 'host'):
        if key in meta:
            facts.append(f'{key}: {meta[key]}')
    parts.append('<p class="meta">' + ' &middot; '.join(html.escape(str(f)) for f in facts)
                 + '</p>')
    notes = list(run.notes)
    left = figures.not_drawn(run)
    if left:
        notes.append(f'figures: drawn from the finite data ({left} values not finite or '
                     'beyond any physical range left out)')
    if notes:
        parts.append('<ul class="notes">' + ''.join(f'<li>{html.escape(n)}</li>'
                                                    for n in notes) + '</ul>')
    parts.append('<div class="figures">')
    for name, fn in figures.FIGURES.items():
        plot = fn(run)
        caption = html.escape(plot.caption or name)
        img = _img(plot, caption, assets, rel, f'{figures._safe(label)}_{plot.name}', dpi)
        parts.append(f'<figure>{img}<figcaption>{caption}</figcaption></figure>')
        plot.fig.clear()
    parts.append('</div>')
    return '\n'.join(parts)


def _img(plot, caption: str, assets: Path | None, rel: str, stem: str, dpi: int) -> str:
    """Return a figure as an embedded PNG, or PNG + SVG files in ``assets`` (linked)."""
    if assets is None:
        return f'<img alt="{caption}" src="{_png_data_uri(plot, dpi)}">'
    path = assets / stem
    plot.save(path, ('png', 'svg'), dpi)
    base = f'{rel}/{path.name}'
    return (f'<a href="{html.escape(base)}.svg"><img alt="{caption}" '
            f'src="{html.escape(base)}.png"></a>')


def panels_html(runs_: Sequence, *, assets: Path | None = None, rel: str = '',
                dpi: int = 110) -> str:
    """
    Return the paper's figures with one panel per run, as one section.

    The panels are (a), (b), (c) (:func:`.figures.paper_panels`); the section is empty with fewer
    than two planar runs.
    """
    from . import figures  # start-up cost: matplotlib only when figures are drawn

    plots = figures.paper_panels(runs_)
    if not plots:
        return ''
    parts = ['<h2 id="panels">The paper\'s figures, every run side by side</h2>',
             '<div class="panels">']
    for plot in plots:
        caption = html.escape(plot.caption)
        img = _img(plot, caption, assets, rel, plot.name, dpi)
        parts.append(f'<figure>{img}<figcaption>{caption}</figcaption></figure>')
        plot.fig.clear()
    parts.append('</div>')
    return '\n'.join(parts)


def spatial_facts(cfg) -> list[str]:
    """
    Return what a reader of a spatial run's section must know (none for a planar run).

    That is the task space, that the errors are 3-D distances, the tendons and their angles.
    """
    if not getattr(cfg, 'spatial', False):
        return []
    tendons = ', '.join(f'{name} at {float(a):g} deg' for name, a in
                        zip(cfg.actuator_names[1:], cfg['tendon_angles']))
    return [f'task space: spatial, tip ({", ".join(cfg.task_names)}): errors and '
            'deviations are 3-D distances [mm]',
            f'{cfg.n_tendons} tendons: {tendons} (score rows "tendon j" = tendon_j)']


def _anchor(label: str) -> str:
    return 'run-' + ''.join(c if c.isalnum() else '-' for c in label)


def render(runs_: Sequence, *, title: str = 'continuum_control runs',
           assets: Path | None = None, rel: str = '', dpi: int = 110,
           failures: Iterable[str] = (), progress=None) -> str:
    """Return the whole HTML page for some :class:`~.runs.Run` objects (see the module doc)."""
    labels = _unique_names(runs_)
    body = [f'<h1>{html.escape(title)}</h1>',
            f'<p class="meta">generated {time.strftime("%Y-%m-%d %H:%M:%S")} &middot; '
            f'{len(runs_)} run(s). Scores: docs/METHOD.md section 7 (tracking phase; '
            f'distances in mm; {html.escape(convergence_text())}).</p>']
    fails = list(failures)
    if fails:
        body.append('<ul class="notes">' + ''.join(f'<li>not loaded: {html.escape(f)}</li>'
                                                   for f in fails) + '</ul>')
    if runs_:
        body.append('<p>' + ' &middot; '.join(
            f'<a href="#{html.escape(_anchor(lab))}">{html.escape(lab)}</a>' for lab in labels)
            + '</p>')
        body.append(summary_table_html(runs_))
        body.append('<details><summary>every score of every run</summary>'
                    + score_table_html(runs_) + '</details>')
    if len(runs_) > 1:
        if progress is not None:
            progress("drawing the paper's figures of every run as panels")
        body.append(panels_html(runs_, assets=assets, rel=rel, dpi=dpi))
    for i, (run, lab) in enumerate(zip(runs_, labels)):
        if progress is not None:
            progress(f'drawing the figures of {lab} ({i + 1}/{len(runs_)})')
        body.append(run_section_html(run, lab, assets=assets, rel=rel, dpi=dpi))
    return ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<title>{html.escape(title)}</title><style>{_CSS}</style></head>\n<body>\n'
            + '\n'.join(body) + '\n</body></html>\n')


def write_report(bags: Sequence[str | Path], out: str | Path = 'report.html', *,
                 assets: bool = False, dpi: int = 110, title: str | None = None,
                 progress=None) -> tuple[Path, list[str]]:
    """
    Load each bag, write the report; returns (page path, one-line failures).

    ``progress(text)``: told what it does, run by run (the command prints it).
    """
    from . import runs  # start-up cost: the bag analysis only when a run is read

    out = Path(out)
    loaded, failures = [], []
    for b in bags:
        if beside_a_bag(b):  # an older run's params file or logs (``report bags/*``)
            continue
        if progress is not None:
            progress(f'reading {b}')
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', bagio.BagWarning)
                loaded.append(runs.load_run(b, warn=False))
        except (bagio.BagError, runs.RunError) as exc:
            failures.append(str(exc))
    asset_dir = None
    rel = ''
    if assets:
        asset_dir = out.parent / f'{out.stem}_files'
        asset_dir.mkdir(parents=True, exist_ok=True)
        rel = asset_dir.name
    out.parent.mkdir(parents=True, exist_ok=True)
    page = render(loaded, title=title or 'continuum_control runs', assets=asset_dir, rel=rel,
                  dpi=dpi, failures=failures, progress=progress)
    out.write_text(page, encoding='utf-8')
    return out, failures


def _say(text: str) -> None:
    """Progress on the terminal (stderr: the page's path stays the one line on stdout)."""
    print(f'report: {text}', file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``report``; returns the exit status."""
    ap = cli_config.Parser(prog='report', description='One HTML page with the scores '
                           'and figures of one or more recorded runs.')
    ap.add_argument('bags', nargs='+', metavar='BAG', help='rosbag2 directory or .mcap file')
    ap.add_argument('-o', '--output', type=Path, default=Path('report.html'),
                    help='the HTML page to write (default: report.html)')
    ap.add_argument('--assets', action='store_true',
                    help='write PNG + SVG files next to the page instead of embedding PNGs')
    ap.add_argument('--dpi', type=cli_config.number(20, 600, integer=True), default=110,
                    help='PNG resolution (default: 110)')
    ap.add_argument('--title', default=None, help='page title')
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        cli_config.check_out_file(args.output)
    except cli_config.ConfigError as e:
        print(cli_config.error_line('report', e), file=sys.stderr)
        return 2
    out, failures = write_report(args.bags, args.output, assets=args.assets, dpi=args.dpi,
                                 title=args.title, progress=_say)
    for f in failures:
        print(f'report: {f}', file=sys.stderr)
    n = len(args.bags) - len(failures)
    print(f'{out}: {n} run(s)' + (f', {len(failures)} not loaded' if failures else ''))
    return 1 if failures else 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
