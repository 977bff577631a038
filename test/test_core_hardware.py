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
The hardware plant (issue #23).

A robot behind its standard interfaces, sampled on the plant node's ticks. Frames, joint names,
units, stale sensors and absolute commands.
"""
from __future__ import annotations

import math

from continuum_control.core import params
from continuum_control.core.hardware import (
    HardwareError,
    HardwarePlant,
    quat_matrix,
    TrackerTransform,
)
from continuum_control.core.plants import make_plant, PlantFailure
import numpy as np
import pytest


def _cfg(**kw):
    return params.validate(dict({'plant': 'hardware', 'timing': 'realtime'}, **kw))


def _plant(cfg=None, now=None):
    sent = []
    clock = now or [100.0]
    hw = HardwarePlant(cfg or _cfg(), sent.append, lambda: clock[0])
    return hw, sent, clock


def test_a_rotated_shifted_tracker_with_a_tip_offset():
    # the tracker frame turned 90 deg about z and 1 m away; the tip 10 mm along the
    # tracked body's x, the body turned 90 deg about y
    qz = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    cfg = _cfg(tracker_rotation=qz, tracker_translation=(1.0, 0.0, 0.0),
               tip_offset=(0.01, 0.0, 0.0))
    tf = TrackerTransform.from_cfg(cfg)
    qy = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))
    x = tf.tip((0.1, 0.2, 0.3), qy)
    body = np.array([0.1, 0.2, 0.3]) + np.array([0.0, 0.0, -0.01])   # R_y(90) (0.01,0,0)
    np.testing.assert_allclose(x, quat_matrix(qz) @ body + [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(tf.tip(tf.inverse(x, qy), qy), x, atol=1e-12)
    with pytest.raises(params.ConfigError, match='not a rotation'):
        _cfg(tracker_rotation=(0.0, 0.0, 0.0, 0.0))


def test_joints_by_name_in_any_order_with_units_and_the_planar_tip():
    cfg = _cfg(hw_joint_names='stage, left ,right', hw_position_scale=0.01,
               hw_effort_scale=2.0)
    hw, sent, clock = _plant(cfg)
    hw.joints(100.0, ['right', 'gripper', 'stage', 'left'], [3.0, 9.0, 1.0, 2.0],
              [0.6, 0.0, 0.2, 0.4])
    hw.tracker(100.0, (0.01, 0.5, 0.2), (0.0, 0.0, 0.0, 1.0))
    m = hw.reset()
    np.testing.assert_allclose(m.y, [0.01, 0.02, 0.03])
    np.testing.assert_allclose(m.tau, [0.4, 0.8, 1.2])
    np.testing.assert_allclose(m.x, [0.01, 0.2])                     # planar: (x, z)
    assert hw.stale == ''
    with pytest.raises(HardwareError, match='lacks left'):
        hw.joints(100.0, ['stage', 'right'], [0.0, 0.0], [0.0, 0.0])


def test_commands_are_absolute_positions_from_where_the_robot_started():
    hw, sent, clock = _plant(_cfg(hw_position_scale=0.5))
    hw.joints(100.0, list(hw.joint_names), [0.2, 0.4, 0.6], [1.0, 1.0, 1.0])
    hw.tracker(100.0, (0.0, 0.0, 0.2), (0, 0, 0, 1))
    m0 = hw.reset()
    np.testing.assert_allclose(m0.y, [0.1, 0.2, 0.3])
    m = hw.step(np.zeros(3))
    np.testing.assert_allclose(sent[-1], [0.2, 0.4, 0.6])   # hold where it is
    assert m.k == 1
    # the servo has not moved yet: the next target still adds to the commanded one
    m = hw.step(np.array([0.001, 0.0, -0.002]))
    m = hw.step(np.array([0.001, 0.0, 0.0]))
    np.testing.assert_allclose(sent[-1], (np.array([0.1, 0.2, 0.3]) +
                                          [0.002, 0.0, -0.002]) / 0.5)
    np.testing.assert_allclose(m.y, [0.102, 0.2, 0.298])     # commanded, as sent
    np.testing.assert_allclose(m.dy_applied, [0.001, 0.0, 0.0])
    np.testing.assert_allclose(hw.measured_y, [0.1, 0.2, 0.3])


def test_a_stale_or_missing_sensor_is_named():
    hw, sent, clock = _plant(_cfg(max_age=0.05))
    hw.joints(100.0, list(hw.joint_names), [0, 0, 0], [1.0, 1.0, 1.0])
    m = hw.reset()
    assert 'tracker never came' in hw.stale and np.isnan(m.x).all()
    hw.tracker(100.0, (0, 0, 0.2), (0, 0, 0, 1))
    clock[0] = 100.2
    hw.step(np.zeros(3))
    assert hw.stale.startswith('tracker 0.200 s old') and 'joint_states 0.200 s old' in hw.stale
    assert hw.ready() == {'tracker': True, 'joint_states': True, 'tensions': True}


def test_the_loop_cannot_run_a_real_robot_and_lockstep_is_refused():
    with pytest.raises(PlantFailure, match='only the plant node'):
        make_plant(_cfg())
    with pytest.raises(params.ConfigError, match='timing = realtime'):
        params.validate({'plant': 'hardware'})
