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
A gate that refuses every measurement must not lock the loop out for ever.

Here it refuses them because the plant itself is out of range (issue #10 notes): the
surrogate, whose measurements lag 10 steps behind (``delay_steps``) while the controller
assumes none, overshoots and drives tendon 1 to about -1.9 N, below ``tension_sensor_min``.
Before, the controller answered HELD_BAD_INPUT for every later step, past the end of the
path, the plant held where it was and no node ever ended the run. Now,
``measurement_timeout x rate`` steps of refused measurements later, the controller reports
FAULT_REFUSED (naming the gate and the value), commands nothing more, and says so on
``controller/phase``.
"""
from __future__ import annotations

import re

import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from continuum_control.core import gates, params  # noqa: E402, I100
from continuum_control.core.status import StepCode  # noqa: E402
from continuum_control.nodes.graph import InProcessGraph  # noqa: E402

LOCKED = {'jacobian_init': 'surrogate', 'path': 'circle', 'max_steps': 600, 'delay_steps': 10}


def _faulted(m):
    return any(s.code == StepCode.FAULT_REFUSED for s in m.phase_log)


def _done(m):
    return any(s.code == StepCode.DONE for s in m.phase_log)


@pytest.mark.parametrize('timing', ['lockstep', 'realtime'])
def test_a_plant_out_of_the_gates_range_ends_the_run_with_a_fault(ros_context, timing):
    cfg = params.validate(dict(LOCKED, timing=timing))
    limit = gates.lockout_steps(cfg)
    with InProcessGraph(cfg, context=ros_context) as g:
        m = g.monitor
        # realtime on a loaded machine: late cycles change the motion, and the surrogate may
        # not be driven out of the sensor range at all; the run must then end (DONE), which is
        # what matters: never locked out for ever. Lockstep always goes out of range.
        assert g.spin_until(lambda: _faulted(m) or (timing == 'realtime' and _done(m)),
                            180.0), 'neither FAULT_REFUSED nor the end of the path: locked out'
        if not _faulted(m):
            return   # realtime, not driven out of range this time: the run ended
        fault = next(s for s in m.phase_log if s.code == StepCode.FAULT_REFUSED)
        # a little longer: nothing more is commanded, no step is solved any more
        g.spin_until(lambda: False, 0.5)
        held = [s for s in m.status_log if s.code == StepCode.HELD_BAD_INPUT]
    assert fault.phase == 'hold'
    # lockstep: tendon 1 every time; realtime (late cycles under load) may drive another one
    # out first
    tendon = '1' if timing == 'lockstep' else r'\d+'
    assert re.search(rf'tension_range: tension {tendon} =', fault.reason), fault.reason
    assert 'sensor range [-0.5' in fault.reason
    assert f'limit {limit}' in fault.reason
    # the refusals before it: consecutive, from the first one, spanning `limit` steps
    first = min(s.step for s in held)
    assert fault.step == first + limit - 1 if timing == 'lockstep' else \
        fault.step >= first + limit - 1
    assert all('tension_range' in s.reason for s in held)
    assert max(m.cmds) < fault.step            # no command for the fault step or later
    later = [s for s in m.status_log if s.step > fault.step]
    assert all(s.code == StepCode.FAULT_REFUSED for s in later)
    if timing == 'lockstep':                    # the same step every time
        assert fault.step == 213 and not later
