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
The bringup restarts a recorder that writes nothing while the graph goes on.

Seen once in CI: a restarted recorder subscribed to every topic and then heard nothing.
"""
from __future__ import annotations

from continuum_control.bringup.supervision import _flush_period, RecorderWatch


def test_a_silent_recorder_is_named_once_the_graph_went_on_long_enough(tmp_path):
    f = tmp_path / 'run_0.mcap'
    f.write_bytes(b'x' * 10)
    w = RecorderWatch(tmp_path, silent=15.0, steps=50)
    assert w.check(0.0, 100) is None                 # the first look: the baseline
    assert w.check(14.9, 400) is None                # not long enough
    assert w.check(20.0, 120) is None                # long, but the graph made 20 steps
    why = w.check(20.0, 150)
    assert why and 'wrote nothing to run_0.mcap for 20 s while the graph made 50 steps' in why


def test_a_growing_or_new_file_is_a_recorder_at_work(tmp_path):
    f = tmp_path / 'run_0.mcap'
    f.write_bytes(b'x')
    w = RecorderWatch(tmp_path, silent=15.0, steps=50)
    w.check(0.0, 0)
    f.write_bytes(b'xx')                              # a flush
    assert w.check(16.0, 500) is None
    (tmp_path / 'run_1.mcap').write_bytes(b'x')       # restarted into its next file
    assert w.check(32.0, 1000) is None
    assert w.check(48.0, 1500) is not None


def test_the_flush_period_comes_from_the_params_file(tmp_path):
    p = tmp_path / 'params.yaml'
    p.write_text('/**/recorder:\n  ros__parameters:\n    flush_period: 8.0\n')
    assert _flush_period(p) == 8.0
    p.write_text('/**/plant:\n  ros__parameters:\n    rate: 100.0\n')
    assert _flush_period(p) == 0.5
    assert _flush_period(tmp_path / 'missing.yaml') == 0.5
