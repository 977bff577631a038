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
The recorder's gate on ``/clock`` (issue #22, item 2).

Only the run's own ticks (the plant's simulated time, the stamps of its tips) are kept; another
process's clock (a ``ros2 bag play --clock``, a second run) is refused and counted, whatever its
values.
"""
from __future__ import annotations

from continuum_control.bag.clockgate import ClockGate, foreign_publishers, PENDING_MAX

S = 1_000_000_000
STEP = S // 100


def _gate():
    kept: list = []
    return ClockGate.for_rate(kept.append, 100.0), kept


def test_own_ticks_kept_foreign_ones_refused_in_order():
    g, kept = _gate()
    for k in range(2000, 2300):
        g.measured(k * STEP)
        assert g.offer(k * STEP, ('own', k)) is True
        # a replayed clock from 0, a clock at 2e9 s, a jump of 1e6 s, one just ahead
        for t in (0, 2_000_000_000 * S, k * STEP + 1_000_000 * S, (k + 3) * STEP + 1):
            assert g.offer(t, ('foreign', t)) is None
    g.close()
    assert kept == [('own', k) for k in range(2000, 2300)]
    assert g.refused == 4 * 300 and g.pending == 0
    assert g.first_refused_ns == 0 and g.run_ns_at_first is not None
    assert g.summary(['/x/sim'])['publishers'] == ['/x/sim']


def test_a_replay_from_0_beside_a_run_at_0_is_refused():
    """
    The run's own tick pairs with its tip.

    The replay's tick of the same time finds no unpaired tip.
    """
    g, kept = _gate()
    for k in range(300):
        g.measured(k * STEP)
        g.offer(k * STEP, ('own', k))
        g.offer(k * STEP, ('replay', k))
    g.close()
    assert kept == [('own', k) for k in range(300)] and g.refused == 300


def test_ticks_taken_before_their_tips_wait_for_them():
    g, kept = _gate()
    for k in range(50):                           # the /clock backlog first
        assert g.offer(k * STEP, k) is None
    assert kept == []
    for k in range(50):
        g.measured(k * STEP)
    assert kept == list(range(50)) and g.refused == 0


def test_a_republished_step_keeps_its_tick_and_a_stray_tip_lets_in_at_most_one():
    g, kept = _gate()
    for k in (0, 1, 1, 2):                        # the plant re-published step 1
        g.measured(k * STEP)
        g.offer(k * STEP, k)
    g.measured((2**31 - 1) * S)                   # one tip at the end of time
    g.measured(3 * STEP)
    g.offer(3 * STEP, 3)
    assert kept == [0, 1, 1, 2, 3] and g.refused == 0


def test_nothing_is_lost_when_no_tip_comes():
    g, kept = _gate()
    for k in range(PENDING_MAX + 5):
        g.offer(k * STEP, k)
    assert kept == list(range(5))                  # the buffer is bounded: oldest written
    g.close()
    assert kept == list(range(PENDING_MAX + 5)) and g.refused == 0


def test_a_flood_of_foreign_ticks_does_not_evict_the_runs_own():
    g, kept = _gate()
    g.measured(0)
    g.offer(0, 'own 0')
    g.offer(STEP, 'own 1')                        # waits for its tip
    for i in range(3 * PENDING_MAX):
        g.offer((10**6 + i) * S, 'flood')
    g.measured(STEP)
    assert kept == ['own 0', 'own 1'] and g.pending == PENDING_MAX - 1
    g.close()
    assert g.refused == 3 * PENDING_MAX


def test_the_plant_of_the_run_is_not_foreign():
    infos = [('plant', '/'), ('plant', '/a'), ('rosbag2_player', '/'), ('sim', '/lab/')]
    assert foreign_publishers(infos, '/') == ['/a/plant', '/lab/sim', '/rosbag2_player']
    assert foreign_publishers(infos, '/a') == ['/lab/sim', '/plant', '/rosbag2_player']


def test_a_publisher_of_an_undiscovered_node_is_not_named_foreign():
    """Check that rclpy's placeholder for a node not discovered (yet, or any more) is no one."""
    infos = [('_NODE_NAME_UNKNOWN_', '_NODE_NAMESPACE_UNKNOWN_'), ('plant', '/')]
    assert foreign_publishers(infos, '/') == []
    assert foreign_publishers([*infos, ('sim', '/lab')], '/') == ['/lab/sim']


def test_the_analysis_names_what_the_recorder_counted():
    from continuum_control.bag.reader import recorder_notes

    meta = {'custom_data': {
        'recorder_foreign_clock': '{count: 180, first_ns: 0, run_ns: 100000000000, '
                                  'publishers: [/lab/simulator]}',
        'recorder_lost': '{/clock: 1, /tip: 2}', 'recorder_dropped': 'not: [yaml',
        'run_config': '...'}}
    notes = recorder_notes(meta)
    assert notes == [
        'the recorder counted 3 messages DDS reported lost before the recorder took them: '
        '/clock 1, /tip 2',
        "/clock: 180 tick(s) of another process were not recorded (not this run's time); "
        "publishers on /clock other than the run's plant: /lab/simulator"]
    assert recorder_notes(None) == [] and recorder_notes({'custom_data': 'x'}) == []
