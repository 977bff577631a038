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

"""The actuation QP (eq. 10) against its constraints and against a fresh solve."""
from continuum_control.core.controller import clip_step, ControllerCore
from continuum_control.core.params import validate
from continuum_control.core.qp import ActuationQP, QPBounds, QPWeights
from continuum_control.core.status import StepCode
import numpy as np
import pytest

TOL_N = 1e-4   # [N] tension bound tolerance (OSQP eps on tension / tau_max rows)


def _bounds(n, rng=None, y0=None):
    y0 = np.zeros(n) if y0 is None else y0
    return QPBounds(0.3, 3.0, -np.full(n, 1e-3), np.full(n, 1e-3), y0 - 0.02, y0 + 0.02)


def _check_bounds(res, b, tau, K, y):
    dy = res.dy
    assert np.all(dy >= b.dy_min - 1e-15) and np.all(dy <= b.dy_max + 1e-15)
    assert np.all(y + dy >= b.y_min - 1e-15) and np.all(y + dy <= b.y_max + 1e-15)
    t = tau + K @ dy
    assert np.all(t >= b.tau_min - TOL_N) and np.all(t <= b.tau_max + TOL_N)
    np.testing.assert_allclose(res.tau_pred, t)


@pytest.mark.parametrize('n,m', [(3, 2), (4, 3), (6, 3)])
def test_every_result_respects_every_bound(n, m):
    rng = np.random.default_rng(n * 7 + m)
    qp = ActuationQP(n, m, eps=1e-6)
    w = QPWeights(1.0, 0.01, 0.01, 1e-3)
    solved = recovering = 0
    for trial in range(300):
        J = rng.normal(size=(m, n)) * rng.choice([1.0, 20.0], size=n)
        K = np.diag(rng.uniform(50, 500, n)) + rng.normal(size=(n, n)) * rng.choice([0, 30])
        tau = rng.uniform(0.4, 2.9, n)
        y = rng.uniform(-0.025, 0.025, n)   # sometimes near / at the travel limits
        b = _bounds(n)
        if np.any(np.maximum(b.dy_min, b.y_min - y) > np.minimum(b.dy_max, b.y_max - y)):
            continue
        dx = rng.normal(size=m) * 1e-3
        res = qp.solve(J, K, dx, tau, y, rng.normal(size=n) * 1e-4, b, w)
        if res.code == StepCode.SOLVED:
            solved += 1
            _check_bounds(res, b, tau, K, y)
        elif res.code == StepCode.RECOVERING:
            # only where dy = 0 is not admissible (here: y below its travel by < 1 step)
            assert np.any(y < b.y_min) or np.any(y > b.y_max)
            recovering += 1
            dy = res.dy
            assert np.all(dy >= b.dy_min - 1e-15) and np.all(dy <= b.dy_max + 1e-15)
            t = tau + K @ dy
            assert res.violation == pytest.approx(
                max(0.0, np.max(np.maximum(b.tau_min - t, t - b.tau_max))), abs=1e-12)
        else:
            assert res.code == StepCode.HELD_NOT_SOLVED
            np.testing.assert_array_equal(res.dy, 0.0)
        assert res.solve_time >= 0 and res.wall_time > 0
    assert solved > 50


def test_matches_a_fresh_tight_solve_when_entries_cross_zero():
    """
    In-place updates (fixed sparsity) give what a from-scratch solve gives.

    Also when an entry of J or K passes through zero.
    """
    n, m = 3, 2
    qp = ActuationQP(n, m, eps=1e-9, max_iter=200000)
    b = _bounds(n, y0=np.array([0.0, 0.28, 0.28]))
    w = QPWeights(1.0, 0.01, 0.01, 1e-3)
    y = np.array([0.0, 0.28, 0.28])
    tau = np.array([1.6, 0.5, 2.0])
    for s in np.linspace(-1.0, 1.0, 9):  # includes exactly 0
        J = np.array([[0.0, -20.0 * s, 20.0], [1.0, -12.5, -12.5 * s]])
        K = np.diag([90.0, 400.0 * s, 400.0])
        K[1, 2] = 50.0 * s
        dx = np.array([8e-4, -3e-4])
        res = qp.solve(J, K, dx, tau, y, np.zeros(n), b, w)
        fresh = ActuationQP(n, m, eps=1e-9, max_iter=200000).solve(J, K, dx, tau, y,
                                                                   np.zeros(n), b, w)
        assert res.solved and fresh.solved
        np.testing.assert_allclose(res.dy, fresh.dy, atol=1e-9)
        _check_bounds(res, b, tau, K, y)


