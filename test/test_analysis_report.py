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

"""The report page and the analyze command."""
from __future__ import annotations

import html
import json
import math
import re

from continuum_control.analysis import cli, figures, report, runs
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.scoring import format_table, score_rows
import pytest

pytest.importorskip('rosbags')


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('bags')
    out = []
    for shape in ('circle', 'pentagon', 'square'):
        log = run_closed_loop({'path': shape, 'laps': 0.3}, record_backbone=True)
        out.append(runs.write_run_bag(root / f'run_{shape}', log))
    return out


def _cells(page: str) -> list[str]:
    return [html.unescape(c) for c in re.findall(r'<td[^>]*>(.*?)</td>', page)]


def test_report_has_every_table_and_figure(bags, tmp_path):
    out = tmp_path / 'r.html'
    assert report.main([str(b) for b in bags] + ['-o', str(out), '--dpi', '40']) == 0
    page = out.read_text(encoding='utf-8')
    assert page.startswith('<!DOCTYPE html>') and page.rstrip().endswith('</html>')
    header = re.search(r'<table class="scores">\s*<tr>(.*?)</tr>', page, re.S).group(1)
    assert re.findall(r'<th>(.*?)</th>', header) == ['metric'] + [b.name for b in bags]
    cells = _cells(page)
    for b in bags:
        run = runs.load_run(b, warn=False)
        for label, value in score_rows(run.score):
            assert label in cells and value in cells, (label, value)
        assert f'id="run-{b.name.replace("_", "-")}"' in page
    want = len(bags) * len(figures.FIGURES) + len(figures.PANEL_FIGURES)
    assert page.count('src="data:image/png;base64,') == want
    assert 'every run side by side' in page
    # the summary first (one row per run), the scoring's convergence rule in the header,
    # the figures in a grid
    assert page.index('class="scores summary"') < page.index('<table class="scores">')
    summary = re.search(r'<table class="scores summary">(.*?)</table>', page, re.S).group(1)
    assert summary.count('<tr>') == 1 + len(bags)
    assert 'stays below 2 mm for it and the next 20 steps' in page and 'e &lt; 2' not in page
    assert page.count('<div class="figures">') == len(bags)


def test_report_says_what_it_reads_and_draws(bags, tmp_path, capsys):
    assert report.main([str(bags[0]), '-o', str(tmp_path / 'p.html'), '--dpi', '30']) == 0
    err = capsys.readouterr().err
    assert f'report: reading {bags[0]}' in err and 'drawing the figures of' in err


def test_report_with_assets_links_png_and_svg(bags, tmp_path):
    out = tmp_path / 'page.html'
    page_path, failures = report.write_report(bags[:1], out, assets=True, dpi=40)
    assert failures == []
    page = page_path.read_text(encoding='utf-8')
    assert 'data:image' not in page
    files = sorted((tmp_path / 'page_files').iterdir())
    assert len(files) == 2 * len(figures.FIGURES)
    for f in files:
        assert f'page_files/{f.name}' in page


def test_report_lists_what_did_not_load(bags, tmp_path, capsys):
    out = tmp_path / 'r.html'
    assert report.main([str(bags[0]), str(tmp_path / 'nope'), '-o', str(out),
                        '--dpi', '40']) == 1
    err = capsys.readouterr().err
    assert 'nope: no such file or directory' in err
    page = out.read_text(encoding='utf-8')
    assert 'not loaded' in page and 'nope' in page
    assert page.count('data:image/png') == len(figures.FIGURES)


def test_same_bag_twice_gets_two_labels(bags):
    run = runs.load_run(bags[0], warn=False)
    page = report.render([run, run], dpi=40)
    assert f'<th>{run.name}#1</th>' in page and f'<th>{run.name}#2</th>' in page


def test_analyze_prints_the_score_table(bags, capsys):
    assert cli.main([str(bags[1])]) == 0
    out = capsys.readouterr().out
    run = runs.load_run(bags[1], warn=False)
    assert format_table({run.name: run.score}) in out
    assert cli.main([str(b) for b in bags]) == 0
    out = capsys.readouterr().out
    assert '== all runs' in out
    loaded = {runs.load_run(b, warn=False).name: runs.load_run(b, warn=False).score
              for b in bags}
    assert format_table(loaded) in out


