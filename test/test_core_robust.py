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
Robust control mechanisms (issue 7), each pinned on its own.

The delay the probe measures, the dead-band probe, the tightened bounds, the controller's
prediction across the delay, the estimator's pairing across it and its dead-band skip, the trust
factor.
"""
from continuum_control.core.controller import ControllerCore
from continuum_control.core.estimator import ModelEstimator
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
from continuum_control.core.plants import make_plant
from continuum_control.core.probe import Probe
from continuum_control.core.qp import QPBounds
from continuum_control.core.status import EstimatorCode, StepCode
import numpy as np
import pytest


def run_probe(cfg):
    plant = make_plant(cfg)
    probe = Probe(cfg)
    meas = plant.reset()
    for _ in range(5000):
        if probe.done or (probe.failed and not np.any(probe.offset)):
            break
        meas = plant.step(probe.command(meas.x, meas.tau))
    return probe, plant


@pytest.mark.parametrize('plant', ['surrogate', 'mechanics'])
@pytest.mark.parametrize('delay', [0, 1, 3, 7])
def test_probe_measures_the_delay(plant, delay):
    probe, _ = run_probe(validate({'plant': plant, 'delay_steps': delay}))
    assert probe.done and probe.report.delay == delay and probe.report.delay_measured


def test_probe_takes_a_given_delay_and_measures_the_delay_under_tip_noise():
    probe, _ = run_probe(validate({'delay_steps': 2, 'measurement_delay': 2}))
    assert probe.report.delay == 2 and not probe.report.delay_measured
    probe, _ = run_probe(validate({'delay_steps': 2, 'tip_noise': 2e-4, 'seed': 3}))
    assert probe.report.delay == 2


@pytest.mark.parametrize('plant', ['surrogate', 'mechanics'])
def test_dead_band_probe_grows_through_it_and_measures_the_true_columns(plant):
    cfg = validate({'plant': plant, 'backlash': 2e-4})
    probe, p = run_probe(cfg)
    ref, _ = run_probe(validate({'plant': plant}))
    assert probe.done, probe.reason
    np.testing.assert_allclose(probe.J, ref.J, rtol=0.05, atol=0.02)
    np.testing.assert_allclose(probe.report.deadband[1:], 2e-4, rtol=0.1)
    assert probe.report.deadband[0] == 0.0
    assert np.all(np.linalg.norm(probe.J, axis=0) > 0.5)       # no zero column
    assert 'dead band' in probe.reason


def test_delay_beyond_the_probe_window_stops_it_and_says_how_late():
    probe, _ = run_probe(validate({'delay_steps': 12}))
    assert probe.failed and '12 steps late' in probe.reason
    assert 'probe_max_delay' in probe.reason and not np.any(probe.offset)
    probe, _ = run_probe(validate({'delay_steps': 12, 'probe_max_delay': 15}))
    assert probe.done and probe.report.delay == 12


def test_dead_band_beyond_the_limit_stops_the_probe_naming_the_actuator():
    probe, _ = run_probe(validate({'backlash': 5e-3}))
    assert probe.failed and not probe.done
    assert 'tendon_left' in probe.reason and 'no answer above the noise' in probe.reason
    assert not np.any(probe.offset)                                 # back home


def test_probe_measures_tension_noise_and_the_bounds_are_tightened_by_it():
    cfg = validate({'tension_noise': 0.05, 'seed': 1})
    probe, _ = run_probe(cfg)
    s = probe.report.sigma_tau
    assert s[1:] == pytest.approx([0.05, 0.05], rel=0.35)
    ctrl = ControllerCore(cfg)
    ctrl.set_probe(0, s)
    lo, hi = ctrl.bounds.tension_limits()
    np.testing.assert_allclose(lo, 0.3 + 3.0 * s)
    np.testing.assert_allclose(hi, 3.0 - 3.0 * s)
    # a margin wider than the band leaves the midpoint, never a crossed interval
    b = QPBounds(1.0, 1.2, -np.ones(3), np.ones(3), -np.ones(3), np.ones(3), 0.5)
    lo, hi = b.tension_limits()
    np.testing.assert_allclose(lo, 1.1) and np.testing.assert_allclose(hi, 1.1)


def test_controller_predicts_the_present_across_the_delay():
    """With d increments in flight the step answers x + J s, not the stale x."""
    cfg = validate()
    J = np.array([[0.0, -20.0, 20.0], [1.0, -12.5, -12.5]])
    K = np.diag(cfg.arr('stiffness'))
    a, b = ControllerCore(cfg), ControllerCore(cfg)
    a.set_probe(2)
    s = np.array([0.0, -1e-5, 1e-5])
    y0 = cfg.y0
    for c in (a, b):     # the actuators moved s over the last two steps
        c.observe(y0)
        c.observe(y0 + s / 2)
    x = np.zeros(2)
    x_d = np.array([4e-4, 0.0])
    ra = a.step(x, x_d, cfg.arr('tau0'), y0 + s, J, K)
    np.testing.assert_allclose(a.in_flight(), s, atol=1e-18)
    rb = b.step(x + J @ s, x_d, cfg.arr('tau0') + K @ s, y0 + s, J, K)
    np.testing.assert_allclose(ra.dx_cmd, rb.dx_cmd, atol=1e-12)
    np.testing.assert_allclose(ra.dy, rb.dy, atol=1e-9)


def test_estimator_pairs_each_increment_with_the_motion_it_caused_d_steps_later():
    J = np.array([[0.0, -20.0, 20.0], [1.0, -12.5, -12.5]])
    cfg = validate({'measurement_delay': 3})
    rng = np.random.default_rng(0)
    est = ModelEstimator(cfg)
    est.set_probe(3)
    est.initialise(J * 0.8)
    dys = [rng.normal(size=3) * np.array([2e-3, 1e-4, 1e-4]) for _ in range(400)]
    codes = []
    for k, dy in enumerate(dys):
        caused = dys[k - 3] if k >= 3 else np.zeros(3)   # the motion seen now
        codes.append(est.update(dy, J @ caused, np.zeros(3)).code)
    assert codes[:3] == [EstimatorCode.NO_PAIR] * 3
    np.testing.assert_allclose(est.J, J, rtol=0.02, atol=0.05)
    # the same data paired without the delay does not converge to J
    wrong = ModelEstimator(validate())
    wrong.initialise(J * 0.8)
    for k, dy in enumerate(dys):
        wrong.update(dy, J @ (dys[k - 3] if k >= 3 else np.zeros(3)), np.zeros(3))
    assert np.abs(wrong.J - J).max() > 1.0


def test_estimator_skips_inside_the_dead_band_after_a_reversal():
    J = np.array([[0.0, -20.0, 20.0], [1.0, -12.5, -12.5]])
    est = ModelEstimator(validate())
    est.set_probe(0, deadband=np.array([0.0, 2e-4, 2e-4]))
    est.initialise(J)
    up = np.array([0.0, 1e-4, 0.0])
    for _ in range(5):
        assert est.update(up, J @ up, np.zeros(3)).code == EstimatorCode.UPDATED
    # reversal: the first 2e-4 of travel move nothing; those steps must not shrink J
    for _ in range(2):
        r = est.update(-up, np.zeros(2), np.zeros(3))
        assert r.code == EstimatorCode.SKIPPED and 'dead band' in r.reason
    assert est.update(-up, J @ -up, np.zeros(3)).code == EstimatorCode.UPDATED
    np.testing.assert_allclose(est.J, J, atol=1e-9)


def test_trust_factor_names_a_tension_mismatch_and_recovers_without_deadlock():
    """The paper's K on the mechanics plant: the tensions answer ~40x what K says."""
    log = run_closed_loop(validate({'plant': 'mechanics', 'path': 'square', 'max_steps': 300}))
    codes = log.qp_code[log.tracking]
    assert not np.any([StepCode(int(c)).held for c in codes])
    assert np.any(codes == StepCode.RECOVERING)
    K = np.diag([90.0, 400.0, 400.0])
    J = np.array([[0.0, -14.0, 14.0], [1.0, -0.2, -0.2]])
    y0 = validate().y0
    # online: the plant answers 16 N/mm per tendon where K says 0.4
    c = ControllerCore(validate({'plant': 'mechanics'}))
    tau, y = np.full(3, 1.65), y0.copy()
    for k in range(4):
        r = c.step(np.zeros(2), np.array([0.0, -1e-3 if k % 2 else 1e-3]), tau, y, J, K)
        tau = tau + np.diag([15.0, 16000.0, 16000.0]) @ r.dy
        y = y + r.dy
    assert c.trust > 10 and 'tension mismatch' in r.reason
    # one disturbance (a tension jump with nothing commanded to cause it) does not move it
    d = ControllerCore(validate())
    tau, y = np.full(3, 1.65), y0.copy()
    for k in range(6):
        r = d.step(np.zeros(2), np.array([1e-4, 0.0]), tau, y, J, K)
        tau = tau + K @ r.dy + (np.array([0.0, 0.5, 0.0]) if k == 3 else 0.0)
        y = y + r.dy
    assert d.trust == pytest.approx(1.0)
    # from the probe: a measured K far stiffer than the one used starts the factor there
    e = ControllerCore(validate())
    e.set_probe(0, None, np.diag([15.0, 16000.0, 16000.0]), K)
    assert e.trust == pytest.approx(40.0)


