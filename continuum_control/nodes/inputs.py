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
One way in per input: each node declares its inputs, one :class:`InputPort` runs them.

An input is a table row (:class:`Input`): its topic, how a message parses, how its stamp
becomes a step (:data:`STEP_RULES`), its value gates, the order rule it must pass
(:data:`ORDER_RULES`) and what the node does with it then (``take``, the ``join`` slot,
``joined``, ``late``, ``then``). :class:`InputPort` subscribes to every row and runs each
message through the same path::

    parse -> step -> (answered already?) -> gates -> order -> take -> join -> joined | late
                                                                          -> then

and does the accounting of every drop on the way through the node's ``BadInputGuard``
(``guard.drop`` for a message that does not parse or whose stamp is refused,
``guard.reject`` for one a gate refuses: counted per gate); the order rules drop through
the node's ``NodeIdentity``. An input with ``mark_bad`` marks its step's slot of the
node's ``StepJoin`` bad when it is dropped (the controller: the step is answered, held):
a message that does not parse at the nearest step of its stamp (:func:`wire.nearest_step`,
as it is), one a gate refuses at its step unless a good value of that step is there.

No rclpy here (the node passes its subscribe function): the rules run with anything
shaped like a guard, an identity and a join (``test/test_inputs.py``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterable

from continuum_control.core.gates import Implausible
from continuum_control.wire import BadInput, nearest_step, stamp_ns, step_of

# ---------------------------------------------------------------------------- step rules
#: on the step grid and not too far ahead of the node's last step, or a far step both
#: parts of the plant's pair came with (``NodeIdentity.step_of``: the node rejoins there)
CHECKED = 'checked'
#: on the step grid (:func:`wire.step_of`, against no last step)
GRID = 'grid'
#: the nearest step (:func:`wire.nearest_step`, no grid check); a negative one is dropped
NEAREST = 'nearest'
#: no step: ``take`` gets the stamp [ns] itself (the plant matches a command by it)
STAMP = 'stamp'
#: no stamp at all (a latched matrix): ``take`` gets None
NO_STEP = 'none'
STEP_RULES = (CHECKED, GRID, NEAREST, STAMP, NO_STEP)

# --------------------------------------------------------------------------- order rules
#: a measurement of step k: one per step, in stamp order; the same one again (a
#: re-published measurement) passes again (``NodeIdentity.measurement_ok``; ``hold``)
MEASUREMENT = 'measurement'
#: a per-step input that is not a measurement (a reference, a command): not out of
#: order, not the same step with other values, lockstep not after the next step measured
#: (``NodeIdentity.per_step_ok``; ``hold``)
PER_STEP = 'per_step'
#: a status of ``owner``'s instance of this run, tied to a step near the node's
#: (``NodeIdentity.status_ok``: ``extra``, ``track_start``, ``sender``)
STATUS = 'status'
#: a command the node matches by its stamp: no order of its own (the input topics'
#: publishers are looked at, ``NodeIdentity.tick``)
COMMAND = 'command'
#: a latched value: the latest stands, no order
LATCHED = 'latched'
ORDER_RULES = (MEASUREMENT, PER_STEP, STATUS, COMMAND, LATCHED)


@dataclass(frozen=True)
class Input:
    """
    One input of a node (see the module docstring).

    ``parse(msg) -> value`` raises :class:`BadInput`; ``gates(k, value)`` raises
    :class:`gates.Implausible`; ``take(k, value)`` is the node's own part after the order
    check, returning the value to join or None (taken, or answered: nothing more);
    ``join``: the node's ``StepJoin`` slot the value goes into (then ``joined(k, value)``
    and the port's ``advance()``, or ``late(k, value)`` when the slot does not take the
    step any more); ``mark_bad``: a dropped message marks its step of slot ``join`` bad
    (default: the topic's slot); ``skip_answered``: a message of a step the slot does not
    take any more is ignored before its gates; ``then()``: once its gates passed, whatever
    the order check said (the estimator's catch-up of held inputs). ``hold``: offered a
    measurement or per-step input only too far ahead (``NodeIdentity``); ``owner``,
    ``extra(k, value)``, ``track_start()`` and ``sender(k, value)`` (what the status
    check reads, default the value): of a :data:`STATUS`.
    """

    topic: str
    parse: Callable[[Any], Any]
    step: str = CHECKED
    gates: Callable[[int, Any], Any] | None = None
    order: str = MEASUREMENT
    take: Callable[[Any, Any], Any] | None = None
    join: str | None = None
    joined: Callable[[int, Any], Any] | None = None
    late: Callable[[int, Any], Any] | None = None
    then: Callable[[], Any] | None = None
    mark_bad: bool = False
    skip_answered: bool = False
    hold: Callable[[str, int, Any, str], bool] | None = None
    owner: str | None = None
    extra: Callable[[int, Any], str | None] | None = None
    track_start: Callable[[], int | None] | None = None
    sender: Callable[[int, Any], Any] | None = None

    def __post_init__(self):
        if self.step not in STEP_RULES:
            raise ValueError(f'{self.topic}: step rule {self.step!r} not one of {STEP_RULES}')
        if self.order not in ORDER_RULES:
            raise ValueError(f'{self.topic}: order rule {self.order!r} not one of '
                             f'{ORDER_RULES}')
        if self.order == STATUS and self.owner is None:
            raise ValueError(f'{self.topic}: a status needs its owner')
        if (self.mark_bad or self.skip_answered) and self.slot is None:
            raise ValueError(f'{self.topic}: mark_bad / skip_answered need a join slot')
        if self.step in (STAMP, NO_STEP) and (self.join or self.order in (
                MEASUREMENT, PER_STEP, STATUS)):
            raise ValueError(f'{self.topic}: no step ({self.step}), nothing to join or order')

    @property
    def slot(self) -> str | None:
        """The join slot of this input (None: not joined by the port)."""
        return self.join


class InputPort:
    """
    Runs a node's inputs (see the module docstring).

    ``guard``: the node's ``BadInputGuard``; ``ident``: its ``NodeIdentity`` (the stamp
    check, the order rules); ``rate`` [Hz]; ``last()``: the node's last step (-1: none);
    ``join()``: its current ``StepJoin`` (a new run makes a new one); ``advance()``: the
    node's step function, called when the join changed (a value joined, a step marked
    bad).
    """

    def __init__(self, guard: Any, ident: Any, rate: float, inputs: Iterable[Input] = (),
                 last: Callable[[], int] = lambda: -1,
                 join: Callable[[], Any] | None = None,
                 advance: Callable[[], Any] = lambda: None):
        self.guard, self.ident, self.rate = guard, ident, float(rate)
        self.last, self.join, self.advance = last, join, advance
        self.inputs: dict[str, Input] = {}
        for inp in inputs:
            self.add(inp)

    def add(self, inp: Input) -> Input:
        if inp.topic in self.inputs:
            raise ValueError(f'{inp.topic}: declared twice')
        if inp.slot is not None and self.join is None:
            raise ValueError(f'{inp.topic}: joined into slot {inp.slot!r}, but no join')
        self.inputs[inp.topic] = inp
        return inp

    def subscribe(self, subscribe: Callable[[str, Callable], Any],
                  topics: Iterable[str] | None = None) -> dict[str, Any]:
        """
        Subscribe to the topic of each input: {topic: its subscription}.

        ``subscribe(topic, callback)`` for each input of ``topics`` (default all, in table order).
        """
        want = list(self.inputs) if topics is None else list(topics)
        return {t: subscribe(t, lambda msg, inp=self.inputs[t]: self.receive(inp, msg))
                for t in want}

    # ------------------------------------------------------------------ the path
    def receive(self, inp: Input | str, msg: Any) -> None:
        """Take a message on ``inp``'s topic: parse, step, gates, then :meth:`take`."""
        if isinstance(inp, str):
            inp = self.inputs[inp]
        if inp.order == STATUS and not self._owner_first(inp, msg):
            return
        try:
            value = inp.parse(msg)
        except Implausible as e:
            self.guard.reject(inp.topic, e)
            return
        except BadInput as e:
            self._dropped(inp, msg, str(e))
            return
        ok, k = self._step(inp, msg)
        if not ok:
            return
        if inp.skip_answered and not self.join().accepts(inp.slot, k):
            return
        if inp.gates is not None:
            try:
                inp.gates(k, value)
            except Implausible as e:
                self.guard.reject(inp.topic, e)
                if inp.mark_bad:
                    j = self.join()
                    if not j.has(inp.slot, k) and j.mark_bad(inp.slot, k, f'implausible {e}'):
                        self.advance()
                return
            except BadInput as e:
                self.guard.drop(inp.topic, str(e))
                return
        self.take(inp, k, value)
        if inp.then is not None:
            inp.then()

    def take(self, inp: Input | str, k: Any, value: Any) -> None:
        """
        Take a parsed, gated value of step ``k`` (a held one, too).

        In turn: the order check, the node's ``take``, the join.
        """
        if isinstance(inp, str):
            inp = self.inputs[inp]
        if not self._in_order(inp, k, value):
            return
        if inp.take is not None:
            value = inp.take(k, value)
            if value is None:
                return
        if inp.slot is None:
            return
        if self.join().put(inp.slot, k, value):
            if inp.joined is not None:
                inp.joined(k, value)
            self.advance()
        elif inp.late is not None:
            inp.late(k, value)

    # ------------------------------------------------------------------ the rules
    def _owner_first(self, inp: Input, msg: Any) -> bool:
        """
        Return a status's sender before its content.

        The ``run_id`` and ``instance`` keys read from the message as it is, and one that is not
        this run's owner dropped before anything else is parsed (a stray status with a NaN J is a
        stranger's, not a bad step of this run). A message without them goes on to the parser
        (which names what is wrong with it).
        """
        ids = getattr(self.ident, 'ids', None)
        if ids is None:
            return True
        try:
            st = msg.status[0]
            vals = {kv.key: kv.value for kv in st.values
                    if kv.key in ('run_id', 'instance')}
        except (AttributeError, IndexError, TypeError):
            return True
        if 'instance' not in vals:
            return True
        why = ids.status_problem(inp.owner, str(vals.get('run_id', '')),
                                 str(vals['instance']))
        if why is None:
            return True
        self.guard.drop(inp.topic, f'status {why}')
        return False

    def _dropped(self, inp: Input, msg: Any, reason: str) -> None:
        """
        Record a message that does not parse as dropped.

        ``mark_bad``: its stamp's nearest step (as it is, if it has one) marked bad.
        """
        self.guard.drop(inp.topic, reason)
        if not inp.mark_bad:
            return
        try:
            k = nearest_step(stamp_ns(msg.header.stamp), self.rate)
        except (AttributeError, TypeError, ValueError):
            return
        if self.join().mark_bad(inp.slot, k, reason):
            self.advance()

    def _step(self, inp: Input, msg: Any) -> tuple[bool, Any]:
        """Return (False, None) when the stamp is refused (dropped, counted), else (True, k)."""
        rule, topic = inp.step, inp.topic
        if rule == CHECKED:
            k = self.ident.step_of(topic, msg, self.rate, self.last())
            return k is not None, k
        if rule == NO_STEP:
            return True, None
        stamp = msg.header.stamp
        if rule == STAMP:
            return True, stamp_ns(stamp)
        if rule == NEAREST:
            k = nearest_step(stamp_ns(stamp), self.rate)
            if k < 0:
                self.guard.drop(topic, f'negative stamp {stamp}')
                return False, None
            return True, k
        try:   # GRID
            return True, step_of(stamp_ns(stamp), self.rate, -1)
        except BadInput as e:
            self.guard.drop(topic, str(e))
            return False, None

    def _in_order(self, inp: Input, k: Any, value: Any) -> bool:
        rule, ident = inp.order, self.ident
        if rule == MEASUREMENT:
            return ident.measurement_ok(inp.topic, k, value, inp.hold)
        if rule == PER_STEP:
            return ident.per_step_ok(inp.topic, k, value, inp.hold)
        if rule == STATUS:
            extra = None if inp.extra is None else inp.extra(k, value)
            ts = None if inp.track_start is None else inp.track_start()
            st = value if inp.sender is None else inp.sender(k, value)
            return ident.status_ok(inp.topic, inp.owner, st, self.last(), extra, ts)
        if rule == COMMAND:
            ident.tick()
        return True
