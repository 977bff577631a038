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

"""Every probe of the fault suite (``test/faults/``) must observe its safe outcome."""
from __future__ import annotations

from faults import load_all
import pytest

PROBES = load_all()


def _marks(p):
    marks = []
    if p.shares:   # probes reading one shared run: in one worker under pytest-xdist
        marks.append(pytest.mark.xdist_group(p.shares))
    if p.processes:
        marks.append(pytest.mark.processes)
    if p.ros or p.processes:
        marks.append(pytest.mark.ros)
    return marks


@pytest.mark.parametrize('probe', [pytest.param(p, id=p.id, marks=_marks(p)) for p in PROBES])
def test_fault_probe(probe, tmp_path):
    outcome = probe.run(tmp_path)
    assert outcome.ok, f'{probe.id}: expected {probe.expected}; observed {outcome.observed}'


def test_the_suite_covers_every_area():
    areas = {p.area for p in PROBES}
    assert {'gates', 'identity', 'processes', 'bags', 'cli'} <= areas, areas
