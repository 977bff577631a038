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
The end of a run: a finished controller says so once, and the lockstep plant stops re-publishing.

With exit_when_done the controller also ends its spin; the plant stops re-publishing once the
controller says DONE.
"""
from __future__ import annotations

import time

import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from continuum_control.core import params  # noqa: E402, I100
from continuum_control.core.status import StepCode  # noqa: E402
from continuum_control.nodes.controller_node import ControllerNode, EXIT_GRACE  # noqa: E402
from continuum_control.nodes.graph import InProcessGraph, overrides  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402


def _graph_with_controller(cfg, ctx, **extra):
    g = InProcessGraph(cfg, ctx, sections=(params.TRAJECTORY, params.ESTIMATOR, params.PLANT))
    ctrl = ControllerNode(context=ctx, parameter_overrides=overrides(params.CONTROLLER, cfg)
                          + [Parameter(k, value=v) for k, v in extra.items()])
    g.nodes[params.CONTROLLER] = ctrl
    g.executor.add_node(ctrl)
    return g, ctrl


def test_controller_with_exit_when_done_ends_its_spin_after_done_and_logs_once(
        ros_context, capfd):
    cfg = params.validate({'jacobian_init': 'surrogate', 'path': 'square', 'max_steps': 40,
                           'timing': 'realtime'})
    g, ctrl = _graph_with_controller(cfg, ros_context, exit_when_done=True)
    try:
        deadline = time.monotonic() + 60.0
        while ros_context.ok() and time.monotonic() < deadline:
            g.executor.spin_once(timeout_sec=0.01)
        assert not ros_context.ok(), 'the controller did not end the spin'
        assert ctrl.end.requested and ctrl.session.finished
        assert g.monitor.done
        # realtime: the plant kept ticking for EXIT_GRACE, so several DONE statuses ...
        assert sum(1 for s in g.monitor.status_log if s.code == StepCode.DONE) > 1
    finally:
        g.close()
    err = capfd.readouterr().err
    # ... but one log line
    assert err.count('[controller]: done at step') == 1, err
    assert 'exiting (exit_when_done)' in err


def test_controller_without_exit_when_done_keeps_running(ros_context):
    cfg = params.validate({'jacobian_init': 'surrogate', 'path': 'square', 'max_steps': 30})
    g, ctrl = _graph_with_controller(cfg, ros_context)
    try:
        assert g.run(60)
        assert not g.spin_until(lambda: not ros_context.ok(), EXIT_GRACE + 0.5)
        assert not ctrl.end.requested
    finally:
        g.close()


def test_lockstep_plant_stops_republishing_after_done(ros_context, capfd):
    cfg = params.validate({'jacobian_init': 'surrogate', 'path': 'square', 'max_steps': 30,
                           'measurement_timeout': 0.1})
    with InProcessGraph(cfg, ros_context) as g:
        assert g.run(60)
        plant = g.nodes[params.PLANT]
        assert g.spin_until(lambda: plant.run_done, 5.0)
        last = plant.k   # the step the run ended on (never re-published)
        n_tips = g.monitor.tip_count
        before = plant.republished
        g.spin_until(lambda: False, 10 * cfg['measurement_timeout'])   # 1 s of silence
        assert plant.republished == before
        assert g.monitor.tip_count == n_tips
    err = capfd.readouterr().err
    assert err.count('the controller says the path is done') == 1, err
    # (a step before it may have been re-published: a busy machine delays a command)
    assert f'no command for step {last} ' not in err
