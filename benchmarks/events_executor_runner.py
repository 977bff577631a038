#!/usr/bin/env python3
"""Experiment for bench_graph.py only: run one node under rclpy's EventsExecutor.

    python benchmarks/events_executor_runner.py NAME --ros-args --params-file F

NAME is an executable of the package (plant, trajectory, jacobian_estimator, controller,
recorder). Same shutdown as ``common.run_node`` (Ctrl-C / SIGTERM -> destroy_node ->
try_shutdown), but the spin is ``EventsExecutor.spin_once`` in a loop (its ``spin()`` busy-
loops without running callbacks in this rclpy build). The nodes do not use this: it
measures what the C++ executor would give the graph.
"""
from __future__ import annotations

import importlib
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor

CLASSES = {
    'plant': ('continuum_control.nodes.plant_node', 'PlantNode'),
    'trajectory': ('continuum_control.nodes.trajectory_node', 'TrajectoryNode'),
    'jacobian_estimator': ('continuum_control.nodes.estimator_node', 'EstimatorNode'),
    'controller': ('continuum_control.nodes.controller_node', 'ControllerNode'),
    'recorder': ('continuum_control.nodes.recorder_node', 'RecorderNode'),
}


def main() -> int:
    name = sys.argv[1]
    mod, cls = CLASSES[name]
    node_cls = getattr(importlib.import_module(mod), cls)
    rclpy.init(args=sys.argv)
    node = None
    try:
        node = node_cls()
        ex = EventsExecutor()
        ex.add_node(node)
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
