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
ROS parameters from the parameter table (:mod:`continuum_control.core.params`).

The descriptors, the declaration of a node's section with its start values checked against the
table's rules, and the live re-validation of every change.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

from continuum_control.core import params, robot
from continuum_control.core.params import Config, ConfigError, Param
from continuum_control.nodes.qos import drop_default_event_handlers
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter


class NodeConfigError(ConfigError):
    """
    A node's configuration breaks a rule of the table; the message says which.

    ``logged`` is true when the node already logged the message (``run_node`` then does not
    print it a second time).
    """

    def __init__(self, message: str, logged: bool = False):
        super().__init__(message)
        self.logged = logged


_ROS_TYPE = {
    'bool': ParameterType.PARAMETER_BOOL,
    'int': ParameterType.PARAMETER_INTEGER,
    'float': ParameterType.PARAMETER_DOUBLE,
    'str': ParameterType.PARAMETER_STRING,
    'float_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
}


def _unit_text(p: Param) -> str:
    if p.kind in ('str', 'bool'):
        return ''
    return f' [{p.unit}]' if p.unit else ' [dimensionless]'


def descriptor_for(p: Param, read_only: bool | None = None) -> ParameterDescriptor:
    """
    Return the ROS parameter descriptor of a table entry.

    The description ends with the unit in brackets; scalar numbers carry a
    ``FloatingPointRange``/``IntegerRange`` (inclusive, no step); arrays and strings state
    their rule in ``additional_constraints``. ``read_only`` overrides the table's flag.
    """
    d = ParameterDescriptor(
        name=p.name,
        type=_ROS_TYPE[p.kind],
        description=p.description + _unit_text(p),
        read_only=p.read_only if read_only is None else bool(read_only),
    )
    unit = f' {p.unit}' if p.unit else ''
    if p.kind == 'float' and p.low is not None and p.high is not None:
        d.floating_point_range = [FloatingPointRange(
            from_value=float(p.low), to_value=float(p.high), step=0.0)]
        d.additional_constraints = f'in [{p.low:g}, {p.high:g}]{unit}'
    elif p.kind == 'int' and p.low is not None and p.high is not None:
        d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=0)]
        d.additional_constraints = f'integer in [{int(p.low)}, {int(p.high)}]{unit}'
    elif p.kind == 'float_array':
        count = (f'{p.length} values' if p.length is not None else _PER_TEXT[p.per])
        rng = (f', each in [{p.low:g}, {p.high:g}]{unit}'
               if p.low is not None and p.high is not None else '')
        d.additional_constraints = count + rng
    elif p.kind == 'str' and p.choices:
        d.additional_constraints = 'one of: ' + ', '.join(p.choices)
    elif p.kind == 'str' and p.pattern:
        d.additional_constraints = f'matches {p.pattern}'
    return d


_PER_TEXT = {'actuator': 'one value per actuator (as many as tau0)',
             'tendon': 'one value per tendon (one fewer than tau0)',
             'task': 'one value per task coordinate (2: planar, 3: spatial)'}


def start_default(p: Param, given: dict[str, Any]) -> Any:
    """
    Return the default ``p`` is declared with, given the start values ``given``.

    The table's, except for a per-task array (``params.TASK_ARRAYS``) of a spatial start
    (``task_space = spatial`` given), which is declared with its lifted 3-D default (``(x_lat,
    x_ax) -> (x, 0, z)``, what ``params.validate`` makes of it), so that ``ros2 param get`` shows
    the value the node uses.
    """
    if p.name in params.TASK_ARRAYS and given.get('task_space') == robot.SPATIAL:
        return params.spatial_default(p.name)
    return p.default


def _to_ros(p: Param, value: Any) -> Any:
    return list(value) if p.kind == 'float_array' else value


def _from_ros(p: Param, value: Any) -> Any:
    if p.kind == 'float_array' and value is not None and not isinstance(value, (str, bytes)):
        try:
            return tuple(float(v) for v in value)
        except TypeError:
            return value
    return value


def _ros_type_name(value: Any) -> str:
    try:
        return Parameter.Type.from_parameter_value(value).name
    except (TypeError, ValueError, AttributeError):
        return type(value).__name__


def _kind_hint(p: Param, value: Any) -> str:
    want = {'bool': 'a bool (true/false)', 'int': 'an integer', 'float': 'a float',
            'str': 'a string', 'float_array': 'a list of floats'}[p.kind]
    hint = ''
    if p.kind == 'float' and isinstance(value, int) and not isinstance(value, bool):
        hint = f' (write {float(value)!r})'
    elif p.kind == 'float_array':
        hint = ' (write every element with a decimal point, e.g. [1.0, 2.0, 3.0])'
    return (f'{p.name} = {value!r}: ROS type {_ros_type_name(value)}, expected {want}{hint} '
            f'({p.description})')


