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
The four control nodes in one process, one executor: for tests and the graph benchmark.

``InProcessGraph(cfg)`` builds plant, trajectory, jacobian_estimator and controller with
the parameters of ``cfg`` (each node gets its table section as parameter overrides) plus a
:class:`Monitor` node that records what a bag would hold for the comparison with
``core.loop.run_closed_loop``: every tip, reference, command and controller status by
step, and the controller's run state (``controller/phase``) as it came. The processes of
a real run are started by ``continuum_control.bringup``.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Iterable, Mapping

from continuum_control import wire
from continuum_control.core import params
from continuum_control.core.gates import Implausible
from continuum_control.core.params import Config
from continuum_control.core.status import StepCode
from continuum_control.executables import EXECUTABLES
from continuum_control.nodes import protocol
from continuum_control.nodes.common import BadInput, step_from_stamp
import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

#: table section -> node class path (module, class), from the executables table (each
#: control node's executable is named after its section)
NODE_CLASSES = {section: (EXECUTABLES[section].module, EXECUTABLES[section].node_class)
                for section in params.NODES}


def overrides(section: str, cfg: Mapping[str, Any]) -> list[Parameter]:
    """Return the ROS parameter overrides of one table section (arrays as lists of float)."""
    out = []
    for p in params.node_params(section):
        v = cfg[p.name]
        if isinstance(v, tuple):
            v = [float(e) for e in v]
        out.append(Parameter(p.name, value=v))
    return out


def make_node(section: str, cfg: Mapping[str, Any], context=None,
              extra: Iterable[Parameter] = (), **kwargs) -> Node:
    """
    One control node of the table ``section``.

    Configured from ``cfg`` (``extra``: more parameter overrides). The plant waits for no other
    node unless ``extra`` names them in ``wait_for_nodes``.
    """
    import importlib

    mod, cls = NODE_CLASSES[section]
    node_cls = getattr(importlib.import_module(mod), cls)
    more = list(extra)
    if section == params.PLANT and not any(p.name == 'wait_for_nodes' for p in more):
        more.append(Parameter('wait_for_nodes', value=['']))
    return node_cls(context=context, parameter_overrides=overrides(section, cfg) + more,
                    **kwargs)


