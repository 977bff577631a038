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
The estimator's decisions without ROS (``core/estimator_session.py``).

The initial J, which controller statuses it takes, each step's update and the status it says. The
node's part (gates on the measurements, the join, lost steps, publishing) stays tested through
rclpy (test_nodes_safety.py, test_nodes_resync.py, test_nodes_rejoin.py).
"""
from __future__ import annotations

from dataclasses import dataclass

from continuum_control.core import gates, params
from continuum_control.core.estimator import ModelEstimator
from continuum_control.core.estimator_session import EstimatorSession
from continuum_control.core.probe import surrogate_jacobian
from continuum_control.core.session import Joints
from continuum_control.core.status import EstimatorCode
import numpy as np


@dataclass(frozen=True)
class Status:
    """What the estimator reads of a controller status."""

    step: int
    phase: str
    J: np.ndarray | None = None
    K: np.ndarray | None = None
    J0: np.ndarray | None = None
    K0: np.ndarray | None = None
    delay: int | None = None
    sigma_tau: np.ndarray | None = None
    deadband: np.ndarray | None = None
    track_start: int | None = None


def _m(cfg, x=(0.0, 0.0), dy=None, tau=None):
    return np.asarray(x, float), Joints(cfg.y0, cfg.arr('tau0') if tau is None else tau,
                                        np.zeros(3) if dy is None else dy * cfg['rate'])


def test_surrogate_start_then_each_tracking_pair_updates_as_the_model_does():
    cfg = params.validate({'jacobian_init': 'surrogate', 'estimate_stiffness': True})
    s = EstimatorSession(cfg)
    a0 = s.step(0, *_m(cfg))
    assert a0.code == EstimatorCode.INITIALISED and 'surrogate' in a0.reason
    assert a0.track_start == 0 and a0.delay == 0
    dy = np.array([3e-4, -2e-4, 2e-4])
    x1, tau1 = np.array([7e-3, 3e-4]), cfg.arr('tau0') + np.array([0.01, -0.08, 0.09])
    a1 = s.step(1, *_m(cfg, x1, tau=tau1), Status(0, 'track'), dy)
    model = ModelEstimator(cfg)
    model.initialise(*surrogate_jacobian(cfg))
    res = model.update(dy, x1, tau1 - cfg.arr('tau0'))
    assert a1.code == res.code == EstimatorCode.UPDATED
    assert np.array_equal(a1.J, model.J) and np.array_equal(a1.K, model.K)
    a2 = s.step(2, *_m(cfg, x1, tau=tau1), None, None, has_inputs=False)
    assert a2.code == EstimatorCode.NO_PAIR and 'of step 1 missing' in a2.reason


def test_the_probes_j0_initialises_the_model_with_its_report():
    cfg = params.validate({'path': 'circle'})
    s = EstimatorSession(cfg)
    assert s.step(0, *_m(cfg)).code == EstimatorCode.WAITING
    J0, K0 = surrogate_jacobian(cfg)
    band, sig = np.array([0.0, 1e-4, 1e-4]), np.array([0.0, 0.01, 0.01])
    st = Status(1, 'probe', J0=J0, K0=K0, delay=2, sigma_tau=sig, deadband=band,
                track_start=2)
    assert s.status_problem(st) is None
    s.take_status(st)
    a = s.step(2, *_m(cfg), st, np.zeros(3))
    assert a.code == EstimatorCode.INITIALISED and 'from the probe' in a.reason
    assert a.track_start == 2 and a.delay == 2 and s.j0_step == 1
    assert s.probe_report == (sig, band) and np.array_equal(s.model.deadband, band)
    # a second J0 is not of this run's probe; nor one after tracking started
    assert 'completed at step 1' in s.status_problem(Status(5, 'probe', J0=J0))
    s.j0_step = None
    assert 'after tracking started' in s.status_problem(Status(5, 'probe', J0=J0))


def test_a_j0_with_the_surrogate_or_outside_the_gates_is_not_taken():
    cfg = params.validate({'jacobian_init': 'surrogate'})
    J0, K0 = surrogate_jacobian(cfg)
    s = EstimatorSession(cfg)
    assert 'starts from the surrogate' in s.status_problem(Status(3, 'probe', J0=J0))
    s = EstimatorSession(params.validate({'path': 'circle'}))
    got, refused = s.gate_status(Status(3, 'probe', J0=J0 * 1e6, K0=K0))
    assert isinstance(refused, gates.Implausible) and got.J0 is None and got.J is None


def test_joining_mid_run_it_starts_from_the_controllers_model():
    cfg = params.validate({'path': 'circle'})
    s = EstimatorSession(cfg)
    J, K = surrogate_jacobian(cfg)
    a = s.step(50, *_m(cfg), Status(49, 'track', J=J, K=K, track_start=20), np.zeros(3))
    assert a.code == EstimatorCode.INITIALISED and 'joined mid-run' in a.reason
    assert np.allclose(a.J, J)


def test_realtime_pairs_the_increment_the_plant_applied():
    cfg = params.validate({'jacobian_init': 'surrogate', 'timing': 'realtime'})
    s = EstimatorSession(cfg)
    s.step(0, *_m(cfg))
    s.take_status(Status(0, 'track'))
    dy = np.array([3e-4, -2e-4, 2e-4])
    a = s.step(1, *_m(cfg, (7e-3, 3e-4), dy=dy))
    model = ModelEstimator(cfg)
    model.initialise(*surrogate_jacobian(cfg))
    res = model.update(dy * cfg['rate'] / cfg['rate'], np.array([7e-3, 3e-4]), np.zeros(3))
    assert a.code == res.code and np.array_equal(a.J, model.J)
