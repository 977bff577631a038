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
The lower rates of the derivable topics, in the lockstep graph (one process).

The plant sends ``backbone_shape`` on the steps that are a multiple of ``shape_period`` (each the
shape of its step, exact), the estimator its latched ``jacobian`` / ``stiffness`` at most once per
``matrix_period`` of simulated time, each one a revision its status carried; the run itself is
the in-process loop's either way.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from continuum_control.core import params  # noqa: E402, I100
from continuum_control.core.loop import run_closed_loop  # noqa: E402
from continuum_control.nodes import protocol  # noqa: E402
from continuum_control.nodes.common import stamp_from_step  # noqa: E402
from continuum_control.nodes.graph import InProcessGraph  # noqa: E402


def _listen(cfg, ctx):
    """
    Run the graph with a listener on the three topics.

    Return (monitor, shapes {step: (P, 3)}, [J], [K] in arrival order).
    """
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    deep = QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)

    rate = float(cfg['rate'])
    shapes: dict[int, np.ndarray] = {}
    Js: list[np.ndarray] = []
    Ks: list[np.ndarray] = []
    g = InProcessGraph(cfg, ctx, sections=(params.TRAJECTORY, params.ESTIMATOR,
                                           params.CONTROLLER))
    node = Node('period_listener', context=ctx)
    subs = [  # noqa: F841 - kept alive
        protocol.subscription(node, 'backbone_shape', lambda m: shapes.setdefault(
            int(round(protocol.ns_of(m) * rate / 1e9)), protocol.parse_path(m, 'shape'))),
        # the latched topics with a deep history: not one of them is overwritten unread
        node.create_subscription(Float64MultiArray, 'jacobian', lambda m: Js.append(
            protocol.parse_matrix(m, (2, 3), 'jacobian')), deep),
        node.create_subscription(Float64MultiArray, 'stiffness', lambda m: Ks.append(
            protocol.parse_matrix(m, (3, 3), 'stiffness')), deep),
    ]
    g.executor.add_node(node)
    try:
        g.start(params.PLANT)
        assert g.run(120), f'graph did not finish: last step {g.monitor.last_step}'
        last = max(g.monitor.tips)
        g.spin_until(lambda: max(shapes, default=-1) >= last - last % cfg['shape_period']
                     and max(g.monitor.est, default=-1) >= last, 5.0)
        g.spin_until(lambda: False, 0.3)   # and whatever is still on its way
    finally:
        g.executor.remove_node(node)
        node.destroy_node()
        g.close()
    return g.monitor, shapes, Js, Ks


def _first_step(est: dict, M: np.ndarray, key: str) -> int:
    steps = [k for k in sorted(est) if est[k].J is not None
             and np.array_equal(getattr(est[k], key), M)]
    assert steps, f'a latched {key} no status carried'
    return steps[0]


@pytest.mark.parametrize('shape_period, matrix_period', [(7, 0.1), (1, 0.0)],
                         ids=['lower-rates', 'every-step'])
def test_shape_and_matrices_at_their_periods(ros_context, shape_period, matrix_period):
    cfg = params.validate({'path': 'circle', 'max_steps': 150, 'plant': 'mechanics',
                           'estimate_stiffness': True, 'shape_period': shape_period,
                           'matrix_period': matrix_period, 'measurement_timeout': 5.0})
    # (a long measurement_timeout: a stall of the loaded machine re-publishes nothing)
    log = run_closed_loop(cfg, record_backbone=True)
    mon, shapes, Js, Ks = _listen(cfg, ros_context)
    x, _ = mon.series(len(log))
    assert np.max(np.abs(x - log.x)) <= 1e-9            # the same run as the loop
    last = max(mon.tips)
    # the shape on the steps that are a multiple of shape_period, each of its step
    assert sorted(shapes) == [k for k in range(last + 1) if k % shape_period == 0]
    for k, pts in shapes.items():
        if k < len(log):
            assert np.max(np.abs(pts - log.backbone[k])) <= 1e-9, k
    # J and K: every latched one is a revision the status carried, in order
    est = mon.est
    for key, got in (('J', Js), ('K', Ks)):
        # (both go out once there is a J: before it, K is only the configured one)
        revisions = [est[k] for k in sorted(est) if est[k].J is not None]
        changes = 1 + sum(not np.array_equal(getattr(a, key), getattr(b, key))
                          for a, b in zip(revisions, revisions[1:]))
        firsts = [_first_step(est, M, key) for M in got]
        assert firsts == sorted(firsts) and len(got) >= 2
        # the last one: current at most one period before the last revision appeared
        period = matrix_period * cfg['rate']
        f_last = _first_step(est, getattr(revisions[-1], key), key)
        held = max(k for k in est if est[k].J is not None
                   and np.array_equal(getattr(est[k], key), got[-1]))
        assert held >= f_last - period - 1
        if matrix_period == 0:
            assert len(got) == changes                   # every change, as before
        else:
            assert len(got) < changes                     # fewer messages than revisions
            assert len(got) <= 1 + (last + 1) / period


def test_plant_sends_the_shape_on_its_first_step_and_the_multiples(ros_context, spin):
    """
    Check that the plant sends the shape on its first step and on the multiples.

    A plant that starts at step k (resumed) sends the shape of k, then on the multiples of
    shape_period only (a re-published step as its step).
    """
    from continuum_control.nodes.plant_node import PlantNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    plant = PlantNode(context=ros_context, parameter_overrides=[
        Parameter('shape_period', value=4), Parameter('wait_for_nodes', value=[''])])
    node = Node('shape_listener', context=ros_context)
    got: list[int] = []
    sub = protocol.subscription(node, 'backbone_shape', lambda m: got.append(  # noqa: F841
        int(round(protocol.ns_of(m) * plant.rate / 1e9))))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(plant)
    ex.add_node(node)
    try:
        assert spin(ex, lambda: plant.pubs['backbone_shape'].get_subscription_count() > 0)
        plant.start_step = 5
        for k in (5, 6, 7, 8, 8, 9, 12):
            plant.k = k
            plant.stamp = stamp_from_step(k, plant.rate)
            plant.publish_measurement()
        assert spin(ex, lambda: len(got) >= 4)
        spin(ex, lambda: False, 0.2)
        assert got == [5, 8, 8, 12]
    finally:
        ex.shutdown()
        plant.destroy_node()
        node.destroy_node()
