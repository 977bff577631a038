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
The MuJoCo plant (issue 19) against closed forms, not against our other plants.

Static bends against the constant-curvature arc, the moment balance of the tendons, slack, the
first bending mode from the parameters, pull-only tensions, the wall; planar and spatial. Then its
refusals, its instability stop and its restart from a state file.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('mujoco')

from continuum_control.core import mujoco_plant  # noqa: E402, I100
from continuum_control.core.params import ConfigError, validate  # noqa: E402
from continuum_control.core.plants import make_plant, PlantFailure  # noqa: E402
from continuum_control.core.resume import StateFile  # noqa: E402

L, R_OFF, EI, KS = 0.28, 0.005, 2.945e-3, 5.0e4


def planar(**v):
    return validate({'plant': 'mujoco', **v})


def spatial4(**v):
    na = 5
    return validate({'plant': 'mujoco', 'task_space': 'spatial',
                     'tendon_angles': [0.0, 90.0, 180.0, 270.0], 'tau0': [1.65] * na,
                     'plant_stiffness': [90.0] + [400.0] * 4, 'stiffness': [90.0] + [400.0] * 4,
                     'dy_max': [1e-3] * na, 'dy_min': [-1e-3] * na,
                     'travel_min': [-0.1] + [-0.02] * 4, 'travel_max': [0.1] + [0.02] * 4,
                     'probe_delta': [5e-4] + [2e-5] * 4,
                     'probe_delta_max': [1e-2] + [2e-3] * 4,
                     'actuator_step_max': [1e-2] + [2e-3] * 4, **v})


def hold(p, dy, steps=150):
    """Apply ``dy`` (split into steps the plant takes) and hold until at rest."""
    dy = np.asarray(dy, float)
    parts = int(np.ceil(np.max(np.abs(dy)) / 1e-3)) or 1
    m = None
    for _ in range(parts):
        m = p.step(dy / parts)
    for _ in range(steps):
        m = p.step(np.zeros(p.n_act))
    return m


def arc(kappa, length=L):
    """Tip (lateral, axial - L) of a constant-curvature arc."""
    return (1.0 - np.cos(kappa * length)) / kappa, np.sin(kappa * length) / kappa - length


def kappa_pair(dp, ks=KS):
    """
    Curvature of a rod of EI with a pair of opposite tendons at offset r, both taut.

    Servo stiffness ks, pulled differentially by dp = p_pull - p_other: the moment balance ``EI
    kappa = r (tau_pull - tau_other)`` with ``tau = tau0 + ks (p -+ r L kappa)``.
    """
    return R_OFF * ks * dp / (EI + 2.0 * R_OFF ** 2 * ks * L)


def tip_angle(p):
    """Return the tip disk's bending angle [rad] (its axis against z)."""
    zaxis = p.data.xmat[p._bodies[-1]].reshape(3, 3)[:, 2]
    return float(np.arccos(np.clip(zaxis[2], -1.0, 1.0)))


# --- statics --------------------------------------------------------------------------

@pytest.mark.parametrize('pull', [2e-4, 5e-3], ids=['small', 'large'])
def test_planar_static_bend_is_the_constant_curvature_arc(pull):
    """
    Tolerance 0.2 % of the deflection (+ 1 um).

    The disks lie on the arc to second order in ds (joints halfway between disks), the tendons'
    length is L - r (sum of angles) exactly in the plane of the joints; what is left is the
    chord-versus-arc of the tendons between guides (third order) and the settling residue.
    """
    p = make_plant(planar())
    p.reset()
    m = hold(p, [0.0, 0.0, pull])
    lat, ax = arc(kappa_pair(pull))
    assert lat > 0
    tol = 2e-3 * np.hypot(lat, ax) + 1e-6
    assert abs(m.x_true[0] - lat) < tol and abs(m.x_true[1] - ax) < tol, (m.x_true, lat, ax)
    # the moment balance at rest: (tau_r - tau_l) r = EI kappa, kappa = tip angle / L
    kappa = tip_angle(p) / L
    assert kappa == pytest.approx(kappa_pair(pull), rel=2e-3)
    assert (m.tau_true[2] - m.tau_true[1]) * R_OFF == pytest.approx(EI * kappa, rel=1e-2)
    assert not any(p.slack)


