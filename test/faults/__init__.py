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
The fault suite: hostile-but-realistic probes of the package.

Each with the safe outcome it must have (issue #9).

A probe is a function registered with :func:`probe`. It gets a fresh temporary
directory and returns an :class:`Outcome`: whether the safe outcome was observed, and a
short line saying what was observed. ``test/test_faults.py`` runs every probe as a test
(a failed probe fails the test with its observation); ``tools/fault_table.py`` runs them
all and prints the table (probe, expected, observed).

Probes live in the modules of this package, one per area (``gates``, ``identity``,
``processes``, ``bags``, ``cli``); :func:`load_all` imports them. A probe that starts
real processes is registered with ``processes=True`` (it then runs under the pytest
marker of the same name, and ``fault_table.py --fast`` skips it).
"""
from __future__ import annotations

from dataclasses import dataclass
import importlib
from pathlib import Path
import pkgutil
from typing import Callable


@dataclass(frozen=True)
class Outcome:
    """
    What a probe saw: ``ok`` is True when the safe outcome was observed.

    ``observed`` says what happened in one short line (shown in the table).
    """

    ok: bool
    observed: str


@dataclass(frozen=True)
class Probe:
    area: str                    # gates, identity, processes, bags, cli
    name: str                    # short, unique within the area
    expected: str                # the safe outcome, one line
    run: Callable[[Path], Outcome]
    processes: bool = False      # starts real processes (slow)
    ros: bool = False            # starts rclpy nodes in this process
    shares: str = ''             # the name of a run it shares with other probes (one worker)

    @property
    def id(self) -> str:  # noqa: A003 (the probe's id, as pytest's ids)
        return f'{self.area}/{self.name}'


PROBES: list[Probe] = []


def probe(area: str, name: str, expected: str, *, processes: bool = False,
          ros: bool = False, shares: str = ''):
    """
    Register the decorated ``fn(tmp_path) -> Outcome`` as a probe.

    ``shares``: the name of a run computed once per test process and read by every probe that
    names it (the suite runs those in one worker).
    """
    def deco(fn: Callable[[Path], Outcome]):
        p = Probe(area, name, expected, fn, processes=processes, ros=ros, shares=shares)
        if any(q.id == p.id for q in PROBES):
            raise ValueError(f'probe {p.id} registered twice')
        PROBES.append(p)
        return fn
    return deco


def check(ok: bool, observed: str) -> Outcome:
    """``Outcome(bool(ok), observed)``, the observation cut to one line of 200 chars."""
    line = ' '.join(str(observed).split())
    return Outcome(bool(ok), line if len(line) <= 200 else line[:197] + '...')


def load_all() -> list[Probe]:
    """Import every probe module of this package; the registered probes, in order."""
    for info in sorted(pkgutil.iter_modules([str(Path(__file__).parent)]),
                       key=lambda i: i.name):
        importlib.import_module(f'{__name__}.{info.name}')
    return list(PROBES)
