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

"""paper_compare: our figures beside the paper's claims (spec section 7)."""
import dataclasses

from continuum_control.analysis import paper
from continuum_control.analysis.runs import write_run_bag
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
from continuum_control.core.scoring import score_log
from continuum_control.core.status import StepCode


def test_in_process_comparison_has_every_claim(capsys):
    assert paper.main(['--in-process']) == 0
    out = capsys.readouterr().out
    for path in ('circle', 'pentagon', 'square'):
        assert path in out
    assert 'steady-state deviation [mm]' in out and 'edge deviation [mm]' in out
    assert '0.3-0.4' in out and '1-3' in out and '>= 0.3' in out
    assert 'worse' not in out          # defaults: as good as or better than the paper


def test_verdicts_follow_the_claimed_ranges():
    assert paper._verdict(0.05, 1.0, 3.0) == 'better'
    assert paper._verdict(2.0, 1.0, 3.0) == 'as the paper'
    assert paper._verdict(3.5, 1.0, 3.0) == 'worse'
    assert paper._verdict(float('nan'), 1.0, 3.0) == 'not converged'


def test_scores_recorded_bags(tmp_path, capsys):
    bags, want = [], {}
    for path in ('pentagon', 'square'):
        log = run_closed_loop(validate({'path': path, 'max_steps': 250, 'tip_noise': 5e-5}))
        bags.append(str(write_run_bag(tmp_path / path, log)))
        want[path] = score_log(log)
    assert paper.main(['--bags', *bags]) == 0
    out = capsys.readouterr().out
    rows = paper.comparison_rows(want)
    for row in rows:
        assert row[3] in out   # the bag-scored figures equal the in-process ones
    assert paper.main(['--bags', str(tmp_path / 'nope')]) == 1


def test_a_failed_run_is_judged_failed_not_on_its_deviation(tmp_path, capsys):
    log = run_closed_loop(validate({'path': 'square', 'max_steps': 300}))
    codes = log.qp_code.copy()
    codes[log.tracking.nonzero()[0][100:200]] = StepCode.HELD_INFEASIBLE   # held 33 %
    held = dataclasses.replace(log, qp_code=codes)
    s = score_log(held)
    assert s.failed and s.edge_deviation.mean < 0.4      # its deviation alone would pass
    rows = paper.comparison_rows({'square': s})
    assert rows and all(r[4] == 'FAILED' for r in rows)
    bag = write_run_bag(tmp_path / 'square', held)
    assert paper.main(['--bags', str(bag)]) == 1
    cap = capsys.readouterr()
    assert 'FAILED: square: held for 100 of 300 tracking steps' in cap.err


def test_better_only_on_a_set_up_at_least_as_hard_as_the_papers():
    """
    The paper simulated the affine map and does not state its noise.

    A noiseless surrogate run below the paper's range is 'lower (easier set-up)', not 'better'; a
    nonlinear plant or any noise may be called better. Both set-ups are printed.
    """
    easy = validate({'path': 'square', 'max_steps': 300})
    hard = validate({'path': 'square', 'max_steps': 300, 'tip_noise': 5e-5})
    assert not paper.at_least_as_hard(easy) and paper.at_least_as_hard(hard)
    assert paper.at_least_as_hard(validate({'plant': 'mechanics'}))
    assert not paper.at_least_as_hard(None)
    s = score_log(run_closed_loop(easy))
    row = {r[1]: r for r in paper.comparison_rows({'square': s}, setups={'square': easy})}
    assert row['edge deviation [mm]'][4] == paper.LOWER
    row = {r[1]: r for r in paper.comparison_rows({'square': s}, setups={'square': hard})}
    assert row['edge deviation [mm]'][4] == 'better'
    text = paper.format_comparison({'square': s}, setups={'square': hard})
    assert 'set-up, the paper: simulation of the affine surrogate map' in text
    assert 'set-up, this run (square): surrogate plant, 0.05 mm tip noise' in text


def test_sub_mm_is_said_of_the_mean_and_p95_and_a_larger_max_is_named():
    s = score_log(run_closed_loop(validate({'path': 'circle', 'max_steps': 400})))
    assert s.error.mean < 1.0 and s.error.p95 < 1.0 and s.error.max > 1.0
    row = next(r for r in paper.comparison_rows({'circle': s})
               if r[1] == 'steady-state error e [mm]')
    assert row[4] == paper.SUB_MM_P95 and f'max {s.error.max:.3f}' in row[3]
