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
nodes/common.py: QoS from the topic table, parameters from the parameter table.

The parameters are declared with descriptors and re-validated on every live change. The tests
also cover run_node, stamps and input checks.
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from conftest import spin_until  # noqa: E402, I100
from continuum_control import topics as topic_table  # noqa: E402
from continuum_control.core import params  # noqa: E402
from continuum_control.nodes import common  # noqa: E402
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


# --- QoS -------------------------------------------------------------------------------

def test_qos_kinds():
    state = common.qos_for(topic_table.STATE)
    latched = common.qos_for(topic_table.LATCHED)
    clock = common.qos_for(topic_table.CLOCK)
    assert (state.depth, state.durability) == (100, DurabilityPolicy.VOLATILE)
    assert (latched.depth, latched.durability) == (1, DurabilityPolicy.TRANSIENT_LOCAL)
    assert (clock.depth, clock.durability) == (100, DurabilityPolicy.VOLATILE)
    for q in (state, latched, clock):
        assert q.reliability == ReliabilityPolicy.RELIABLE
    with pytest.raises(ValueError, match='unknown QoS kind'):
        common.qos_for('sometimes')


def test_qos_for_every_table_topic_and_name_forms():
    for t in topic_table.TOPICS:
        assert common.qos_for_topic(t.name) == common.qos_for(t.qos)
        assert common.message_class(t.type).__name__ == t.type.rsplit('/', 1)[1]
    assert common.qos_for_topic('/reference_path').durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert common.table_topic('/robot1/ground_truth/tip').name == 'ground_truth/tip'
    assert common.table_topic('/robot1/tip').name == 'tip'
    with pytest.raises(common.UnknownTopicError, match='not in the topic table'):
        common.qos_for_topic('/no/such/topic')


# --- parameters ------------------------------------------------------------------------

def _node(ctx, name, overrides=()):
    return Node(name, context=ctx, parameter_overrides=list(overrides))


@pytest.mark.parametrize('table_node', params.NODES)
def test_declare_gives_descriptors_from_the_table(ros_context, table_node):
    node = _node(ros_context, table_node)
    try:
        cfg = common.declare_table_params(node, table_node)
        assert cfg == params.defaults()
        for p in params.node_params(table_node):
            d = node.describe_parameter(p.name)
            assert d.read_only == p.read_only, p.name
            assert d.description.startswith(p.description), p.name
            if p.kind in ('float', 'int', 'float_array'):
                assert d.description.endswith(f'[{p.unit or "dimensionless"}]'), d.description
            if p.kind == 'float':
                assert d.type == ParameterType.PARAMETER_DOUBLE
                (r,) = d.floating_point_range
                assert (r.from_value, r.to_value) == (p.low, p.high)
            elif p.kind == 'int':
                assert d.type == ParameterType.PARAMETER_INTEGER
                (r,) = d.integer_range
                assert (r.from_value, r.to_value) == (p.low, p.high)
            elif p.kind == 'float_array':
                assert d.type == ParameterType.PARAMETER_DOUBLE_ARRAY
                assert f'[{p.low:g}, {p.high:g}]' in d.additional_constraints
            elif p.kind == 'str' and p.choices:
                assert d.additional_constraints == 'one of: ' + ', '.join(p.choices)
            elif p.kind == 'str':
                assert d.additional_constraints == f'matches {p.pattern}'
        declared = set(node.get_parameters_by_prefix(''))
        assert {p.name for p in params.node_params(table_node)} <= declared
    finally:
        node.destroy_node()


def test_start_values_win_and_are_validated(ros_context):
    node = _node(ros_context, 'controller', [Parameter('tau_max', value=4.0),
                                             Parameter('dy_max', value=[0.002, 0.001, 0.001])])
    try:
        cfg = common.declare_table_params(node, params.CONTROLLER)
        assert cfg.tau_max == 4.0 and cfg.dy_max == (0.002, 0.001, 0.001)
    finally:
        node.destroy_node()


@pytest.mark.parametrize('overrides, parts', [
    ([Parameter('tau_min', value=3.5)], ['tau_min = 3.5 N', 'rule tau_min < tau_max']),
    ([Parameter('rate', value=100)], ['rate = 100', 'write 100.0']),
    ([Parameter('s_max', value=5.0)], ['s_max = 5 m/step', 'must be in [1e-06, 0.1]']),
    ([Parameter('path', value='hexagon')], ["path = 'hexagon'", 'must be one of']),
], ids=['relation', 'int_for_float', 'range', 'choice'])
def test_bad_start_values_raise_a_clear_error(ros_context, overrides, parts):
    node = _node(ros_context, 'controller', overrides)
    try:
        with pytest.raises(common.NodeConfigError) as e:
            common.declare_table_params(node, params.CONTROLLER)
        msg = str(e.value)
        assert msg.startswith("node 'controller'")
        for part in parts:
            assert part in msg, msg
    finally:
        node.destroy_node()


