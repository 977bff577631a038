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

"""core/join.StepJoin: inputs by step, completeness, bad marks, forgetting (no ROS)."""
from __future__ import annotations

from continuum_control.core.join import StepJoin
import pytest


def controller_join() -> StepJoin:
    return StepJoin({'tip': 0, 'joint_states': 0, 'reference': 0, 'status': 0},
                    required=('tip', 'joint_states'))


def test_a_step_is_complete_when_every_required_input_is_there_in_any_order():
    j = controller_join()
    assert j.put('joint_states', 3, 'js3') and j.complete() == []
    assert j.put('reference', 3, 'r3') and j.complete() == []      # not required
    assert j.missing(3) == ['tip']
    assert j.put('tip', 3, 'x3') and j.complete() == [3]
    j.put('tip', 1, 'x1')
    j.put('joint_states', 1, 'js1')
    assert j.complete() == [1, 3]                                   # oldest first
    assert j.get('tip', 3) == 'x3' and j.has('reference', 3) and not j.has('reference', 1)
    assert j.get('reference', 1, 'none') == 'none'


def test_a_bad_input_completes_the_step_and_a_good_one_replaces_it():
    j = controller_join()
    assert j.mark_bad('tip', 2, 'non-finite') and j.complete() == []
    j.put('joint_states', 2, 'js2')
    assert j.complete() == [2] and j.bad_at(2) == {'tip': 'non-finite'}
    j.mark_bad('reference', 2, 'nan')
    assert j.bad_at(2, ('reference', 'status')) == {'reference': 'nan'}
    assert j.missing(2, ('reference', 'status')) == ['status']
    j.put('tip', 2, 'x2')                       # a good tip of the same step clears its mark
    assert j.bad_at(2) == {'reference': 'nan'}
    j.put('reference', 2, 'r2')
    assert j.bad_at(2) == {} and 2 not in j.bad
    j.mark_bad('reference', 7, 'nan')           # a mark of an input that is not required
    assert j.complete() == [2]


def test_done_moves_on_and_forgets_the_old_steps():
    j = controller_join()
    for k in range(4):
        j.put('tip', k, k)
        j.put('joint_states', k, k)
        j.first_seen(k, float(k))
    j.mark_bad('reference', 2, 'nan')
    j.done(2)
    assert j.last == 2 and j.complete() == [3]
    assert not j.has('tip', 2) and j.bad == {} and list(j.seen) == [3]
    assert not j.put('tip', 2, 'late') and not j.mark_bad('tip', 1, 'late')  # answered
    assert j.first_seen(3, 99.0) == 3.0                             # the first time stays
    j.drop(3)                                                       # realtime: skipped
    assert j.complete() == [] and j.seen == {}


def test_a_lagged_slot_holds_the_step_before():
    """
    Check that a lagged slot holds the step before.

    The estimator's command / controller status k-1 come after measurement k-1 was
    answered and are needed for step k.
    """
    j = StepJoin({'tip': 0, 'joint_states': 0, 'command': 1, 'status': 1},
                 required=('tip', 'joint_states'))
    j.put('tip', 0, 'x0')
    j.put('joint_states', 0, 'js0')
    j.done(0)
    assert j.put('command', 0, 'dy0') and j.put('status', 0, 's0')   # k = last: taken
    assert not j.put('tip', 0, 'again')                              # lag 0: not taken
    assert j.missing(0, ('command', 'status')) == []
    j.put('tip', 1, 'x1')
    j.put('joint_states', 1, 'js1')
    assert j.complete() == [1]
    j.done(1)
    assert j.get('command', 0) is None and not j.has('status', 0)   # k-1 gone with k
    assert not j.put('command', 0, 'late') and j.put('command', 1, 'dy1')


def test_required_slots_must_be_slots():
    with pytest.raises(ValueError, match='required'):
        StepJoin({'tip': 0}, required=('tip', 'joint_states'))


def test_fill_gives_the_open_steps_without_an_input_that_value_only():
    """
    The tip of steps the tracker did not see.

    Open steps with joint states and no tip, not a step already answered, already having a tip or
    marked bad.
    """
    j = controller_join()
    for k in (1, 2, 3, 4, 5):
        j.put('joint_states', k, f'js{k}')
    j.put('tip', 1, 'x1')
    j.done(1)
    j.put('tip', 3, 'x3')
    j.mark_bad('tip', 4, 'not finite')
    j.fill('tip', 'lost', where='joint_states')
    assert [j.get('tip', k) for k in (2, 3, 5)] == ['lost', 'x3', 'lost']
    assert not j.has('tip', 4) and not j.has('tip', 6)
