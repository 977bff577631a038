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

"""Plants, the probe and the reference paths."""
from continuum_control.core.params import validate
from continuum_control.core.paths import deviation, make_path, PathError
from continuum_control.core.plants import make_plant, MechanicsPlant, PlantInputError
from continuum_control.core.probe import Probe, probe_step_count, surrogate_jacobian
import numpy as np
import pytest


def run_probe(cfg, plant):
    probe = Probe(cfg)
    meas = plant.reset()
    total = np.zeros(3)
    steps = 0
    while not (probe.done or probe.failed):
        dy = probe.command(meas.x, meas.tau)
        total += dy
        meas = plant.step(dy)
        steps += 1
    return probe, total, steps


def test_probe_on_surrogate_equals_analytic_jacobian():
    cfg = validate()
    plant = make_plant(cfg)
    probe, total, steps = run_probe(cfg, plant)
    assert probe.done and not probe.failed
    # the nominal length: noise at rest, the delay window, four moves per actuator
    assert steps == probe_step_count(cfg) == 19 + 16 + 15 + 2 * 20 + 1
    np.testing.assert_allclose(total, 0.0, atol=1e-18)           # back home
    np.testing.assert_allclose(probe.J, plant.jacobian(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(probe.K, np.diag(cfg.arr('plant_stiffness')), rtol=1e-9,
                               atol=1e-8)
    J_s, K_s = surrogate_jacobian(cfg)
    np.testing.assert_allclose(J_s, plant.jacobian(), rtol=1e-9, atol=1e-12)


def test_probe_with_noise_is_close():
    cfg = validate({'tip_noise': 5e-5})
    plant = make_plant(cfg)
    probe, _, _ = run_probe(cfg, plant)
    J = make_plant(validate()).jacobian()
    # a J entry's noise is about 0.25 sigma / delta = 0.6 here (line fit of 30 samples)
    np.testing.assert_allclose(probe.J[:, 1:], J[:, 1:], atol=2.0)
    assert probe.report.sigma_x == pytest.approx([5e-5, 5e-5], rel=0.4)


def _tension_map(plant, y):
    _, tau = plant._model(y)
    return tau


def test_probe_on_mechanics_matches_finite_differences_of_K():
    cfg = validate({'plant': 'mechanics', 'probe_settle': 2})
    plant = make_plant(cfg)
    probe, _, _ = run_probe(cfg, plant)
    y0 = cfg.y0
    K_fd = np.zeros((3, 3))
    J_fd = np.zeros((2, 3))
    for i, h in enumerate([1e-6, 1e-8, 1e-8]):
        e = np.zeros(3)
        e[i] = h
        K_fd[:, i] = (_tension_map(plant, y0 + e) - _tension_map(plant, y0 - e)) / (2 * h)
        J_fd[:, i] = (plant._model(y0 + e)[0] - plant._model(y0 - e)[0]) / (2 * h)
    np.testing.assert_allclose(probe.K, K_fd, rtol=1e-4, atol=1e-6)
    # the lateral row to 1e-3; the axial answer of a tendon is curved (second order in the
    # bending) and the probe's pushes (0 .. 2 delta) centre on +delta, not on home
    np.testing.assert_allclose(probe.J[0], J_fd[0], rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(probe.J[1], J_fd[1], atol=0.03)
    # the spec's modes: common about 31 N/mm, differential about 0.21 N/mm
    common = 0.5 * (K_fd[1, 1] + K_fd[1, 2]) * 2
    diff = (K_fd[2, 2] - K_fd[2, 1])
    assert 30e3 < common < 32.5e3 and 200 < diff < 220


def test_probe_stops_when_a_tension_leaves_its_bounds():
    cfg = validate({'plant': 'mechanics', 'probe_delta': [5e-4, 5e-4, 5e-4]})
    plant = make_plant(cfg)
    probe, total, steps = run_probe(cfg, plant)
    assert probe.failed and not probe.done
    assert 'tension' in probe.reason and 'home' in probe.reason
    np.testing.assert_allclose(total, 0.0, atol=1e-15)  # returned home
    assert np.all(plant.last.tau[1:] <= cfg['tau_max'])


def test_mechanics_slack_tendon_has_zero_tension_and_other_solved_alone():
    plant = MechanicsPlant(validate({'plant': 'mechanics'}))
    m = plant.step(np.array([0.0, -0.01, 0.0]))   # release the left tendon a lot
    assert plant.slack == (True, False)
    assert m.tau[1] == 0.0 and m.tau[2] > 0.0
    assert np.all(np.isfinite(m.x))
    plant.reset()
    m = plant.step(np.array([0.0, -0.002, 0.002]))
    assert plant.slack == (False, False) and m.x[0] > 0.02   # pulls right: +x_lat


def test_surrogate_map_and_conventions():
    cfg = validate()
    p = make_plant(cfg)
    m = p.step(np.array([0.001, -0.0001, 0.0001]))
    np.testing.assert_allclose(m.x, [20 * 0.0002, 0.001])
    np.testing.assert_allclose(m.tau, [1.65 + 0.09, 1.65 - 0.04, 1.65 + 0.04])
    assert m.t_bb == pytest.approx(1.65)
    with pytest.raises(PlantInputError):
        p.step(np.array([np.nan, 0, 0]))
    with pytest.raises(PlantInputError):
        p.step(np.zeros(2))
    pts = p.backbone(21)
    assert pts.shape == (21, 3)
    np.testing.assert_allclose(pts[-1, [0, 2]], [m.x[0], cfg['backbone_length'] + m.x[1]],
                               atol=1e-12)


def test_disturbances_delay_backlash_noise_wall_gain():
    d = make_plant(validate({'delay_steps': 3}))
    xs = [d.step(np.array([1e-3, 0, 0])).x[1] for _ in range(5)]
    # step k reports the tip of step k - 3 (home before that)
    np.testing.assert_allclose(xs, [0.0, 0.0, 0.0, 1e-3, 2e-3], atol=1e-15)
    b = make_plant(validate({'backlash': 1e-4}))
    b.step(np.array([0, 0, 2e-4]))                 # takes up half the band first
    x1 = b.last.x_true[0]
    b.step(np.array([0, 0, -1e-4]))                # reversal: inside the dead band
    assert b.last.x_true[0] == pytest.approx(x1)
    n = make_plant(validate({'tip_noise': 1e-4, 'seed': 3}))
    samples = np.array([n.step(np.zeros(3)).x for _ in range(2000)])
    assert samples.std() == pytest.approx(1e-4, rel=0.1)
    w = make_plant(validate({'wall_enabled': True, 'wall_point': [0.01, 0.0]}))
    m = w.step(np.array([0.0, -0.001, 0.001]))     # free tip would be at 40 mm
    assert m.x_true[0] == pytest.approx(0.01)
    g = make_plant(validate({'gain_step_time': 0.02, 'gain_step_factor': 2.0}))
    a = g.step(np.array([0, -1e-4, 1e-4])).x[0]
    c = g.step(np.zeros(3)).x[0]                   # t = 0.02: gain doubled
    assert c == pytest.approx(2 * a)


@pytest.mark.parametrize('shape,size,length', [
    ('circle', 0.08, 2 * np.pi * 0.08),
    ('pentagon', 0.08, 5 * 2 * 0.08 * np.sin(np.pi / 5)),
    ('square', 0.08, 0.32)])
def test_paths_geometry(shape, size, length):
    p = make_path(shape, size, 0.0005)
    assert p.length == pytest.approx(length, rel=1e-4)
    assert len(p.points) == round(length / 0.0005)
    step = np.linalg.norm(np.diff(p.points, axis=0), axis=1)
    assert step.max() <= 0.0005 + 1e-12 and np.median(step) == pytest.approx(0.0005, rel=1e-5)
    np.testing.assert_allclose(p.deviation(p.points), 0.0, atol=1e-7)
    # counter-clockwise: positive signed area of the outline
    x, y = p.polyline[:, 0], p.polyline[:, 1]
    assert 0.5 * np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) > 0
    if shape == 'pentagon':
        np.testing.assert_allclose(p.points[0], [0.0, 0.08], atol=1e-12)
        assert np.linalg.norm(p.vertices[1] - p.vertices[0]) == pytest.approx(0.0940, abs=1e-4)
    if shape == 'circle':
        np.testing.assert_allclose(p.points[0], [0.08, 0.0])
    with pytest.raises(PathError):
        make_path('hexagon', 0.08, 0.0005)


def test_polyline_deviation():
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    d = deviation(np.array([[0.5, -0.2], [2.0, 0.5], [0.5, 0.5]]), poly)
    np.testing.assert_allclose(d, [0.2, 1.0, 0.0], atol=1e-12)


def test_the_probe_reports_the_noise_of_all_its_samples():
    """
    Check that the probe reports the noise of all its samples.

    With noisy sensors the report's noise is the scatter of every sample the probe took (about
    700 readings), not the noise phase's 20 alone (here 36 % low on the lateral tip axis, 10 %
    and 21 % off for the tensions in seeds 0 and 1).
    """
    for seed in (0, 1):
        cfg = validate({'tip_noise': 5e-4, 'tension_noise': 0.1, 'seed': seed})
        probe, _, _ = run_probe(cfg, make_plant(cfg))
        assert probe.report.sigma_x == pytest.approx([5e-4, 5e-4], rel=0.06)
        assert probe.report.sigma_tau == pytest.approx([0.1, 0.1, 0.1], rel=0.06)
    # noise-free: the noise phase's (floors), as before
    cfg = validate()
    probe, _, _ = run_probe(cfg, make_plant(cfg))
    np.testing.assert_array_equal(probe.report.sigma_x, probe.sigma_x)
    np.testing.assert_array_equal(probe.report.sigma_tau, probe.sigma_tau)