def test_a_node_checks_the_rules_over_what_it_declares(ros_context):
    """
    tau0 within [tau_min, tau_max] is the controller's rule.

    The plant (which has no tension bounds) accepts tau0 = 3.5 N, the controller refuses it against
    tau_max.
    """
    given = [Parameter('tau0', value=[1.65, 3.5, 1.65])]
    plant = _node(ros_context, 'plant', given)
    ctrl = _node(ros_context, 'controller', given)
    try:
        assert common.declare_table_params(plant, params.PLANT).tau0 == (1.65, 3.5, 1.65)
        with pytest.raises(common.NodeConfigError) as e:
            common.declare_table_params(ctrl, params.CONTROLLER)
        assert 'tau0[1] = 3.5 N: rule tau_min <= tau0 <= tau_max' in str(e.value)
    finally:
        plant.destroy_node()
        ctrl.destroy_node()


def test_live_set_that_breaks_a_rule_is_refused(ros_context):
    node = _node(ros_context, 'controller')
    calls = []
    try:
        cfg = common.declare_table_params(node, params.CONTROLLER, on_change=calls.append)
        (res,) = node.set_parameters([Parameter('tau_min', value=3.5)])  # above tau_max = 3
        assert not res.successful
        assert 'tau_min = 3.5 N, tau_max = 3 N: rule tau_min < tau_max' in res.reason
        assert node.get_parameter('tau_min').value == 0.3 and cfg.tau_min == 0.3
        assert calls == []
        # several at once are checked together
        res = node.set_parameters_atomically([Parameter('tau_max', value=1.0),
                                              Parameter('tau_min', value=0.5)])
        assert not res.successful and 'tau0[1] = 1.65 N' in res.reason  # tau0 above tau_max
        assert (cfg.tau_min, cfg.tau_max) == (0.3, 3.0)
        res = node.set_parameters_atomically([Parameter('tau_max', value=2.0),
                                              Parameter('tau_min', value=1.0)])
        assert res.successful, res.reason
        assert (cfg.tau_min, cfg.tau_max) == (1.0, 2.0)
        assert len(calls) == 1 and calls[0] is cfg
        # the descriptor refuses out of range and read-only before the table rules
        (res,) = node.set_parameters([Parameter('s_max', value=1.0)])
        assert not res.successful and 's_max' in res.reason
        (res,) = node.set_parameters([Parameter('rate', value=50.0)])
        assert not res.successful and 'read-only' in res.reason
        assert cfg.rate == 100.0
    finally:
        node.destroy_node()


def test_live_valid_set_updates_config_and_calls_hook(ros_context):
    node = _node(ros_context, 'controller')
    calls = []
    try:
        cfg = common.declare_table_params(node, params.CONTROLLER,
                                          on_change=lambda c: calls.append(dict(c)))
        (res,) = node.set_parameters([Parameter('tau_min', value=0.5)])
        assert res.successful
        assert cfg.tau_min == 0.5 and node.get_parameter('tau_min').value == 0.5
        assert len(calls) == 1 and calls[0]['tau_min'] == 0.5
        (res,) = node.set_parameters([Parameter('dy_max', value=[0.002, 0.002, 0.002])])
        assert res.successful and cfg.dy_max == (0.002, 0.002, 0.002)
    finally:
        node.destroy_node()


def test_live_set_through_the_parameter_service(ros_context):
    from rclpy.parameter_client import AsyncParameterClient

    target = _node(ros_context, 'controller')
    user = _node(ros_context, 'param_user')
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(target)
    ex.add_node(user)
    try:
        cfg = common.declare_table_params(target, params.CONTROLLER)
        client = AsyncParameterClient(user, 'controller')
        assert spin_until(ex, lambda: client.services_are_ready(), timeout=10)
        bad = client.set_parameters([Parameter('tau_max', value=0.2)])  # below tau_min = 0.3
        assert spin_until(ex, bad.done, timeout=10)
        (r,) = bad.result().results
        assert not r.successful and 'rule tau_min < tau_max' in r.reason
        good = client.set_parameters([Parameter('lambda_y', value=0.5)])
        assert spin_until(ex, good.done, timeout=10)
        assert good.result().results[0].successful
        assert cfg.lambda_y == 0.5 and cfg.tau_max == 3.0
    finally:
        ex.shutdown(timeout_sec=1.0)
        user.destroy_node()
        target.destroy_node()