def test_analyze_json_and_figures(bags, tmp_path, capsys):
    assert cli.main([str(bags[2]), '--json', '--figures', str(tmp_path / 'figs'),
                     '--formats', 'png']) == 0
    doc = json.loads(capsys.readouterr().out)
    run = runs.load_run(bags[2], warn=False)
    assert len(doc) == 1 and doc[0]['name'] == run.name and doc[0]['rows'] == len(run.log)

    def clean(v):
        if isinstance(v, float) and math.isnan(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v
    assert doc[0]['score'] == clean(run.score.as_dict())
    assert len(list((tmp_path / 'figs').glob('*.png'))) == len(figures.FIGURES)


def test_analyze_info_lists_topics_and_what_is_missing(bags, tmp_path, capsys):
    small = runs.write_run_bag(tmp_path / 'small', run_closed_loop({'path': 'square',
                                                                    'laps': 0.1}),
                               topics=['tip', 'joint_states', '/clock'])
    assert cli.main(['info', str(small)]) == 0
    out = capsys.readouterr().out
    assert re.search(r'/tip\s+geometry_msgs/msg/PointStamped\s+\d+', out)
    missing = re.search(r'missing: (.*)', out).group(1).split(', ')
    assert 'controller/status' in missing and 'tip' not in missing
    assert cli.main(['--formats', 'gif', str(small)]) == 2


def test_analyze_into_a_closed_pipe_ends_quietly():
    from pathlib import Path
    import subprocess
    import sys

    sample = Path(__file__).resolve().parents[1] / 'bags' / 'sample'
    p = subprocess.Popen([sys.executable, '-m', 'continuum_control.analysis.cli', str(sample)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.read(10)
    p.stdout.close()          # like `| head -c 10`
    err = p.stderr.read().decode()
    p.wait(timeout=60)
    assert 'Traceback' not in err and 'BrokenPipeError' not in err


def test_analyze_shows_a_failed_run_and_exits_1(tmp_path, capsys):
    """
    Check that a run that fails its score says so and exits 1.

    Issue 22: whoever opens the bag later must not be told a failed run was fine. The table is
    printed all the same.
    """
    log = run_closed_loop({'path': 'square', 'max_steps': 15})
    bag = runs.write_run_bag(tmp_path / 'short', log)
    assert cli.main([str(bag)]) == 1
    out = capsys.readouterr().out
    assert re.search(r'result\s+FAILED', out)
    assert 'FAILED: short: never converged' in out
    assert cli.main([str(bag), '--json']) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc[0]['score']['failed'] is True
    assert doc[0]['score']['fail_reasons'][0].startswith('never converged')
    assert doc[0]['score']['tip_source'] == 'true'


def test_the_paper_figures_as_a_b_c_panels_of_several_runs(bags, tmp_path, capsys):
    """
    Check Figs. 2-4 of the paper for a set of runs, as (a), (b), (c) panels.

    One figure each, one panel per run in order, (a), (b), (c), every series of each panel drawn,
    one legend for the figure; analyze --figures over several bags writes them (PNG and SVG).
    """
    loaded = [runs.load_run(b, warn=False) for b in bags]
    plots = figures.paper_panels(loaded)
    assert [p.name for p in plots] == [f'panels_{n}' for n in figures.PANEL_FIGURES]
    for p in plots:
        titles = [ax.get_title(loc='left') for ax in p.fig.axes]
        assert titles == [f'({c}) {r.log.path.shape} - {r.name}'
                          for c, r in zip('abc', loaded)], titles
        assert all(ax.get_title() == '' for ax in p.fig.axes)   # no second title
    tip = plots[0]
    for c, r in zip('abc', loaded):
        x, z = tip.lines[f'({c}) tracked tip']
        assert len(x) == len(r.log.t)
    assert tip.fig.legends and 'vertices' in [t.get_text() for t in tip.fig.legends[0].texts]
    assert figures.paper_panels(loaded[:1]) == []
    out = tmp_path / 'figs'
    assert cli.main([str(b) for b in bags] + ['--figures', str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    for n in figures.PANEL_FIGURES:
        assert {f'panels_{n}.png', f'panels_{n}.svg'} <= names, names
    assert 'panel figure files (a), (b)' in capsys.readouterr().out
