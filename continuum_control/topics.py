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
The topic table of the node graph: names, types, QoS and meaning (no rclpy import).

Names are relative (they follow the node namespace and remap), except ``/clock``, which
ROS time needs at the root. Every quantity is SI. This table is the source of truth for
the nodes, the recorder, the live ``topic`` command, the analysis and docs/GRAPH.md.

QoS kinds:
- ``state``   reliable, volatile, keep last 100: per-step data and commands;
- ``latched`` reliable, transient local, keep last 1: the path, the run's configuration,
  the latest Jacobian/stiffness, the controller's run state (late joiners get the last
  one);
- ``clock``   reliable, volatile, keep last 100, as deep as ``state``: the recorder takes
  it beside a dozen per-step topics, and a shallower queue lost ticks whenever the recorder
  fell a few steps behind (ROS time subscribers are best effort, which matches).
"""
from __future__ import annotations

from dataclasses import dataclass

STATE = 'state'
LATCHED = 'latched'
CLOCK = 'clock'


@dataclass(frozen=True)
class Topic:
    name: str
    type: str  # noqa: A003 (ROS 2 type name, pkg/msg/Type, as ros2 topic type)
    qos: str           # STATE, LATCHED or CLOCK
    publisher: str     # node that publishes it
    description: str


TOPICS: tuple[Topic, ...] = (
    Topic('/clock', 'rosgraph_msgs/msg/Clock', CLOCK, 'plant',
          'simulated time, one tick per plant step (t_k = k / rate)'),
    Topic('joint_states', 'sensor_msgs/msg/JointState', STATE, 'plant',
          'measured actuators: name [insertion, tendon_left, tendon_right] (n tendons: '
          '[insertion, tendon_1 .. tendon_n]), position y [m], '
          'velocity = increment applied in the step that led here / dt [m/s], '
          'effort = tension tau [N]; stamp t_k'),
    Topic('tip', 'geometry_msgs/msg/PointStamped', STATE, 'plant',
          'measured tip in frame "task" (origin at the home tip): x = x_lat, z = x_ax, y = 0 '
          '[m] (spatial: the tip x, y, z); stamp t_k (same as joint_states)'),
    Topic('ground_truth/tip', 'geometry_msgs/msg/PointStamped', STATE, 'plant',
          'simulator only: the true tip (no noise, no delay), as tip'),
    Topic('ground_truth/joint_states', 'sensor_msgs/msg/JointState', STATE, 'plant',
          'simulator only: the true tensions, as joint_states (same names, position y [m], '
          'velocity) but effort = true tension tau [N] (no noise, no delay); stamp t_k'),
    Topic('backbone_load', 'std_msgs/msg/Float64', STATE, 'plant',
          'measured backbone load T_bb = (tau_l + tau_r) / 2 [N] (n tendons: their mean '
          'tension)'),
    Topic('backbone_shape', 'nav_msgs/msg/Path', STATE, 'plant',
          'backbone centre line in frame "base" (x, y lateral, z along the straight backbone, '
          'origin at the fixed base), 21 poses [m]; on the steps that are a multiple of '
          'shape_period and the first step the plant publishes'),
    Topic('reference', 'geometry_msgs/msg/PointStamped', STATE, 'trajectory',
          'reference tip x_d for the measurement with the same stamp, frame "task" [m]; '
          'none before the announced tracking start (track_start)'),
    Topic('reference_path', 'nav_msgs/msg/Path', LATCHED, 'trajectory',
          'the whole reference path (one lap), frame "task" [m]'),
    Topic('command', 'sensor_msgs/msg/JointState', STATE, 'controller',
          'commanded increment dy: position = dy [m] per actuator; header.stamp = stamp of '
          'the measurement it answers'),
    Topic('controller/status', 'diagnostic_msgs/msg/DiagnosticArray', STATE, 'controller',
          'one status per answered measurement (header.stamp = its stamp): code, reason, '
          'phase, QP solve time, the J and K used, track_start (the first tracking step, '
          'once known); the probe-complete status also J0, K0 and the probe report '
          '(delay, noise, dead band); keys in continuum_control/wire.py; the status of '
          'a change of the run state is also on controller/phase'),
    Topic('jacobian', 'std_msgs/msg/Float64MultiArray', LATCHED, 'jacobian_estimator',
          'latest J, m x n row-major (planar 2x3), dims labelled rows "x_lat,x_ax" '
          '(spatial "x,y,z"), columns "insertion,tendon_left,tendon_right" (the actuators '
          'of joint_states) [m/m]; when it changed, at most once per '
          'matrix_period of simulated time (every revision: jacobian_estimator/status)'),
    Topic('stiffness', 'std_msgs/msg/Float64MultiArray', LATCHED, 'jacobian_estimator',
          'latest K (tension stiffness), n x n (planar 3x3) row-major, labelled [N/m]; as '
          'jacobian'),
    Topic('jacobian_estimator/status', 'diagnostic_msgs/msg/DiagnosticArray', STATE,
          'jacobian_estimator', 'one status per measurement (header.stamp = its stamp): '
          'updated / skipped below the noise floor / rejected, revision, J and K exact'),
    Topic('run_config', 'std_msgs/msg/String', LATCHED, 'recorder',
          "the run's full validated configuration as YAML (recorded first, then again "
          "as assembled from the nodes' <node>/config reports: the last one is what ran)"),
)

#: the controller's run state (latched): published only when it changes, plus a heartbeat;
#: for the nodes and supervisors that need the run's rare events (tracking start, done, a
#: failed probe), not every step. Recorded; not part of :data:`TOPICS` (the per-run data a
#: bag holds and the analysis reads: bags recorded before it lack it and are complete)
RUN_STATE: tuple[Topic, ...] = (
    Topic('controller/phase', 'diagnostic_msgs/msg/DiagnosticArray', LATCHED, 'controller',
          'the run state, published only when it changes (the first answer of a run, the '
          'probe complete with track_start, a failed probe, done) and at most once a '
          'second of wall time while steps are answered (progress, late_cycles): a copy '
          'of the controller/status of that step (same keys, stamp, run_id and instance), '
          'so the last one holds everything known: phase, code, reason, step, '
          'track_start, late_cycles'),
)

#: topics the recorder records that no node of ours publishes (rclpy does, in every node);
#: not in TOPICS (the graph's own topics: the start gate, the exporter, ``missing``)
RECORDED: tuple[Topic, ...] = (
    Topic('/parameter_events', 'rcl_interfaces/msg/ParameterEvent', STATE,
          'every node (rclpy)', 'declared, changed and deleted parameters of every node '
          '(a live `ros2 param set` among them); recorded, and listed by `analyze`'),
)

#: the nodes that report the parameters they run with on ``<node>/config`` (the table's
#: sections; the recorder reports through ``run_config``)
CONFIG_NODES: tuple[str, ...] = ('plant', 'trajectory', 'jacobian_estimator', 'controller')
CONFIG_SUFFIX = 'config'

#: each node's own report (latched, republished on every live change): YAML with ``node``,
#: ``params`` (its declared table parameters as validated) and ``matched`` (per table topic
#: it publishes: the subscriptions matched so far; the plant's start gate reads it)
NODE_CONFIGS: tuple[Topic, ...] = tuple(
    Topic(f'{n}/{CONFIG_SUFFIX}', 'std_msgs/msg/String', LATCHED, n,
          f'the parameters {n} runs with (YAML: node, params as validated, matched '
          'subscriptions per published topic); republished on a live change')
    for n in CONFIG_NODES)

#: every topic a node of the package publishes: the table, the run state and the nodes'
#: reports
ALL_TOPICS: tuple[Topic, ...] = TOPICS + RUN_STATE + NODE_CONFIGS

#: table topics each node subscribes to (the recorder: every table topic but its own);
#: the start gate holds step 0 until every (publisher, topic, subscriber) is matched
#: (the plant and the trajectory need only the run's rare events: ``controller/phase``)
SUBSCRIPTIONS: dict[str, tuple[str, ...]] = {
    'recorder': tuple(t.name for t in TOPICS + RUN_STATE if t.publisher != 'recorder'),
    'trajectory': ('tip', 'controller/phase'),
    'jacobian_estimator': ('tip', 'joint_states', 'command', 'controller/status'),
    'controller': ('tip', 'joint_states', 'reference', 'jacobian_estimator/status'),
    'plant': ('command', 'controller/phase'),
}


#: subscribers outside the graph that a supervisor may name in the plant's
#: ``wait_for_nodes``: the bringup's observer (it follows the run state: progress, done,
#: failure; the bringup starts every node at once, so the plant's gate waits for it too)
OBSERVERS: dict[str, tuple[str, ...]] = {
    'bringup': ('controller/phase',),
}


def config_topic(node: str) -> str:
    """Return the name of ``node``'s parameter report (``controller/config``)."""
    return f'{node}/{CONFIG_SUFFIX}'


