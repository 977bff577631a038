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

"""nodes/protocol: messages <-> arrays and the exact status encoding (no graph needed)."""
from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip('rclpy')

from continuum_control.core.status import EstimatorCode, StepCode  # noqa: E402, I100
from continuum_control.nodes import protocol as P  # noqa: E402
from continuum_control.nodes.common import BadInput, stamp_from_step  # noqa: E402

STAMP = stamp_from_step(7, 100.0)


def test_float_encoding_round_trips_bit_exactly():
    rng = np.random.default_rng(3)
    vals = np.concatenate([rng.normal(size=50) * 10.0 ** rng.integers(-300, 300, 50),
                           [0.0, -0.0, 1e-320, 0.1, 1 / 3, np.nan, np.inf, -np.inf]])
    text = P.encode_value(vals)
    back = P.decode_floats(text)
    assert back.shape == vals.shape
    same = (back == vals) | (np.isnan(back) & np.isnan(vals))
    assert same.all()
    assert np.array_equal(np.signbit(back), np.signbit(vals))
    assert P.encode_value(np.float64(0.1)) == '0.1'   # plain repr, not 'np.float64(0.1)'
    assert P.encode_value(np.int64(5)) == '5'
    assert P.encode_value(True) == 'true'
    with pytest.raises(P.ProtocolError):
        P.decode_floats('1.0,abc')


def test_joint_states_names_in_any_order_or_positional():
    msg = P.joint_state_msg(STAMP, [0.0, 0.28, 0.281], [1.0, 2.0, 3.0], [1.6, 1.7, 1.8])
    jm = P.parse_joint_states(msg)
    assert jm.ns == 70_000_000
    assert jm.y.tolist() == [0.0, 0.28, 0.281]
    msg.name = ['tendon_right', 'insertion', 'tendon_left']   # reorder the names only
    jm = P.parse_joint_states(msg)
    assert jm.y.tolist() == [0.28, 0.281, 0.0]
    assert jm.tau.tolist() == [1.7, 1.8, 1.6]
    cmd = P.command_msg(STAMP, [1e-4, -2e-5, 3e-5])
    cmd.name = []
    assert P.parse_command(cmd).tolist() == [1e-4, -2e-5, 3e-5]


@pytest.mark.parametrize('mutate, words', [
    (lambda m: setattr(m, 'position', [0.0, math.nan, 0.0]), 'non-finite'),
    (lambda m: setattr(m, 'position', [0.0, 0.0]), '2 values'),
    (lambda m: setattr(m, 'velocity', [0.0, math.inf, 0.0]), 'velocity'),
    (lambda m: setattr(m, 'name', ['insertion', 'left', 'right']), 'name'),
    (lambda m: setattr(m, 'name', ['insertion', 'insertion', 'tendon_left']), 'name'),
])
def test_joint_states_bad_values_are_refused(mutate, words):
    msg = P.joint_state_msg(STAMP, [0.0, 0.28, 0.28], [0.0] * 3, [1.65] * 3)
    mutate(msg)
    with pytest.raises(BadInput, match=words):
        P.parse_joint_states(msg)


def test_point_path_and_matrix_conversions():
    pt = P.point_msg(STAMP, [0.01, -0.02])
    assert (pt.point.x, pt.point.y, pt.point.z, pt.header.frame_id) == (0.01, 0.0, -0.02, 'task')
    assert P.parse_point(pt, 'tip').tolist() == [0.01, -0.02]
    pt.point.z = math.nan
    with pytest.raises(BadInput, match='tip'):
        P.parse_point(pt, 'tip')
    pts = np.arange(21 * 3, dtype=float).reshape(21, 3) * 1e-3
    path = P.path_msg(STAMP, pts, P.BASE_FRAME)
    assert np.array_equal(P.parse_path(path, 'backbone_shape'), pts)
    P.fill_path(path, stamp_from_step(8, 100.0), pts * 2)   # re-uses the poses in place
    assert np.array_equal(P.parse_path(path, 'backbone_shape'), pts * 2)
    assert path.poses[3].header.stamp.nanosec == 80_000_000
    J = np.array([[0.0, -20.0, 20.0], [1.0, -12.5, -12.5]]) / 3.0
    m = P.matrix_msg(J)
    assert [d.label for d in m.layout.dim] == ['x_lat,x_ax', 'insertion,tendon_left,tendon_right']
    assert [(d.size, d.stride) for d in m.layout.dim] == [(2, 6), (3, 3)]
    assert np.array_equal(P.parse_matrix(m, (2, 3), 'jacobian'), J)
    with pytest.raises(BadInput, match='layout'):
        P.parse_matrix(m, (3, 3), 'stiffness')


