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

"""The closed loop in one process: the issue's acceptance figures."""
import subprocess
import sys

from continuum_control.core.controller import ControllerCore
from continuum_control.core.estimator import ModelEstimator
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
from continuum_control.core.scoring import format_table, score_log
from continuum_control.core.status import StepCode
import numpy as np
import pytest

PATHS = ('circle', 'pentagon', 'square')
NOISE = 5e-5  # [m] tip noise sigma 0.05 mm


def _tensions_ok(log, lo=0.29, hi=3.1):
    t = log.tau[:, 1:]
    return float(t.min()), float(t.max()), bool(t.min() >= lo and t.max() <= hi)


@pytest.mark.parametrize('path', PATHS)
@pytest.mark.parametrize('plant', ['surrogate', 'mechanics'])
def test_tracks_each_path_within_0p1_mm_and_tension_bounds(plant, path):
    over = {'path': path, 'plant': plant, 'tip_noise': NOISE}
    if plant == 'mechanics':
        over['estimate_stiffness'] = True
    log = run_closed_loop(validate(over))
    s = score_log(log)
    assert log.reason == 'path complete'
    assert s.converged
    assert s.deviation.mean <= 0.1, format_table({path: s})
    lo, hi, ok = _tensions_ok(log)  # every step, probe included
    assert ok, f'tension range {lo:.3f}..{hi:.3f} N'
    assert not np.isnan(log.x).any()


def test_mechanics_with_paper_fixed_K_is_beaten_by_measured_K():
    fixed = run_closed_loop(validate({'plant': 'mechanics', 'path': 'circle'}))
    measured = run_closed_loop(validate({'plant': 'mechanics', 'path': 'circle',
                                         'estimate_stiffness': True}))
    for log in (fixed, measured):
        assert np.all(np.isfinite(log.x)) and np.all(np.isfinite(log.tau))
    sf, sm = score_log(fixed), score_log(measured)
    # the paper's K (0.4 N/mm) is ~80x too soft in common mode: the probe measures the
    # mismatch and the trust factor scales K up; what is left of the violations is
    # recovered from at once (no held step, never more than 5 steps in a row outside)
    assert 0 < sf.tension_violations < 0.05 * sf.steps
    assert sf.held_steps == 0 and sf.recovering_steps > 0
    tt = fixed.tau_true[fixed.tracking][:, 1:]
    out = np.any((tt < 0.3 - 1e-4) | (tt > 3.0 + 1e-4), axis=1).astype(int)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, out, 0])))[::2]
    assert runs.max() <= 5
    assert sm.tension_violations == 0
    assert sm.converged and (not sf.converged or sm.deviation.mean < sf.deviation.mean)


@pytest.mark.parametrize('plant', ['surrogate', 'mechanics'])
def test_wall_tip_slides_along_it_and_tensions_hold(plant):
    """A wall above the home tip (x_ax <= 60 mm) that the circle runs into mid-lap."""
    wall = 0.06
    cfg = validate({'path': 'circle', 'plant': plant, 'estimate_stiffness': plant == 'mechanics',
                    'wall_enabled': True, 'wall_point': [0.0, wall], 'wall_normal': [0.0, -1.0]})
    log = run_closed_loop(cfg)
    assert log.reason == 'path complete'
    m = log.tracking
    xt, xd = log.x_true[m], log.x_d[m]
    assert xt[:, 1].max() <= wall + 1e-12                       # never through the wall
    _, _, ok = _tensions_ok(log)
    assert ok
    behind = xd[:, 1] > wall + 0.005
    assert behind.sum() > 100 and np.flatnonzero(behind)[0] > 150
    assert np.all(xt[behind, 1] > wall - 0.001)                 # in contact with it
    span_tip = np.ptp(xt[behind, 0])
    span_ref = np.ptp(xd[behind, 0])
    assert span_tip > 0.8 * span_ref                            # and sliding along it
    # it moves the way the reference moves (right to left across the top), lagging a
    # bounded distance: the step cap spends most of s_max on the unreachable normal part
    same_way = np.mean(np.sign(np.diff(xt[behind, 0])) == np.sign(np.diff(xd[behind, 0])))
    assert same_way > 0.9
    assert np.abs(xt[behind, 0] - xd[behind, 0]).max() < 0.02