@pytest.mark.parametrize('pull', [2e-4, 3e-3], ids=['small', 'large'])
def test_spatial_static_bend_in_any_tendon_plane(pull):
    """
    Four tendons: pulling the one at 90 degrees bends the rod toward +y by the pair's arc.

    The 0/180 pair lies on that bend's neutral axis and keeps its tension.
    """
    p = make_plant(spatial4())
    p.reset()
    m = hold(p, [0.0, 0.0, pull, 0.0, 0.0])
    lat, ax = arc(kappa_pair(pull))
    tol = 2e-3 * np.hypot(lat, ax) + 1e-6
    assert abs(m.x_true[0]) < 1e-6
    assert abs(m.x_true[1] - lat) < tol and abs(m.x_true[2] - ax) < tol, (m.x_true, lat, ax)
    kappa = tip_angle(p) / L
    assert (m.tau_true[2] - m.tau_true[4]) * R_OFF == pytest.approx(EI * kappa, rel=1e-2)
    assert m.tau_true[1] == pytest.approx(1.65, abs=0.05)
    assert m.tau_true[3] == pytest.approx(1.65, abs=0.05)


def test_home_is_straight_and_pretensioned():
    for cfg in (planar(), spatial4()):
        m = make_plant(cfg).reset()
        assert np.allclose(m.x_true, 0.0, atol=1e-12)
        assert np.allclose(m.tau_true, 1.65, atol=1e-9)


# --- slack ----------------------------------------------------------------------------

@pytest.mark.parametrize('cfg', [planar, spatial4], ids=['planar', 'spatial'])
def test_a_released_tendon_reads_zero_and_is_slack(cfg):
    c = cfg()
    p = make_plant(c)
    p.reset()
    dy = np.zeros(c.n_act)
    dy[1] = -2e-3                    # release tendon 1 by more than its pre-stretch
    m = hold(p, dy, 50)
    assert m.tau_true[1] == 0.0 and m.tau[1] == 0.0
    assert p.slack[0] and not any(p.slack[1:])
    assert np.all(m.tau_true[2:] > 0.0)


@pytest.mark.parametrize('cfg', [planar, spatial4], ids=['planar', 'spatial'])
def test_tensions_are_never_negative(cfg):
    c = cfg(tension_noise=0.0)
    p = make_plant(c)
    p.reset()
    rng = np.random.default_rng(3)
    lo = np.inf
    for _ in range(150):
        dy = rng.uniform(-1e-3, 1e-3, c.n_act)
        dy[0] = 0.0
        if np.any(np.abs(p.y[1:] + dy[1:] - L) > 0.01):
            dy[1:] = 0.0
        m = p.step(dy)
        lo = min(lo, float(m.tau_true[1:].min()))
        assert np.all(m.tau_true[1:] >= 0.0)
        assert all(s == (t <= 0.0) for s, t in zip(p.slack, m.tau_true[1:]))
    assert lo == 0.0                      # some tendon did go slack on the way


# --- dynamics -------------------------------------------------------------------------

def first_mode_lumped(cfg) -> float:
    """
    Return the first bending mode [rad/s] of the rod alone (tendons slack) from the parameters.

    The chain of ``disks`` point masses m (rotary inertia m R^2 / 4) at s_j = j ds, joints of
    stiffness EI / ds at (i - 1/2) ds; small angles phi_i: lateral u_j = sum_{i<=j} phi_i (s_j -
    z_i), rotation theta_j = sum_{i<=j} phi_i.
    """
    n = int(cfg['disks'])
    ds = L / n
    m, Rd = float(cfg['disk_mass']), float(cfg['disk_radius'])
    s = ds * np.arange(1, n + 1)
    z = ds * (np.arange(1, n + 1) - 0.5)
    A = np.where(s[:, None] >= z[None, :], s[:, None] - z[None, :], 0.0)
    B = (s[:, None] >= z[None, :]).astype(float)
    M = m * A.T @ A + 0.25 * m * Rd * Rd * B.T @ B
    K = (float(cfg['bending_stiffness']) / ds) * np.eye(n)
    w2 = np.linalg.eigvals(np.linalg.solve(M, K)).real
    return float(np.sqrt(w2.min()))


