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

"""The parameter table against config/defaults.yaml, and validate()'s refusals."""
from __future__ import annotations

from pathlib import Path

from continuum_control.core import params, paramsfile
from continuum_control.core.params import ConfigError
import pytest

DEFAULTS_YAML = Path(__file__).resolve().parents[1] / 'config' / 'defaults.yaml'


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (isinstance(a, (list, tuple)) and isinstance(b, (list, tuple))
                and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b)))
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return type(a) is type(b) and a == pytest.approx(b, rel=1e-12, abs=0.0)
    return a == b


def test_defaults_yaml_has_exactly_the_table_per_node():
    sections = paramsfile.load_yaml(DEFAULTS_YAML)
    # one section per node of the graph: the recorder's holds the whole table
    assert set(sections) == {*params.NODES, 'recorder'}, 'one section per node of the graph'
    for node in sections:
        want = {p.name: p.default for p in (params.TABLE if node == 'recorder'
                                            else params.node_params(node))}
        got = sections[node]
        missing = sorted(set(want) - set(got))
        extra = sorted(set(got) - set(want))
        assert not missing and not extra, f'{node}: missing {missing}, not in the table {extra}'
        wrong = {n: (got[n], want[n]) for n in want if not _same(got[n], want[n])}
        assert not wrong, f'{node}: value (yaml, table) differs: {wrong}'


def test_defaults_yaml_validates_and_equals_the_defaults():
    cfg = paramsfile.config_from_yaml(DEFAULTS_YAML)
    assert cfg == params.defaults()
    assert params.validate() == params.defaults()


def test_every_param_is_documented_and_its_default_is_valid():
    names = [p.name for p in params.TABLE]
    assert len(names) == len(set(names)), 'parameter names are unique'
    for p in params.TABLE:
        assert isinstance(p.unit, str), p.name
        assert isinstance(p.description, str) and len(p.description.strip()) >= 10, p.name
        assert p.nodes and set(p.nodes) <= set(params.NODES), p.name
        if p.kind in ('int', 'float', 'float_array'):
            assert p.low is not None and p.high is not None and p.low <= p.high, (
                f'{p.name}: a number needs a range')
        if p.kind == 'str':
            assert (p.choices and p.default in p.choices) or p.pattern, \
                f'{p.name}: a string needs choices or a pattern'
    # every default passes its own rule (validate() checks all of them)
    params.validate({p.name: p.default for p in params.TABLE})


def _outside(p: params.Param) -> float:
    """Return a value below the range of ``p``."""
    step = max(1.0, abs(p.low)) if p.kind != 'int' else 1
    return p.low - step


@pytest.mark.parametrize('p', [p for p in params.TABLE if p.low is not None],
                         ids=lambda p: p.name)
def test_validate_refuses_out_of_range_naming_value_and_rule(p):
    bad = _outside(p)
    if p.kind == 'float_array':
        n = p.length if p.length is not None else len(params.defaults()['tau0'])
        value = [float(bad)] + [float(v) for v in p.default][1:n]
        where = f'{p.name}[0]'
    else:
        value = int(bad) if p.kind == 'int' else float(bad)
        where = p.name
    with pytest.raises(ConfigError) as e:
        params.validate({p.name: value})
    msg = str(e.value)
    assert where in msg
    assert f'{float(bad):g}' in msg, msg
    assert f'must be in [{p.low:g}, {p.high:g}]' in msg


@pytest.mark.parametrize('p', [p for p in params.TABLE if p.choices], ids=lambda p: p.name)
def test_validate_refuses_a_choice_not_in_the_list(p):
    with pytest.raises(ConfigError) as e:
        params.validate({p.name: 'no_such_choice'})
    msg = str(e.value)
    assert p.name in msg and "'no_such_choice'" in msg and 'must be one of' in msg
    for c in p.choices:
        assert c in msg


@pytest.mark.parametrize('values, parts', [
    ({'tau_min': 2.0, 'tau_max': 1.0},
     ['tau_min = 2 N', 'tau_max = 1 N', 'rule tau_min < tau_max']),
    ({'travel_min': [-0.1, 0.0, -0.02], 'travel_max': [0.1, 0.0, 0.02]},
     ['travel_min[1] = 0 m', 'travel_max[1] = 0 m', 'rule y_min < y_max']),
    ({'tau0': [1.65, 0.1, 1.65]}, ['tau0[1] = 0.1 N', 'rule tau_min <= tau0 <= tau_max']),
    ({'wall_normal': [0.0, 0.0]}, ['wall_normal', 'rule ||wall_normal|| > 0']),
    ({'dy_max': [0.001, 0.001]}, ['dy_max has 2 values', 'needs 3']),
    ({'wall_point': [0.0, 0.0, 0.0]}, ['wall_point has 3 values', 'needs 2']),
], ids=['tau_limits', 'travel', 'tau0_in_limits', 'wall_normal', 'array_length',
        'fixed_length'])
def test_validate_refuses_broken_relations(values, parts):
    with pytest.raises(ConfigError) as e:
        params.validate(values)
    msg = str(e.value)
    for part in parts:
        assert part in msg, f'{part!r} not in {msg!r}'


def test_validate_refuses_unknown_names_and_wrong_types():
    with pytest.raises(ConfigError, match='tau_mni: unknown parameter'):
        params.validate({'tau_mni': 1.0})
    with pytest.raises(ConfigError, match=r"rate = 'fast': expected float"):
        params.validate({'rate': 'fast'})
    with pytest.raises(ConfigError, match='max_steps = 2.5: expected int'):
        params.validate({'max_steps': 2.5})
    with pytest.raises(ConfigError, match='wall_enabled'):
        params.validate({'wall_enabled': 'maybe'})
    with pytest.raises(ConfigError, match=r'rate = nan: must be finite'):
        params.validate({'rate': float('nan')})


def test_validate_lists_every_problem_at_once():
    with pytest.raises(ConfigError) as e:
        params.validate({'rate': 0.0, 'path_size': 9.0, 'path': 'hexagon'})
    msg = str(e.value)
    assert 'rate = 0 Hz' in msg and 'path_size = 9 m' in msg and "'hexagon'" in msg


def test_node_params_cover_the_table():
    declared = {p.name for node in params.NODES for p in params.node_params(node)}
    assert declared == set(params.PARAMS)
