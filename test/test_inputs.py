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

"""nodes/inputs.py: one way in per input (no rclpy: a fake identity, the real guard and join)."""
from __future__ import annotations

from types import SimpleNamespace

from continuum_control import wire
from continuum_control.core.gates import Implausible
from continuum_control.core.join import StepJoin
from continuum_control.nodes import inputs
from continuum_control.nodes.guard import BadInputGuard, finite_array
from continuum_control.nodes.inputs import Input, InputPort
import numpy as np
import pytest

RATE = 100.0


class Log:

    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)


class FakeIdentity:
    """What the port asks of a NodeIdentity, recorded; ``ok``: what the order rules say."""

    def __init__(self, guard):
        self.guard, self.ok, self.calls = guard, True, []

    def step_of(self, topic, msg, rate, last):
        self.calls.append(('step_of', topic, last))
        try:
            return wire.step_of(wire.stamp_ns(msg.header.stamp), rate, last)
        except wire.BadInput as e:
            self.guard.drop(topic, str(e))
            return None

    def measurement_ok(self, topic, k, value, hold=None):
        self.calls.append(('measurement', topic, k, hold))
        return self.ok

    def per_step_ok(self, topic, k, value, hold=None):
        self.calls.append(('per_step', topic, k, hold))
        return self.ok

    def status_ok(self, topic, owner, st, last, extra=None, track_start=None):
        self.calls.append(('status', topic, owner, st, last, extra, track_start))
        return self.ok

    def tick(self):
        self.calls.append(('tick',))


