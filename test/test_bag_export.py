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
The RunLog exporter (bag.export) writes through the recorder's BagSink and encoder.

A RunLog exported and read back by ``analysis.runs.load_run`` gives the same arrays, exactly, and
the same score.
"""
import dataclasses

from continuum_control.analysis import runs
from continuum_control.bag import export
from continuum_control.core.loop import run_closed_loop
from continuum_control.core.scoring import score_log
import numpy as np
import pytest
import yaml

ARRAYS = ('k', 'y', 'dy', 'x', 'x_true', 'x_d', 'tau', 't_bb', 'qp_code', 'est_code', 'J',
          'K', 'phase')


@pytest.mark.parametrize('path', ['square', 'circle'])
def test_round_trip_gives_the_same_arrays_and_score(tmp_path, path):
    log = run_closed_loop({'path': path, 'max_steps': 150})
    bag = export.write_run_bag(tmp_path / path, log)
    run = runs.load_run(bag, warn=False)
    for name in ARRAYS:
        want, got = np.asarray(getattr(log, name)), np.asarray(getattr(run.log, name))
        assert got.shape == want.shape, name
        assert np.array_equal(got, want, equal_nan=True), name
    assert (dataclasses.asdict(run.score) == dataclasses.asdict(score_log(log, run.score
                                                                          .step_rate_hz)))


def test_written_by_the_recorders_sink(tmp_path):
    log = run_closed_loop({'path': 'square', 'max_steps': 20})
    bag = export.write_run_bag(tmp_path / 'r', log)
    assert [f.name for f in bag.glob('*.mcap')] == ['r_0.mcap']      # BagSink's file name
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert runs.write_run_bag is export.write_run_bag                   # the old name
