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
The tracker lost (issue #23, item 3), in the core.

Steps without a tip are tracked on the tip predicted from the last one seen (moved by J times the
actuators' motion since), marked ``predicted``, for up to ``occlusion_max``; then the robot holds
until the tip is back.
"""
from __future__ import annotations

from continuum_control.core import params
from continuum_control.core.paths import path_for
from continuum_control.core.plants import make_plant
from continuum_control.core.session import (
    ControllerSession,
    Inputs,
    Joints,
    OCCLUDED,
    OCCLUDED_AFTER,
    reference_at,
)
from continuum_control.core.status import StepCode
import numpy as np


def _run(occlusion_max, lost=range(100, 160), steps=220):
    cfg = params.validate({'jacobian_init': 'surrogate', 'path': 'circle', 'max_steps': 400,
                           'timing': 'realtime', 'occlusion_max': occlusion_max})
    s = ControllerSession(cfg)
    plant = make_plant(cfg)
    meas = plant.reset()
    path = path_for(cfg)
    out = {}
    for k in range(steps):
        x = OCCLUDED if k in lost else meas.x
        d = s.decide(Inputs(k, x, Joints(meas.y, meas.tau, meas.dy_applied * cfg['rate']),
                            reference=reference_at(path, 0, k), now=float(k)))
        out[k] = (d.status, meas.x_true.copy())
        meas = plant.step(d.dy if d.dy is not None else np.zeros(plant.n_act))
    return cfg, out


def test_short_losses_are_tracked_on_the_prediction_and_marked():
    cfg, out = _run(occlusion_max=1.0)          # 100 steps at 100 Hz: all 60 predicted
    lost = [out[k][0] for k in range(100, 160)]
    assert all(st.code == StepCode.SOLVED and st.predicted == i + 1
               and st.reason.startswith(f'predicted tip (the tracker lost for {i + 1} steps)')
               for i, st in enumerate(lost))
    assert all(out[k][0].predicted == 0 for k in range(160, 220))
    # the surrogate is linear: the prediction is exact, so the tracking goes on as if seen
    _, seen = _run(occlusion_max=1.0, lost=())
    for k in range(100, 220):
        np.testing.assert_allclose(out[k][1], seen[k][1], atol=1e-9)


def test_a_longer_loss_holds_after_occlusion_max_and_goes_on_after():
    cfg, out = _run(occlusion_max=0.2)          # 20 steps
    codes = [out[k][0].code for k in range(100, 160)]
    assert codes[:20] == [StepCode.SOLVED] * 20
    assert codes[20:] == [StepCode.HELD_STALE] * 40
    assert 'more than occlusion_max = 0.2 s' in out[130][0].reason
    assert not np.any(out[130][0].dy)                          # held: no motion
    np.testing.assert_allclose(out[159][1], out[121][1], atol=1e-12)
    assert out[165][0].code == StepCode.SOLVED and out[165][0].predicted == 0


def test_without_occlusion_max_a_lost_tip_holds_at_once():
    cfg, out = _run(occlusion_max=0.0)
    assert all(out[k][0].code == StepCode.HELD_STALE for k in range(100, 160))
    assert 'the tracker lost for 1 steps: holding until it is back' in out[100][0].reason


def test_the_tracker_is_lost_after_occluded_after_periods_only_in_realtime_with_occlusion():
    cfg = params.validate({'timing': 'realtime', 'occlusion_max': 0.5})
    s = ControllerSession(cfg)
    period = 1.0 / float(cfg['rate'])
    assert not s.tracker_lost(0.9 * OCCLUDED_AFTER * period)
    assert s.tracker_lost(OCCLUDED_AFTER * period)
    for other in ({'timing': 'lockstep', 'occlusion_max': 0.5},
                  {'timing': 'realtime', 'occlusion_max': 0.0}):
        assert not ControllerSession(params.validate(other)).tracker_lost(1e3)


def test_a_lost_tracker_before_the_operator_enables_holds_and_its_status_encodes():
    """
    Under load the tracker's first poses may come late.

    A step marked OCCLUDED while the robot waits for ~/enable (require_enable) is held like any
    other step, and its status goes on the wire (it crashed the controller: the occluded tip as
    x_used).
    """
    from continuum_control.core.plants import make_plant
    from continuum_control.wire import ControllerStatus

    cfg = params.validate({'timing': 'realtime', 'occlusion_max': 0.5, 'require_enable': True})
    s = ControllerSession(cfg, status=ControllerStatus)
    meas = make_plant(cfg).reset()
    joints = Joints(meas.y, meas.tau, np.zeros(cfg.n_act))
    for k, x in enumerate((meas.x, OCCLUDED, meas.x)):
        d = s.decide(Inputs(k, x, joints, now=float(k)))
        assert d.status.code == StepCode.HELD_OPERATOR
        assert d.status.values(cfg.m, cfg.n_act)   # encodes
    d = s.decide(Inputs(1, OCCLUDED, joints, now=1.0))
    assert d.status.x_used is None
