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

"""The secant Jacobian update (eq. 11-13) against its definition."""
from continuum_control.core.estimator import (
    clip_update,
    column_norms,
    EstimatorError,
    min_norm_update,
    ModelEstimator,
    SecantEstimator,
)
from continuum_control.core.params import validate
from continuum_control.core.status import EstimatorCode
import numpy as np
import pytest


@pytest.mark.parametrize('m,n', [(2, 3), (3, 3), (3, 5), (1, 4)])
def test_min_norm_update_meets_secant_and_is_minimum_norm(m, n):
    rng = np.random.default_rng(m * 10 + n)
    Jh = rng.normal(size=(m, n))
    v = rng.normal(size=n)
    d = rng.normal(size=m)
    dJ = min_norm_update(Jh, v, d)
    # secant condition before clipping
    np.testing.assert_allclose((Jh + dJ) @ v, d, atol=1e-12)
    # every other solution adds a matrix N with N v = 0, and is larger
    P_null = np.eye(n) - np.outer(v, v) / (v @ v)
    for _ in range(20):
        N = rng.normal(size=(m, n)) @ P_null
        np.testing.assert_allclose((Jh + dJ + N) @ v, d, atol=1e-10)
        assert np.linalg.norm(dJ + N) >= np.linalg.norm(dJ) - 1e-12
    # the minimum-norm solution lies in the row space of v^T (rank one along v)
    np.testing.assert_allclose(dJ @ P_null, 0.0, atol=1e-12)


def test_min_norm_update_equals_lstsq_minimum_norm_solution():
    """Cross-check against the generic minimum-norm solver of vec(dJ)."""
    rng = np.random.default_rng(3)
    m, n = 2, 3
    Jh, v, d = rng.normal(size=(m, n)), rng.normal(size=n), rng.normal(size=m)
    A = np.kron(np.eye(m), v[None, :])  # (m, m*n): row-major vec(dJ)
    sol, *_ = np.linalg.lstsq(A, d - Jh @ v, rcond=None)
    np.testing.assert_allclose(min_norm_update(Jh, v, d), sol.reshape(m, n), atol=1e-12)


def test_clip_is_elementwise_and_keeps_sign():
    dJ = np.array([[0.5, -0.01, -2.0], [0.0, 0.035, -0.0349]])
    np.testing.assert_array_equal(clip_update(dJ, 0.035),
                                  [[0.035, -0.01, -0.035], [0.0, 0.035, -0.0349]])


def test_update_applies_clipped_smoothed_increment():
    J0 = np.array([[0.0, -20.0, 20.0], [1.0, -12.5, -12.5]])
    est = SecantEstimator(J0, alpha=0.15, d_max=0.035, noise_floor=1e-6)
    w = column_norms(J0)
    np.testing.assert_allclose(est.J, J0)
    np.testing.assert_allclose(est.Jh, J0 / w)
    dy = np.array([1e-4, 2e-5, -1e-5])
    dx = np.array([5e-4, -2e-4])  # far from J0 dy: the raw update is clipped
    Jh0 = est.Jh.copy()
    raw = min_norm_update(Jh0, w * dy, dx)
    assert np.abs(raw).max() > 0.035
    res = est.update(dy, dx)
    assert res.code == EstimatorCode.UPDATED
    np.testing.assert_allclose(est.Jh, Jh0 + 0.15 * clip_update(raw, 0.035), atol=1e-15)
    np.testing.assert_allclose(est.J, est.Jh * w)  # J+ = Jh+ W with W fixed
    assert est.revision == 1


def test_small_increment_is_skipped_and_bad_data_rejected():
    est = SecantEstimator(np.eye(2, 3) + 0.1, 0.15, 0.035, noise_floor=1e-5)
    J = est.J.copy()
    r = est.update(np.array([1e-9, 0.0, 0.0]), np.array([1e-9, 0.0]))
    assert r.code == EstimatorCode.SKIPPED and 'noise floor' in r.reason
    assert est.update(np.array([np.nan, 0, 0]), np.zeros(2)).code == EstimatorCode.REJECTED
    assert est.update(np.zeros(2), np.zeros(2)).code == EstimatorCode.REJECTED
    assert est.update(np.ones(3) * 1e-3, np.array([np.inf, 0])).code == EstimatorCode.REJECTED
    np.testing.assert_array_equal(est.J, J)
    with pytest.raises(EstimatorError):
        SecantEstimator(np.array([[np.nan, 1.0]]), 0.1, 0.1, 0.0)


