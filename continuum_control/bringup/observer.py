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
The bringup's observer.

A small rclpy node in the bringup's process (own context) that checks which nodes and endpoints are
in the graph, whether another graph already uses the namespace, and follows the controller's run
state (``controller/phase``) of one run.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Sequence

from continuum_control import topics as topic_table
from continuum_control import wire
from continuum_control.bringup.config import normalise_namespace
from continuum_control.bringup.graph import START_ORDER
from continuum_control.core import identity, params
from continuum_control.core.status import StepCode


class Observer:
    """
    A small rclpy node in this process (own context, no signal handlers).

    Checks that nodes are in the graph and follows the controller's run state ``controller/phase``
    (latched, published when it changes and about once a second while steps are answered: progress,
    done, failure, late cycles; not ``controller/status``, which would cost a reception every
    step).

    ``namespace``: the graph's namespace (its node is ``<namespace>/bringup``). A run
    state counts only when it is of this run (``run_id`` of :meth:`reset`) and from the
    controller's announced instance (its latched ``controller/config``); a DONE only once
    the path can be complete (``track_start + n_track``), a PROBE_FAILED only before
    tracking started (``core/identity.py``); the others are counted in ``dropped``.
    ``step`` is the newest step answered that a run state said (once done: the last
    tracking step, ``total - 1``); ``last_status_time`` when the last one came (the
    bringup's stall check: it comes at least every ``PHASE_PERIOD`` while the graph
    steps).
    """

    def __init__(self, namespace: str = ''):
        from continuum_control.nodes import protocol  # start-up cost: rclpy only for the observer

        # start-up cost: rclpy only for the observer
        from continuum_control.nodes.config import parse_report

        # start-up cost: rclpy only for the observer
        from continuum_control.nodes.qos import drop_default_event_handlers
        import rclpy  # start-up cost: rclpy only for the observer

        # start-up cost: rclpy only for the observer
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node  # start-up cost: rclpy only for the observer

        # start-up cost: rclpy only for the observer
        from rclpy.signals import SignalHandlerOptions

        self._protocol = protocol
        self._parse_report = parse_report
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.namespace = normalise_namespace(namespace)
        self.node = Node('bringup', namespace=self.namespace or None, context=self.context)
        drop_default_event_handlers(
            self.node, getattr(self.node, '_parameter_event_publisher', None))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sub = protocol.subscription(self.node, 'controller/phase', self._on_status)
        self.sub_config = protocol.subscription(
            self.node, topic_table.config_topic(params.CONTROLLER), self._on_config)
        self.reset(0)

    def _on_config(self, msg) -> None:
        doc = self._parse_report(msg.data)
        if doc is not None:
            self.ids.on_report(params.CONTROLLER, doc)

    def reset(self, total: int, n_track: int | None = None, run_id: str = '', *,
              m: int = 2, n: int = 3) -> None:
        """
        Forget the previous run.

        ``total`` = steps the controller will answer (the nominal count); ``n_track``: tracking
        steps, with which ``total`` becomes ``track_start + n_track`` once the controller announces
        ``track_start`` (the probe's length depends on what it measures); ``m``, ``n``: the run's
        task coordinates and actuators (``cfg.m``, ``cfg.n_act``: the sizes of its statuses).
        """
        self.total = total
        self.m, self.n = int(m), int(n)
        self.n_track = n_track
        self.track_start: int | None = None
        self.step = -1
        self.done = False
        self.failed: str | None = None
        self.fault: str | None = None   # FAULT_REFUSED: the controller holds for good
        self.last_status_time = time.monotonic()
        self.late_cycles = 0
        self.codes: dict[str, int] = {}
        self.first_time: float | None = None
        self.first_step = 0
        self.ids = identity.RunIdentity('bringup', run_id)   # this run's controller: its
        # report comes when it starts (latched)
        self.dropped: dict[str, int] = {}

    def trust(self, st) -> str | None:
        """Why the parsed status ``st`` is not trusted (None: it is)."""
        why = self.ids.status_problem(params.CONTROLLER, st.run_id, st.instance)
        if why:
            return why
        return identity.controller_status_problem(st, self.track_start, self.n_track)

    def _on_status(self, msg) -> None:
        try:
            st = self._protocol.parse_controller_status(msg, self.m, self.n)
        except Exception:  # a malformed status is the controller's problem, not ours
            return
        why = self.trust(st)
        if why is not None:
            n = self.dropped.get(why, 0)
            self.dropped[why] = n + 1
            if n == 0:
                print(f'[bringup] dropped a controller/phase: {why}', file=sys.stderr,
                      flush=True)
            return
        now = time.monotonic()
        self.last_status_time = now
        if self.first_time is None:
            self.first_time, self.first_step = now, st.step
        if st.phase in (wire.PHASE_PROBE, wire.PHASE_TRACK):
            self.step = max(self.step, st.step)
        self.late_cycles = st.late_cycles
        if st.track_start is not None:
            self.track_start = st.track_start
            if self.n_track is not None:
                self.total = st.track_start + self.n_track
        self.codes[st.code.name] = self.codes.get(st.code.name, 0) + 1
        if st.phase == wire.PHASE_DONE or st.code == StepCode.DONE:
            self.done = True
            # every tracking step answered (a DONE is trusted only then)
            self.step = max(self.step, self.total - 1)
        elif st.code == StepCode.PROBE_FAILED:
            self.failed = st.reason
        elif st.code == StepCode.FAULT_REFUSED:
            self.step = max(self.step, st.step)   # the step it faulted at (answered)
            self.fault = f'at step {st.step}: {st.reason}'

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def has_endpoints(self, node_name: str, subs: Sequence[str], pubs: Sequence[str]
                      ) -> list[str]:
        """Return the endpoints of ``node_name`` not in the graph yet (empty: all there)."""
        missing = []
        ns = self.namespace or '/'
        for kind, names, query in (('subscription', subs,
                                    self.node.get_subscriptions_info_by_topic),
                                   ('publisher', pubs, self.node.get_publishers_info_by_topic)):
            for t in names:
                infos = query(self.node.resolve_topic_name(t))
                if not any(i.node_name == node_name and i.node_namespace == ns
                           for i in infos):
                    missing.append(f'{kind} {t}')
        return missing

    def graph_in_use(self, wait: float) -> str | None:
        """
        Return, in one line, what of another graph already uses this namespace on this domain.

        That is our nodes, or table topics with publishers, looked for during ``wait`` [s]
        (discovery takes a moment); None when nothing does.
        """
        deadline = time.monotonic() + wait
        while True:
            found = self._in_use()
            if found or time.monotonic() >= deadline:
                return found
            self.spin(0.1)

    def _in_use(self) -> str | None:
        ns = self.namespace or '/'
        ours = set(START_ORDER) | {'bringup'}
        names = [n for n, nns in self.node.get_node_names_and_namespaces()
                 if nns == ns and n in ours]
        names.remove(self.node.get_name())   # this observer (another bringup's stays)
        nodes = sorted(set(names))
        topics = []
        for t in topic_table.ALL_TOPICS:
            if t.name.startswith('/'):
                continue   # /clock: one for every namespace
            name = self.node.resolve_topic_name(t.name)
            if self.node.count_publishers(name):
                topics.append(name)
        if not nodes and not topics:
            return None
        parts = []
        if nodes:
            parts.append('nodes ' + ', '.join(f'{ns.rstrip("/")}/{n}' for n in nodes))
        if topics:
            parts.append('topics with publishers ' + ', '.join(topics[:6])
                         + (f' (+{len(topics) - 6} more)' if len(topics) > 6 else ''))
        return ('another graph already runs in namespace ' + ns + ' on ROS_DOMAIN_ID '
                + os.environ.get('ROS_DOMAIN_ID', '0') + ': ' + '; '.join(parts)
                + ' (stop it, or give this run another --namespace)')

    @property
    def rate(self) -> float:
        """Steps per second since the first status [1/s]."""
        if self.first_time is None or self.step <= self.first_step:
            return 0.0
        return (self.step - self.first_step) / max(1e-9, time.monotonic() - self.first_time)

    def trigger(self, name: str, timeout: float) -> tuple[bool, str]:
        """
        Call the ``std_srvs/srv/Trigger`` service ``name`` and return (success, message).

        ``name`` is relative to the run's namespace. Returns (False, why) when the service did not
        answer within ``timeout`` [s].
        """
        from std_srvs.srv import Trigger  # start-up cost: only for a run that needs it

        client = self.node.create_client(Trigger, name)
        try:
            deadline = time.monotonic() + timeout
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    return False, f'no {client.srv_name} service within {timeout:g} s'
                self.spin(0.05)
            fut = client.call_async(Trigger.Request())
            while not fut.done():
                if time.monotonic() > deadline:
                    return False, f'{client.srv_name} did not answer within {timeout:g} s'
                self.spin(0.05)
            res = fut.result()
            return bool(res.success), str(res.message)
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        import rclpy  # start-up cost: rclpy only for the observer

        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)
