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
A run is one directory: the bag's files, the run's params.yaml and the nodes' logs/.

The writer accepts a run directory that holds the params and logs already; the reader
(load, inspect, iter_raw) ignores the extra files; older runs (params and logs beside the
bag) still load, and analyze / report skip those two paths.
"""
from __future__ import annotations

from continuum_control import bag as bagpkg
from continuum_control.analysis import cli, report, runs
from continuum_control.bag.locate import beside_a_bag
from continuum_control.core.loop import run_closed_loop
import pytest

STRING = bytes([0, 1, 0, 0, 2, 0, 0, 0, 120, 0])  # std_msgs/String 'x'


def _run_dir(tmp_path):
    d = tmp_path / 'run1'
    (d / 'logs').mkdir(parents=True)
    (d / 'params.yaml').write_text('recorder:\n  ros__parameters: {run_name: run1}\n')
    (d / 'logs' / 'recorder.log').write_text('$ recorder\n')
    return d


def test_the_sink_writes_into_a_run_directory_and_the_reader_ignores_the_rest(tmp_path):
    d = _run_dir(tmp_path)
    with bagpkg.BagSink(d, fsync=False) as sink:
        sink.add_topic('/a', 'std_msgs/msg/String', [bagpkg.qos_dict()])
        for i in range(5):
            sink.write('/a', STRING, 1000 + i)
    assert (d / 'params.yaml').exists() and (d / 'logs' / 'recorder.log').exists()
    b = bagpkg.load(d)
    assert b.warnings == [] and b.files == [d / 'run1_0.mcap']
    assert list(b.topics['/a'].strings['data']) == ['x'] * 5
    assert bagpkg.inspect(d).counts == {'/a': 5}
    assert [m.log_time for m in bagpkg.iter_raw(d)] == list(range(1000, 1005))
    with pytest.raises(bagpkg.BagError, match='exists already'):
        bagpkg.BagSink(d)  # it holds a bag now


def _scored_bag(tmp_path):
    log = run_closed_loop({'path': 'square', 'laps': 0.3})   # converges: analyze exits 0
    return runs.write_run_bag(tmp_path / 'run2', log)


def test_older_runs_with_files_beside_load_and_are_skipped(tmp_path, capsys):
    bag = _scored_bag(tmp_path)
    params = tmp_path / 'run2.params.yaml'
    params.write_text('controller: {}\n')
    (tmp_path / 'run2.logs').mkdir()
    (tmp_path / 'run2.logs' / 'plant.log').write_text('plant\n')
    assert beside_a_bag(params) and beside_a_bag(tmp_path / 'run2.logs')
    assert not beside_a_bag(bag) and not beside_a_bag(tmp_path / 'other.params.yaml')
    paths = [str(p) for p in sorted(tmp_path.iterdir())]   # as the shell expands bags/*
    assert len(paths) == 3
    assert runs.load_run(bag, warn=False).score.steps > 0
    assert cli.main(['info', *paths]) == 0
    assert cli.main(paths) == 0
    err = capsys.readouterr().err
    assert 'not a bag' not in err and 'not an MCAP' not in err
    page, failures = report.write_report(paths, tmp_path / 'out' / 'r.html')
    assert failures == [] and page.exists()


def test_a_run_directory_with_params_and_logs_scores(tmp_path, capsys):
    bag = _scored_bag(tmp_path)
    (bag / 'params.yaml').write_text('controller: {}\n')
    (bag / 'logs').mkdir()
    (bag / 'logs' / 'plant.log').write_text('plant\n')
    assert cli.main([str(bag)]) == 0
    assert 'not a bag' not in capsys.readouterr().err