def test_estimator_converges_to_a_known_jacobian():
    """Random increments on a linear map: the estimate approaches the true J."""
    rng = np.random.default_rng(0)
    J_true = np.array([[0.0, -18.0, 22.0], [1.0, -11.0, -14.0]])
    J0 = J_true * (1 + 0.3 * rng.normal(size=J_true.shape)) + 0.5 * (J_true == 0)
    est = SecantEstimator(J0, alpha=0.15, d_max=0.035, noise_floor=1e-7)
    err0 = np.linalg.norm(est.J - J_true)
    for _ in range(4000):
        dy = rng.normal(size=3) * np.array([5e-4, 2e-5, 2e-5])
        est.update(dy, J_true @ dy)
    assert np.linalg.norm(est.J - J_true) < 0.02 * err0


def test_model_estimator_fixed_and_measured_stiffness():
    cfg = validate()
    me = ModelEstimator(cfg)
    assert not me.ready and me.update(np.zeros(3), np.zeros(2), np.zeros(3)).code == \
        EstimatorCode.WAITING
    J = np.array([[1.0, 2.0, 1.0], [1.0, 1.0, 2.0]])   # full rank (a gate refuses less)
    me.initialise(J, np.eye(3) * 7)
    np.testing.assert_array_equal(me.K, np.diag(cfg.arr('stiffness')))  # fixed K
    me2 = ModelEstimator(cfg.with_(estimate_stiffness=True))
    me2.initialise(J, np.eye(3) * 7 + 1)
    np.testing.assert_allclose(me2.K, np.eye(3) * 7 + 1)
    K_true = np.eye(3) * 9 + 2
    rng = np.random.default_rng(1)
    for _ in range(3000):
        dy = rng.normal(size=3) * 1e-3
        me2.update(dy, J @ dy, K_true @ dy)
    assert np.linalg.norm(me2.K - K_true) < 0.05 * np.linalg.norm(K_true)


def _noisy_tip_run(seed, sigma_x):
    """
    Return the mean relative error of J of a ModelEstimator whose tip is read with noise.

    ModelEstimator on a linear robot whose tip is read with 0.2 mm of noise, moving about
    0.5 mm per step: the mean relative error of J over the last 500 updates.
    """
    J = np.array([[0.0, -20.0, 20.0], [1.0, -12.5, -12.5]])
    rng = np.random.default_rng(seed)
    est = ModelEstimator(validate())
    est.set_probe(0, sigma_x=sigma_x)
    est.initialise(J, None)
    y, x_prev, errs = np.zeros(3), rng.normal(0.0, 2e-4, 2), []
    for k in range(600):
        t = 2.0 * np.pi * k / 300.0
        dy = 2.5e-5 * np.array([np.cos(t), np.sin(t), np.cos(2.0 * t)])
        y = y + dy
        x = J @ y + rng.normal(0.0, 2e-4, 2)
        est.update(dy, x - x_prev, np.zeros(3))
        x_prev = x
        errs.append(np.linalg.norm(est.J - J) / np.linalg.norm(J))
    return float(np.mean(errs[100:]))


def test_a_noisy_tip_is_paired_over_a_window_of_increments():
    """
    Check that with a noisy tip the J update pairs a window of increments with the motion.

    With the probe's tip noise above NOISY_TIP the J update pairs the last TIP_WINDOW
    increments with the tip motion over them: the noise of one difference against five
    steps of motion (measured here: 1.4 % mean error of J, 3.2 % step by step).
    """
    assert _noisy_tip_run(0, np.full(2, 2e-4)) < 0.022
    # without a noisy tip the update is the single step's, as before
    J = np.array([[1.0, 2.0, 1.0], [1.0, 1.0, 2.0]])
    a, b = ModelEstimator(validate()), SecantEstimator(J, 0.15, 0.035, 1e-5)
    a.set_probe(0, sigma_x=np.full(2, 1e-7))
    a.initialise(J, None)
    for dy in (np.array([1e-3, 0.0, 2e-4]), np.array([0.0, 5e-4, -1e-4])):
        dx = 1.1 * J @ dy
        a.update(dy, dx, np.zeros(3))
        b.update(dy, dx)
    np.testing.assert_array_equal(a.J, b.J)