def test_probe_failure_stops_the_run_and_says_why():
    log = run_closed_loop(validate({'plant': 'mechanics', 'probe_delta': [5e-4, 5e-4, 5e-4]}))
    assert log.qp_code[-1] == StepCode.PROBE_FAILED
    assert 'tension' in log.reason
    assert not log.tracking.any()


def test_loop_is_deterministic():
    cfg = validate({'path': 'square', 'tip_noise': NOISE, 'max_steps': 200, 'seed': 7})
    a, b = run_closed_loop(cfg), run_closed_loop(cfg)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.dy, b.dy)


def test_surrogate_initialisation_skips_the_probe():
    log = run_closed_loop(validate({'jacobian_init': 'surrogate', 'max_steps': 300}))
    assert log.probe_steps == 0 and log.tracking.all()
    assert score_log(log).converged


def test_other_dimensions_four_actuators_three_d_task():
    """Estimator + QP are written for any n and m: a linear 4-actuator, 3-D task plant."""
    n, m = 4, 3
    cfg = validate({'task_space': 'spatial', 'tendon_angles': [0.0, 120.0, 240.0],
                    'tau0': [1.65] * n, 'plant_stiffness': [90.0] + [400.0] * (n - 1),
                    'stiffness': [90.0] + [400.0] * (n - 1), 'dy_max': [1e-3] * n,
                    'dy_min': [-1e-3] * n, 'travel_min': [-0.1] + [-0.02] * (n - 1),
                    'travel_max': [0.1] + [0.02] * (n - 1),
                    'probe_delta': [5e-4] + [2e-5] * (n - 1),
                    'probe_delta_max': [1e-2] + [2e-3] * (n - 1),
                    'actuator_step_max': [1e-2] + [2e-3] * (n - 1)})
    rng = np.random.default_rng(0)
    J_true = np.array([[0.0, -20.0, 20.0, 0.0], [0.0, 0.0, -20.0, 20.0],
                       [1.0, -8.0, -8.0, -8.0]])
    K = np.diag(cfg.arr('stiffness'))
    ctrl = ControllerCore(cfg, m)
    est = ModelEstimator(cfg)
    est.initialise(J_true * (1 + 0.2 * rng.normal(size=J_true.shape)) + 0.05, K)
    y = cfg.y0.copy()
    tau = cfg.arr('tau0').copy()
    x = np.zeros(m)
    target = np.array([0.01, -0.008, 0.005])
    for _ in range(200):
        r = ctrl.step(x, target, tau, y, est.J, est.K)
        assert r.code == StepCode.SOLVED
        dx = J_true @ r.dy
        est.update(r.dy, dx, K @ r.dy)
        x, y, tau = x + dx, y + r.dy, tau + K @ r.dy
        assert np.all(tau >= 0.3 - 1e-4) and np.all(tau <= 3.0 + 1e-4)
    assert np.linalg.norm(x - target) < 1e-4


def test_core_imports_no_rclpy():
    code = (
        'import sys\n'
        'class Block:\n'
        '    def find_spec(self, name, path=None, target=None):\n'
        "        if name == 'rclpy' or name.startswith('rclpy.'):\n"
        "            raise ImportError('rclpy is blocked in this test')\n"
        'sys.meta_path.insert(0, Block())\n'
        'import continuum_control.core as c\n'
        'import pkgutil, importlib\n'
        'for m in pkgutil.iter_modules(c.__path__):\n'
        "    importlib.import_module('continuum_control.core.' + m.name)\n"
        'from continuum_control.core.loop import run_closed_loop\n'
        'from continuum_control.core.params import validate\n'
        "run_closed_loop(validate({'max_steps': 20}))\n"
        "assert not any(k.startswith('rclpy') for k in sys.modules)\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'ok'