def test_controller_status_round_trip_and_keys():
    J = np.random.default_rng(1).normal(size=(2, 3))
    K = np.diag([90.0, 400.0, 400.0]) + 1e-9
    st = P.ControllerStatus(7, StepCode.SOLVED, 'solved', P.PHASE_TRACK,
                            np.array([1e-4, 0, -1e-4]),
                            dx_cmd=np.array([1e-3, 0.0]), tau_pred=np.array([1.6, 1.7, 1.8]),
                            J=J, K=K, solve_time=1.5e-5, wall_time=2e-4, iterations=25,
                            jacobian_age_steps=0, jacobian_age_s=1e-4, late_cycles=2)
    msg = st.to_msg(STAMP)
    keys = [kv.key for kv in msg.status[0].values]
    assert keys == ['code', 'reason', 'phase', 'solve_time', 'wall_time', 'iterations', 'dy',
                    'dx_cmd', 'tau_pred', 'J', 'K', 'jacobian_age_steps', 'jacobian_age_s',
                    'late_cycles', 'step']
    assert msg.status[0].level == P.LEVEL_OK and msg.status[0].message == 'solved'
    back = P.parse_controller_status(msg)
    assert back.step == 7 and back.code == StepCode.SOLVED and back.phase == 'track'
    assert np.array_equal(back.J, J) and np.array_equal(back.K, K)
    assert back.J0 is None and back.late_cycles == 2
    # the probe-complete step carries J0/K0; a stale Jacobian raises the level to WARN
    st2 = P.ControllerStatus(32, StepCode.PROBING, 'probe complete', P.PHASE_PROBE,
                             np.zeros(3), J0=J, K0=K, jacobian_stale=True)
    back2 = P.parse_controller_status(st2.to_msg(STAMP))
    assert np.array_equal(back2.J0, J) and np.array_equal(back2.K0, K)
    assert back2.J is None and back2.level == 1
    assert P.controller_level(StepCode.PROBE_FAILED) == P.LEVEL_ERROR
    assert P.controller_level(StepCode.HELD_STALE) == P.LEVEL_WARN
    # a recovering step says how far outside, the trust factor and the margin, at WARN
    st3 = P.ControllerStatus(40, StepCode.RECOVERING, 'recovering: ...', P.PHASE_TRACK,
                             np.array([0.0, 1e-3, 0.0]), violation=0.19, stiffness_factor=39.5,
                             tension_margin=np.array([0.0, 0.15, 0.15]))
    msg3 = st3.to_msg(STAMP)
    assert msg3.status[0].level == P.LEVEL_WARN
    back3 = P.parse_controller_status(msg3)
    assert back3.code == StepCode.RECOVERING and not back3.code.held
    assert float(back3.values['violation']) == 0.19
    assert float(back3.values['stiffness_factor']) == 39.5
    np.testing.assert_array_equal(P.decode_floats(back3.values['tension_margin']),
                                  [0.0, 0.15, 0.15])


