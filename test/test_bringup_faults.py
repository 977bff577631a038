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
An exception inside the bringup's observer ends the run with a FAILED line.

The nodes stopped, the bag finalised and the score of what was recorded; the help's examples.
"""
from __future__ import annotations

from continuum_control import bringup
import pytest


@pytest.mark.processes
def test_an_observer_exception_fails_the_run_and_scores_the_bag(
        tmp_path, monkeypatch, capsys):
    pytest.importorskip('rclpy')
    from continuum_control.analysis import runs

    spin = bringup.Observer.spin

    def broken_spin(self, seconds):
        spin(self, seconds)
        if self.step >= 30:  # as seen once in about 30 runs (pybind11, from spin_once)
            raise RuntimeError("Unable to convert call argument '0' to Python object")

    monkeypatch.setattr(bringup.Observer, 'spin', broken_spin)
    code = bringup.main(['--path', 'circle', '--max-steps', '2000', '--out', str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 1, out + err
    assert ('FAILED: circle: observer error: RuntimeError: Unable to convert call argument '
            "'0' to Python object") in err, err
    assert 'scores (read back from the bags):' in out, out
    bag = next(d for d in tmp_path.iterdir() if d.is_dir())
    assert (bag / 'metadata.yaml').exists()  # finalised
    run = runs.load_run(bag, warn=False)
    assert len(run.log) > 10 and run.log.k[0] == 0


def test_help_examples_are_ros2_run():
    text = bringup.make_parser().format_help()
    assert 'ros2 run continuum_control bringup --path circle' in text
    assert 'python3 dev.py run' in text
    examples = text.split('examples:')[1].split('what you get')[0].splitlines()
    assert not [ln for ln in examples if ln.startswith('  python -m')]
