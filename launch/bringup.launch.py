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
Launch the continuum_control graph with one params file.

The graph: recorder, trajectory, jacobian_estimator, controller and plant.

    ros2 launch continuum_control bringup.launch.py path:=square plant:=mechanics
    ros2 launch continuum_control bringup.launch.py params_file:=bags/<run>/params.yaml
    ros2 launch continuum_control bringup.launch.py path:=helix \
        params_file:=$(ros2 pkg prefix --share continuum_control)/config/spatial_4tendon.yaml

Arguments: ``params_file`` (``node: ros__parameters:`` file; default the package's
``config/defaults.yaml``; a run's file written by ``bringup`` and the spatial files of
``config/`` work too), ``plant`` (surrogate | mechanics ...), ``path`` (any path of the
table; helix and tilted_circle need a spatial params file) and ``timing`` (lockstep |
realtime): each overrides the params file only when it is given, else the file's value
(else the table's default) holds; ``robot_sim`` (``plant = hardware`` without a robot:
also start ``robot_sim``, a lab robot simulated by that plant, in the root namespace) and
``enable`` (``true``: the robot enabled at start); ``output_dir`` (the recorder's bag
directory; default the file's, else ``bags``), ``namespace`` (every node's; two runs at
once on one domain need two; the params files key their sections ``/**/node``, so they
apply in any namespace) and ``run_id`` (the run's identity on every status; default made
up here, one per launch). The file and the arguments are checked together before any node starts: a
bad value ends the launch with one line and exit code 1.

The plant waits for the other four nodes to be in the graph before its first measurement
(``wait_for_nodes``), so the recorder has everything from step 0. When the path is done
the controller exits 0 (``exit_when_done``): the launch prints how to score the run and
shuts down (the other nodes get SIGINT, the recorder closes the bag). Any node that ends
before that (a bad parameter, a failed probe or a controller fault, a crash, a kill) ends
the launch too, with that node's reason and exit code 1; Ctrl-C ends it the same way with
the bag closed. What each node is given is decided in :mod:`continuum_control.launch_plan`.
The launch does not score: ``ros2 run continuum_control analyze <bag>`` does (``ros2 run
continuum_control bringup`` runs, records and scores in one command).
"""
from collections import deque
from functools import partial

from continuum_control import launch_plan
from continuum_control.core.identity import new_token
from continuum_control.core.params import PARAMS
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'continuum_control'
DONE_MESSAGE = launch_plan.DONE_MESSAGE
#: the lines of a node's output kept to name why it ended
KEPT_LINES = 5


def _choices(name):
    return f'; one of {", ".join(PARAMS[name].choices)}'


def generate_launch_description():
    args = [
        DeclareLaunchArgument('params_file', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'config', 'defaults.yaml']),
            description='params file (node: ros__parameters:) for every node'),
        DeclareLaunchArgument('plant', default_value='', description=(
            "simulated plant (default: the params file's)" + _choices('plant'))),
        DeclareLaunchArgument('path', default_value='', description=(
            "reference path (default: the params file's)" + _choices('path'))),
        DeclareLaunchArgument('timing', default_value='', description=(
            "lockstep (deterministic) or realtime (default: the params file's)")),
        DeclareLaunchArgument('output_dir', default_value='', description=(
            "directory of the recorder's bags (default: the params file's, else bags)")),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node (default the root)'),
        DeclareLaunchArgument('run_id', default_value=f'launch-{new_token()[:12]}',
                              description='identity of the run (statuses of another run '
                              'are dropped)'),
        DeclareLaunchArgument('robot_sim', default_value='', description=(
            'plant = hardware without a robot: also start robot_sim, a lab robot simulated '
            'by this plant behind its standard topics (surrogate, mechanics or mujoco)')),
        DeclareLaunchArgument('enable', default_value='false', description=(
            "true: the robot is enabled at start (the controller's require_enable off); "
            'else, with require_enable, nothing moves before ~/enable')),
    ]
    return LaunchDescription(args + [OpaqueFunction(function=_graph)])


def _graph(context):
    """
    Return the five nodes with their overrides (launch_plan.plan) and, per node.

    The handlers that end the launch when it exits.
    """
    def value(name):
        return LaunchConfiguration(name).perform(context)

    params_file, namespace = value('params_file'), value('namespace')
    overrides = launch_plan.plan(
        params_file, namespace=namespace, run_id=value('run_id'),
        output_dir=value('output_dir'), robot_sim=value('robot_sim'),
        enable=value('enable'),
        **{name: value(name) for name in launch_plan.TABLE_ARGUMENTS})
    ending = {}   # set once the run ends (done or failed): later exits are the shutdown
    actions = []
    # the simulated lab robot first, in the root namespace (a driver's topics are there)
    sim = [launch_plan.ROBOT_SIM] if launch_plan.ROBOT_SIM in overrides else []
    for name in sim + list(launch_plan.NODES):
        node = Node(package=PACKAGE, executable=name, name=name, output='screen',
                    emulate_tty=True, namespace='' if name in sim else namespace,
                    parameters=[params_file, overrides[name]])
        last = deque(maxlen=KEPT_LINES)
        actions += [
            node,
            RegisterEventHandler(OnProcessIO(
                target_action=node, on_stdout=partial(_keep, last),
                on_stderr=partial(_keep, last))),
            RegisterEventHandler(OnProcessExit(
                target_action=node, on_exit=partial(_on_exit, name, last, ending))),
        ]
    return actions


def _keep(last, event):
    last.extend(event.text.decode(errors='replace').splitlines())


def _on_exit(name, last, ending, event, context):
    """
    Return a node ended: the controller's exit 0 is the run done (shut down).

    Any other end before the launch shuts down fails the launch with the node's reason.
    """
    if context.is_shutdown or ending:
        return None
    ending['by'] = name
    if launch_plan.exit_ends_run_ok(name, event.returncode):
        return [LogInfo(msg=DONE_MESSAGE), EmitEvent(event=Shutdown(reason='run done'))]
    raise launch_plan.LaunchFailed(launch_plan.exit_reason(name, event.returncode,
                                                           list(last)))
