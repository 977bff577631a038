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
The controller's decisions without ROS (``core/session.py``).

What the node graph's safety, lock-out and end tests check of the controller, one step at a time,
in milliseconds. The node's own part (parsing, gating, the join, publishing, timers, the exit)
stays tested through rclpy (test_nodes_safety.py, test_nodes_lockout.py, test_nodes_end.py).
"""
from __future__ import annotations

from continuum_control.core import gates, params
from continuum_control.core.loop import reference_at, run_closed_loop
from continuum_control.core.paths import path_for
from continuum_control.core.plants import make_plant
from continuum_control.core.probe import probe_step_count, surrogate_jacobian
from continuum_control.core.session import (
    ControllerSession,
    Decision,
    ESTIMATE,
    Estimate,
    Inputs,
    JOIN_WAIT,
    Joints,
    REPORT_WAIT,
)
from continuum_control.core.status import controller_health, Health, StepCode, StepStatus
import numpy as np
import pytest

RATE = 100.0


def _session(**over):
    cfg = params.validate(over)
    return cfg, ControllerSession(cfg)


def _home(cfg):
    return np.zeros(cfg.m), Joints(cfg.y0, cfg.arr('tau0'), np.zeros(cfg.n_act))


def _step(s, cfg, k, *, ref=True, est=True, J=None, K=None, x=None, joints=None, **kw):
    """
    Step k at home: the reference of the path (``ref``).

    The estimate (J, K: the surrogate's unless given; ``est`` False: none).
    """
    x0, jm0 = _home(cfg)
    if J is None:
        J, K = surrogate_jacobian(cfg)
    start = s.track_start if s.track_start is not None else probe_step_count(cfg)
    x_d = reference_at(path_for(cfg), start, k) if ref else None
    return s.decide(Inputs(k, x0 if x is None else x, jm0 if joints is None else joints,
                           x_d, Estimate(J, K) if est else None, **kw))


def _answered(d: Decision) -> StepStatus:
    assert not d.waiting
    return d.status


# --------------------------------------------------------------------------------------
# holds on bad input, the lock-out
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize('topic', ['tip', 'joint_states', 'reference', ESTIMATE])
def test_each_bad_input_holds_the_step_then_it_recovers(topic):
    cfg, s = _session(jacobian_init='surrogate', path='circle')
    st = _answered(_step(s, cfg, 0, bad={topic: 'non-finite value'}))
    assert st.code == StepCode.HELD_BAD_INPUT and topic in st.reason
    assert st.phase == 'track' and st.track_start == 0
    s2 = ControllerSession(cfg)
    d = _step(s2, cfg, 0, bad={topic: 'x'})
    assert np.array_equal(d.dy, np.zeros(3)) and d.resend
    J, K = surrogate_jacobian(cfg)
    st = _answered(d := _step(s, cfg, 1))
    assert st.code == StepCode.SOLVED and np.linalg.norm(d.dy) > 1e-5
    assert np.array_equal(st.J, J) and st.x_used is not None


def test_refused_measurements_for_the_lockout_limit_fault_the_run_for_good():
    cfg, s = _session(jacobian_init='surrogate', path='circle', measurement_timeout=0.05)
    limit = gates.lockout_steps(cfg)
    assert limit == 5
    why = {'joint_states': 'implausible tension_range: tension 1 = -1.9 N'}
    for k in range(3):                        # a streak broken by a usable measurement
        _step(s, cfg, k, bad=why)
    assert _answered(_step(s, cfg, 3)).code == StepCode.SOLVED
    codes = [_answered(_step(s, cfg, k, bad=why)) for k in range(4, 4 + limit)]
    assert [c.code for c in codes[:-1]] == [StepCode.HELD_BAD_INPUT] * (limit - 1)
    fault = codes[-1]
    d = s.decide(Inputs(4 + limit, None, None, bad=why))      # as the node would ask
    assert fault.code == StepCode.FAULT_REFUSED and fault.phase == 'hold'
    assert fault.step == 4 + limit - 1
    assert 'tension_range: tension 1 =' in fault.reason and f'limit {limit}' in fault.reason
    # nothing commanded from the fault on, every later step says so, the run failed once
    assert d.dy is None and d.status.code == StepCode.FAULT_REFUSED and not d.resend
    assert d.end is None
    s2 = ControllerSession(cfg)
    ends = [_step(s2, cfg, k, bad=why) for k in range(limit + 3)]
    assert [e.end for e in ends if e.end] == [ends[limit - 1].end]
    assert ends[limit - 1].end.failed and ends[limit - 1].dy is None
    assert ends[limit - 1].log == [('error', f'step {limit - 1}: {ends[limit - 1].end.reason}')]
    later = [_step(s2, cfg, limit + 5)]       # a good measurement does not revive it
    assert later[0].status.code == StepCode.FAULT_REFUSED and later[0].dy is None


# --------------------------------------------------------------------------------------
# the end of the run
# --------------------------------------------------------------------------------------

def test_past_the_last_tracking_step_done_once_and_no_command():
    cfg, s = _session(jacobian_init='surrogate', path='square', max_steps=5)
    ds = [_step(s, cfg, k) for k in range(8)]
    assert [d.status.code for d in ds[:5]] == [StepCode.SOLVED] * 5
    assert all(d.status.code == StepCode.DONE and d.status.phase == 'done' and d.dy is None
               and not d.resend for d in ds[5:])
    assert [d.end for d in ds if d.end] == [ds[5].end] and not ds[5].end.failed
    assert s.finished and s.N == 5


# --------------------------------------------------------------------------------------
# probe
# --------------------------------------------------------------------------------------

def _probe_run(cfg, s, until=None):
    plant = make_plant(cfg)
    meas = plant.reset()
    k, out = 0, []
    while k < (until or 10_000):
        d = s.decide(Inputs(k, meas.x, Joints(meas.y, meas.tau)))
        out.append(d)
        if d.status.J0 is not None or d.end is not None:
            break
        meas = plant.step(d.dy)
        k += 1
    return out


def test_the_probe_announces_j0_its_report_and_the_tracking_start():
    cfg, s = _session(path='circle')
    assert s.track_start is None and s.N is None
    ds = _probe_run(cfg, s)
    last = ds[-1].status
    assert all(d.status.code == StepCode.PROBING and d.status.phase == 'probe' for d in ds)
    assert all(d.status.J0 is None for d in ds[:-1])
    assert last.J0 is not None and last.K0 is not None and last.delay == 0
    assert last.sigma_x is not None and last.deadband is not None
    assert s.track_start == last.step + 1 == last.track_start
    assert np.array_equal(s.J, last.J0) and s.J_step == last.step
    assert ds[-1].log[0][0] == 'info' and 'probe complete at step' in ds[-1].log[0][1]
    # the next step tracks (it waits for its reference and estimate first)
    assert _step(s, cfg, last.step + 1, ref=False, est=False).waiting


def test_a_probed_j0_outside_the_gates_fails_the_probe():
    cfg, s = _session(path='circle', jacobian_gain_max=1.0)
    d = _probe_run(cfg, s)[-1]
    assert d.status.code == StepCode.PROBE_FAILED and 'implausible model' in d.status.reason
    assert d.end.failed and d.dy is not None          # the probe's last move still goes
    assert s.rejections.last.startswith('probe: ') and s.rejections.counts
    # and the in-process loop, deciding through the same session, ends the run so
    log = run_closed_loop(cfg)
    assert log.reason == d.status.reason and log.qp_code[-1] == StepCode.PROBE_FAILED


def test_a_tension_out_of_bounds_fails_the_probe_then_nothing_is_commanded():
    cfg, s = _session(path='circle')
    x0, jm = _home(cfg)
    assert _answered(s.decide(Inputs(0, x0, jm))).code == StepCode.PROBING
    slack = Joints(cfg.y0, np.r_[cfg.arr('tau0')[0], 0.01, 1.0], np.zeros(3))
    d = s.decide(Inputs(1, x0, slack))
    assert d.status.code == StepCode.PROBE_FAILED and d.status.phase == 'probe'
    assert d.dy is not None and d.end.failed and 'probe stopped' in d.end.reason
    after = s.decide(Inputs(2, x0, jm))
    assert after.status.code == StepCode.PROBE_FAILED and after.status.phase == 'hold'
    assert after.dy is None and after.end is None


# --------------------------------------------------------------------------------------
# tracking: waits, timeouts, the estimate
# --------------------------------------------------------------------------------------

def test_lockstep_waits_for_the_estimate_however_long_and_says_so_once():
    """Issue 22 item 14: no wall-clock timeout changes what a lockstep run computes."""
    cfg, s = _session(jacobian_init='surrogate', path='circle', measurement_timeout=0.25,
                      jacobian_max_age=0.3)
    assert _answered(_step(s, cfg, 0, now=10.0)).jacobian_age_steps == 0
    assert _step(s, cfg, 1, est=False, waited=0.1).waiting
    d = _step(s, cfg, 1, est=False, waited=0.25, now=10.26)
    assert d.waiting and d.remind and d.log[0][0] == 'warning'
    assert 'no estimator status for step 1 within 0.25 s: lockstep waits' in d.log[0][1]
    d = _step(s, cfg, 1, est=False, waited=60.0, now=70.0)   # a minute later: still
    assert d.waiting and d.remind and d.log == []               # said once
    est, refused, log = s.gate_estimate(1, Estimate(*surrogate_jacobian(cfg)))
    assert refused is None and log == []         # it was waited for, never given up
    assert _answered(_step(s, cfg, 1, now=70.1)).jacobian_age_steps == 0


def test_realtime_does_not_wait_for_the_estimate():
    cfg, s = _session(jacobian_init='surrogate', path='circle', measurement_timeout=0.25,
                      timing='realtime')
    assert _answered(_step(s, cfg, 0, now=10.0)).jacobian_age_steps == 0
    st = _answered(_step(s, cfg, 1, est=False, now=10.01))
    assert st.code == StepCode.SOLVED and st.jacobian_age_steps == 1


def test_no_reference_within_the_timeout_holds_stale_in_realtime_and_waits_in_lockstep():
    cfg, s = _session(jacobian_init='surrogate', path='circle', measurement_timeout=0.25,
                      timing='realtime')
    assert _step(s, cfg, 0, ref=False).waiting
    st = _answered(d := _step(s, cfg, 0, ref=False, waited=0.3))
    assert st.code == StepCode.HELD_STALE and 'no reference for step 0' in st.reason
    assert np.array_equal(d.dy, np.zeros(3)) and st.phase == 'track'
    cfg, s = _session(jacobian_init='surrogate', path='circle', measurement_timeout=0.25)
    _answered(_step(s, cfg, 0))
    d = _step(s, cfg, 1, ref=False, waited=0.3)
    assert d.waiting and d.remind and \
        'no reference for step 1 within 0.25 s: lockstep waits' in d.log[0][1]
    assert _step(s, cfg, 1, ref=False, waited=30.0).waiting
    assert _answered(_step(s, cfg, 1, waited=30.1)).code == StepCode.SOLVED


def test_an_implausible_estimate_is_used_without_its_j_and_k():
    cfg, s = _session(jacobian_init='surrogate', estimate_stiffness=True)
    J, K = surrogate_jacobian(cfg)
    est = Estimate(J, K, track_start=0, delay=0)
    got, refused, log = s.gate_estimate(0, est)
    assert got is est and refused is None and not log
    for bad in (Estimate(J * 100.0, K), Estimate(J, -K)):
        got, refused, _ = s.gate_estimate(0, bad)
        assert got.J is None and got.K is None and isinstance(refused, gates.Implausible)
    st = _answered(s.decide(Inputs(0, *_home(cfg), reference_at(path_for(cfg), 0, 0), got)))
    assert st.code == StepCode.SOLVED and np.array_equal(st.J, J)   # the last good J


def test_realtime_takes_the_newest_estimate_as_it_comes():
    cfg, s = _session(jacobian_init='surrogate', timing='realtime')
    J, K = surrogate_jacobian(cfg)
    s.take_estimate(5, Estimate(2 * J, K), now=1.0)
    s.take_estimate(4, Estimate(3 * J, K), now=1.1)     # older than the one in use
    assert np.array_equal(s.J, 2 * J) and s.J_step == 5
    st = _answered(_step(s, cfg, 6, est=False, now=1.2))   # never waits for one
    assert np.array_equal(st.J, 2 * J) and st.jacobian_age_steps == 1


def test_late_cycles_count_answers_the_plant_did_not_apply_and_skipped_steps():
    cfg, s = _session(jacobian_init='surrogate', path='circle')
    d0 = _step(s, cfg, 0)
    x0, jm = _home(cfg)
    applied = Joints(jm.y, jm.tau, d0.dy * RATE)
    d1 = _step(s, cfg, 1, joints=applied)
    assert d1.status.late_cycles == 0
    d2 = _step(s, cfg, 2, joints=applied)
    assert d2.status.late_cycles == 1                 # not step 1's answer
    s.skipped()                                       # realtime: a step never answered
    assert _step(s, cfg, 3, joints=Joints(jm.y, jm.tau, d2.dy * RATE)).status.late_cycles == 2


@pytest.mark.parametrize('timing', ['lockstep', 'realtime'])
def test_stale_measurements_hold_with_the_step_waited_for(timing):
    """
    Realtime holds (the increment in flight forgotten).

    Lockstep only says so: the step still comes and is answered as on a fast machine (issue 22 item
    14).
    """
    cfg, s = _session(jacobian_init='surrogate', measurement_timeout=0.25, timing=timing)
    dy0 = _step(s, cfg, 0).dy
    st = s.stale(1, 0.31, now=5.0)
    assert st.code == StepCode.HELD_STALE and st.phase == 'hold' and st.step == 1
    assert st.reason.startswith('no measurement for 0.31 s (> measurement_timeout 0.25 s) '
                                'after step 0')
    kept = dy0 if timing == 'lockstep' else np.zeros(3)
    assert st.track_start == 0 and np.array_equal(s.core.dy_prev, kept)
    assert np.any(dy0 != 0)


def test_live_parameter_changes_reach_the_core_and_the_timeouts():
    cfg, s = _session(jacobian_init='surrogate')
    s.configure(params.validate({'jacobian_init': 'surrogate', 'tau_max': 2.5, 'lambda_t': 0.05,
                                 'measurement_timeout': 0.8}))
    assert s.core.bounds.tau_max == 2.5 and s.core.weights.l_t == 0.05
    assert s.timeout == 0.8 and s.streak.limit == 80


# --------------------------------------------------------------------------------------
# joining a run in progress (a restarted controller)
# --------------------------------------------------------------------------------------

def test_joined_mid_run_it_takes_start_delay_noise_and_band_from_the_estimator():
    cfg, s = _session(path='square', backlash=1e-4)
    P = probe_step_count(cfg)
    k = P + 40
    est = Estimate(*surrogate_jacobian(cfg), track_start=P + 3, delay=2)
    s.gate_estimate(k, est)
    assert s.wants_report
    x0, jm = _home(cfg)
    x_d = reference_at(path_for(cfg), P + 3, k)
    assert s.decide(Inputs(k, x0, jm, x_d, est, waited=0.1)).waiting   # report awaited
    band, sigma_tau = np.array([0.0, 1e-4, 1e-4]), np.array([0.0, 0.01, 0.01])
    d = s.decide(Inputs(k, x0, jm, x_d, est, waited=0.2, report=(sigma_tau, band)))
    assert s.track_start == P + 3 and s.core.delay == 2 and s.N == P + 3 + s.n_track
    assert np.array_equal(s.core.deadband, band)
    assert np.array_equal(s.core.sigma_tau, sigma_tau)
    assert d.status.code in (StepCode.SOLVED, StepCode.RECOVERING)
    assert d.status.track_start == P + 3 and 'dead band [' in d.log[0][1]
    # no report within REPORT_WAIT: it goes on without
    s2 = ControllerSession(cfg)
    s2.gate_estimate(k, est)
    d = s2.decide(Inputs(k, x0, jm, x_d, est, waited=REPORT_WAIT))
    assert "without the probe's noise and dead band" in d.log[0][1]


def test_joined_on_a_reference_it_tracks_with_the_latched_model():
    cfg, s = _session(path='circle', estimate_stiffness=True, measurement_timeout=0.2)
    J = np.array([[0.01, -19.0, 21.0], [1.0, -12.0, -13.0]])
    K = np.diag([80.0, 420.0, 380.0])
    s.take_latched(jacobian=J, now=3.0)
    s.take_latched(stiffness=K, now=3.0)
    P = probe_step_count(cfg)
    k = P + 5
    x0, jm = _home(cfg)
    x_d = reference_at(path_for(cfg), P, k)
    # joined, nothing commanded yet: past the timeout it goes on with the latched J
    w = d = s.decide(Inputs(k, x0, jm, x_d, None, now=3.1, waited=0.5))
    st = d.status
    assert st.code == StepCode.SOLVED and st.phase == 'track'
    assert np.array_equal(st.J, J) and np.array_equal(st.K, K)
    assert st.jacobian_age_steps == 0                # a latched J ages from here
    assert s.joined_tracking and s.track_start is None and s.N == P + s.n_track
    assert w.log[0][0] == 'warning' and 'a reference says it is a tracking step' in w.log[0][1]
    # the first estimator status tells the start: the run's end follows it
    s.gate_estimate(k + 1, Estimate(J, K, track_start=P + 2, delay=0))
    assert s.wants_report
    s.decide(Inputs(k + 1, x0, jm, reference_at(path_for(cfg), P, k + 1), None,
                    report=(None, None)))
    assert s.track_start == P + 2 and not s.joined_tracking and s.N == P + 2 + s.n_track


def test_joined_without_a_jacobian_it_holds():
    cfg, s = _session(path='circle')
    P = probe_step_count(cfg)
    x0, jm = _home(cfg)
    # lockstep waits for one (the latched J, the restarted estimator's), saying so
    d = s.decide(Inputs(P + 5, x0, jm, reference_at(path_for(cfg), P, P + 5), None,
                        waited=0.6))
    assert d.waiting and any('no Jacobian for step' in t for _, t in d.log)
    cfg, s = _session(path='circle', timing='realtime')   # realtime holds
    st = s.decide(Inputs(P + 5, x0, jm, reference_at(path_for(cfg), P, P + 5), None,
                         waited=0.6)).status
    assert st.code == StepCode.HELD_NO_JACOBIAN and st.jacobian_age_steps == -1


def test_joined_during_the_probe_it_says_it_cannot_resume():
    cfg, s = _session(path='circle', measurement_timeout=0.25)
    x0, jm = _home(cfg)
    assert s.decide(Inputs(20, x0, jm, waited=1.0)).waiting     # waits for a hint
    d = s.decide(Inputs(20, x0, jm, waited=JOIN_WAIT))
    assert d.status.code == StepCode.PROBE_FAILED and 'during the probe' in d.status.reason
    assert d.dy is None and d.end.failed and not d.resend
    # an estimator status without track_start says the same at once
    s2 = ControllerSession(cfg)
    d = s2.decide(Inputs(20, x0, jm, None, Estimate(None)))
    assert d.status.code == StepCode.PROBE_FAILED and d.log[0][0] == 'error'
    assert s2.decide(Inputs(21, x0, jm)).status.code == StepCode.PROBE_FAILED


def test_joining_past_step_0_restores_the_increment_applied_last():
    cfg, s = _session(jacobian_init='surrogate')
    x0, jm = _home(cfg)
    vel = np.array([1e-4, -2e-4, 3e-4]) * RATE
    assert s.decide(Inputs(7, x0, Joints(jm.y, jm.tau, vel), None, None)).waiting
    assert s.probe is None and s.started
    assert np.array_equal(s.core.dy_prev, vel / RATE)


def test_the_health_on_diagnostics_follows_the_last_status_and_its_age():
    """
    OK tracking, WARN held or recovering, ERROR after a fault.

    STALE when silent past the timeout (not after DONE), the status's reason as the message.
    """
    def st(code, reason='why'):
        return StepStatus(step=7, code=code, reason=reason, phase='track', dy=np.zeros(2))
    assert controller_health(None, 0.0, 1.0)[0] == Health.STALE
    level, text, values = controller_health(st(StepCode.SOLVED, 'tracking'), 0.1, 1.0, 3)
    assert (level, text) == (Health.OK, 'tracking')
    assert values == {'step': 7, 'code': 'SOLVED', 'phase': 'track', 'late cycles': 3}
    assert controller_health(st(StepCode.HELD_STALE), 0.1, 1.0)[0] == Health.WARN
    assert controller_health(st(StepCode.RECOVERING), 0.1, 1.0)[0] == Health.WARN
    assert controller_health(st(StepCode.FAULT_REFUSED), 0.1, 1.0)[0] == Health.ERROR
    assert controller_health(st(StepCode.PROBE_FAILED), 0.1, 1.0)[0] == Health.ERROR
    assert controller_health(st(StepCode.SOLVED), 2.0, 1.0)[:2] == (
        Health.STALE, 'no measurement for 2.0 s')
    assert controller_health(st(StepCode.DONE), 2.0, 1.0)[0] == Health.OK
