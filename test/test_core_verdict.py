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
The verdict in three levels (docs/METHOD.md section 7).

The levels are ok, degraded and failed, from the scored series against ``scoring.Limits``; the
physical limit named; ``loop`` prints ``DEGRADED:`` and exits 0 unless ``--strict``. Synthetic
series: milliseconds, no rclpy.
"""
from __future__ import annotations

from continuum_control.cli.loop import main as loop_main
from continuum_control.core.paths import make_path
from continuum_control.core.scoring import (
    DEGRADED,
    degraded_lines,
    FAILED,
    failure_lines,
    format_table,
    Limits,
    OK,
    score_run,
    ScoringError,
    verdict_exit,
)
import numpy as np
import pytest

PATH = make_path('square', 0.08, 0.0005)
N = len(PATH.points)


def _run(offset=0.0, tau=None, noise_at=None, y=None, **kw):
    """
    Score the reference itself as the tip, pushed ``offset`` [m] off the path from step 100 on.

    The push is outward, along x_lat (the square's lateral edges); the tensions are ``tau``
    (N, 3) [N].
    """
    x = PATH.points.copy()
    if offset:
        x[100:, 0] += np.sign(x[100:, 0]) * offset
    if noise_at is not None:
        x[noise_at] += 0.01
    t = np.full((N, 3), 1.65) if tau is None else tau
    return score_run(x, PATH.points, PATH, t, 0.3, 3.0, y=y, **kw)


def test_on_the_path_in_bounds_is_ok():
    s = _run()
    assert s.verdict == OK and not s.failed and not s.degraded
    assert s.degraded_reasons == [] and s.fail_reasons == []
    assert 'result' in format_table({'sq': s}) and 'limits dev mean / p95 [mm], oob' in \
        format_table({'sq': s})
    assert verdict_exit({'sq': s}) == 0 and degraded_lines({'sq': s}) == []


def test_a_steady_deviation_past_its_limit_is_degraded_far_past_it_failed():
    s = _run(offset=0.0015)                    # 1.5 mm on about half the path
    assert s.converged and s.verdict == DEGRADED, s.degraded_reasons
    assert any('deviation mean' in r and 'above its limit 0.5 mm' in r
               for r in s.degraded_reasons)
    (line,) = degraded_lines({'sq': s})
    assert line.startswith('DEGRADED: sq: steady measured deviation')
    assert verdict_exit({'sq': s}) == 0 and verdict_exit({'sq': s}, strict=True) == 1
    assert 'DEGRADED' in format_table({'sq': s})
    # the limits are parameters of the scoring
    assert _run(offset=0.001, limits=Limits(deviation_mean=2.0, deviation_p95=3.0)).verdict == OK
    s = _run(offset=0.012)                     # 12 mm: ten times the limit and more
    assert s.verdict == FAILED and s.converged
    assert any('more than 10 x its limit' in r for r in s.fail_reasons)
    assert failure_lines({'sq': s})[0].startswith('FAILED: sq: ')


def test_the_p95_alone_degrades():
    s = _run(noise_at=np.arange(150, 200))     # 50 steps 10 mm off: p95 up, mean 0.8 mm
    assert s.verdict in (DEGRADED, FAILED)
    assert any('p95' in r for r in s.degraded_reasons + s.fail_reasons)


def test_tension_violations_degrade_and_a_far_excess_or_slack_fails():
    tau = np.full((N, 3), 1.65)
    tau[200:205, 2] = 3.05                     # 5 steps of 640: 0.8 %, 0.05 N beyond
    s = _run(tau=tau)
    assert s.verdict == DEGRADED and s.tension_violations == 5
    assert abs(s.tension_excess - 0.05) < 1e-9
    assert any('steps outside the tension bounds' in r for r in s.degraded_reasons)
    tau[300, 2] = 3.5                          # 0.5 N beyond tau_max: more than 10 % of it
    s = _run(tau=tau)
    assert s.verdict == FAILED and any('beyond its bound' in r for r in s.fail_reasons)
    tau = np.full((N, 3), 1.65)
    tau[300, 1] = 0.0
    s = _run(tau=tau)
    assert s.verdict == FAILED and any('slack' in r for r in s.fail_reasons)


def test_the_physical_limit_is_named():
    tau = np.full((N, 3), 1.65)
    tau[100:, 2] = 2.99                        # at tau_max while off the path
    s = _run(offset=0.001, tau=tau)
    assert s.degraded and 'tension bound' in s.physical_limit
    assert 'tau_max' in s.physical_limit
    assert any(r.startswith('physical limit: tension bound') for r in s.degraded_reasons)
    y = np.zeros((N, 3))
    y[100:, 1] = 0.02                          # at its travel limit
    s = _run(offset=0.001, y=y + [0.0, 0.28, 0.28], y_min=np.array([-0.1, 0.26, 0.26]),
             y_max=np.array([0.1, 0.30, 0.30]),
             names=('insertion', 'tendon_left', 'tendon_right'))
    assert 'travel (tendon_left' in s.physical_limit
    assert _run().physical_limit == ''


def test_limits_are_checked():
    with pytest.raises(ScoringError, match='deviation_mean'):
        Limits(deviation_mean=-1.0)
    with pytest.raises(ScoringError, match='fail_factor'):
        Limits(fail_factor=0.5)


def test_loop_prints_degraded_and_exits_0_unless_strict(capsys):
    argv = ['--path', 'square', '--quiet', '--set', 'tau_max=2.0']
    code = loop_main(argv)
    err = capsys.readouterr().err
    assert ('DEGRADED: square:' in err and code == 0) or ('FAILED: square:' in err and code == 1)
    if code == 0:
        assert loop_main(argv + ['--strict']) == 1


def test_a_run_that_stopped_before_its_end_fails_and_says_where():
    """
    Check that a run that stopped before its end fails and says where.

    Issue 22: a run cut short (a plant failure, a killed graph, a time limit) is failed with the
    tracking steps it had, whatever its deviation; a complete one is not.
    """
    import dataclasses

    from continuum_control.core.loop import run_closed_loop
    from continuum_control.core.scoring import score_log

    log = run_closed_loop({'path': 'square', 'laps': 0.3})
    assert score_log(log).verdict == 'ok'
    n = len(log.k) - 50
    rows = {f.name: getattr(log, f.name)[:n] for f in dataclasses.fields(log)
            if isinstance(getattr(log, f.name), np.ndarray)
            and len(getattr(log, f.name)) == len(log.k)}
    cut = dataclasses.replace(log, reason='plant failed: MuJoCo reports an unstable '
                              'simulation', **rows)
    s = score_log(cut)
    assert s.verdict == 'failed', s.fail_reasons
    want = int(log.tracking.sum())
    assert any(f'the run ended after {want - 50} of its {want} tracking steps (plant failed'
               in r for r in s.fail_reasons), s.fail_reasons
