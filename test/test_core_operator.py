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
The operator's enable / hold / resume (issue #23, item 4), in the core.

A robot that must not move before it is enabled, held where it is and let go on, each refused in
the wrong state with the reason; every held step says why in its status.
"""
from __future__ import annotations

from continuum_control.core import params
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.status import StepCode
import numpy as np


def _session(**kw):
    from continuum_control.core.session import ControllerSession

    return ControllerSession(params.validate(dict({'jacobian_init': 'surrogate',
                                                   'path': 'circle', 'max_steps': 200}, **kw)))


def test_the_services_refuse_what_the_state_does_not_allow():
    s = _session(require_enable=True)
    assert s.operator_held.startswith('not enabled yet')
    assert s.hold() == (False, 'refused: not enabled (nothing moves yet)')
    assert s.resume() == (False, 'refused: not enabled (call ~/enable)')
    assert s.enable()[0] and s.enable() == (False, 'refused: already enabled')
    assert s.operator_held == ''
    assert s.resume() == (False, 'refused: not held')
    assert s.hold('the e-stop button')[0]
    assert s.hold()[1].startswith('refused: already held (the e-stop button)')
    assert 'the e-stop button' in s.operator_held
    assert s.resume()[0] and s.operator_held == ''


def test_a_robot_not_enabled_or_held_does_not_move_and_goes_on_after():
    """
    Driven like the loop's controller half.

    The plant stays where it is while held (zero commands, HELD_OPERATOR with the reason), tracks
    after enable and resume.
    """
    from continuum_control.core.plants import make_plant
    from continuum_control.core.session import Inputs, Joints

    s = _session(require_enable=True, timing='realtime')   # (no estimator to wait for)
    cfg = s.cfg
    plant = make_plant(cfg)
    meas = plant.reset()
    from continuum_control.core.paths import path_for
    from continuum_control.core.session import reference_at

    path = path_for(cfg)
    codes = {}
    y_at = {}
    for k in range(120):
        if k == 10:
            assert s.enable()[0]
        if k == 60:
            assert s.hold('a person near the robot')[0]
        if k == 80:
            assert s.resume()[0]
        ref = reference_at(path, 0, k)
        d = s.decide(Inputs(k, meas.x, Joints(meas.y, meas.tau, meas.dy_applied * cfg['rate']),
                            reference=ref, estimate=None, now=float(k)))
        assert d.status is not None
        codes[k] = d.status.code
        if d.status.code == StepCode.HELD_OPERATOR:
            assert d.dy is not None and not np.any(d.dy)
            assert ('not enabled' in d.status.reason if k < 10 else
                    'a person near the robot' in d.status.reason)
        y_at[k] = meas.y.copy()
        meas = plant.step(d.dy if d.dy is not None else np.zeros(plant.n_act))
    assert all(codes[k] == StepCode.HELD_OPERATOR for k in range(10))
    assert all(codes[k] == StepCode.HELD_OPERATOR for k in range(60, 80))
    assert codes[20] != StepCode.HELD_OPERATOR and codes[100] != StepCode.HELD_OPERATOR
    np.testing.assert_array_equal(y_at[9], y_at[0])          # nothing moved
    np.testing.assert_array_equal(y_at[79], y_at[61])
    assert np.any(y_at[100] != y_at[80])                       # and it goes on


def test_enabled_at_start_by_default_the_loop_unchanged():
    log = run_closed_loop(params.validate({'jacobian_init': 'surrogate', 'path': 'circle',
                                           'max_steps': 50}))
    assert StepCode.HELD_OPERATOR not in {int(c) for c in log.qp_code}