@pytest.mark.parametrize('cfg', [planar, spatial4], ids=['planar', 'spatial'])
def test_a_released_bend_rings_down_at_the_first_bending_mode(cfg):
    """
    Bend the rod with one tendon (the other released), then release it too (a step).

    The tip rings at the first mode of the rod alone, computed from the parameters (within 2 %; the
    continuum cantilever, 1.875^2 sqrt(EI / (mu L^4)), within 5 %), and its amplitude decays.
    """
    c = cfg(bending_damping=2e-5, servo_damping=0.0)
    p = make_plant(c)
    p.reset()
    n = c.n_act
    pull = np.full(n, -3e-3)
    pull[0] = pull[2] = 0.0            # every tendon but tendon 2 slack
    hold(p, pull, 10)
    pull = np.zeros(n)
    pull[2] = 1e-3                     # bend with tendon 2
    hold(p, pull, 300)
    rel = np.zeros(n)
    rel[2] = -3e-3                     # release it: every tendon slack, the rod rings
    lat = 0 if not c.spatial else 1
    xs = []
    for k in range(3):
        p.step(rel / 3)
    for _ in range(300):
        m = p.step(np.zeros(n))
        xs.append(m.x_true[lat])
        assert all(p.slack)
    xs = np.array(xs)
    sign = np.signbit(xs)
    cross = np.flatnonzero(sign[1:] != sign[:-1])
    # interpolated zero crossings [s]
    t = np.array([(k + xs[k] / (xs[k] - xs[k + 1])) * c.dt for k in cross])
    period = 2.0 * np.mean(np.diff(t))
    w = 2.0 * np.pi / period
    w_lumped = first_mode_lumped(c)
    mu = c['disks'] * c['disk_mass'] / L
    w_beam = 1.875104 ** 2 * np.sqrt(EI / (mu * L ** 4))
    assert w == pytest.approx(w_lumped, rel=0.02), (w, w_lumped)
    assert w == pytest.approx(w_beam, rel=0.05), (w, w_beam)
    assert 1.0 < w / (2 * np.pi) < 5.0              # a hertz or a few
    peaks = [np.max(np.abs(xs[a:b])) for a, b in zip(cross[:-2:2], cross[2::2])]
    assert peaks[-1] < peaks[0]


def test_a_step_settles_with_the_default_damping():
    """
    Check that a tendon step settles with the default damping.

    The default damping (bending_damping 4e-4 N m^2 s: about critical for the first
    mode with the tendons held) leaves a tendon step 10 % of overshoot and within 1 % of
    its final value after 0.5 s.
    """
    p = make_plant(planar())
    p.reset()
    xs = [p.step([0.0, 0.0, 2e-5]).x_true[0]]
    xs += [p.step(np.zeros(3)).x_true[0] for _ in range(150)]
    xs = np.array(xs)
    fin = xs[-1]
    assert fin == pytest.approx(arc(kappa_pair(2e-5))[0], rel=2e-3)
    assert xs.max() < 1.15 * fin
    assert np.all(np.abs(xs[50:] - fin) < 0.01 * fin)


# --- contact --------------------------------------------------------------------------

@pytest.mark.parametrize('cfg,wall,lat', [
    (planar, {'wall_point': [0.02, 0.0], 'wall_normal': [-1.0, 0.0]}, 0),
    (spatial4, {'wall_point': [0.0, 0.02, 0.0], 'wall_normal': [0.0, -1.0, 0.0]}, 1)],
    ids=['planar', 'spatial'])
