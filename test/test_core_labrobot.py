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
core/labrobot.py: the simulated lab robot behind its standard interfaces.

And the whole hardware chain (HardwarePlant sampling it) in one process on a virtual clock (no
ROS).
"""
from __future__ import annotations

from continuum_control.core import params
from continuum_control.core.hardware import quat_matrix, Sample, value_at
from continuum_control.core.labrobot import LabRobot, LabRobotRates, OTHER_JOINT, SimulatedHardware
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.scoring import score_log
import numpy as np
import pytest

#: a tracker frame rotated 90 degrees about z and shifted, a tip offset from the body
TRACKER = {'tracker_rotation': (0.0, 0.0, float(np.sin(np.pi / 4)), float(np.cos(np.pi / 4))),
           'tracker_translation': (0.1, -0.2, 0.05), 'tip_offset': (0.0, 0.0, 0.01)}


def _cfg(**kw):
    return params.validate(dict(plant='hardware', timing='realtime', path='circle',
                                hw_joint_names='stage, left, right',
                                hw_position_scale=0.001, **TRACKER, **kw))


def test_joint_states_by_name_in_the_drivers_order_and_units():
    cfg = _cfg()
    robot = LabRobot(cfg)
    names, pos, eff = robot.tick()
    assert names == ['right', 'left', 'stage', OTHER_JOINT]
    y = np.asarray(cfg.y0)
    assert pos[:3] == pytest.approx(list((y / 0.001)[::-1]))   # mm as the joint unit
    assert eff[:3] == pytest.approx(list(robot.meas.tau[::-1]))


def test_the_servo_moves_at_most_its_speed_per_tick_toward_the_target():
    cfg = _cfg(rate=100.0)
    robot = LabRobot(cfg, rates=LabRobotRates(joint_rate=200.0))
    y0 = np.asarray(cfg.y0, dtype=float)
    step = cfg.arr('actuator_step_max') * 100.0 / 200.0
    target = y0 + np.array([0.01, -0.003, 0.003])
    assert robot.command(target / 0.001) is None
    robot.tick()
    assert robot.plant.y - y0 == pytest.approx(np.clip(target - y0, -step, step))
    for _ in range(10):
        robot.tick()
    assert robot.plant.y == pytest.approx(target)
    assert 'needs 3 finite' in robot.command([1.0, np.nan, 2.0])
    assert robot.commands == 1


def test_the_pose_through_the_tracker_transform_is_the_plants_tip_again():
    cfg = _cfg()
    sim = SimulatedHardware(cfg)
    m = sim.reset()
    x3 = np.array([m.x_true[0], 0.0, m.x_true[1]])
    assert m.x == pytest.approx(m.x_true, abs=1e-12)
    body = sim.robot.pose()
    R = quat_matrix(TRACKER['tracker_rotation'])
    assert R @ (body + np.array(TRACKER['tip_offset'])) + \
        np.array(TRACKER['tracker_translation']) == pytest.approx(x3, abs=1e-12)


def test_the_tracker_is_late_and_an_occluded_one_goes_stale_by_name():
    cfg = _cfg(rate=100.0, max_age=0.05)
    rates = LabRobotRates(joint_rate=200.0, tracker_rate=100.0, latency=0.02, jitter=0.0)
    sim = SimulatedHardware(cfg, rates=rates)
    sim.reset()
    x0 = sim.step(np.array([0.0, -0.001, 0.001])).x
    xs = [sim.step(np.zeros(3)).x for _ in range(4)]
    # the servo moves within the next control tick; the tracker says so 20 ms (2 ticks)
    # later: the tip moves in the measurement 3 ticks after the command
    changed = [abs(x[0] - x0[0]) > 1e-3 for x in xs]
    assert changed == [False, False, True, True]
    assert not sim.stale
    sim.robot.occluded = True
    for _ in range(10):
        sim.step(np.zeros(3))
    assert sim.stale.startswith('tracker ') and sim.hw.tracker_only


def test_the_hardware_chain_tracks_the_circle_on_the_surrogate():
    """
    Servo, joint states at 200 Hz, a 120 Hz tracker 5 +- 1 ms late in a rotated.

    Shifted frame, the controller at 100 Hz: the probe measures the chain's delay and the run
    tracks (0.008 mm measured; the bound leaves room for a changed numeric path).
    """
    cfg = _cfg(rate=100.0)
    log = run_closed_loop(cfg, plant=SimulatedHardware(cfg, 'surrogate', LabRobotRates()))
    s = score_log(log, 100.0)
    assert not s.failed, s.fail_reasons
    assert log.meta['delay'] >= 1
    assert s.deviation.mean < 0.05 and s.tension_violations == 0


def test_value_at_interpolates_between_the_samples_around_and_holds_outside():
    samples = [Sample(1.0, np.array([0.0, 10.0])), Sample(2.0, np.array([1.0, 20.0])),
               Sample(4.0, np.array([3.0, 0.0]))]
    assert value_at(samples, 1.5) == pytest.approx([0.5, 15.0])
    assert value_at(samples, 3.0) == pytest.approx([2.0, 10.0])
    assert value_at(samples, 2.0) == pytest.approx([1.0, 20.0])
    assert value_at(samples, 0.0) == pytest.approx([0.0, 10.0])
    assert value_at(samples, 9.0) == pytest.approx([3.0, 0.0])


def test_a_sample_age_measures_the_tip_and_the_tensions_of_one_instant():
    """
    Stiff tendons (mechanics, K about 15 800 N/m) behind a tracker 10 ms late.

    The newest tip is two control periods old, the newest tensions one; with hw_sample_age both are
    of the instant 20 ms back, one constant delay, and the run tracks as the plant with a pure
    delay of 3 steps does (0.177 mm measured; newest samples: 23 mm, held 211 steps,
    bench_hardware.py).
    """
    rates = LabRobotRates(joint_rate=200.0, tracker_rate=200.0, latency=0.01, jitter=0.0)
    cfg = _cfg(rate=100.0, estimate_stiffness=True, hw_sample_age=0.02)
    sim = SimulatedHardware(cfg, 'mechanics', rates)
    log = run_closed_loop(cfg, plant=sim)
    s = score_log(log, 100.0)
    assert not s.failed, s.fail_reasons
    assert log.meta['delay'] == 3
    assert s.deviation.mean < 0.5 and s.tension_violations == 0 and s.held_steps == 0
