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
Realtime: a late command goes to the target it meant (issue #22, item 15).

Applied on top of a move its controller did not see, it stacked two increments where the tension
rows of its quadratic program allowed one.
"""
from __future__ import annotations

from continuum_control.core.actuation import TargetCommands
import numpy as np


def _targets(*ys):
    t = TargetCommands(keep=4)
    for k, y in enumerate(ys):
        t.measured(k, np.array(y, dtype=float))
    return t


def test_on_time_the_increment_is_the_command_bit_for_bit():
    t = _targets([0.1, 0.2], [0.2, 0.2])
    dy = np.array([1e-4 / 3, -2e-4 / 7])
    a = t.increment(1, dy, np.array([0.2, 0.2]))
    assert np.array_equal(a.dy, dy) and not a.late and t.late == 0


def test_two_late_commands_never_stack():
    """
    Check that two late commands never stack.

    Measurement 0 at y0; command 0 (d1) comes after tick 1 published measurement 1 (nothing
    applied: y1 = y0); command 1 (d2), planned from y1, comes after tick 2 applied d1. Applied as
    targets, the actuators end at y1 + d2, where command 1 planned: not at y1 + d1 + d2.
    """
    y0 = np.array([0.0, 0.0, 0.0])
    d1, d2 = np.array([1e-3, -1e-3, 0.0]), np.array([1e-3, 0.0, -1e-3])
    t = TargetCommands()
    t.measured(0, y0)
    t.measured(1, y0)                           # tick 1: nothing came
    a1 = t.increment(0, d1, y0)                 # tick 2: command 0, late
    y2 = y0 + a1.dy
    t.measured(2, y2)
    a2 = t.increment(1, d2, y2)                 # tick 3: command 1, late
    y3 = y2 + a2.dy
    assert a1.late and a2.late and t.late == 2
    np.testing.assert_allclose(y2, y0 + d1, atol=1e-18)
    np.testing.assert_allclose(y3, y0 + d2, atol=1e-18)


def test_a_command_for_a_step_not_kept_is_dropped():
    t = _targets([0.0], [0.0], [0.0], [0.0], [0.0])   # keep 4: step 0 forgotten
    a = t.increment(0, np.array([1e-4]), np.array([0.0]))
    assert a.dy is None and 'older than the last 4' in a.why and t.dropped == 1
    a = t.increment(9, np.array([1e-4]), np.array([0.0]))
    assert a.dy is None and 'not measured yet' in a.why