def test_tracking_start_and_probe_report_round_trip():
    """
    The probe-complete status carries the probe report and track_start exactly.

    Later statuses track_start only; the estimator echoes track_start and the delay.
    """
    J = np.random.default_rng(2).normal(size=(2, 3))
    K = np.diag([90.0, 400.0, 400.0])
    sx, stau, band = np.array([1e-7, 2.5e-6]), np.array([1e-5, 3e-3, 2e-3]), np.array(
        [0.0, 1.0001e-4, 9.9e-5])
    st = P.ControllerStatus(102, StepCode.PROBING, 'probe complete', P.PHASE_PROBE,
                            np.zeros(3), J0=J, K0=K, delay=2, sigma_x=sx, sigma_tau=stau,
                            deadband=band, track_start=103)
    msg = st.to_msg(STAMP)
    keys = [kv.key for kv in msg.status[0].values]
    assert {'J0', 'K0', 'delay', 'sigma_x', 'sigma_tau', 'deadband', 'track_start'} <= set(keys)
    back = P.parse_controller_status(msg)
    assert back.track_start == 103 and back.delay == 2
    assert np.array_equal(back.sigma_x, sx) and np.array_equal(back.sigma_tau, stau)
    assert np.array_equal(back.deadband, band) and np.array_equal(back.J0, J)
    assert P.track_start_of(msg) == 103
    later = P.parse_controller_status(P.ControllerStatus(
        104, StepCode.SOLVED, 'solved', P.PHASE_TRACK, np.zeros(3), track_start=103
    ).to_msg(STAMP))
    assert later.track_start == 103 and later.delay is None and later.deadband is None
    early = P.ControllerStatus(3, StepCode.PROBING, 'probing', P.PHASE_PROBE, np.zeros(3))
    assert 'track_start' not in [kv.key for kv in early.to_msg(STAMP).status[0].values]
    assert P.parse_controller_status(early.to_msg(STAMP)).track_start is None
    assert P.track_start_of(early.to_msg(STAMP)) is None
    est = P.estimator_status_msg(STAMP, 104, EstimatorCode.NO_PAIR, 'in flight', 0, J, K, 0.0,
                                 track_start=103, delay=2)
    eb = P.parse_estimator_status(est)
    assert eb.track_start == 103 and eb.delay == 2 and P.track_start_of(est) == 103
    # malformed: a negative start, a report vector of the wrong size
    bad = st.to_msg(STAMP)
    for kv in bad.status[0].values:
        if kv.key == 'track_start':
            kv.value = '-4'
    with pytest.raises(BadInput, match='negative'):
        P.parse_controller_status(bad)
    bad = st.to_msg(STAMP)
    for kv in bad.status[0].values:
        if kv.key == 'deadband':
            kv.value = '0.0,1.0'
    with pytest.raises(BadInput, match='deadband'):
        P.parse_controller_status(bad)


def test_status_parsers_refuse_malformed_values():
    st = P.estimator_status_msg(STAMP, 7, EstimatorCode.UPDATED, 'updated', 3,
                                np.ones((2, 3)), np.eye(3), 0.5)
    back = P.parse_estimator_status(st)
    assert back.revision == 3 and np.array_equal(back.J, np.ones((2, 3)))
    waiting = P.parse_estimator_status(P.estimator_status_msg(
        STAMP, 0, EstimatorCode.WAITING, 'waiting', 0, None, None, 0.0))
    assert waiting.J is None
    st.status[0].values[3].value = '1.0,2.0,3.0,4.0,5.0'         # J of 5 values
    with pytest.raises(BadInput, match='5 values'):
        P.parse_estimator_status(st)
    st.status[0].values[3].value = '1.0,nan,3.0,4.0,5.0,6.0'     # partly non-finite
    with pytest.raises(BadInput, match='non-finite'):
        P.parse_estimator_status(st)
    bad = P.ControllerStatus(1, StepCode.SOLVED, 'x', P.PHASE_TRACK, np.zeros(3)).to_msg(STAMP)
    bad.status[0].values[2].value = 'dancing'
    with pytest.raises(BadInput, match='phase'):
        P.parse_controller_status(bad)
    bad.status[0].values = bad.status[0].values[1:]               # no code
    with pytest.raises(BadInput, match='code'):
        P.parse_controller_status(bad)