def test_the_wall_stops_the_tip(cfg, wall, lat):
    """
    Pulling toward a wall 20 mm away (free: the tip would go about 68 mm).

    The disks hit it and the tip (a disk's centre) never reaches it (the tendon, far stiffer than
    the rod, keeps the total bend: the rod takes an S shape under the wall).
    """
    c = cfg(wall_enabled=True, **wall)
    p = make_plant(c)
    p.reset()
    dy = np.zeros(c.n_act)
    dy[2] = 1e-3                         # the tendon toward the wall (0 or 90 degrees)
    touched, xs = 0, []
    for k in range(60):
        m = p.step(dy if k < 5 else np.zeros(c.n_act))
        xs.append(m.x_true[lat])
        touched += p.data.ncon > 0
    assert max(xs) < 0.02 - 0.5 * c['disk_radius'] and max(xs) > 0.005
    assert touched > 0
    assert arc(kappa_pair(5e-3))[0] > 0.06          # without the wall: far beyond it


# --- gravity --------------------------------------------------------------------------

def test_gravity_sags_the_rod_and_home_is_at_rest():
    """
    Gravity along -x: at home the rod hangs toward -x.

    At rest (the plant settles it before step 0), and the time starts at 0.
    """
    c = planar(gravity=True, gravity_direction=[-1.0, 0.0, 0.0])
    p = make_plant(c)
    m0 = p.reset()
    assert m0.x_true[0] < -1e-4 and p.sim_time == 0.0
    m1 = hold(p, [0.0, 0.0, 0.0], 20)
    assert np.allclose(m1.x_true, m0.x_true, atol=2e-6)
    off = make_plant(planar()).reset()
    assert np.allclose(off.x_true, 0.0, atol=1e-12)


# --- bad input, instability, restart ----------------------------------------------------

@pytest.mark.parametrize('bad,text', [
    ({'disks': 0}, 'disks = 0'),
    ({'disk_mass': -0.001}, 'disk_mass = -0.001'),
    ({'sim_timestep': 0.005}, 'unstable for this robot'),
    ({'sim_timestep': 0.003}, 'whole number'),
    ({'disk_radius': 0.004}, 'disk_radius > tendon_offset'),
])
def test_a_configuration_mujoco_cannot_build_is_refused(bad, text):
    with pytest.raises(ConfigError, match=text):
        planar(**bad)


def test_an_unstable_simulation_stops_with_the_reason_not_a_nan():
    p = make_plant(planar())
    p.reset()
    p.step(np.zeros(3))
    p.data.qvel[3] = np.inf              # what a blown-up integration leaves
    with pytest.raises(PlantFailure, match='MuJoCo simulation unstable'):
        p.step(np.zeros(3))


def test_the_model_file_is_the_plant_s_and_builds():
    mj = pytest.importorskip('mujoco')
    c = spatial4(wall_enabled=True)
    files = make_plant(c).run_files(c)
    xml = files[mujoco_plant.MODEL_FILE]
    model = mj.MjModel.from_xml_string(xml)
    assert model.ntendon == 4 and model.nu == 5 and model.ngeom == 21


@pytest.mark.parametrize('cfg', [planar, spatial4], ids=['planar', 'spatial'])
def test_restart_from_the_state_file_continues_bit_for_bit(cfg, tmp_path):
    c = cfg(tip_noise=1e-5)
    a = make_plant(c)
    a.reset()
    rng = np.random.default_rng(0)
    cmds = rng.uniform(-2e-4, 2e-4, (30, c.n_act))
    for dy in cmds[:15]:
        meas = a.step(dy)
    sf = StateFile(tmp_path / 'plant.state', c)
    sf.save(a.k, a, meas)
    got, why = StateFile(tmp_path / 'plant.state', c).load(lambda: make_plant(c))
    assert got is not None, why
    k, b, mb = got
    assert k == 15 and np.array_equal(mb.x, meas.x)
    for dy in cmds[15:]:
        ma, mb = a.step(dy), b.step(dy)
        assert np.array_equal(ma.x, mb.x) and np.array_equal(ma.tau, mb.tau)
    assert np.array_equal(a.backbone(), b.backbone())
