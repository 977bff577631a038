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
The spatial robot's plants (docs/METHOD.md section 9).

The tests hold the mechanics plant for n tendons against the planar plant and closed forms, and
cover the generalised surrogate, the disturbances in 3-D and the layouts refused. Plain pytest,
no ROS.
"""
from __future__ import annotations

from continuum_control.core import robot
from continuum_control.core.params import ConfigError, validate
from continuum_control.core.plants import (
    arc_tip_3d,
    MechanicsPlant,
    surrogate_map,
    SurrogatePlant,
    tendon_solve,
)
import numpy as np
import pytest

FOUR = (0.0, 90.0, 180.0, 270.0)
THREE = (90.0, 210.0, 330.0)


def spatial(angles=FOUR, **over) -> dict:
    """Return a valid spatial configuration with the tendons at ``angles`` [deg]."""
    nt = len(angles)
    na = nt + 1
    cfg = {'task_space': 'spatial', 'tendon_angles': list(angles), 'tau0': [1.65] * na,
           'plant_stiffness': [90.0] + [400.0] * nt, 'stiffness': [90.0] + [400.0] * nt,
           'dy_max': [1e-3] * na, 'dy_min': [-1e-3] * na,
           'travel_min': [-0.1] + [-0.02] * nt, 'travel_max': [0.1] + [0.02] * nt,
           'probe_delta': [5e-4] + [2e-5] * nt, 'probe_delta_max': [1e-2] + [2e-3] * nt,
           'actuator_step_max': [1e-2] + [2e-3] * nt, 'path': 'square',
           'path_center': [0.0, 0.0, -0.02]}
    cfg.update(over)
    return validate(cfg)


def _cls(kind: str):
    return MechanicsPlant if kind == 'mechanics' else SurrogatePlant


def planar_mech(**over) -> MechanicsPlant:
    return MechanicsPlant(validate({'plant': 'mechanics', **over}))


def at(plant, y) -> tuple[np.ndarray, np.ndarray]:
    """Return the plant's true tip and tensions with the actuators at ``y`` (from home)."""
    plant.reset()
    m = plant.step(np.asarray(y, dtype=float) - plant.y)
    return m.x_true, m.tau_true


def arc_by_quadrature(kappa, length, n=20001) -> np.ndarray:
    """
    Return the arc's tip by integrating its unit tangent (Simpson).

    This is independent of the closed form: the tangent is
    tangent(s) = (sin(|k| s) cos psi, sin(|k| s) sin psi, cos(|k| s)).
    """
    kn = float(np.hypot(*kappa))
    u = np.array(kappa, float) / kn if kn > 0 else np.array([1.0, 0.0])
    s = np.linspace(0.0, length, n)
    w = np.ones(n)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    w *= (s[1] - s[0]) / 3.0
    lat = float(w @ np.sin(kn * s))
    return np.array([lat * u[0], lat * u[1], float(w @ np.cos(kn * s))])


