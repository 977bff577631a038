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
A run's data in one call (analysis/tables.py).

The signals of the sample bag by name, their CSV files read back equal to the run (a round trip), a
DataFrame where pandas is, ``analyze --csv``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rosbags')

from continuum_control.analysis import load_run, read_csv, signal_columns  # noqa: E402, I100
from continuum_control.analysis.cli import main as analyze  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / 'bags' / 'sample'


@pytest.fixture(scope='module')
def run():
    return load_run(SAMPLE, warn=False)


def test_the_signals_are_the_runs_arrays_by_name(run):
    sig = run.signals()
    log = run.log
    assert {'tip', 'tip_true', 'reference', 'actuators', 'tensions', 'command',
            'status'} <= set(sig)
    np.testing.assert_array_equal(sig['tip']['x_lat'], log.x[:, 0])
    np.testing.assert_array_equal(sig['tip']['x_ax'], log.x[:, 1])
    for j, name in enumerate(run.cfg.actuator_names):
        np.testing.assert_array_equal(sig['tensions'][name], log.tau[:, j])
        np.testing.assert_array_equal(sig['command'][name], log.dy[:, j])
    np.testing.assert_array_equal(sig['status']['step_code'], log.qp_code)
    cols = signal_columns(run)
    assert 'tip.x_lat' in cols and 'tensions.tendon_left' in cols and 'k' in cols
    assert all(len(v) == len(log.t) for v in cols.values())


def test_csv_files_read_back_equal_to_the_run(run, tmp_path):
    files = run.to_csv(tmp_path)
    assert {f.name for f in files} >= {'tip.csv', 'tensions.csv', 'status.csv'}
    for f in files:
        back = read_csv(f)
        want = run.signals()[f.stem]
        assert list(back) == list(want)
        for c, v in want.items():
            np.testing.assert_array_equal(back[c], np.asarray(v, dtype=float), err_msg=c)


def test_to_dataframe_where_pandas_is(run):
    pd = pytest.importorskip('pandas')
    df = run.to_dataframe()
    assert isinstance(df, pd.DataFrame) and len(df) == len(run.log.t)
    np.testing.assert_array_equal(df['tip.x_lat'].to_numpy(), run.log.x[:, 0])


def test_analyze_csv_writes_one_directory_per_run(tmp_path, capsys):
    assert analyze([str(SAMPLE), '--csv', str(tmp_path / 'csv')]) == 0
    out = capsys.readouterr().out
    assert 'CSV files in' in out
    got = sorted(p.name for p in (tmp_path / 'csv' / 'sample').iterdir())
    assert 'tip.csv' in got and 'tensions.csv' in got


def test_the_readme_example_runs_as_written(tmp_path, monkeypatch):
    """The README's "Data in one call" block, run as it is written (in a scratch dir)."""
    import re

    text = (Path(__file__).resolve().parents[1] / 'README.md').read_text()
    block = re.search(r'\*\*Data in one call\*\*.*?```python\n(.*?)```', text, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'bags').symlink_to(SAMPLE.parent)
    scope: dict = {}
    exec(compile(block, 'README.md', 'exec'), scope)   # noqa: S102 - the README's own code
    assert (tmp_path / 'out' / 'tip.csv').exists() and len(scope['df']) > 0
