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

"""The recorded run shipped in bags/sample loads, scores and reproduces in process."""
from pathlib import Path

from continuum_control.analysis import bagio
from continuum_control.analysis.runs import load_run
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.params import validate
from continuum_control.topics import ALL_TOPICS, RECORDED, TOPICS
import numpy as np
import pytest


def bag_name(name: str) -> str:
    """Return the absolute name a table topic has in a bag."""
    return name if name.startswith('/') else '/' + name


SAMPLE = Path(__file__).resolve().parents[1] / 'bags' / 'sample'


def test_sample_bag_is_complete_and_scores():
    if not SAMPLE.exists():
        pytest.fail('bags/sample is missing: python3 dev.py exec python tools/make_sample_bag.py')
    assert sum(f.stat().st_size for f in SAMPLE.iterdir()) < 2e6
    bag = bagio.load(SAMPLE, warn=False)
    # recorded before the plant published the true tensions: that topic may be absent
    older = bag.missing() == ['ground_truth/joint_states']
    assert older or bag.missing() == []
    assert not bag.truncated
    run = load_run(SAMPLE, warn=False)
    s = run.score
    assert run.cfg['plant'] == 'mechanics' and run.cfg['estimate_stiffness']
    assert s.converged and s.deviation.mean < 0.1 and s.tension_violations == 0
    assert not s.failed and s.tip_source == 'true'
    if older:   # no true tensions: the measured ones are scored, and the score says so
        assert run.log.tau_true is None and s.tension_source == 'measured'
        assert s.measured_tension_violations == s.tension_violations
    else:
        assert s.tension_source == 'true'
    # the same configuration in one process gives the same tip trajectory
    cfg = validate({k: run.cfg[k] for k in run.cfg})
    log = run_closed_loop(cfg)
    np.testing.assert_allclose(run.log.x[run.log.tracking], log.x[log.tracking], atol=1e-12)
    # every topic a node publishes (the table, the run state, the nodes' reports) and the
    # ones the recorder adds; an older sample (before the run state and the reports were
    # recorded) has the table's only
    names = {bag_name(t.name) for t in ALL_TOPICS + RECORDED}
    table = {bag_name(t.name) for t in TOPICS}
    assert set(bag.topics) in (names, table - ({'/ground_truth/joint_states'} if older
                                               else set())), sorted(set(bag.topics) ^ names)


def test_sample_bag_loads_without_a_note():
    """
    ``analyze bags/sample`` opens with no warning.

    The sample records every parameter of the table and every step (regenerate it with
    tools/make_sample_bag.py when the table grows: this test says so).
    """
    run = load_run(SAMPLE, warn=False)
    assert run.notes == [], ('bags/sample is stale, regenerate it: python3 dev.py exec '
                             f'python tools/make_sample_bag.py ({run.notes})')
    assert run.missing == []