def test_a_live_tau_max_below_a_present_tension_is_brought_down_at_the_step_limit():
    cfg = validate()
    plant = make_plant(cfg)
    ctrl = ControllerCore(cfg)
    J, K = plant.jacobian(), np.diag(cfg.arr('plant_stiffness'))
    meas = plant.reset()
    x_d = np.array([0.075, 0.0])  # far right: the right tendon ends above 2.1 N
    for _ in range(300):
        meas = plant.step(ctrl.step(meas.x, x_d, meas.tau, meas.y, J, K).dy)
    before = float(meas.tau[2])
    assert before > 2.1
    ctrl.configure(cfg.with_(tau_max=1.8))
    codes, reasons = [], []
    for _ in range(8):
        r = ctrl.step(meas.x, x_d, meas.tau, meas.y, J, K)
        codes.append(r.code)
        reasons.append(r.reason)
        meas = plant.step(r.dy)
    assert codes[0] == StepCode.RECOVERING and 'tension 2' in reasons[0]
    assert not any(c.held for c in codes)
    # 400 N/m at 1 mm per step: at most 0.4 N down per step, and nothing slower
    need = int(np.ceil((before - 1.8) / 0.4))
    assert all(c == StepCode.RECOVERING for c in codes[:need])
    assert codes[-1] == StepCode.SOLVED
    assert meas.tau_true[2] <= 1.8 + 1e-4
