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
The reference generator: ``reference`` x_d [m] for every measurement, and the whole path.

At start it publishes ``reference_path`` (latched, one lap, frame task). For each ``tip``
with stamp t_k it publishes ``reference`` stamped t_k with
``core.paths.reference_at(path, track_start, k)``: nothing while the probe runs
(k < track_start), the path point k - track_start while tracking, the last point past
the end.

``timing = realtime``: with the reference for t_k it also publishes the one for t_{k+1}
(each step's reference once), so the controller has it when measurement k+1 arrives and
the trajectory is not a hop on the way from the plant to the command (in lockstep the
controller waits for the estimator's status of the step anyway, which takes longer than
the reference: there each tip is answered with its own step's reference only).

The probe's length depends on what it measures, so ``track_start`` (the first tracking
step) is not computed here: with ``jacobian_init = surrogate`` it is 0; with the probe it
is learned from the ``track_start`` key of ``controller/phase``: the controller's run
state, latched, published when it changes (the probe complete carries ``track_start``,
every later one too), not every step as ``controller/status``. The stamps of the latest
tips are kept (``TIP_BUFFER``), so a tip that arrived before the run state announcing
``track_start`` is answered when it comes.

A trajectory restarted mid-run gets the controller's last run state as it subscribes
(latched; it used to follow ``controller/status`` and the estimator's echo of
``track_start`` for that) and answers the buffered tips from then on. A restarted
controller announces its run state with its first answer. The run state is checked
like a status (owner, run, ``track_start``) but not for being far behind the last tip
(``status_step_problem``): it is said once, and the last one may be older than any tip
(what it says holds for the whole run). A tip received twice is answered twice
(the reference is a pure function of k), so a re-published measurement finds its
reference again. A restarted plant is announced (``plant/config``, ``nodes/identity.py``):
from home (start_step 0) it starts a new run (``track_start`` is forgotten until announced
again); a tip stamped 0 after a later one is only an implausible stamp (dropped). Statuses
are read only from their owner of this run (``run_id``, announced ``instance``). The
trajectory has no status topic: what it dropped is counted in its ``trajectory/config``
report (``rejected``, ``rejected_last``, ``dropped``; see ``nodes/config.py``).
"""
from __future__ import annotations

from collections import OrderedDict

from continuum_control import topics as topic_table
from continuum_control.core import params
from continuum_control.core.identity import NEW_RUN, track_start_problem
from continuum_control.core.paths import path_for, reference_at
from continuum_control.nodes import inputs, protocol
from continuum_control.nodes.common import (
    BadInputGuard,
    declare_table_params,
    run_node,
    stamp_from_step,
)
from continuum_control.nodes.config import ConfigReporter
from continuum_control.nodes.diagnostics import Diagnostics, Level
from continuum_control.nodes.identity import NodeIdentity
from continuum_control.nodes.inputs import Input, InputPort
from continuum_control.nodes.run import FAST_EXIT
from rclpy.node import Node

#: tips (step -> stamp) kept while ``track_start`` is not known
TIP_BUFFER = 100


class _Sender:
    """What the identity check reads of a status (step, run id, instance)."""

    def __init__(self, step: int, run_id: str, instance: str):
        self.step, self.run_id, self.instance = step, run_id, instance


class _Tip:
    """A parsed tip: x (m,) [m] and its stamp as it came (a reference answers with it)."""

    def __init__(self, x, stamp):
        self.x, self.stamp = x, stamp


class TrajectoryNode(Node):
    """The trajectory node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('trajectory', **kwargs)
        self.cfg = declare_table_params(self, params.TRAJECTORY)
        self.guard = BadInputGuard(self.get_logger())
        self.rate = float(self.cfg['rate'])
        self.realtime = self.cfg['timing'] == 'realtime'
        self.ahead = -1   # realtime: the newest step whose reference went out ahead
        self.path = path_for(self.cfg)
        self.published = 0
        self.last_tip = -1
        self.pending: OrderedDict[int, object] = OrderedDict()   # step -> stamp, unanswered
        self._reset_run()
        self.pub_ref = protocol.publisher(self, 'reference')
        self.diagnostics = Diagnostics(self, self._diagnose)
        self.pub_path = protocol.publisher(self, 'reference_path')
        self.ident = NodeIdentity(self, params.TRAJECTORY, None, self.guard,
                                  topic_table.SUBSCRIPTIONS['trajectory'],
                                  lockstep=False,   # a stray future tip: the controller
                                  on_plant=self._on_plant,
                                  layout=self.cfg)
        self.reporter = ConfigReporter(
            self, params.TRAJECTORY, self.cfg,
            lambda: {**self.ident.report_keys(), **self.guard.report_keys()})
        self.port = InputPort(self.guard, self.ident, self.rate, (
            # a tip of any step (the nearest one; a stray future tip is the controller's)
            Input('tip', lambda msg: _Tip(protocol.parse_point(
                msg, 'tip', self.cfg.m, self.cfg['task_frame']), msg.header.stamp),
                  step=inputs.NEAREST, order=inputs.MEASUREMENT, take=self._on_tip),
            # the controller's run state: its owner's, of this run (not far behind: last -1)
            Input('controller/phase', lambda msg: (protocol.status_values(msg),
                                                   protocol.track_start_of(msg)),
                  step=inputs.GRID, order=inputs.STATUS, owner=params.CONTROLLER,
                  sender=lambda k, v: _Sender(k, v[0].get('run_id', ''),
                                              v[0].get('instance', '')),
                  extra=lambda k, v: track_start_problem(self.track_start, v[1]),
                  take=self._on_status)))
        subs = self.port.subscribe(lambda t, cb: protocol.subscription(self, t, cb))
        self.sub_tip, self.sub_status = subs['tip'], subs['controller/phase']
        lap = path_for({**self.cfg, 'laps': 1.0})   # one lap, where the path is
        self.pub_path.publish(protocol.path_msg(
            stamp_from_step(0, self.rate),
            protocol.task_points_3d(lap.points, self.cfg['task_space']),
            self.cfg['task_frame'] or protocol.TASK_FRAME))
        self.get_logger().info(
            f'path {self.path.shape} ({len(self.path.points)} references, '
            f'{self.path.length * 1e3:.1f} mm per lap)')

    def _reset_run(self) -> None:
        self.track_start: int | None = 0 if self.cfg['jacobian_init'] == 'surrogate' else None
        self.pending.clear()

    def _on_plant(self, event: str, start: int) -> None:
        if event == NEW_RUN:
            self._reset_run()   # the plant restarted from home: a new run, a new probe
            self.last_tip = -1
            self.ahead = -1

    def _on_status(self, k: int, got) -> None:
        """Take the controller's run state (``controller/phase``): ``track_start``."""
        ts = got[1]
        if ts is None or ts == self.track_start:
            return
        if self.track_start is not None:
            self.get_logger().warning(
                f'track_start changes from {self.track_start} to {ts} (a new run?)')
        else:
            self.get_logger().info(f'tracking starts at step {ts}')
        self.track_start = ts
        pending, self.pending = self.pending, OrderedDict()
        for k, stamp in pending.items():
            self._answer(k, stamp)

    def _on_tip(self, k: int, tip: _Tip) -> None:
        self.last_tip = k
        stamp = protocol.copy_stamp(tip.stamp)
        if self.track_start is None:
            self.pending[k] = stamp
            while len(self.pending) > TIP_BUFFER:
                self.pending.popitem(last=False)
            return
        if not self.realtime:
            self._answer(k, stamp)
            return
        if k > self.ahead:   # not sent ahead with the previous step's (a gap, the start)
            self._answer(k, stamp)
        if k + 1 > self.ahead:
            self.ahead = k + 1
            self._answer(k + 1, stamp_from_step(k + 1, self.rate))

    def _diagnose(self) -> tuple[Level, str, dict]:
        """``/diagnostics``: STALE before the tracking start is known, OK after."""
        values = {'references sent': self.published, 'last tip step': self.last_tip}
        if self.track_start is None:
            return Level.STALE, 'waiting for the tracking start (the probe)', values
        return Level.OK, f'references from step {self.track_start}', values

    def _answer(self, k: int, stamp) -> None:
        x_d = reference_at(self.path, self.track_start, k)
        if x_d is None:
            return  # probing: no reference
        self.pub_ref.publish(protocol.point_msg(stamp, x_d,
                                                self.cfg['task_frame'] or protocol.TASK_FRAME))
        self.published += 1


def main(args=None):
    run_node(TrajectoryNode, args, exit_within=FAST_EXIT)


if __name__ == '__main__':
    main()
