"""The live view and the diagnostics (issue #23, item 5): the viewer's markers against the
plant's own shape, tip and path; every node's /diagnostics at a real level."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from continuum_control.core import params  # noqa: E402


def test_the_markers_are_the_plants_shape_tip_and_the_reference_path(ros_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from visualization_msgs.msg import MarkerArray

    from continuum_control.nodes.graph import InProcessGraph, overrides
    from continuum_control.nodes.viewer_node import MARKER_TOPIC, ViewerNode, task_to_base

    cfg = params.validate(dict(jacobian_init='surrogate', path='circle', max_steps=300,
                               shape_period=1))
    got: dict = {'markers': [], 'diag': {}}
    with InProcessGraph(cfg, ros_context) as g:
        viewer = ViewerNode(context=ros_context, parameter_overrides=overrides(
            params.CONTROLLER, cfg))
        watcher = Node('watcher', context=ros_context)
        watcher.create_subscription(MarkerArray, MARKER_TOPIC,
                                    lambda m: got['markers'].append(m), 10)
        watcher.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: got['diag'].update({s.name: s for s in m.status}), 50)
        for n in (viewer, watcher):
            g.executor.add_node(n)
        assert g.run(120), 'the run did not end'
        # the plant stands still now: what the viewer drew last is its final shape
        assert g.spin_until(lambda: got['markers']
                            and {'/controller', '/plant', '/viewer', '/trajectory',
                                 '/jacobian_estimator'} <= set(got['diag']),
                            30.0)
        g.spin_until(lambda: False, 0.5)
        plant = g.nodes['plant']
        shape = plant.plant.backbone(21)
        tip = np.asarray(plant.meas.x)
        arr = viewer.markers()
        by = {mk.ns: mk for mk in arr.markers}
        for n in (viewer, watcher):
            g.executor.remove_node(n)
            n.destroy_node()
    assert {'backbone', 'tip', 'reference_path', 'target', 'tensions'} <= set(by)
    assert all(mk.header.frame_id == 'base' for mk in arr.markers)
    drawn = np.array([[p.x, p.y, p.z] for p in by['backbone'].points])
    assert drawn.shape == (21, 3) and np.abs(drawn - shape).max() < 1e-9
    p = by['tip'].pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], task_to_base(tip, cfg['backbone_length']),
                               atol=1e-9)
    # the tip of the backbone is the tip marker's point (both in frame base)
    np.testing.assert_allclose(drawn[-1], [p.x, p.y, p.z], atol=1e-6)
    path = np.array([[q.x, q.y, q.z] for q in by['reference_path'].points])
    assert len(path) > 20 and np.allclose(path[:, 1], 0.0)
    assert len([mk for mk in arr.markers if mk.ns == 'tensions']) == cfg.n_tendons
    d = got['diag']
    assert d['/controller'].level in (b'\x00', b'\x01') and d['/controller'].message
    assert d['/plant'].level == b'\x00' and d['/plant'].hardware_id == 'continuum_control'
    assert {kv.key for kv in d['/controller'].values} >= {'step', 'code', 'phase'}
    assert d['/trajectory'].level == b'\x00' and d['/jacobian_estimator'].message
