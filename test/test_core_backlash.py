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
The controller with a dead band (docs/METHOD.md, "Dead band during tracking" and section 9).

The tests cover the model of each output behind its band, the backlash inverse, the band learned
at the reversals, and closed loops with backlash that must not jump off the path. Plain pytest,
in process, no ROS.
"""
from __future__ import annotations

from pathlib import Path

from continuum_control.core.controller import ControllerCore, DeadbandError
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
from continuum_control.core.paramsfile import config_from_yaml
from continuum_control.core.plants import SurrogatePlant
from continuum_control.core.probe import surrogate_jacobian
from continuum_control.core.scoring import score_log
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _spatial(n: int, **over):
    return config_from_yaml(ROOT / 'config' / f'spatial_{n}tendon.yaml',
                            {'tip_noise': 5e-5, 'backlash': 1e-4, **over})


def test_the_output_model_is_the_plants_dead_band():
    """
    Check that the output model is the plant's dead band.

    Observed positions through the model give the plant's outputs (its y_eff) once every tendon
    has crossed its band, whatever the moves.
    """
    b = 1e-4
    cfg = validate({'backlash': b})
    plant = SurrogatePlant(cfg)
    core = ControllerCore(cfg)
    rng = np.random.default_rng(1)
    core.observe(plant.y)
    for _ in range(50):                      # before the band is known: positions kept
        core.observe(plant.step(rng.uniform(-3e-4, 3e-4, 3)).y)
    assert core.outputs is None
    core.set_deadband(np.array([0.0, b, b]))
    assert np.allclose(core.outputs, plant.y_eff, atol=1e-15, rtol=0)
    for _ in range(200):
        core.observe(plant.step(rng.uniform(-1e-4, 1e-4, 3)).y)
        assert np.allclose(core.outputs, plant.y_eff, atol=1e-15, rtol=0)
    assert np.array_equal(core.deadband, [0.0, b, b])


def test_a_zero_or_too_large_band_changes_nothing():
    """
    Check that a band of 0 or one too large changes nothing.

    A band of 0 (the probe's answer without backlash), or one too large to take up in one step,
    leaves every step bit-identical to a core that was never given one.
    """
    cfg = validate({})
    J, K = surrogate_jacobian(cfg)
    big = 0.6 * float(cfg.arr('dy_max').min())   # above BAND_STEP_FRACTION of a step
    for band in ([0.0, 0.0, 0.0], [0.0, big, big]):
        plain, banded = ControllerCore(cfg), ControllerCore(cfg)
        banded.set_probe(0, None, None, None, deadband=np.array(band))
        assert banded.outputs is None and not banded.deadband.any()
        y, tau, x = cfg.y0.copy(), cfg.arr('tau0'), np.zeros(2)
        for k in range(20):
            x_d = np.array([1e-3 * np.sin(0.3 * k), 1e-3 * np.cos(0.3 * k)])
            a = plain.step(x, x_d, tau, y, J, K)
            c = banded.step(x, x_d, tau, y, J, K)
            assert np.array_equal(a.dy, c.dy) and a.code == c.code
            assert np.array_equal(a.qp.tau_pred, c.qp.tau_pred)
            y, x, tau = y + a.dy, x + J @ a.dy, tau + K @ a.dy


@pytest.mark.parametrize('band', [[1e-4, 1e-4], [0.0, np.nan, 1e-4], [0.0, -1e-4, 1e-4]])
def test_an_unusable_band_is_refused(band):
    core = ControllerCore(validate({}))
    with pytest.raises(DeadbandError):
        core.set_deadband(np.array(band))


def test_a_reversal_adds_the_take_up_and_predicts_the_effective_move():
    """
    Check that a reversal adds the take-up and predicts the effective move.

    Driven down (the outputs dragged at y + b/2), a step whose answer goes up commands the whole
    band first; the predicted tensions are those of the effective move only.
    """
    b = 1e-4
    cfg = validate({'backlash': b})
    J, K = surrogate_jacobian(cfg)
    core = ControllerCore(cfg)
    y = cfg.y0.copy()
    for _ in range(5):                       # the tendons pulled down by 0.5 mm
        y = y + np.array([0.0, -1e-4, -1e-4])
        core.observe(y)
    core.set_deadband(np.array([0.0, b, b]))
    e = core.outputs
    assert np.allclose(e[1:], y[1:] + b / 2, atol=1e-15, rtol=0)
    tau = cfg.arr('tau0') + K @ (e - cfg.y0)
    x = J @ (e - cfg.y0)
    # ask for a lateral move that needs the right tendon up, the left down
    res = core.step(x, x + np.array([5e-4, 0.0]), tau, y, J, K)
    u = res.dy - np.where(res.dy > 1e-12, np.r_[0.0, b, b], 0.0)
    assert res.dy[2] > b                     # up: the band, then the move
    assert res.dy[1] < 0.0                   # down: no take-up (already dragged)
    assert np.allclose(res.qp.tau_pred, tau + K @ u, atol=1e-12, rtol=0)


def test_planar_backlash_tensions_predicted_through_the_band():
    """
    The planar surrogate with 0.1 mm backlash.

    Every one-step tension prediction is right within 2 mN (without the dead-band model a reversal
    is K b = 40 mN off).
    """
    log = run_closed_loop(validate({'backlash': 1e-4, 'max_steps': 300}))
    tr = np.flatnonzero(log.tracking)[5:]
    err = np.abs(log.tau_pred[tr[:-1]] - log.tau_true[tr[1:]])[:, 1:]
    assert err.max() < 2e-3


def test_planar_mechanics_backlash_with_delay_stays_in_bounds():
    """
    Check that the planar mechanics plant with backlash and a delay stays in bounds.

    Delay 2 steps and 0.1 mm backlash on the mechanics plant with the measured K: no tension out
    of bounds (without the dead-band model: 141 of the 400 steps).
    """
    log = run_closed_loop(validate({'backlash': 1e-4, 'delay_steps': 2, 'plant': 'mechanics',
                                    'estimate_stiffness': True, 'max_steps': 400}))
    s = score_log(log)
    assert s.tension_violations == 0 and s.slack_steps == 0
    assert s.deviation.max < 2.0


@pytest.mark.parametrize('n, path, seed', [(4, 'helix', 0), (3, 'square', 1)])
def test_spatial_backlash_no_jump_no_slack(n, path, seed):
    """
    Check that the spatial robot with 0.1 mm tendon backlash stays on its path.

    The cases are the 4-tendon helix (without the model: a slack tendon at step 266 and a 73 mm
    jump) and the 3-tendon square at seed 1 (whose probe measures one band 10 % short: learned at
    the reversals). No tension out of bounds, no slack step, the steady-state deviation never
    above 2 mm.
    """
    log = run_closed_loop(_spatial(n, path=path, seed=seed, max_steps=400))
    s = score_log(log)
    assert s.converged
    assert s.slack_steps == 0 and s.tension_violations == 0
    assert s.deviation.max < 2.0 and s.deviation.mean < 0.1


def test_spatial_band_errors_do_not_sound_the_filter_alarm():
    """
    Check that the dead band's errors do not sound the tension filter's alarm.

    The 4-tendon square, 0.1 mm backlash, 0.02 N tension noise (the tension filter runs;
    bench_robustness.py, issue 21), seed 0: the band's errors (a few um of output at 18 N/mm)
    raised the filter's normalised innovations to its change alarm (step 404 of the tracking);
    the stiffness's covariance, widened about home with the stage 16 mm away, put about 300 N of
    uncertainty in the tension margin, the window collapsed and the recovery left the path by
    25 mm. The alarm now weighs the innovations against the band's uncertainty too: no alarm, the
    steady state within 2 mm.
    """
    log = run_closed_loop(_spatial(4, tip_noise=0.0, backlash=1e-4, tension_noise=0.02,
                                   seed=0, max_steps=450))
    s = score_log(log)
    assert s.converged
    assert s.tension_violations == 0 and s.slack_steps == 0
    assert s.deviation.max < 2.0


def test_spatial_recovery_makes_a_small_reversal_rather_than_leave_the_path():
    """
    The 4-tendon square, 0.2 mm backlash, 0.01 N tension noise, seed 2 (issue 21).

    A tendon just reversed sits below its (margined) tension window, and the reversal that would
    lift it is under REVERSE_MIN of the band. Not made, the recovery reached for the directions
    that barely load that tendon (the stage, the opposite pair: 146-266 um steps) and left the path
    by 2.4 mm at tracking step 160 (21 mm later). The reversal is now made when not making it costs
    more than half an s_max of tracking.
    """
    log = run_closed_loop(_spatial(4, tip_noise=0.0, backlash=2e-4, tension_noise=0.01,
                                   seed=2, max_steps=250))
    s = score_log(log)
    assert s.converged
    assert s.tension_violations == 0 and s.slack_steps == 0
    assert s.deviation.max < 2.0


def test_spatial_probe_band_after_a_short_reverse_take_up():
    """
    The 4-tendon robot, 0.2 mm backlash, 0.01 N tension noise, seed 0.

    The reverse take-up of the last tendon ends on a tension's noise before the band is crossed
    (the tip has not moved); the band is then measured through the measuring push (before: 133 um
    instead of 200, the learning at the reversals capped at 25 % of that, and steps out of the
    tension bounds at the first tracking steps).
    """
    log = run_closed_loop(_spatial(4, tip_noise=0.0, backlash=2e-4, tension_noise=0.01,
                                   seed=0, max_steps=5))
    band = log.meta['deadband'][1:]
    assert np.allclose(band, 2e-4, rtol=0.02, atol=0.0), band
