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
The plausibility gates (core/gates.py), the QP's data gate and reset.

Also the estimator's refusal of its own implausible updates.
"""
from types import SimpleNamespace

from continuum_control.core import gates
from continuum_control.core import qp as qp_mod
from continuum_control.core.estimator import ModelEstimator
from continuum_control.core.params import ConfigError, validate
from continuum_control.core.probe import surrogate_jacobian
from continuum_control.core.qp import ActuationQP, check_data, QPBounds, QPDataError, QPWeights
from continuum_control.core.status import EstimatorCode, StepCode
import numpy as np
import pytest

CFG = validate()
B = gates.Bounds.from_cfg(CFG)
J0, K0 = surrogate_jacobian(CFG)


def test_bounds_come_from_the_table_with_their_meaning():
    assert gates.workspace_radius(CFG) == pytest.approx(4.0 * 0.280)
    assert B.workspace == pytest.approx(1.12) and B.tip_jump == 0.25
    assert (B.tau_lo, B.tau_hi) == (-0.5, 100.0)
    assert gates.workspace_radius(CFG.with_(backbone_length=0.5)) == pytest.approx(2.0)


def test_tip_reference_and_positions_in_the_workspace():
    gates.check_tip([0.08, -0.05], B)
    gates.check_reference([0.0, 1.1], B)
    for bad, fn, gate in (([1e300, 0.0], gates.check_tip, 'tip_workspace'),
                          ([0.0, -1.2], gates.check_tip, 'tip_workspace'),
                          ([1e300, 0.0], gates.check_reference, 'reference_workspace')):
        with pytest.raises(gates.Implausible) as e:
            fn(bad, B)
        assert e.value.gate == gate and 'workspace bound 1.12 m' in str(e.value)
    gates.check_positions(CFG.y0 + 0.1, CFG.y0, B)
    with pytest.raises(gates.Implausible, match='position_range: actuator 2'):
        gates.check_positions(CFG.y0 + [0.0, 0.0, 2.0], CFG.y0, B)


def test_tensions_within_the_sensor_range():
    gates.check_tensions([0.0, -0.4, 99.0], B)      # slack tendon with noise; a big load
    for tau, i in (([1.65, -5.0, 1.65], 1), ([1.65, 1.65, 1e300], 2), ([-0.6, 1, 1], 0)):
        with pytest.raises(gates.Implausible, match=f'tension_range: tension {i} ='):
            gates.check_tensions(tau, B)


def test_tip_jump_drops_an_outlier_and_accepts_a_real_jump_later():
    g = gates.TipJumpGate(0.25)
    g.check(0, [0.0, 0.0])
    g.accept(0, [0.0, 0.0])
    g.check(1, [0.2, 0.0])                            # within one step's bound
    with pytest.raises(gates.Implausible, match='tip_jump: tip moved 1 m in 1 step'):
        g.check(1, [1.0, 0.0])
    g.check(2, [0.01, 0.0])                           # the next good tip passes
    g.accept(2, [0.01, 0.0])
    with pytest.raises(gates.Implausible):
        g.check(3, [1.0, 0.0])
    g.check(6, [1.0, 0.0])                            # 4 steps: 1 m is within 4 x 0.25 m
    g.accept(1, [5.0, 5.0])                           # an older step does not replace
    assert g.last[0] == 2


def test_jacobian_gates_gain_condition_and_scale():
    gates.check_jacobian(J0, B, J0)
    gates.check_jacobian(J0 * 2.0, B, J0)             # a gain step of 2: accepted
    cases = [(J0 * 1e300, 'jacobian_gain'), (J0 * 20.0, 'jacobian_scale'),
             (J0 * 0.05, 'jacobian_scale'),
             (np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]]), 'jacobian_condition'),
             (np.zeros((2, 3)), 'jacobian_condition')]
    for J, gate in cases:
        with pytest.raises(gates.Implausible) as e:
            gates.check_jacobian(J, B, J0)
        assert e.value.gate == gate, str(e.value)
    gates.check_jacobian(J0 * 20.0, B)                # without J0 only the absolute bounds


def test_stiffness_gates_diagonal_gain_and_scale():
    gates.check_stiffness(K0, B, K0)
    for K, gate in ((np.diag([90.0, -400.0, 400.0]), 'stiffness_diagonal'),
                    (np.diag([90.0, 0.0, 400.0]), 'stiffness_diagonal'),
                    (K0 * 1e300, 'stiffness_gain'), (K0 * 11.0, 'stiffness_scale')):
        with pytest.raises(gates.Implausible) as e:
            gates.check_stiffness(K, B, K0)
        assert e.value.gate == gate


def test_command_step_limit_is_exact_and_travel_allows_a_way_back():
    lim = CFG.arr('actuator_step_max')
    y0 = CFG.y0
    lo, hi = y0 + CFG.arr('travel_min'), y0 + CFG.arr('travel_max')
    gates.check_command(lim, y0, lim, lo, hi)           # exactly at the limit: applied
    gates.check_command(-lim, y0, lim, lo, hi)
    over = lim.copy()
    over[1] = np.nextafter(lim[1], np.inf)              # one ulp above
    with pytest.raises(gates.Implausible, match=r'command_step: dy\[1\]'):
        gates.check_command(over, y0, lim, lo, hi)
    with pytest.raises(gates.Implausible, match='command_step'):
        gates.check_command([1e300, 0.0, 0.0], y0, lim, lo, hi)
    at = hi.copy()
    gates.check_command(np.zeros(3), at, lim, lo, hi)
    with pytest.raises(gates.Implausible, match='command_travel: actuator 0'):
        gates.check_command([1e-6, 0.0, 0.0], at, lim, lo, hi)
    outside = hi + np.array([0.0, 0.005, 0.0])          # after a live travel change
    gates.check_command([0.0, -0.001, 0.0], outside, lim, lo, hi)   # back toward it: ok
    with pytest.raises(gates.Implausible, match='command_travel: actuator 1'):
        gates.check_command([0.0, 1e-6, 0.0], outside, lim, lo, hi)


def test_command_gate_fast_path_decides_as_the_numpy_check(monkeypatch):
    """
    Check that the command gate's fast path decides as the numpy check does.

    The Python-float pass of check_command (the plant's every step) says "passes" only where the
    numpy check passes: commands around the step and travel limits, one ulp either side,
    actuators outside their travel, non-finite values.
    """
    rng = np.random.default_rng(3)
    lim = CFG.arr('actuator_step_max')
    lo, hi = CFG.y0 + CFG.arr('travel_min'), CFG.y0 + CFG.arr('travel_max')
    edges = [lo, hi, lo - 0.004, hi + 0.004, CFG.y0]
    passes = fails = 0
    fast_path = gates._command_passes
    monkeypatch.setattr(gates, '_command_passes', lambda *a: False)
    for trial in range(3000):
        y = edges[trial % len(edges)] + rng.normal(0, 1e-9, 3) * (trial % 3)
        dy = rng.choice([-1.0, 1.0], 3) * lim * rng.choice([0.0, 0.5, 1.0, 1.0 + 1e-16], 3)
        dy = np.where(rng.random(3) < 0.2, np.nextafter(dy, rng.choice([-1, 1]) * np.inf), dy)
        if trial % 97 == 0:
            dy[trial % 3] = rng.choice([np.nan, np.inf, -np.inf])
        fast = fast_path(dy, y, lim, lo, hi)
        try:
            gates.check_command(dy, y, lim, lo, hi)   # numpy alone (fast path off)
            numpy_ok = True
        except gates.Implausible:
            numpy_ok = False
        assert not fast or numpy_ok, (dy, y)
        assert fast == numpy_ok or not np.all(np.isfinite(dy)), (dy, y)
        passes += numpy_ok
        fails += not numpy_ok
    assert passes > 300 and fails > 300


def test_rejection_counts_round_trip():
    r = gates.Rejections()
    assert r.text() == '' and r.total == 0
    r.add('tip_jump', 'tip_jump: far', 'tip')
    r.add('tip_jump', 'tip_jump: far', 'tip')
    r.add('command_step', 'command_step: big', 'command')
    assert r.text() == 'command_step=1,tip_jump=2' and r.total == 3
    assert r.last == 'command: command_step: big'
    assert gates.decode_counts(r.text()) == r.counts
    with pytest.raises(ValueError):
        gates.decode_counts('tip_jump')


def test_the_plant_step_limit_covers_the_controller_and_the_probe():
    with pytest.raises(ConfigError, match='rule .dy_max. <= actuator_step_max'):
        validate({'dy_max': [0.02, 0.001, 0.001]})
    with pytest.raises(ConfigError, match='probe_delta_max'):
        validate({'actuator_step_max': [0.005, 0.002, 0.002]})


# ------------------------------------------------------------------ the QP's data gate

def _qp_case():
    b = QPBounds(0.3, 3.0, -np.full(3, 1e-3), np.full(3, 1e-3), CFG.y0 - 0.02, CFG.y0 + 0.02)
    w = QPWeights(1.0, 0.01, 0.01, 1e-3)
    return b, w, np.full(3, 1.65), CFG.y0.copy()


def test_check_data_refuses_what_breaks_osqp_and_keeps_p_definite():
    P = np.diag([1.0, 2.0, 3.0])
    q = np.ones(3)
    with pytest.raises(QPDataError, match='P has a non-finite'):
        check_data(P + np.diag([np.inf, 0.0, 0.0]), q, np.ones(3), -np.ones(3), np.ones(3))
    with pytest.raises(QPDataError, match='A has an entry'):
        check_data(P, q, np.full(3, 1e300), -np.ones(3), np.ones(3))
    with pytest.raises(QPDataError, match='crossed'):
        check_data(P, q, np.ones(3), np.ones(3), -np.ones(3))
    P2, q2, f = check_data(P, q, np.ones(3), -np.ones(3), np.ones(3))
    assert f == 1.0 and np.array_equal(P2, P) and np.array_equal(q2, q)   # untouched
    singular = np.diag([1.0, 1.0, 0.0])
    P3, _, _ = check_data(singular, q, np.ones(3), -np.ones(3), np.ones(3))
    lam = np.linalg.eigvalsh(P3)
    assert lam[0] >= qp_mod.PD_MARGIN * lam[-1] * (1 - 1e-9)
    huge = np.diag([1e20, 1.0, 1.0])
    P4, q4, f4 = check_data(huge, q, np.ones(3), -np.ones(3), np.ones(3))
    assert f4 == pytest.approx(1e-12) and np.max(P4) == pytest.approx(qp_mod.P_NORM)


def test_qp_never_hands_1e300_to_osqp_and_solves_the_next_step():
    b, w, tau, y = _qp_case()
    qp = ActuationQP(3, 2, eps=1e-6)
    dx = np.array([1e-3, 0.0])
    good = qp.solve(J0, K0, dx, tau, y, np.zeros(3), b, w)
    assert good.code == StepCode.SOLVED
    for J, K in ((J0 * 1e300, K0), (J0, K0 * 1e300)):
        res = qp.solve(J, K, dx, tau, y, np.zeros(3), b, w)
        assert res.code == StepCode.HELD_NOT_SOLVED and 'QP data rejected' in res.reason
        assert np.array_equal(res.dy, np.zeros(3))
    # finite but huge: the objective is scaled down (same minimiser), OSQP still solves it
    res = qp.solve(J0 * 1e150, K0, dx, tau, y, np.zeros(3), b, w)
    assert res.code == StepCode.SOLVED and np.linalg.norm(res.dy) < 1e-6
    again = qp.solve(J0, K0, dx, tau, y, np.zeros(3), b, w)
    assert again.code == StepCode.SOLVED and np.allclose(again.dy, good.dy, atol=1e-9)
    assert qp.resets == 0


def test_qp_sets_osqp_up_again_after_an_error_and_after_repeated_failures(monkeypatch):
    b, w, tau, y = _qp_case()
    qp = ActuationQP(3, 2, eps=1e-6)
    dx = np.array([1e-3, 0.0])
    ref = qp.solve(J0, K0, dx, tau, y, np.zeros(3), b, w)
    broken = qp._hard

    def boom(*a, **k):
        raise ValueError('KKT matrix not quasidefinite')

    monkeypatch.setattr(broken, 'solve', boom)
    res = qp.solve(J0, K0, dx, tau, y, np.zeros(3), b, w)
    assert res.code == StepCode.HELD_NOT_SOLVED and 'set up again from scratch' in res.reason
    assert qp.resets == 1 and 'KKT' in qp.last_reset and qp._hard is not broken
    res = qp.solve(J0, K0, dx, tau, y, np.zeros(3), b, w)
    assert res.code == StepCode.SOLVED and np.allclose(res.dy, ref.dy, atol=1e-9)
    # an unsolved status RESET_AFTER steps in a row: set up again, then solved
    S = qp_mod.osqp.SolverStatus
    unsolved = SimpleNamespace(x=None, info=SimpleNamespace(
        status_val=S.OSQP_UNSOLVED, status='unsolved', iter=7, solve_time=0.0,
        update_time=0.0, prim_res=np.nan, dual_res=np.nan))
    monkeypatch.setattr(qp._hard, 'solve', lambda *a, **k: unsolved)
    codes = [qp.solve(J0, K0, dx, tau, y, np.zeros(3), b, w).code
             for _ in range(qp_mod.RESET_AFTER)]
    assert codes == [StepCode.HELD_NOT_SOLVED] * qp_mod.RESET_AFTER
    assert qp.resets == 2 and 'unsolved 3 steps in a row' in qp.last_reset
    res = qp.solve(J0, K0, dx, tau, y, np.zeros(3), b, w)
    assert res.code == StepCode.SOLVED


# ------------------------------------------------------------------ the estimator

def test_estimator_refuses_an_implausible_initial_matrix():
    me = ModelEstimator(CFG.with_(estimate_stiffness=True))
    for J, K in ((J0 * 1e300, K0), (J0, np.diag([90.0, -400.0, 400.0])),
                 (np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]]), K0)):
        with pytest.raises(gates.Implausible):
            me.initialise(J, K)
    me.initialise(J0, K0)
    with pytest.raises(gates.Implausible, match='jacobian_scale'):
        me.check_initial(J0 * 15.0, K0)               # mid-run: outside the factor of J0
    me.check_initial(J0 * 1.5, K0)


def test_estimator_refuses_its_own_update_that_would_leave_the_bounds():
    cfg = CFG.with_(estimate_stiffness=True, alpha_j=1.0, dj_max=10.0, alpha_k=1.0,
                    dk_max=10.0)
    me = ModelEstimator(cfg)
    me.initialise(J0, K0)
    dy = np.array([0.0, 0.0, 1e-3])
    res = me.update(dy, J0 @ dy * 1e4, K0 @ dy)        # the tip said 10^4 x what J says
    assert res.code == EstimatorCode.REJECTED and 'jacobian_scale' in res.reason
    assert np.array_equal(me.J, J0) and me.revision == 0
    res = me.update(dy, J0 @ dy, -K0 @ dy * 3.0)       # a tension that fell: K_rr < 0
    assert res.code == EstimatorCode.REJECTED and 'stiffness_diagonal' in res.reason
    np.testing.assert_allclose(me.K, K0)
    assert me.rejections.counts == {'jacobian_scale': 1, 'stiffness_diagonal': 1}
    res = me.update(dy, J0 @ dy * 1.1, K0 @ dy)        # a plausible one still updates
    assert res.code == EstimatorCode.UPDATED


def test_estimator_refuses_an_increment_beyond_the_workspace_and_never_goes_non_finite():
    me = ModelEstimator(CFG.with_(estimate_stiffness=True))
    me.initialise(J0, K0)
    res = me.update(np.array([1e300, 0.0, 0.0]), np.array([1e-3, 0.0]), np.zeros(3))
    assert res.code == EstimatorCode.REJECTED and 'command_step' in res.reason
    assert me.rejections.counts == {'command_step': 1}
    with np.errstate(all='raise'):   # nothing overflows on the way
        gates.check_increment([1.0, 0.0, 0.0], B.workspace)
    res = me.update(np.array([1e-3, 0.0, 0.0]), np.array([1e-3, 1e300]), np.full(3, 1e300))
    assert np.all(np.isfinite(me.J)) and np.all(np.isfinite(me.K))
    with pytest.raises(gates.Implausible, match='jacobian_gain: J has a non-finite'):
        gates.check_jacobian(np.full((2, 3), np.nan), B)
    with pytest.raises(gates.Implausible, match='stiffness_gain: K has a non-finite'):
        gates.check_stiffness(np.full((3, 3), np.inf), B)


# ------------------------------------------------------------------ lock-out (refused for good)

def test_lockout_steps_are_measurement_timeout_times_rate():
    assert gates.lockout_steps(CFG) == 50                        # 0.5 s at 100 Hz
    assert gates.lockout_steps(CFG.with_(rate=500.0)) == 250
    assert gates.lockout_steps({'measurement_timeout': 0.01, 'rate': 1.0}) == 1


def test_refusal_streak_trips_only_on_consecutive_refusals_and_names_the_gate():
    s = gates.RefusalStreak(5)
    for k in range(10, 14):
        assert not s.refused(k, 'joint_states: implausible tension_range: tension 1 = -2 N')
    s.accepted()                         # one usable measurement: the streak starts again
    assert s.span == 0 and not s.tripped
    assert not any(s.refused(k, 'x') for k in range(20, 24))
    assert s.refused(24, 'joint_states: implausible tension_range: tension 1 = -2 N')
    assert (s.first, s.last, s.count) == (20, 24, 5)
    assert 'steps 20..24' in s.reason() and 'tension_range: tension 1 = -2 N' in s.reason()
    # realtime skips measurements: the span of steps counts, not the answers
    r = gates.RefusalStreak(5)
    assert not r.refused(0, 'a') and r.refused(4, 'b') and r.count == 2


def test_a_plant_driven_below_the_sensor_range_is_refused_for_good_while_held():
    """
    The lock-out in process: the surrogate's tension is linear (it can go negative).

    A tendon released past its pre-tension reads below tension_sensor_min, and holding (dy = 0,
    what the controller does with a refused measurement) leaves it there: every later measurement
    is refused, and the streak trips after exactly lockout_steps.
    """
    from continuum_control.core.plants import SurrogatePlant

    cfg = CFG.with_(tau0=(1.65, 0.4, 1.65), tau_min=0.0)
    b = gates.Bounds.from_cfg(cfg)
    plant = SurrogatePlant(cfg)
    meas = plant.reset()
    release = np.array([0.0, -1e-3, 0.0])    # 1 mm per step: 400 N/m -> -0.4 N per step
    steps = 0
    while meas.tau[1] >= b.tau_lo:
        gates.check_tensions(meas.tau, b)
        meas = plant.step(release)
        steps += 1
    assert steps == 3 and meas.tau[1] == pytest.approx(-0.8)
    limit = gates.lockout_steps(cfg)
    streak = gates.RefusalStreak(limit)
    k0 = steps
    tripped = None
    for k in range(k0, k0 + 2 * limit):
        try:
            gates.check_tensions(meas.tau, b)
            streak.accepted()
        except gates.Implausible as e:
            if streak.refused(k, f'joint_states: implausible {e}') and tripped is None:
                tripped = k
        meas = plant.step(np.zeros(3))        # held: the plant stays where it is
    assert meas.tau[1] == pytest.approx(-0.8)
    assert tripped == k0 + limit - 1
    assert 'tension_range: tension 1 = -0.8 N' in streak.reason()


def test_the_refusal_fault_is_a_held_error_code():
    from continuum_control import wire
    assert StepCode.FAULT_REFUSED == 10 and StepCode.FAULT_REFUSED.held
    assert wire.controller_level(StepCode.FAULT_REFUSED) == wire.LEVEL_ERROR
