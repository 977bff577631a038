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
The per-step input join of a node: inputs buffered by step, until the step is answered.

A node of the graph answers step k once the inputs of step k have come, in whatever
order they arrive: the controller needs ``tip`` and ``joint_states`` k (and, while
tracking, ``reference`` k and ``jacobian_estimator/status`` k), the estimator ``tip``
and ``joint_states`` k and ``command`` / ``controller/status`` k-1. :class:`StepJoin`
holds them, one slot per input, keyed by step:

- a slot has a ``lag``: 0 for the inputs of the step itself, 1 for those of the step
  before (the estimator's command k-1): a slot of lag L takes steps ``k > last - L``
  (``last``: the last step answered) and keeps them until step ``k + L`` is answered;
- ``required`` slots decide when a step is complete (:meth:`complete`): each holds a
  value or a bad mark for it (a dropped message stamped k: the step is answered, held);
- :meth:`mark_bad` / :meth:`bad_at` say which inputs of a step were dropped and why; a
  good value of the same slot and step clears the mark; :meth:`missing` names the ones
  that have neither;
- :meth:`done` answers a step: ``last`` moves on and everything older goes;
  :meth:`drop` forgets one step (realtime: a newer measurement came first);
- :meth:`first_seen` remembers when a step was first looked at (for timeouts).

Plain Python, no ROS: the nodes keep the timing policy (lockstep waits, realtime newest
first, answers from cache), the join only the bookkeeping.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping


class StepJoin:
    """
    Inputs by step (see the module docstring).

    ``slots``: name -> lag (0 or 1) of every input; ``required``: the slots a step needs
    (a value or a bad mark each) to be complete.
    """

    def __init__(self, slots: Mapping[str, int], required: Iterable[str]):
        self.lags = dict(slots)
        self.required = tuple(required)
        unknown = [r for r in self.required if r not in self.lags]
        if unknown:
            raise ValueError(f'required slots {unknown} are not slots {list(self.lags)}')
        self.values: dict[str, dict[int, Any]] = {name: {} for name in self.lags}
        self.bad: dict[int, dict[str, str]] = {}
        self.seen: dict[int, float] = {}
        self.last = -1     # last step answered (-1: none)

    # ------------------------------------------------------------------ input
    def accepts(self, name: str, k: int) -> bool:
        """Whether slot ``name`` takes step ``k`` now (not answered yet, lag allowing)."""
        return k > self.last - self.lags[name]

    def put(self, name: str, k: int, value: Any) -> bool:
        """
        Store ``value`` for step ``k``; a bad mark of the same slot and step goes.

        False (nothing stored) when the slot does not take ``k`` any more.
        """
        if not self.accepts(name, k):
            return False
        self.values[name][k] = value
        marks = self.bad.get(k)
        if marks is not None:
            marks.pop(name, None)
            if not marks:
                del self.bad[k]
        return True

    def mark_bad(self, name: str, k: int, reason: str) -> bool:
        """
        Input ``name`` of step ``k`` was dropped because of ``reason``.

        False when the step is answered already (nothing marked).
        """
        if k <= self.last:
            return False
        self.bad.setdefault(k, {})[name] = reason
        return True

    # ------------------------------------------------------------------ queries
    def get(self, name: str, k: int, default: Any = None) -> Any:
        return self.values[name].get(k, default)

    def has(self, name: str, k: int) -> bool:
        return k in self.values[name]

    def bad_at(self, k: int, names: Iterable[str] | None = None) -> dict[str, str]:
        """{slot: reason} of the dropped inputs of step ``k`` (only ``names`` if given)."""
        marks = self.bad.get(k, {})
        if names is None:
            return dict(marks)
        return {n: r for n, r in marks.items() if n in names}

    def missing(self, k: int, names: Iterable[str] | None = None) -> list[str]:
        """
        Return the slots with neither a value nor a bad mark for step ``k``.

        ``names``: the slots to look at, default the required ones.
        """
        marks = self.bad.get(k, {})
        return [n for n in (self.required if names is None else names)
                if k not in self.values[n] and n not in marks]

    def fill(self, name: str, value: Any, where: str) -> None:
        """
        Put ``value`` as input ``name`` of every open step that has ``where`` but not ``name``.

        An open step is one after :attr:`last` that is not marked bad. This fills in, for example,
        the tip of a step the tracker did not see.
        """
        for k in [k for k in self.values[where] if k > self.last and not self.has(name, k)
                  and k not in self.bad]:
            self.put(name, k, value)

    def complete(self) -> list[int]:
        """
        Return steps not answered yet whose required inputs are all there (good or bad).

        Oldest first.
        """
        steps = set(self.bad)
        for name in self.required:
            steps |= set(self.values[name])
        return sorted(k for k in steps if k > self.last and not self.missing(k))

    def first_seen(self, k: int, now: float) -> float:
        """When step ``k`` was first looked at (``now`` the first time)."""
        return self.seen.setdefault(k, now)

    # ------------------------------------------------------------------ forgetting
    def drop(self, k: int) -> None:
        """Forget step ``k`` of the required slots, its bad marks and first-seen time."""
        for name in self.required:
            self.values[name].pop(k, None)
        self.bad.pop(k, None)
        self.seen.pop(k, None)

    def done(self, k: int) -> None:
        """
        Step ``k`` is answered: ``last = k``; a slot of lag L keeps only steps > k - L.

        Bad marks and first-seen times of steps <= k go.
        """
        self.last = k
        for name, buf in self.values.items():
            keep_from = k + 1 - self.lags[name]
            for s in [s for s in buf if s < keep_from]:
                del buf[s]
        for d in (self.bad, self.seen):
            for s in [s for s in d if s <= k]:
                del d[s]
