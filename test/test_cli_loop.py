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

"""The ``loop`` command: prints the score table; refuses a bad config with exit 2."""
from continuum_control.cli.loop import main


def test_loop_prints_scores(capsys):
    assert main(['--path', 'square', '--set', 'max_steps=120', '--quiet']) == 0
    out = capsys.readouterr().out
    assert 'square' in out and 'deviation mean / rms [mm]' in out and 'QP status' in out


def test_loop_refuses_a_broken_rule(capsys):
    assert main(['--set', 'tau_min=5', '--quiet']) == 2
    err = capsys.readouterr().err
    assert 'tau_min = 5 N' in err and 'tau_min < tau_max' in err
    assert main(['--set', 'nonsense', '--quiet']) == 2


def _spatial_file(tmp_path):
    from continuum_control.core import params, paramsfile
    import yaml

    n, na = 4, 5
    cfg = params.validate({
        'task_space': 'spatial', 'tendon_angles': [0.0, 90.0, 180.0, 270.0],
        'tau0': [1.65] * na, 'plant_stiffness': [90.0] + [400.0] * n,
        'stiffness': [90.0] + [400.0] * n, 'dy_max': [1e-3] * na, 'dy_min': [-1e-3] * na,
        'travel_min': [-0.1] + [-0.02] * n, 'travel_max': [0.1] + [0.02] * n,
        'probe_delta': [5e-4] + [2e-5] * n, 'probe_delta_max': [1e-2] + [2e-3] * n,
        'actuator_step_max': [1e-2] + [2e-3] * n, 'path_size': 0.04})
    f = tmp_path / 'spatial.yaml'
    f.write_text(yaml.safe_dump(paramsfile.to_yaml_sections(cfg)))
    return f


def test_loop_path_takes_every_path_of_the_table(capsys, tmp_path):
    from continuum_control.cli.loop import build_parser
    from continuum_control.core.paths import PATHS, SPATIAL_PATHS
    for name in (*PATHS, 'all'):
        assert build_parser().parse_args(['--path', name]).path == name
    # a 3-D path on the planar default: one line, exit 2, nothing run
    assert main(['--path', 'helix', '--quiet']) == 2
    err = capsys.readouterr().err
    assert err.strip() == 'loop: invalid configuration: path = helix: a 3-D path, needs ' \
                          'task_space = spatial'
    # with a spatial --config it runs and scores
    f = _spatial_file(tmp_path)
    assert main(['--config', str(f), '--path', SPATIAL_PATHS[0], '--set', 'max_steps=120',
                 '--quiet']) == 0
    out = capsys.readouterr().out
    assert 'helix' in out and 'tendon 4 min / max [N]' in out
