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
Scores that tell the truth (spec section 7).

The true tip and tensions are scored, the measured ones beside; convergence on the path
deviation; held / recovering / frozen counts; the failure rule; ``loop`` exits 1 on a failed
run. No rclpy.
"""
from __future__ import annotations

import dataclasses

from continuum_control.cli.loop import main as loop_main
from continuum_control.core import scoring
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
from continuum_control.core.paths import make_path
from continuum_control.core.scoring import (
    convergence_step,
    format_table,
    longest_true_run,
    score_log,
    score_run,
    ScoringError,
)
from continuum_control.core.status import StepCode
import numpy as np
import pytest


def test_noisy_tip_measured_deviation_is_larger_than_the_true_one():
    log = run_closed_loop(validate({'path': 'square', 'tip_noise': 5e-4, 'seed': 1}))
    s = score_log(log)
    assert s.tip_source == 'true' and s.tension_source == 'true'
    assert s.converged and not s.failed
    # 0.5 mm noise: the measurement looks worse than the tip really is
    assert s.measured_deviation.mean > 1.3 * s.deviation.mean
    assert s.measured_error.rms > s.error.rms
    assert s.measured_edge_deviation.mean > s.edge_deviation.mean
    # the scored series is the truth: the same numbers as scoring x_true as the tip
    m = log.tracking
    alone = score_run(log.x_true[m], log.x_d[m], log.path, log.tau_true[m],
                      log.cfg['tau_min'], log.cfg['tau_max'])
    assert alone.deviation == s.deviation and alone.convergence_step == s.convergence_step
    table = format_table({'square': s})
    assert 'measured deviation mean / rms [mm]' in table and 'scored tip / tensions' in table


def test_tension_noise_measured_violations_exceed_the_true_ones():
    # bounds on the measured tensions as they are (no noise margin): the measured ones sit
    # on the bounds, noise puts them outside more often than the true ones
    log = run_closed_loop(validate({'path': 'circle', 'tension_noise': 0.1, 'seed': 2,
                                    'tension_margin': 0.0}))
    s = score_log(log)
    assert s.tension_source == 'true'
    assert s.measured_tension_violations > s.tension_violations
    m = log.tracking
    assert min(s.tension_min) == pytest.approx(float(log.tau_true[m][:, 1:].min()))
    assert min(s.measured_tension_min) == pytest.approx(float(log.tau[m][:, 1:].min()))


def test_a_run_without_truth_scores_the_measurement_and_says_so():
    log = run_closed_loop(validate({'path': 'square', 'max_steps': 200, 'tip_noise': 2e-4}))
    blind = dataclasses.replace(log, x_true=np.full_like(log.x_true, np.nan), tau_true=None)
    s = score_log(blind)
    assert s.tip_source == s.tension_source == 'measured'
    assert s.measured_deviation == s.deviation and s.measured_error == s.error
    assert s.measured_tension_violations == s.tension_violations
    assert 'measured (no ground truth)' in format_table({'square': s})
    # some rows with truth, some without: those score the truth, and it says 'mixed'
    part = log.x_true.copy()
    rows = np.flatnonzero(log.tracking)
    part[rows[: len(rows) // 2]] = np.nan
    assert score_log(dataclasses.replace(log, x_true=part)).tip_source == 'mixed'


def test_convergence_is_on_the_path_deviation_held_for_20_steps():
    # 2.5 mm per step: the lagged error e_k stays above 2 mm, the tip is on the path
    log = run_closed_loop(validate({'path': 'circle', 'ref_spacing': 0.0025,
                                    's_max': 0.003}))
    s = score_log(log)
    assert s.converged and not s.failed, s.fail_reasons
    assert s.error.mean > 2.0 and s.deviation.mean < 0.5
    # the rule itself: a dip shorter than 21 steps below 2 mm does not count
    d = np.full(100, 0.01)
    d[10:25] = 0.001      # 15 steps
    d[40:61] = 0.001      # 21 steps: k = 40 .. 60
    assert convergence_step(d) == 40
    d[60] = 0.003
    assert convergence_step(d) == -1
    assert convergence_step(np.full(20, 0.0)) == -1          # shorter than the window
    assert convergence_step(np.r_[np.nan, np.zeros(21)]) == 1  # NaN is not below


def test_longest_true_run():
    assert longest_true_run([]) == 0
    assert longest_true_run([False, True, True, False, True]) == 2
    assert longest_true_run([True] * 5) == 5


def _frozen_log():
    """
    Return a converged square run whose tracking steps 60..259 are HELD (dy = 0).

    The run also has a RECOVERING stretch and a SOLVED step without motion.
    """
    log = run_closed_loop(validate({'path': 'square', 'max_steps': 400}))
    codes, dy = log.qp_code.copy(), log.dy.copy()
    tr = np.flatnonzero(log.tracking)
    held = tr[60:260]
    codes[held] = StepCode.HELD_INFEASIBLE
    dy[held] = 0.0
    codes[tr[300:310]] = StepCode.RECOVERING       # moves: not held, not frozen
    dy[tr[270:275]] = 0.0                          # SOLVED, no motion: frozen, not held
    return dataclasses.replace(log, qp_code=codes, dy=dy)


def test_a_frozen_run_fails_and_counts_its_longest_frozen_stretch():
    s = score_log(_frozen_log())
    assert s.converged                            # it tracked before and after
    assert s.held_steps == 200 and s.recovering_steps == 10
    assert s.longest_frozen == 200
    assert s.failed and len(s.fail_reasons) == 1
    assert 'held for 200 of 400 tracking steps' in s.fail_reasons[0]
    assert s.status_counts['HELD_INFEASIBLE'] == 200 and s.status_counts['RECOVERING'] == 10
    table = format_table({'square': s})
    assert 'FAILED' in table and 'held / recovering steps' in table
    assert scoring.failure_lines({'square': s}) == [f'FAILED: square: {s.fail_reasons[0]}']


def test_held_up_to_5_percent_passes():
    base = run_closed_loop(validate({'path': 'square', 'max_steps': 400}))
    tr = np.flatnonzero(base.tracking)
    for n_held, failed in ((20, False), (21, True)):      # 5 % of 400 = 20
        codes = base.qp_code.copy()
        codes[tr[100:100 + n_held]] = StepCode.HELD_NOT_SOLVED
        s = score_log(dataclasses.replace(base, qp_code=codes))
        assert s.held_steps == n_held and s.failed is failed


def test_a_probe_failed_run_fails():
    log = run_closed_loop(validate({'plant': 'mechanics', 'probe_delta': [5e-4] * 3}))
    assert (log.qp_code == StepCode.PROBE_FAILED).any()
    s = score_log(log)
    assert s.failed and s.probe_failed and s.steps == 0
    assert len(s.fail_reasons) == 1 and s.fail_reasons[0].startswith('the probe failed')
    assert 'tension' in s.fail_reasons[0]          # the probe's own reason
    # score_run directly: a probe failure fails even a run that converged
    ok = run_closed_loop(validate({'path': 'square', 'max_steps': 200}))
    m = ok.tracking
    s2 = score_run(ok.x[m], ok.x_d[m], ok.path, ok.tau[m], 0.3, 3.0, probe_failed=True)
    assert s2.converged and s2.failed and s2.fail_reasons == ['the probe failed']


def test_a_run_that_never_converges_fails_with_the_reason():
    log = run_closed_loop(validate({'path': 'square', 'max_steps': 15}))
    s = score_log(log)
    assert not s.converged and s.failed
    assert s.fail_reasons[0].startswith('never converged')


def test_mismatched_rows_are_a_scoring_error():
    p = make_path('square', 0.05, 0.0005)
    with pytest.raises(ScoringError, match='x_true'):
        score_run(np.zeros((5, 2)), np.zeros((5, 2)), p, np.ones((5, 3)), 0.3, 3.0,
                  x_true=np.zeros((4, 2)))


def test_loop_exits_1_on_a_failed_run(capsys):
    assert loop_main(['--path', 'square', '--set', 'max_steps=15', '--quiet']) == 1
    cap = capsys.readouterr()
    assert 'FAILED: square: never converged' in cap.err
    assert 'result' in cap.out and 'FAILED' in cap.out
    assert loop_main(['--path', 'square', '--plant', 'mechanics', '--set',
                      'probe_delta=[5e-4, 5e-4, 5e-4]', '--quiet']) == 1
    assert 'FAILED: square: the probe failed' in capsys.readouterr().err


def test_a_controller_fault_fails_the_run_and_names_itself():
    """
    Check that a controller fault fails the run and names itself.

    FAULT_REFUSED on a tracking row (the controller held for good on refused measurements) fails
    the run with that reason, even when the tip had converged and the fault came too late to make
    the held share large.
    """
    log = run_closed_loop(validate({'path': 'square', 'max_steps': 400}))
    assert not score_log(log).failed
    codes, dy = log.qp_code.copy(), log.dy.copy()
    tr = np.flatnonzero(log.tracking)
    codes[tr[390:]] = StepCode.FAULT_REFUSED
    dy[tr[390:]] = 0.0
    s = score_log(dataclasses.replace(log, qp_code=codes, dy=dy))
    assert s.failed and s.converged
    assert any('controller fault from tracking step 390' in r for r in s.fail_reasons), \
        s.fail_reasons
    assert s.status_counts['FAULT_REFUSED'] == 10
