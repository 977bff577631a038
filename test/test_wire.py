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

"""continuum_control.wire: the ROS-free protocol (stamps, phases, levels, status texts)."""
from __future__ import annotations

import subprocess
import sys

from continuum_control import wire
from continuum_control.core import loop
from continuum_control.core.status import EstimatorCode, Phase, StepCode
import numpy as np
import pytest


def test_wire_imports_no_ros():
    code = (
        'import sys\n'
        'class Block:\n'
        '    def find_spec(self, name, path=None, target=None):\n'
        "        root = name.split('.')[0]\n"
        "        if root in ('rclpy', 'diagnostic_msgs', 'std_msgs', 'builtin_interfaces',\n"
        "                    'geometry_msgs', 'sensor_msgs', 'nav_msgs', 'rosidl_runtime_py'):\n"
        "            raise ImportError('ROS is blocked in this test: ' + name)\n"
        'sys.meta_path.insert(0, Block())\n'
        'import continuum_control.wire as w\n'
        "w.ControllerStatus(0, w.StepCode.SOLVED, 'x', w.PHASE_TRACK, [0, 0, 0]).texts()\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'ok'


def test_stamp_rule_and_step_of():
    assert wire.step_ns(3, 100.0) == 30_000_000
    assert wire.step_ns(1, 3.0) == 333_333_333
    for rate in (3.0, 7.0, 100.0, 1000.0):
        for k in (0, 1, 2, 999, 12345):
            assert wire.step_of(wire.step_ns(k, rate), rate) == k
    with pytest.raises(wire.BadInput, match='grid'):
        wire.step_of(12_345, 100.0)
    with pytest.raises(wire.BadInput, match='ahead'):
        wire.step_of(wire.step_ns(5000, 100.0), 100.0, last_k=10)
    assert issubclass(wire.ProtocolError, wire.BadInput)


#: awkward rates: 1e9 / rate is not an integer number of ns for most of them
RATES = (3.0, 7.0, 30.0, 100.0, 333.3, 1000.0, 29.97, 2000.0)
#: steps up to ~100 days at 1 kHz (ns below 2**53: exact as floats)
STEPS = (0, 1, 2, 3, 999, 12345, 10**6 + 7, 10**8 + 3, 3 * 10**9 + 1)


def _old_step_of(ns, rate):   # the copies nearest_step replaced, as they were written
    return int(round(ns * rate / 1e9))


def test_nearest_step_is_the_inverse_of_step_ns_scalar_and_array():
    rng = np.random.default_rng(0)
    for rate in (*RATES, 100, 1000):   # ints too
        ks = np.array(sorted({*STEPS, *rng.integers(0, 10**9, 200).tolist()}),
                      dtype=np.int64)
        ns = wire.steps_ns(ks, rate)
        assert [wire.step_ns(int(k), rate) for k in ks] == ns.tolist()
        back = wire.nearest_step(ns, rate)
        assert back.dtype == np.int64 and back.shape == ks.shape
        assert np.array_equal(back, ks)
        assert np.array_equal(wire.steps_of(ns, rate), ks)
        for k, t in zip(ks.tolist(), ns.tolist()):
            k1 = wire.nearest_step(t, rate)
            assert type(k1) is int and k1 == k == wire.step_of(t, rate)
            assert wire.nearest_step(np.int64(t), rate) == k


def test_nearest_step_off_the_grid_rounds_half_to_even_like_the_old_copies():
    rng = np.random.default_rng(1)
    for rate in RATES:
        ns = np.concatenate([rng.integers(-10**12, 10**15, 500),
                             # exact half steps (where 1e9 / rate is a whole even number)
                             np.arange(-5, 6) * 5_000_000 if rate == 100.0 else []]
                            ).astype(np.int64)
        scalar = [wire.nearest_step(int(t), rate) for t in ns]
        assert scalar == [_old_step_of(int(t), rate) for t in ns]
        assert scalar == wire.nearest_step(ns, rate).tolist()
        assert scalar == np.rint(ns.astype(np.float64) * rate / 1e9).astype(np.int64).tolist()
    assert wire.nearest_step([5_000_000, 15_000_000, 25_000_000], 100.0).tolist() == [0, 2, 2]
    assert wire.nearest_step(-5_000_000, 100.0) == 0
    for bad in (0, -100.0, float('nan'), float('inf'), None, '100'):
        with pytest.raises(ValueError, match='rate'):
            wire.nearest_step(10, bad)


def test_stamp_ns():
    class T:
        sec, nanosec = 3, 250
    assert wire.stamp_ns(T()) == 3_000_000_250
    assert wire.stamp_ns(7) == 7 and wire.stamp_ns(np.int64(8)) == 8


def test_phases_have_one_definition():
    assert [p.text for p in Phase] == list(wire.PHASES) == ['probe', 'track', 'done', 'hold']
    assert (loop.PROBE, loop.TRACK) == (Phase.PROBE, Phase.TRACK) == (0, 1)
    assert all(Phase.of_text(p.text) is p for p in Phase)
    with pytest.raises(ValueError):
        Phase.of_text('dancing')


def test_levels_of_every_code():
    want = {StepCode.PROBE_FAILED: wire.LEVEL_ERROR, StepCode.FAULT_REFUSED: wire.LEVEL_ERROR,
            StepCode.SOLVED: wire.LEVEL_OK,
            StepCode.PROBING: wire.LEVEL_OK, StepCode.DONE: wire.LEVEL_OK}
    for code in StepCode:
        assert wire.controller_level(code) == want.get(code, wire.LEVEL_WARN), code
    assert wire.controller_level(StepCode.SOLVED, jacobian_stale=True) == wire.LEVEL_WARN
    for code in EstimatorCode:
        warn = code in (EstimatorCode.WAITING, EstimatorCode.REJECTED)
        assert wire.estimator_level(code) == (wire.LEVEL_WARN if warn else wire.LEVEL_OK)


def test_qos_kind_from_the_topic_table():
    assert wire.qos_kind('tip') == (wire.STATE, 100, 'volatile')
    assert wire.qos_kind('/ns/jacobian') == (wire.LATCHED, 1, 'transient_local')
    assert wire.qos_kind('/clock') == (wire.CLOCK, 100, 'volatile')
    with pytest.raises(KeyError):
        wire.qos_kind('nothing')


def test_status_texts_parse_back_exactly():
    rng = np.random.default_rng(5)
    J, K = rng.normal(size=(2, 3)), np.diag([90.0, 400.0, 400.0])
    st = wire.ControllerStatus(9, StepCode.PROBING, 'probe complete', wire.PHASE_PROBE,
                               np.zeros(3), J0=J, K0=K, delay=1, sigma_x=np.array([1e-7, 2e-7]),
                               sigma_tau=np.array([1e-3] * 3), deadband=np.zeros(3),
                               track_start=10)
    texts = st.texts()
    assert [k for k, _ in texts] == [k for k in wire.CONTROLLER_KEYS if k in dict(texts)]
    back = wire.parse_controller_values(dict(texts), level=st.wire_level)
    assert back.step == 9 and back.code == StepCode.PROBING and back.track_start == 10
    assert np.array_equal(back.J0, J) and np.array_equal(back.K0, K) and back.delay == 1
    est = wire.EstimatorStatus(10, EstimatorCode.UPDATED, 'updated', 2, J, K, 0.25,
                               track_start=10, delay=1, rejected='tip_jump=2,tip_workspace=1',
                               rejected_last='tip: tip_jump: far')
    keys = [k for k, _ in est.texts()]
    assert keys == [k for k in wire.ESTIMATOR_KEYS if k not in wire.IDENTITY_KEYS]
    assert wire.rejected_counts(dict(est.texts())) == {'tip_jump': 2, 'tip_workspace': 1}
    eb = wire.parse_estimator_values(dict(est.texts()))
    assert np.array_equal(eb.J, J) and eb.norm_v == 0.25 and eb.revision == 2
    with pytest.raises(wire.ProtocolError, match='phase'):
        wire.parse_controller_values({**dict(texts), 'phase': 'dancing'})