class Monitor(Node):
    """
    Records tips, references, commands and controller statuses by step (in memory).

    And every run state (``phase_log``). ``m``, ``n``: task coordinates and actuators of the robot
    (default the planar robot's 2 and 3; ``cfg.m``, ``cfg.n_act``).
    """

    def __init__(self, rate: float, context=None, name: str = 'graph_monitor', *,
                 m: int = 2, n: int = 3, frame: str = protocol.TASK_FRAME,
                 namespace: str | None = None):
        super().__init__(name, context=context, namespace=namespace)
        self.rate = float(rate)
        self.m, self.n = int(m), int(n)
        self.frame = frame   # a point in another frame is not the graph's (task_frame)
        self.tips: dict[int, np.ndarray] = {}
        self.joints: dict[int, protocol.JointMeasurement] = {}
        self.refs: dict[int, np.ndarray] = {}
        self.cmds: dict[int, np.ndarray] = {}
        self.status: dict[int, protocol.ParsedControllerStatus] = {}
        self.status_log: list[protocol.ParsedControllerStatus] = []
        self.phase_log: list[protocol.ParsedControllerStatus] = []
        self.est: dict[int, protocol.ParsedEstimatorStatus] = {}
        self.tip_count = 0
        self.done = False
        self.failed = False
        self.subs = [
            protocol.subscription(self, 'tip', self._on_tip),
            protocol.subscription(self, 'joint_states', self._on_joints),
            protocol.subscription(self, 'reference', self._on_ref),
            protocol.subscription(self, 'command', self._on_cmd),
            protocol.subscription(self, 'controller/status', self._on_status),
            protocol.subscription(self, 'controller/phase', self._on_phase),
            protocol.subscription(self, 'jacobian_estimator/status', self._on_est),
        ]

    def _k(self, msg) -> int:
        return step_from_stamp(msg.header.stamp, self.rate)

    def _on_tip(self, msg):
        self.tip_count += 1
        try:
            self.tips[self._k(msg)] = protocol.parse_point(msg, 'tip', self.m, self.frame)
        except (BadInput, Implausible):
            pass

    def _on_joints(self, msg):
        try:
            self.joints[self._k(msg)] = protocol.parse_joint_states(msg, self.n)
        except BadInput:
            pass

    def _on_ref(self, msg):
        try:
            self.refs[self._k(msg)] = protocol.parse_point(msg, 'reference', self.m,
                                                           self.frame)
        except (BadInput, Implausible):
            pass

    def _on_cmd(self, msg):
        try:
            self.cmds[self._k(msg)] = protocol.parse_command(msg, self.n)
        except BadInput:
            pass

    def _on_status(self, msg):
        try:
            st = protocol.parse_controller_status(msg, self.m, self.n)
        except BadInput:
            return
        self.status_log.append(st)
        if st.phase != wire.PHASE_HOLD:
            self.status[st.step] = st
        if st.phase == wire.PHASE_DONE:
            self.done = True
        if st.code == StepCode.PROBE_FAILED:
            self.failed = True

    def _on_phase(self, msg):
        try:
            self.phase_log.append(protocol.parse_controller_status(msg, self.m, self.n))
        except BadInput:
            pass

    def _on_est(self, msg):
        try:
            st = protocol.parse_estimator_status(msg, self.m, self.n)
        except BadInput:
            return
        self.est[st.step] = st

    @property
    def last_step(self) -> int:
        """Highest step the controller has answered (-1: none)."""
        return max(self.status) if self.status else -1

    def series(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Tips (n, m) [m] and commands (n, n_act) [m] of steps 0..n-1 (NaN where missing)."""
        x = np.full((n, self.m), np.nan)
        dy = np.full((n, self.n), np.nan)
        for k in range(n):
            if k in self.tips:
                x[k] = self.tips[k]
            if k in self.cmds:
                dy[k] = self.cmds[k]
        return x, dy


class InProcessGraph:
    """
    plant + trajectory + jacobian_estimator + controller + a monitor, one executor.

    ``cfg``: a validated :class:`Config`. ``context``: an initialised rclpy Context (a
    test's own); ``sections`` picks the nodes to start (default all four); ``namespace``:
    every node's (and the monitor's; None: the root).
    """

    def __init__(self, cfg: Config, context=None, sections: Iterable[str] = params.NODES,
                 namespace: str | None = None):
        self.cfg = cfg
        self.context = context
        self.namespace = namespace
        self.executor = SingleThreadedExecutor(context=context)
        self.monitor = Monitor(cfg['rate'], context=context, m=cfg.m, n=cfg.n_act,
                               frame=cfg['task_frame'], namespace=namespace)
        self.executor.add_node(self.monitor)
        self.nodes: dict[str, Node] = {}
        # the plant last: it starts stepping once the others are connected
        for section in (params.TRAJECTORY, params.ESTIMATOR, params.CONTROLLER, params.PLANT):
            if section in tuple(sections):
                self.start(section)

    def start(self, section: str, cfg: Config | None = None,
              extra: Iterable[Parameter] = ()) -> Node:
        """
        Create (or re-create, after :meth:`stop`) one node and add it to the executor.

        The plant's start gate waits for the nodes already running (unless ``extra`` sets
        ``wait_for_nodes``).
        """
        if section in self.nodes:
            raise RuntimeError(f'{section} is already running')
        more = list(extra)
        if section == params.PLANT and not any(p.name == 'wait_for_nodes' for p in more):
            more.append(Parameter('wait_for_nodes', value=list(self.nodes) or ['']))
        kw = {'namespace': self.namespace} if self.namespace else {}
        node = make_node(section, cfg or self.cfg, context=self.context, extra=more, **kw)
        self.nodes[section] = node
        self.executor.add_node(node)
        return node

    def stop(self, section: str) -> None:
        """Remove one node and destroy it (as if its process died)."""
        node = self.nodes.pop(section)
        self.executor.remove_node(node)
        node.destroy_node()

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``condition()`` or ``timeout`` [s] (wall) passes; returns it."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(condition())

    def run(self, timeout: float = 60.0) -> bool:
        """Spin until the controller reports done (or a failed probe) or ``timeout``."""
        m = self.monitor
        return self.spin_until(lambda: m.done or m.failed, timeout)

    def close(self) -> None:
        for section in list(self.nodes):
            self.stop(section)
        self.executor.remove_node(self.monitor)
        self.monitor.destroy_node()
        self.executor.shutdown()

    def __enter__(self) -> 'InProcessGraph':
        return self

    def __exit__(self, *exc) -> None:
        self.close()
