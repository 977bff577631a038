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
The tension filter for noisy load cells and the estimator's change detection.

The filter is core/tension.py (docs/METHOD.md section 8). The tests are decisions on synthetic
data: milliseconds, no rclpy.
"""
from __future__ import annotations

from continuum_control.core.controller import ControllerCore
from continuum_control.core.estimator import ChangeDetector
from continuum_control.core.params import validate
from continuum_control.core.tension import NOISY_TAU, TensionFilter, TensionFilterError
import numpy as np
import pytest

K_TRUE = np.array([[15.0, 0.0, 0.0], [0.0, 15771.0, 15562.0], [0.0, 15562.0, 15771.0]])
Y0 = np.array([0.0, 0.28, 0.28])
SCALE = np.full(3, 1e-3)


def _walk(rng, steps, step=2e-5):
    """Positions (steps, 3) [m]: a differential wander of the tendons, the stage still."""
    d = np.cumsum(rng.normal(0.0, step, steps))
    return Y0 + np.column_stack([np.zeros(steps), -d, d])


def test_the_estimate_is_better_than_the_reading_and_consistent():
    rng = np.random.default_rng(0)
    sigma = 0.05
    K0 = K_TRUE * np.array([1.0, 1.02, 0.98])    # 2 % off: the differential mode 60 % off
    f = TensionFilter(np.full(3, sigma), SCALE, Y0, K0, tau0=np.full(3, 1.6))
    Y = _walk(rng, 1500)
    tau0 = np.array([1.65, 1.65, 1.65])
    z, err = [], []
    for y in Y:
        true = tau0 + K_TRUE @ (y - Y0)
        f.update(y, true + rng.normal(0.0, sigma, 3))
        est, var = f.predict(y)
        err.append(est - true)
        z.append((est - true) / np.sqrt(var))
    err, z = np.array(err[500:]), np.array(z[500:])
    assert np.sqrt(np.mean(err ** 2)) < 0.3 * sigma       # far below the sensor's noise
    assert 0.5 < np.sqrt(np.mean(z ** 2)) < 1.5           # its variance says so
    diff = (f.K[1, 1] - f.K[1, 2]) / (K_TRUE[1, 1] - K_TRUE[1, 2])
    assert abs(diff - 1.0) < 0.1                          # the differential mode learnt


def test_a_stiffness_change_sounds_the_alarm_and_is_relearnt():
    rng = np.random.default_rng(1)
    f = TensionFilter(np.full(3, 0.02), SCALE, Y0, K_TRUE, tau0=np.full(3, 1.65))
    Y = _walk(rng, 2000, 5e-5)
    K2 = K_TRUE.copy()
    K2[1:, 1:] += np.array([[100.0, -100.0], [-100.0, 100.0]])   # differential x2
    for k, y in enumerate(Y):
        K = K_TRUE if k < 1000 else K2
        f.update(y, 1.65 + K @ (y - Y0) + rng.normal(0.0, 0.02, 3))
        if k == 999:
            assert f.changes == 0
    assert f.changes >= 1
    assert abs((f.K[1, 1] - f.K[1, 2]) / (K2[1, 1] - K2[1, 2]) - 1.0) < 0.15


def test_bad_inputs_are_refused():
    with pytest.raises(TensionFilterError):
        TensionFilter(np.full(3, 0.0), SCALE, Y0, K_TRUE)
    f = TensionFilter(np.full(3, 0.01), SCALE, Y0, K_TRUE)
    with pytest.raises(TensionFilterError):
        f.update(np.zeros(2), np.zeros(3))
    f.update(Y0, np.array([np.nan, 1.0, 1.0]))   # a non-finite reading is skipped
    assert f.updates == 0


def test_the_controller_filters_only_noisy_tensions():
    cfg = validate({})
    c = ControllerCore(cfg)
    c.set_probe(0, np.full(3, 1e-5), K_TRUE, K_TRUE)   # a noise-free probe: the floor
    assert c.tfilter is None
    c = ControllerCore(cfg)
    for k in range(60):      # a probe: each actuator pushed in turn, noise-free readings
        y = Y0.copy()
        y[(k // 20) % 3] += [5e-4, 2e-5, 2e-5][(k // 20) % 3] * (k % 2)
        c.observe(y, 1.65 + K_TRUE @ (y - Y0))
    c.set_probe(0, np.full(3, 10 * NOISY_TAU), K_TRUE, K_TRUE)
    assert c.tfilter is not None and c.tfilter.updates == 59   # the probe's data taken
    J = np.array([[0.0, -40.0, 40.0], [1.0, -12.5, -12.5]])
    r = c.step(np.zeros(2), np.array([0.001, 0.0]), np.full(3, 1.65), Y0, J, K_TRUE)
    assert r.dy.shape == (3,) and np.isfinite(r.dy).all()
    lo, hi = c.bounds.tension_limits()
    # the margin is of the estimate, far below 4.5 sigma of the sensor
    assert (lo - 0.3 < 4.5 * 10 * NOISY_TAU).all() and (lo > 0.3).all()


def test_change_detection_sounds_on_a_gain_step_not_on_noise():
    rng = np.random.default_rng(2)
    det = ChangeDetector(sigma=1e-4)
    pred = np.array([5e-4, 0.0])
    for _ in range(500):   # noise only: the residual is the noise of a difference
        assert not det.check(rng.normal(0.0, 1e-4 * np.sqrt(2.0), 2), pred)
    alarms = [det.check(pred * 1.0, pred) for _ in range(10)]   # the tip moves twice as far
    assert any(alarms) and det.changes == 1


def test_a_known_model_error_does_not_sound_the_alarm():
    """
    Check that a known model error does not sound the alarm once its variance is given.

    Readings whose model carries a known error beyond the filter's (the dead band's: a few um of
    output at 18 N/mm, here an offset of 2.5 sigma that persists for 20 steps at a time) sound
    the alarm unless the error's variance is given (``extra_var``); a real change still sounds it
    then.
    """
    rng = np.random.default_rng(2)
    sigma, bias = 0.02, 0.05
    Y = _walk(rng, 1500, 5e-5)
    off = np.repeat(rng.choice([-bias, bias], size=(len(Y) // 20 + 1, 3)), 20, axis=0)
    runs = {}
    for extra in (None, np.full(3, bias ** 2)):
        f = TensionFilter(np.full(3, sigma), SCALE, Y0, K_TRUE, tau0=np.full(3, 1.65))
        for k, y in enumerate(Y):
            f.update(y, 1.65 + K_TRUE @ (y - Y0) + off[k] + rng.normal(0.0, sigma, 3), extra)
        runs['none' if extra is None else 'given'] = f.changes
    assert runs['none'] >= 1 and runs['given'] == 0
    f = TensionFilter(np.full(3, sigma), SCALE, Y0, K_TRUE, tau0=np.full(3, 1.65))
    K2 = K_TRUE.copy()
    K2[1:, 1:] += np.array([[100.0, -100.0], [-100.0, 100.0]])   # differential x2
    for k, y in enumerate(Y):
        K = K_TRUE if k < 750 else K2
        f.update(y, 1.65 + K @ (y - Y0) + rng.normal(0.0, sigma, 3), np.full(3, bias ** 2))
    assert f.changes >= 1


def test_the_sensor_noise_is_learnt_from_the_innovations():
    """
    Check that the sensor noise is learnt from the innovations.

    A probe that under-estimated the load cells' noise (0.07 N for 0.1 N: 20 readings at rest)
    would hold the normalised innovations near 2 for good, and their misfit would widen the
    margin in jumps; R is learnt (R_GAIN) and the innovations come back to 1.
    """
    rng = np.random.default_rng(3)
    sigma = 0.1
    f = TensionFilter(np.full(3, 0.07), SCALE, Y0, K_TRUE, tau0=np.full(3, 1.65))
    nis = []
    for y in _walk(rng, 1500, 5e-5):
        f.update(y, 1.65 + K_TRUE @ (y - Y0) + rng.normal(0.0, sigma, 3))
        nis.append(f.nis)
    np.testing.assert_allclose(np.sqrt(f.R), sigma, rtol=0.15)
    assert 0.8 < np.mean(nis[500:]) < 1.2
    assert not np.any(f.misfit > 0.0) and f.changes == 0


def test_with_the_filter_the_probe_k_does_not_start_the_trust_factor():
    """
    The QP's K is the filter's own (from the probe's K).

    A probe K mostly of noise (5x the configured norm at 0.1 N) must not scale it (measured: a
    factor 5.7, never relaxed, held the surrogate circle 3.3 mm off on average). Quiet load cells:
    as before.
    """
    K = np.diag([90.0, 400.0, 400.0])
    c = ControllerCore(validate({}))
    c.set_probe(0, np.full(3, 0.1), 5.0 * K, K)
    assert c.tfilter is not None and c.trust == 1.0
    d = ControllerCore(validate({}))
    d.set_probe(0, np.full(3, 1e-5), 5.0 * K, K)
    assert d.tfilter is None and d.trust == pytest.approx(5.0)
