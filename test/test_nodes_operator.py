"""The controller's ~/enable, ~/hold, ~/resume services (std_srvs/Trigger, issue #23 item 4)
on a running graph: with require_enable nothing moves until enable; hold keeps the robot
where it is; a call in the wrong state is refused with the reason; the node stays alive."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from continuum_control.core import params  # noqa: E402
from continuum_control.core.status import StepCode  # noqa: E402


def test_enable_hold_resume_on_a_live_graph(ros_context):
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    from continuum_control.nodes.graph import InProcessGraph

    cfg = params.validate(dict(jacobian_init='surrogate', path='circle', max_steps=200,
                               require_enable=True))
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
        assert g.spin_until(lambda: m.last_step >= 20, 60.0)
        before = [s for s in m.status_log if s.step <= 20]
        assert before and all(s.code == StepCode.HELD_OPERATOR for s in before)
        assert 'not enabled yet' in before[-1].reason
        assert not any(np.any(m.cmds[k]) for k in m.cmds if k <= 20)   # nothing moved
        r = call('resume')
        assert not r.success and 'not enabled' in r.message
        r = call('enable')
        assert r.success, r.message
        assert not call('enable').success                               # already enabled
        at = m.last_step
        assert g.spin_until(lambda: m.last_step >= at + 30, 60.0)
        assert call('hold').success
        held_from = m.last_step + 1
        assert g.spin_until(lambda: m.last_step >= held_from + 20, 60.0)
        r = call('hold')
        assert not r.success and 'already held' in r.message
        held = [s for s in m.status_log if held_from + 2 <= s.step <= held_from + 18]
        assert held and all(s.code == StepCode.HELD_OPERATOR for s in held)
        assert all('held by the operator' in s.reason for s in held)
        assert call('resume').success
        assert g.run(120), 'the run did not end after the resume'
        g.executor.remove_node(client)
        client.destroy_node()
    moving = [s for s in m.status_log if s.code == StepCode.SOLVED]
    assert moving and min(s.step for s in moving) > 20