# ---------------------------------------------------------------- the mechanics plant
def test_pure_bending_in_one_pairs_plane_equals_the_planar_plant():
    """
    Check 1: four tendons, an antisymmetric pull of one opposite pair.

    It gives eps = 0, no curvature out of the pair's plane, and the tip and the pair's tensions
    of the planar plant.
    """
    flat = planar_mech()
    for pair, axis in (((2, 0), 0), ((3, 1), 1)):   # (180, 0) bends in x; (270, 90) in y
        plant = MechanicsPlant(spatial(plant='mechanics'))
        for p in (1e-5, 4e-5, -3e-5, 1.5e-4):
            y = plant.y0.copy()
            y[0] = 0.01
            y[1 + pair[1]] += p           # the tendon on the + side pulls
            y[1 + pair[0]] -= p
            x, tau = at(plant, y)
            assert plant.eps == pytest.approx(0.0, abs=1e-15)
            assert plant.kappa_vec[1 - axis] == pytest.approx(0.0, abs=1e-12)
            assert not any(plant.slack)
            xf, tauf = at(flat, [0.01, flat.L - p, flat.L + p])
            np.testing.assert_allclose(x[axis], xf[0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(x[1 - axis], 0.0, atol=1e-15)
            np.testing.assert_allclose(x[2], xf[1], rtol=0, atol=1e-12)
            np.testing.assert_allclose(tau[[1 + pair[0], 1 + pair[1]]], tauf[1:],
                                       rtol=0, atol=1e-12)
            np.testing.assert_allclose(tau[0], tauf[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize('angles', [FOUR, THREE, (0.0, 120.0, 240.0),
                                    tuple(float(a) for a in range(0, 360, 60))],
                         ids=['4', '3', '3b', '6'])
def test_a_symmetric_pull_of_all_tendons_only_shortens(angles):
    """
    Check 2: equally spaced tendons all pulled by p.

    It gives kappa = 0; the tip moves along z by L eps with eps = -nt k_t p / (EA + nt k_t L).
    """
    plant = MechanicsPlant(spatial(angles, plant='mechanics'))
    nt, L, kt, EA = len(angles), plant.L, plant.kt, plant.EA
    for p in (1e-5, -1e-5, 2e-5):
        x, tau = at(plant, np.r_[0.0, np.full(nt, L + p)])
        eps = -nt * kt * p / (EA + nt * kt * L)
        assert plant.eps == pytest.approx(eps, rel=1e-9)
        assert np.hypot(*plant.kappa_vec) < 1e-12
        np.testing.assert_allclose(x[:2], 0.0, atol=1e-14)
        assert x[2] == pytest.approx(L * eps, rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(tau[1:], 1.65 + kt * (p + L * eps), rtol=1e-12)


@pytest.mark.parametrize('psi', [0.0, 0.4, np.pi / 2, 2.5, -np.pi / 3, np.pi])
def test_the_tip_of_a_constant_curvature_arc_matches_its_closed_form(psi):
    """
    Check 3: the arc's tip, for several bending planes psi and |kappa| -> 0.

    The tip is checked against the closed form and against integrating the arc's tangent.
    """
    length = 0.27
    for kn in (5.0, 1.0, 1e-3, 1e-6, 1e-9, 0.0):
        k = kn * np.array([np.cos(psi), np.sin(psi)])
        tip = arc_tip_3d(k, length)
        if kn > 1e-3:
            rho = (1.0 - np.cos(kn * length)) / kn
            want = [rho * np.cos(psi), rho * np.sin(psi), np.sin(kn * length) / kn]
            np.testing.assert_allclose(tip, want, rtol=0, atol=1e-13)
        np.testing.assert_allclose(tip, arc_by_quadrature(k, length), rtol=0, atol=1e-12)
    np.testing.assert_allclose(arc_tip_3d(np.zeros(2), length), [0.0, 0.0, length])
    # the plant's tip is that arc, of length L (1 + eps), carried by the stage
    plant = MechanicsPlant(spatial(plant='mechanics'))
    d = plant.dirs
    y = plant.y0 + np.r_[0.004, 1e-4 * (d @ [np.cos(psi), np.sin(psi)])]
    x, _ = at(plant, y)
    k = plant.kappa_vec
    np.testing.assert_allclose(k / np.hypot(*k), [np.cos(psi), np.sin(psi)], atol=1e-9)
    want = arc_by_quadrature(k, plant.L * (1.0 + plant.eps)) + [0.0, 0.0, 0.004 - plant.L]
    np.testing.assert_allclose(x, want, rtol=0, atol=1e-12)
    bb = plant.backbone(21)
    np.testing.assert_allclose(bb[0], [0.0, 0.0, 0.004], atol=1e-15)
    np.testing.assert_allclose(bb[-1], x + [0.0, 0.0, plant.L], atol=1e-12)
    assert bb.shape == (21, 3)


def test_two_opposite_tendons_in_the_general_code_equal_the_planar_plant():
    """
    Check 4: the general form with the planar pair equals section 5's code to 1e-12.

    This holds over random pulls (both taut, one slack, both slack), pre-tensions and gains (the
    tensions relative to their size: a 1 cm pull of both tendons loads them to 200 N).
    """
    rng = np.random.default_rng(11)
    dirs = robot.tendon_directions(robot.PLANAR_PAIR)
    seen = set()
    for trial in range(600):
        t0 = rng.uniform(0.3, 3.0, 2) if trial % 2 else np.full(2, 1.65)
        gain = (1.0, 0.5, 2.0)[trial % 3]
        over = {'tau0': [1.65, *t0], 'gain_step_time': 0.0 if gain != 1.0 else -1.0,
                'gain_step_factor': gain}
        plant = planar_mech(**over)
        scale = (1e-5, 1e-4, 2e-3, 1e-2)[trial % 4]
        y = plant.y0 + np.r_[rng.uniform(-0.05, 0.05), rng.normal(0.0, scale, 2)]
        x, tau = at(plant, y)
        tau_lr, kap, eps, slack = plant.tendon_state(plant.y_eff)
        g = tendon_solve(plant.y_eff[1:] - plant.L, t0, dirs, plant.kt, plant.L, plant.r,
                         plant.EI / gain, plant.EA)
        np.testing.assert_allclose(g[0], tau_lr, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(g[1], [kap, 0.0], rtol=1e-12, atol=1e-12)
        assert g[2] == pytest.approx(eps, rel=0, abs=1e-15)
        assert g[3] == slack
        seen.add(slack)
        # the whole plant on the general path: tip and tensions
        plant.planar_pair = False
        xg, taug = at(plant, y)
        np.testing.assert_allclose(xg, x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(taug, tau, rtol=1e-12, atol=1e-12)
    assert seen == {(False, False), (True, False), (False, True), (True, True)}


def test_slack_per_tendon_in_the_spatial_plant():
    plant = MechanicsPlant(spatial(plant='mechanics'))
    y = plant.y0.copy()
    y[3] -= 0.01          # release the tendon at 180 degrees far
    y[1] += 2e-5          # pull the one at 0
    x, tau = at(plant, y)
    assert plant.slack == (False, False, True, False)
    assert tau[3] == 0.0 and np.all(tau[[1, 2, 4]] > 0.0)
    assert x[0] > 0.0 and abs(x[1]) < 1e-12
    with pytest.raises(ValueError, match='planar pair'):
        plant.tendon_state(plant.y)


# ---------------------------------------------------------------- the surrogate
def test_the_surrogate_with_the_planar_pair_is_eq_3_bit_for_bit():
    cfg = validate()
    rng = np.random.default_rng(3)
    for _ in range(200):
        y = cfg.y0 + rng.normal(0.0, 0.01, 3)
        got = surrogate_map(y, 20.0, 25.0, cfg['backbone_length'], cfg.tendon_dirs, False)
        want = np.array([20.0 * (y[2] - y[1]),
                         -25.0 * (0.5 * (y[1] + y[2]) - cfg['backbone_length']) + y[0]])
        assert np.array_equal(got, want)


@pytest.mark.parametrize('angles', [THREE, FOUR], ids=['3', '4'])
def test_the_surrogates_analytic_jacobian_matches_finite_differences(angles):
    plant = SurrogatePlant(spatial(angles, gain_step_time=0.0, gain_step_factor=1.7))
    J = plant.jacobian()
    assert J.shape == (3, len(angles) + 1)
    y = plant.y0 + np.r_[0.01, np.linspace(-1e-3, 1e-3, len(angles))]
    h = 1e-6
    fd = np.empty_like(J)
    for i in range(len(y)):
        e = np.zeros(len(y))
        e[i] = h
        fd[:, i] = (at(plant, y + e)[0] - at(plant, y - e)[0]) / (2 * h)
    np.testing.assert_allclose(fd, J, rtol=1e-7, atol=1e-7)
    # the lateral columns point along the tendons
    np.testing.assert_allclose(J[:2, 1:].T, (2 * 20.0 * 1.7 / len(angles)) * plant.dirs)


# ---------------------------------------------------------------- disturbances in 3-D
@pytest.mark.parametrize('kind', ['surrogate', 'mechanics'])
def test_the_wall_is_a_plane_in_3d(kind):
    normal = np.array([-1.0, -1.0, 0.5])
    point = np.array([2e-4, 1e-4, 0.0])
    cfg = spatial(plant=kind, wall_enabled=True, wall_point=list(point),
                  wall_normal=list(normal))
    free = spatial(plant=kind)
    cls = MechanicsPlant if kind == 'mechanics' else SurrogatePlant
    plant, ref = cls(cfg), cls(free)
    nhat = normal / np.linalg.norm(normal)
    crossed = 0
    rng = np.random.default_rng(5)
    for _ in range(100):
        y = plant.y0 + np.r_[rng.uniform(-1e-3, 1e-3), rng.normal(0.0, 1e-4, 4)]
        x, _ = at(plant, y)
        xf, _ = at(ref, y)
        s = float(nhat @ (xf - point))
        assert nhat @ (x - point) >= -1e-15
        if s < 0:
            crossed += 1
            np.testing.assert_allclose(x, xf - s * nhat, atol=1e-15)   # projected back
        else:
            np.testing.assert_array_equal(x, xf)
        assert plant.backbone(11).shape == (11, 3)
    assert 10 < crossed < 90
    # a planar default left in a spatial configuration is the same point, lifted
    c = spatial()
    assert c['wall_point'] == (0.06, 0.0, 0.0) and c['wall_normal'] == (-1.0, 0.0, 0.0)


@pytest.mark.parametrize('kind', ['surrogate', 'mechanics'])
def test_backlash_per_tendon(kind):
    b = 2e-4
    plant = _cls(kind)(
        spatial(plant=kind, backlash=b))
    free = _cls(kind)(spatial(plant=kind))
    plant.reset()
    plant.step(np.array([0.0, 1e-3, 0.0, 0.0, 0.0]))       # tendon 1 forward: takes up b/2
    np.testing.assert_allclose(plant.y_eff - plant.y0, [0, 1e-3 - b / 2, 0, 0, 0], atol=1e-15)
    x1 = plant.last.x_true
    m = plant.step(np.array([0.0, -0.8 * b, 0.0, 0.0, 0.0]))   # reversal inside its band
    np.testing.assert_array_equal(m.x_true, x1)
    m = plant.step(np.array([0.0, 0.0, 3e-4, 0.0, 0.0]))      # tendon 2: its own band
    np.testing.assert_allclose(plant.y_eff - plant.y0, [0, 1e-3 - b / 2, 3e-4 - b / 2, 0, 0],
                               atol=1e-15)
    m = plant.step(np.array([0.0, -0.5 * b, 0.0, 0.0, 0.0]))  # tendon 1 leaves its band
    np.testing.assert_allclose(plant.y_eff[1] - plant.y0[1], 1e-3 - 1.3 * b + b / 2,
                               atol=1e-15)
    np.testing.assert_allclose(m.x_true, at(free, plant.y_eff)[0], atol=1e-15)
    m = plant.step(np.array([0.01, 0.0, 0.0, 0.0, 0.0]))      # the stage has none
    assert plant.y_eff[0] == plant.y[0] == pytest.approx(0.01)


@pytest.mark.parametrize('kind', ['surrogate', 'mechanics'])
def test_tip_noise_per_axis(kind):
    sigma = 5e-5
    plant = _cls(kind)(
        spatial(plant=kind, tip_noise=sigma, tension_noise=0.01))
    plant.reset()
    e, t = [], []
    for _ in range(4000):
        m = plant.step(np.zeros(5))
        e.append(m.x - m.x_true)
        t.append(m.tau - m.tau_true)
    e, t = np.array(e), np.array(t)
    assert e.shape == (4000, 3) and t.shape == (4000, 5)
    np.testing.assert_allclose(e.std(axis=0), sigma, rtol=0.05)
    np.testing.assert_allclose(t.std(axis=0), 0.01, rtol=0.05)
    c = np.corrcoef(e.T)
    assert np.all(np.abs(c[np.triu_indices(3, 1)]) < 0.06)   # independent per axis
    np.testing.assert_allclose(e.mean(axis=0), 0.0, atol=4 * sigma / np.sqrt(4000))


# ---------------------------------------------------------------- layouts refused
@pytest.mark.parametrize('angles, task, part', [
    ((180.0, 0.0), 'spatial', 'needs 3 or more tendons'),
    ((0.0, 45.0, 90.0), 'spatial', 'gap of 270 degrees'),
    ((0.0, 90.0, 180.0), 'spatial', 'gap of 180 degrees'),
    ((0.0, 30.0), 'planar', 'a tendon on each side'),
    ((180.0, 0.0, 90.0), 'planar', r'tendon\(s\) \[3\] would bend the rod out'),
], ids=['two_spatial', 'one_side', 'half_plane', 'planar_one_side', 'planar_out_of_plane'])
def test_a_layout_that_cannot_steer_is_refused(angles, task, part):
    n = len(angles) + 1
    with pytest.raises(ConfigError, match=part):
        validate({'task_space': task, 'tendon_angles': list(angles), 'tau0': [1.65] * n,
                  'plant_stiffness': [90.0] * n, 'stiffness': [90.0] * n,
                  'dy_max': [1e-3] * n, 'dy_min': [-1e-3] * n,
                  'travel_min': [-0.02] * n, 'travel_max': [0.02] * n,
                  'probe_delta': [2e-5] * n, 'probe_delta_max': [2e-3] * n,
                  'actuator_step_max': [2e-3] * n, 'plant': 'mechanics'})