def msg(k=None, data=(1.0, 2.0), ns=None):
    ns = wire.step_ns(k, RATE) if ns is None else ns
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(
        sec=ns // wire.NS_PER_S, nanosec=ns % wire.NS_PER_S)), data=data)


def parse(m):
    return finite_array(m.data, 2, 'x [m]')


def too_far(k, x):
    if x[0] > 10:
        raise Implausible('tip_range', f'{x[0]} m')


class Node:
    """A node of one joined input ``x`` (and what it saw)."""

    def __init__(self, **kw):
        self.guard = BadInputGuard(Log(), period=0.0)
        self.ident = FakeIdentity(self.guard)
        self.join = StepJoin({'x': 0, 'y': 0}, required=('x', 'y'))
        self.advanced, self.joined, self.late, self.then = 0, [], [], 0
        kw.setdefault('join', 'x')
        inp = Input('x', parse, gates=too_far, joined=lambda k, v: self.joined.append(k),
                    late=lambda k, v: self.late.append(k), then=self._then, **kw)
        self.port = InputPort(self.guard, self.ident, RATE, [inp], last=lambda: self.join.last,
                              join=lambda: self.join, advance=self._advance)

    def _advance(self):
        self.advanced += 1

    def _then(self):
        self.then += 1


def test_a_good_message_is_stepped_ordered_and_joined():
    n = Node()
    n.port.receive('x', msg(3))
    assert np.array_equal(n.join.get('x', 3), [1.0, 2.0])
    assert (n.joined, n.advanced, n.then, n.guard.total) == ([3], 1, 1, 0)
    assert n.ident.calls == [('step_of', 'x', -1), ('measurement', 'x', 3, None)]


def test_a_message_that_does_not_parse_marks_its_nearest_step_bad_only_with_mark_bad():
    n = Node(mark_bad=True)
    n.port.receive('x', msg(ns=wire.step_ns(4, RATE) + 7, data=(np.nan, 0.0)))  # off grid too
    assert n.guard.counts == {'x': 1} and 'non-finite' in n.guard.last_reason['x']
    assert n.join.bad_at(4) == {'x': n.guard.last_reason['x']} and n.advanced == 1
    assert n.then == 0 and n.ident.calls == []
    plain = Node()
    plain.port.receive('x', msg(4, data=(np.nan, 0.0)))
    assert plain.guard.counts == {'x': 1} and plain.join.bad == {} and plain.advanced == 0


def test_a_gate_refusal_is_counted_per_gate_and_marks_bad_unless_a_good_value_is_there():
    n = Node(mark_bad=True)
    n.port.receive('x', msg(5, data=(11.0, 0.0)))
    assert n.guard.rejections.counts == {'tip_range': 1} and n.guard.counts == {'x': 1}
    assert n.join.bad_at(5) == {'x': 'implausible tip_range: 11.0 m'} and n.advanced == 1
    n.port.receive('x', msg(5))                  # a good one replaces the mark
    assert n.join.bad_at(5) == {} and n.join.has('x', 5) and n.advanced == 2
    n.port.receive('x', msg(5, data=(12.0, 0.0)))   # the good value stands
    assert n.join.bad_at(5) == {} and n.guard.rejections.counts == {'tip_range': 2}
    assert n.advanced == 2 and n.then == 1


def test_the_order_rule_decides_and_then_runs_after_the_gates_whatever_it_said():
    n = Node()
    n.ident.ok = False
    n.port.receive('x', msg(2))
    assert not n.join.has('x', 2) and n.advanced == 0 and n.then == 1
    n.ident.ok = True
    n.port.receive('x', msg(ns=123))               # off the grid: refused by the step rule
    assert n.guard.counts == {'x': 1} and 'grid' in n.guard.last_reason['x'] and n.then == 1


def test_take_can_stop_and_a_step_answered_is_late_or_skipped_before_the_gates():
    seen = []
    n = Node(take=lambda k, v: seen.append(k) or (v if k != 1 else None))
    n.port.receive('x', msg(1))
    assert seen == [1] and not n.join.has('x', 1) and n.advanced == 0
    n.join.done(6)
    n.port.receive('x', msg(6))
    assert n.late == [6] and n.joined == []
    s = Node(skip_answered=True)
    s.join.done(6)
    s.port.receive('x', msg(6, data=(11.0, 0.0)))   # answered: not even gated
    assert s.guard.total == 0 and s.ident.calls == [('step_of', 'x', 6)] and s.then == 0


def test_held_values_go_back_through_take_from_the_order_check_on():
    hold = object()
    n = Node(hold=hold)
    n.port.take('x', 8, np.array([1.0, 2.0]))
    assert n.ident.calls == [('measurement', 'x', 8, hold)] and n.joined == [8]
    assert n.then == 0


def _port(inp, **kw):
    guard = BadInputGuard(Log(), period=0.0)
    ident = FakeIdentity(guard)
    return InputPort(guard, ident, RATE, [inp], **kw), guard, ident


def test_step_rules_nearest_grid_stamp_none():
    got = []
    take = lambda k, v: got.append(k)   # noqa: E731
    port, guard, _ = _port(Input('t', parse, step=inputs.NEAREST, take=take))
    port.receive('t', msg(ns=wire.step_ns(9, RATE) + 3))
    port.receive('t', msg(ns=-wire.step_ns(2, RATE)))
    assert got == [9] and guard.last_reason['t'].startswith('negative stamp')
    got.clear()
    port, guard, ident = _port(Input('t', parse, step=inputs.GRID, take=take,
                                     order=inputs.STATUS, owner='controller'), last=lambda: 7)
    port.receive('t', msg(ns=wire.step_ns(9, RATE) + 3))
    port.receive('t', msg(5000))                    # far ahead: a grid step all the same
    assert got == [5000] and 'grid' in guard.last_reason['t']
    assert ident.calls[-1][:5] == ('status', 't', 'controller', ident.calls[-1][3], 7)
    got.clear()
    port, guard, ident = _port(Input('t', parse, step=inputs.STAMP, order=inputs.COMMAND,
                                     take=take))
    port.receive('t', msg(ns=12_345))
    assert got == [12_345] and ident.calls == [('tick',)]
    got.clear()
    port, guard, ident = _port(Input('t', parse, step=inputs.NO_STEP, order=inputs.LATCHED,
                                     take=take))
    port.receive('t', SimpleNamespace(data=(1.0, 2.0)))
    assert got == [None] and ident.calls == []


def test_a_status_rule_reads_extra_track_start_and_sender():
    port, guard, ident = _port(Input(
        's', lambda m: m.data, order=inputs.STATUS, owner='estimator',
        extra=lambda k, v: f'extra {k} {v}', track_start=lambda: 42,
        sender=lambda k, v: ('sender', k)), last=lambda: 3)
    port.receive('s', msg(4, data='v'))
    assert ident.calls[-1] == ('status', 's', 'estimator', ('sender', 4), 3, 'extra 4 v', 42)


def test_subscribe_in_table_order():
    made = []
    guard = BadInputGuard(Log())
    port = InputPort(guard, FakeIdentity(guard), RATE, [
        Input('b', parse, step=inputs.NEAREST), Input('a', parse, step=inputs.NEAREST)])
    subs = port.subscribe(lambda t, cb: made.append(t) or (t, cb))
    assert made == ['b', 'a'] and list(subs) == ['b', 'a']


def test_bad_declarations():
    with pytest.raises(ValueError, match='step rule'):
        Input('t', parse, step='sometimes')
    with pytest.raises(ValueError, match='order rule'):
        Input('t', parse, order='whenever')
    with pytest.raises(ValueError, match='owner'):
        Input('t', parse, order=inputs.STATUS)
    with pytest.raises(ValueError, match='join slot'):
        Input('t', parse, mark_bad=True)
    with pytest.raises(ValueError, match='no step'):
        Input('t', parse, step=inputs.STAMP, order=inputs.MEASUREMENT)
    guard = BadInputGuard(Log())
    with pytest.raises(ValueError, match='no join'):
        InputPort(guard, None, RATE, [Input('t', parse, join='t')])
    with pytest.raises(ValueError, match='twice'):
        InputPort(guard, None, RATE, [Input('t', parse, step=inputs.NEAREST)] * 2)


def test_a_status_from_a_stranger_is_dropped_before_its_content_is_parsed():
    """
    Issue 22, owner before content.

    A status of another run (or another instance of its owner) carrying a NaN J is dropped as a
    stranger's: its step is not marked bad (the run is not held on it), the parser never sees it;
    the owner's own NaN J is a bad step of this run.
    """
    from continuum_control.core.identity import RunIdentity

    def status(run_id, instance, j):
        kv = [SimpleNamespace(key='run_id', value=run_id),
              SimpleNamespace(key='instance', value=instance),
              SimpleNamespace(key='J', value=j)]
        m = msg(6)
        m.status = [SimpleNamespace(values=kv)]
        return m

    parsed = []

    def parse_status(m):
        parsed.append(m)
        j = m.status[0].values[2].value
        if 'nan' in j:
            raise wire.BadInput('J is not finite')
        return SimpleNamespace(step=6)

    guard = BadInputGuard(Log(), period=0.0)
    ident = FakeIdentity(guard)
    ident.ids = RunIdentity('controller', run_id='run-a')
    ident.ids.owners['jacobian_estimator'] = 'est-1'
    join = StepJoin({'est': 0, 'x': 0}, required=('x',))
    port = InputPort(guard, ident, RATE, [Input('est', parse_status, order=inputs.STATUS,
                                                owner='jacobian_estimator', join='est',
                                                mark_bad=True)],
                     last=lambda: join.last, join=lambda: join, advance=lambda: None)
    port.receive('est', status('run-b', 'est-1', 'nan,nan'))      # another run
    port.receive('est', status('run-a', 'est-2', 'nan,nan'))      # not this run's owner
    assert parsed == [] and join.bad == {} and guard.counts == {'est': 2}
    assert 'not this run' in guard.last_reason['est'] or 'not from' in \
        guard.last_reason['est']
    port.receive('est', status('run-a', 'est-1', 'nan,nan'))      # the owner's own
    assert len(parsed) == 1 and join.bad_at(6) == {'est': 'J is not finite'}