def matched_pairs() -> list[tuple[str, str, str]]:
    """Every (publisher node, table topic, subscriber node) of :data:`SUBSCRIPTIONS`."""
    return [(BY_NAME[t].publisher, t, sub) for sub, names in SUBSCRIPTIONS.items()
            for t in names]


def observer_pairs() -> list[tuple[str, str, str]]:
    """Every (publisher node, table topic, observer) of :data:`OBSERVERS`."""
    return [(BY_NAME[t].publisher, t, sub) for sub, names in OBSERVERS.items()
            for t in names]


BY_NAME: dict[str, Topic] = {t.name: t for t in ALL_TOPICS}

#: history depth of each QoS kind (messages kept per topic)
QOS_DEPTH: dict[str, int] = {STATE: 100, LATCHED: 1, CLOCK: 100}
#: durability of each QoS kind ('volatile' or 'transient_local'); every kind is reliable
QOS_DURABILITY: dict[str, str] = {STATE: 'volatile', LATCHED: 'transient_local',
                                  CLOCK: 'volatile'}


def entry(name: str) -> Topic | None:
    """
    Return the table entry a topic name stands for.

    The name is a table name (``tip``), or a resolved or recorded one (``/tip``,
    ``/ns/ground_truth/tip``: the longest table name it ends with, so ``/ground_truth/tip`` is
    ``ground_truth/tip``, not ``tip``). None when it stands for none.
    """
    t = BY_NAME.get(name)
    if t is not None:
        return t
    for r in RECORDED:   # root names, like /clock
        if name == r.name:
            return r
    best = None
    for cand in ALL_TOPICS:
        tail = cand.name.lstrip('/')
        if (name == tail or name == '/' + tail or name.endswith('/' + tail)) and (
                best is None or len(tail) > len(best.name.lstrip('/'))):
            best = cand
    return best
