"""The reference generator: ``reference`` x_d [m] for every measurement, and the whole path.

At start it publishes ``reference_path`` (latched, one lap, frame task). For each ``tip``
with stamp t_k it publishes ``reference`` stamped t_k with
``core.loop.reference_at(path, cfg, k)``: nothing while the probe runs (k < P), the path
point k - P while tracking, the last point past the end. A tip received twice is answered
twice (the reference is a pure function of k), so a re-published measurement finds its
reference again.
"""
from __future__ import annotations

from continuum_control.core import params
from continuum_control.core.loop import reference_at
from continuum_control.core.paths import make_path, path_for
from continuum_control.nodes import protocol
from continuum_control.nodes.common import (
    BadInputGuard, declare_table_params, run_node, stamp_from_step,
    step_from_stamp)

from rclpy.node import Node


class TrajectoryNode(Node):
    """The trajectory node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('trajectory', **kwargs)
        self.cfg = declare_table_params(self, params.TRAJECTORY)
        self.guard = BadInputGuard(self.get_logger())
        self.rate = float(self.cfg['rate'])
        self.path = path_for(self.cfg)
        self.published = 0
        self.pub_ref = protocol.publisher(self, 'reference')
        self.pub_path = protocol.publisher(self, 'reference_path')
        self.sub_tip = protocol.subscription(self, 'tip', self._on_tip)
        lap = make_path(self.cfg['path'], float(self.cfg['path_size']),
                        float(self.cfg['ref_spacing']), 1.0)
        self.pub_path.publish(protocol.path_msg(
            stamp_from_step(0, self.rate), protocol.task_points_3d(lap.points),
            protocol.TASK_FRAME))
        self.get_logger().info(
            f'path {self.path.shape} ({len(self.path.points)} references, '
            f'{self.path.length * 1e3:.1f} mm per lap)')

    def _on_tip(self, msg) -> None:
        if self.guard.parse('tip', protocol.parse_point, msg, 'tip') is None:
            return
        k = step_from_stamp(msg.header.stamp, self.rate)
        if k < 0:
            self.guard.drop('tip', f'negative stamp {msg.header.stamp}')
            return
        x_d = reference_at(self.path, self.cfg, k)
        if x_d is None:
            return  # probing: no reference
        self.pub_ref.publish(protocol.point_msg(protocol.copy_stamp(msg.header.stamp), x_d))
        self.published += 1


def main(args=None):
    run_node(TrajectoryNode, args)


if __name__ == '__main__':
    main()