def test_run_node_exits_2_with_the_message_and_no_traceback(tmp_path):
    env = dict(os.environ)
    proc = subprocess.run(
        [sys.executable, '-m', 'continuum_control.nodes.recorder_node', '--ros-args',
         '-p', f'output_dir:={tmp_path}', '-p', 'tau_min:=5.0'],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert 'tau_min = 5 N, tau_max = 3 N: rule tau_min < tau_max' in proc.stderr
    assert 'Traceback' not in proc.stderr
    assert not any(tmp_path.iterdir()), 'no bag for a refused configuration'


# --- stamps ----------------------------------------------------------------------------

def test_stamps():
    s = common.stamp_from_step(150, 100.0)
    assert (s.sec, s.nanosec) == (1, 500_000_000)
    assert common.stamp_to_ns(s) == 1_500_000_000
    assert common.stamp_to_ns(7) == 7
    for rate in (100.0, 3.0, 7.0, 1000.0, 5000.0, 33.3):
        for k in (0, 1, 2, 99, 100, 101, 12345, 10_000_000):
            s = common.stamp_from_step(k, rate)
            assert common.stamp_to_ns(s) == round(k * 1e9 / rate)
            assert 0 <= s.nanosec < 1_000_000_000
            assert common.step_from_stamp(s, rate) == k
    with pytest.raises(ValueError, match='rate'):
        common.stamp_from_step(1, 0.0)


# --- input checks ----------------------------------------------------------------------

class _Log:

    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)


def test_finite_array():
    np.testing.assert_array_equal(common.finite_array([1, 2, 3], 3, 'y'), [1.0, 2.0, 3.0])
    with pytest.raises(common.BadInput, match=r'y \[m\]: 2 values, expected 3'):
        common.finite_array([1.0, 2.0], 3, 'y [m]')
    with pytest.raises(common.BadInput, match=r'non-finite value \[1\] = nan'):
        common.finite_array([1.0, float('nan'), 3.0], 3, 'y')
    with pytest.raises(common.BadInput, match='inf'):
        common.finite_array(np.array([np.inf]), None, 'y')
    with pytest.raises(common.BadInput, match='not a list of numbers'):
        common.finite_array(['a'], 1, 'y')
    assert common.finite_scalar('2.5', 'T_bb') == 2.5
    with pytest.raises(common.BadInput, match='T_bb'):
        common.finite_scalar(float('-inf'), 'T_bb')


def test_bad_input_guard_throttles_per_topic_and_counts():
    now = [0.0]
    log = _Log()
    guard = common.BadInputGuard(log, period=5.0, clock=lambda: now[0])
    assert guard.array('command', [0.0, 0.0, 0.0], 3, 'dy') is not None
    for _ in range(10):
        assert guard.array('command', [np.nan, 0.0, 0.0], 3, 'command.position [m]') is None
    assert guard.scalar('backbone_load', 'x', 'T_bb') is None
    assert guard.counts == {'command': 10, 'backbone_load': 1} and guard.total == 11
    assert len(log.lines) == 2  # one per topic within the period
    assert 'command' in log.lines[0] and 'non-finite' in log.lines[0]
    now[0] = 5.0
    guard.drop('command', 'wrong size')
    assert len(log.lines) == 3
    assert '10 dropped on this topic since the last warning' in log.lines[2]
    assert 'wrong size' in log.lines[2]


def test_executor_choice_from_the_environment():
    from continuum_control.core.params import ConfigError
    from continuum_control.nodes.run import EXECUTOR_ENV, executor_kind

    assert executor_kind({}) == 'events'
    assert executor_kind({EXECUTOR_ENV: ''}) == 'events'
    assert executor_kind({EXECUTOR_ENV: 'Events'}) == 'events'
    assert executor_kind({EXECUTOR_ENV: 'single'}) == 'single'
    with pytest.raises(ConfigError, match=EXECUTOR_ENV):
        executor_kind({EXECUTOR_ENV: 'multi'})


@pytest.mark.parametrize('kind', ['single', 'events'])
def test_run_node_under_either_executor_runs_callbacks_and_stops(tmp_path, kind):
    """
    Check that run_node under either executor runs callbacks and stops.

    A node under run_node with CONTINUUM_EXECUTOR=kind runs its timer and stops on SIGTERM (the
    EventsExecutor's own spin() would neither run it nor return).
    """
    import signal
    import time

    script = tmp_path / 'node.py'
    script.write_text(
        'import sys, rclpy\n'
        'from rclpy.node import Node\n'
        'from continuum_control.nodes.run import run_node\n'
        'def make():\n'
        '    n = Node("exec_choice")\n'
        '    n.create_timer(0.05, lambda: print("tick", flush=True))\n'
        '    return n\n'
        'run_node(make, sys.argv)\n')
    env = dict(os.environ, CONTINUUM_EXECUTOR=kind, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                         env=env)
    try:
        assert p.stdout.readline().strip() == 'tick'
        time.sleep(0.2)
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=10) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