def _start_values(node: Node, table: Sequence[Param]) -> dict[str, Any]:
    """
    Return the values given to the node at start for the table's parameters.

    They come from ``--params-file``, ``-p`` and the constructor's ``parameter_overrides``, and are
    read before any parameter is declared.

    rclpy has no public way to read these: ``Node`` keeps them in the private
    ``_parameter_overrides`` and applies them inside ``declare_parameter`` only, after the
    descriptor's range check, whose failure names neither the table's rule nor the other
    problems. ``rclpy.parameter.parameter_dict_from_yaml_file`` covers a params file but
    not ``-p`` or the constructor; declaring each parameter twice (dynamically typed, then
    undeclared) would publish a parameter event per parameter. So this is the one place
    that reads the private attribute; without it (another rclpy) the result is empty and
    :func:`declare_table_params` still refuses every bad value, with ROS's wording for a
    scalar out of its range.
    """
    overrides = getattr(node, '_parameter_overrides', None) or {}
    out = {}
    for p in table:
        par = overrides.get(p.name)
        if par is not None and getattr(par, 'value', None) is not None:
            out[p.name] = _from_ros(p, par.value)
    return out


def declare_table_params(node: Node, table_node: str | None, *,
                         on_change: Callable[[Config], None] | None = None,
                         read_only: bool | None = None) -> Config:
    """
    Declare the parameters of ``table_node`` (``None``: the whole table) on ``node``.

    Each parameter gets the table default (a per-task array of a spatial start: its 3-D
    lift, :func:`start_default`) and a descriptor (:func:`descriptor_for`); the values
    given at start (``--params-file``, ``-p``) win. The result goes through
    :func:`params.validate`: a broken rule is logged and raised as
    :class:`NodeConfigError` naming the value and the rule (``run_node`` turns it into
    exit code 2). Parameters that this node does not declare take the table default.

    Afterwards an on-set-parameters callback re-validates the whole configuration with each
    proposed change and refuses it (``SetParametersResult(successful=False, reason=...)``)
    when it breaks a rule. An accepted change updates the returned :class:`Config` in place
    and then calls ``on_change(cfg)``.

    ``read_only=True`` declares every parameter read-only (the recorder, which only records
    the configuration).
    """
    if table_node is None:
        table = params.TABLE
    elif table_node in params.NODES:
        table = params.node_params(table_node)
    else:
        raise ValueError(f'{table_node!r} is not a node of the parameter table '
                         f'({", ".join(params.NODES)})')
    declared = {p.name for p in table}
    log = node.get_logger()
    where = f'node {node.get_name()!r}'
    # the node's /parameter_events publisher, created by rclpy.Node with them
    drop_default_event_handlers(node, getattr(node, '_parameter_event_publisher', None))

    def fail(message: str) -> NodeConfigError:
        text = f'{where}: {message}'
        log.error(text)
        return NodeConfigError(text, logged=True)

    # 1. check what was given at start with the table's own messages (all problems at once)
    given = _start_values(node, table)
    if given:
        try:
            params.validate(given, only=declared)
        except ConfigError as e:
            raise fail(str(e)) from None

    # 2. declare, with the descriptors
    values: dict[str, Any] = {}
    errors: list[str] = []
    for p in table:
        try:
            par = node.declare_parameter(p.name, _to_ros(p, start_default(p, given)),
                                         descriptor_for(p, read_only))
            values[p.name] = _from_ros(p, par.value)
        except InvalidParameterTypeException:
            errors.append(_kind_hint(p, given.get(p.name, '<given value>')))
        except InvalidParameterValueException as e:
            errors.append(f'{p.name}: {e}')
    if errors:
        raise fail('invalid configuration:\n  ' + '\n  '.join(errors))

    # 3. the rules over the declared values
    try:
        cfg = params.validate(values, only=declared)
    except ConfigError as e:
        raise fail(str(e)) from None

    by_name = {p.name: p for p in table}

    def proposed(changes: Sequence[Parameter]) -> dict[str, Any]:
        return {c.name: _from_ros(by_name[c.name], c.value)
                for c in changes if c.name in by_name}

    def on_set(changes: list[Parameter]) -> SetParametersResult:
        new = proposed(changes)
        if not new:
            return SetParametersResult(successful=True)
        current = {n: cfg[n] for n in declared}
        try:
            params.validate({**current, **new}, only=declared)
        except ConfigError as e:
            reason = str(e)
            log.warning(f'refused parameter change {new}: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def post_set(changes: list[Parameter]) -> None:
        new = proposed(changes)
        if not new:
            return
        current = {n: cfg[n] for n in declared}
        try:
            updated = params.validate({**current, **new}, only=declared)
        except ConfigError as e:  # cannot happen after on_set accepted; keep the old config
            log.error(f'parameter change {new} passed the check but not validate: {e}')
            return
        cfg.update(updated)
        log.info('parameters changed: ' + ', '.join(f'{k} = {v!r}' for k, v in new.items()))
        if on_change is not None:
            try:
                on_change(cfg)
            except Exception as e:  # a hook error must not break the parameter service
                log.error(f'on_change hook failed after {new}: {type(e).__name__}: {e}')

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)
    return cfg
