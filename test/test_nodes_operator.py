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
The controller's ~/enable, ~/hold, ~/resume services (std_srvs/Trigger, issue #23 item 4).

Tested on a running graph: with require_enable nothing moves until enable; hold keeps the robot
where it is; a call in the wrong state is refused with the reason; the node stays alive.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from continuum_control.core import params  # noqa: E402, I100
from continuum_control.core.status import StepCode  # noqa: E402


def test_enable_hold_resume_on_a_live_graph(ros_context):
    from continuum_control.nodes.graph import InProcessGraph
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    cfg = params.validate({'jacobian_init': 'surrogate', 'path': 'circle', 'max_steps': 200,
                           'require_enable': True})
    with InProcessGraph(cfg, ros_context) as g:
        client = Node('operator', context=ros_context)
        g.executor.add_node(client)
        calls = {n: client.create_client(Trigger, f'/controller/{n}')
                 for n in ('enable', 'hold', 'resume')}

        def call(name):
            assert g.spin_until(lambda: calls[name].service_is_ready(), 30.0)
            fut = calls[name].call_async(Trigger.Request())
            assert g.spin_until(fut.done, 30.0)
            return fut.result()

        m = g.monitor
        # lockstep: not enabled, the run pauses at step 0 (no command: the plant waits),
        # the run state saying why about once a second
        assert g.spin_until(lambda: any(s.code == StepCode.HELD_OPERATOR
                                        for s in m.phase_log), 60.0)
        g.spin_until(lambda: False, 1.5)
        assert m.last_step <= 0 and not m.cmds
        said = [s for s in m.phase_log if s.code == StepCode.HELD_OPERATOR]
        assert said and 'not enabled yet' in said[-1].reason and said[-1].step == 0
        r = call('resume')
        assert not r.success and 'not enabled' in r.message
        r = call('enable')
        assert r.success, r.message
        assert not call('enable').success                               # already enabled
        assert g.spin_until(lambda: m.last_step >= 60, 60.0)
        assert call('hold').success
        g.spin_until(lambda: False, 0.3)
        at = m.last_step
        g.spin_until(lambda: False, 1.5)
        assert m.last_step <= at + 1                                     # paused
        r = call('hold')
        assert not r.success and 'already held' in r.message
        assert any(s.code == StepCode.HELD_OPERATOR and 'held by the operator' in s.reason
                   for s in m.phase_log)
        assert call('resume').success
        assert g.run(120), 'the run did not end after the resume'
        g.executor.remove_node(client)
        client.destroy_node()
    # the same run as one never held: lockstep pauses change nothing of its numbers
    from continuum_control.core.loop import run_closed_loop

    log = run_closed_loop(params.validate({'jacobian_init': 'surrogate', 'path': 'circle',
                                           'max_steps': 200}))
    x, _ = m.series(len(log))
    assert float(np.nanmax(np.abs(x - log.x))) <= 1e-9