def test_unconstrained_optimum_matches_closed_form():
    """With no bound active the QP's solution is the normal-equation solution."""
    n, m = 3, 2
    J = np.array([[0.0, -20.0, 20.0], [1.0, -12.5, -12.5]])
    K = np.diag([90.0, 400.0, 400.0])
    tau = np.full(3, 1.65)
    y = np.array([0.0, 0.28, 0.28])
    dx = np.array([3e-4, 2e-4])
    prev = np.array([1e-5, -2e-5, 3e-5])
    b = _bounds(n, y0=y)
    w = QPWeights(1.0, 0.01, 0.01, 1e-3)
    res = ActuationQP(n, m, eps=1e-10, max_iter=100000).solve(J, K, dx, tau, y, prev, b, w)
    D = np.diag(1 / b.dy_max)
    H = J.T @ J / w.s_max ** 2 + w.l_t * K.T @ K / 9.0 + w.l_y * D @ D
    g = J.T @ dx / w.s_max ** 2 - w.l_t * K.T @ tau / 9.0 + w.l_y * D @ D @ prev
    np.testing.assert_allclose(res.dy, np.linalg.solve(H, g), rtol=1e-5, atol=1e-10)


def test_infeasible_bounds_recover_at_the_step_limit_and_say_why():
    """
    Where tension, step and travel limits cannot all hold.

    The step is the one that brings the tensions back fastest (no deadlock), reported RECOVERING
    with the size.
    """
    n = 3
    qp = ActuationQP(n, 2)
    b = _bounds(n)
    w = QPWeights(1.0, 0.01, 0.01, 1e-3)
    # a tension far below tau_min that no increment within the step cap can lift
    # (tendon stiffness 100 N/m: +1 mm lifts 0.1 N, 0.29 N are needed)
    tau = np.array([1.6, 0.01, 1.6])
    K = np.diag([90.0, 100.0, 100.0])
    res = qp.solve(np.ones((2, 3)), K, np.array([1e-3, 0]), tau, np.zeros(3), np.zeros(3), b, w)
    assert res.solved and res.code == StepCode.RECOVERING and not res.code.held
    assert res.dy[1] == pytest.approx(1e-3)            # the slack tendon pulled at its cap
    assert res.violation == pytest.approx(0.3 - 0.11, abs=1e-6)
    assert 'recovering' in res.reason and 'tension 1' in res.reason
    # repeated, the tension is inside after two more steps: no deadlock
    codes = []
    for _ in range(4):
        res = qp.solve(np.ones((2, 3)), K, np.zeros(2), tau, np.zeros(3), np.zeros(3), b, w)
        tau = tau + K @ res.dy
        codes.append(res.code)
    assert tau[1] >= b.tau_min - 1e-4
    assert codes[-1] == StepCode.SOLVED and StepCode.RECOVERING in codes
    # a tension above a (lowered) tau_max comes down at the step limit
    b2 = QPBounds(0.3, 1.0, b.dy_min, b.dy_max, b.y_min, b.y_max)
    res = qp.solve(np.ones((2, 3)), K, np.zeros(2), np.array([0.5, 1.5, 0.5]), np.zeros(3),
                   np.zeros(3), b2, w)
    assert res.code == StepCode.RECOVERING and res.dy[1] == pytest.approx(-1e-3)
    # an actuator outside its travel by more than one step steps back at its limit
    res = qp.solve(np.ones((2, 3)), np.eye(3), np.zeros(2), np.full(3, 1.6),
                   np.array([0.0, 0.05, 0.0]), np.zeros(3), b, w)
    assert res.code == StepCode.RECOVERING and 'travel' in res.reason
    assert res.dy[1] == pytest.approx(-1e-3)
    # the same problem object still solves a feasible step afterwards
    res = qp.solve(np.ones((2, 3)), np.eye(3), np.array([1e-4, 0]), np.full(3, 1.6),
                   np.zeros(3), np.zeros(3), b, w)
    assert res.solved


def test_controller_step_clips_and_holds_on_bad_input():
    cfg = validate()
    c = ControllerCore(cfg)
    J = np.array([[0.0, -20.0, 20.0], [1.0, -12.5, -12.5]])
    K = np.diag(cfg.arr('stiffness'))
    x, tau, y = np.zeros(2), cfg.arr('tau0'), cfg.y0
    np.testing.assert_allclose(clip_step(np.array([0.08, 0.0]), 1e-3), [1e-3, 0.0])
    np.testing.assert_allclose(clip_step(np.array([1e-4, 0.0]), 1e-3), [1e-4, 0.0])
    r = c.step(x, np.array([0.08, 0.0]), tau, y, J, K)
    assert r.code == StepCode.SOLVED
    np.testing.assert_allclose(r.dx_cmd, [1e-3, 0.0])
    np.testing.assert_allclose(J @ r.dy, r.dx_cmd, atol=2e-6)
    for bad in ({'x': np.array([np.nan, 0.0])}, {'J': np.ones((3, 3))},
                {'tau': np.ones(2)}, {'K': np.full((3, 3), np.inf)}):
        args = {'x': x, 'x_d': np.array([0.08, 0.0]), 'tau': tau, 'y': y, 'J': J, 'K': K} | bad
        r = c.step(**args)
        assert r.code == StepCode.HELD_BAD_INPUT and r.code.held
        np.testing.assert_array_equal(r.dy, 0.0)
    np.testing.assert_array_equal(c.dy_prev, 0.0)  # a hold resets the smoothness reference
