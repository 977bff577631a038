"""Launch the continuum_control graph: recorder, trajectory, jacobian_estimator, controller
and plant, with one params file.

    ros2 launch continuum_control bringup.launch.py path:=square plant:=mechanics
    ros2 launch continuum_control bringup.launch.py params_file:=bags/<run>/params.yaml
    ros2 launch continuum_control bringup.launch.py plant:=mechanics path:=helix \
        params_file:=$(ros2 pkg prefix --share continuum_control)/config/spatial_4tendon.yaml

Arguments: ``params_file`` (``node: ros__parameters:`` file; default the package's
``config/defaults.yaml``; a run's file written by ``bringup`` works too), ``plant``
(surrogate | mechanics; it overrides the params file's: a spatial file's robot is the
mechanics plant, give ``plant:=mechanics`` with it), ``path`` (any path of the table;
default circle, it overrides the params file's: helix and tilted_circle need a spatial
params file), ``timing`` (lockstep | realtime; the choices are the parameter table's),
``output_dir`` (the recorder's bag directory, default ``bags``), ``namespace`` (every
node's; two runs at once on one domain need two; the params files key their sections
``/**/node``, so they apply in any namespace) and ``run_id`` (the run's identity on every
status; default made up here, one per launch). The plant waits
for the other four nodes to be in the graph before its first measurement (its
``wait_for_nodes``), so the recorder has everything from step 0. When the path is done
the controller exits (``exit_when_done``, set here), and an event handler on that exit
prints how to score the run and shuts the launch down: the other nodes get SIGINT and the
recorder closes the bag (Ctrl-C before that ends it the same way). It does not score
itself: ``ros2 run continuum_control analyze <bag>`` does (``ros2 run continuum_control
bringup`` runs, records and scores in one command).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from continuum_control.core.identity import new_token
from continuum_control.core.params import PARAMS

PACKAGE = 'continuum_control'
#: printed when the run ends (the controller exited)
DONE_MESSAGE = ('run done: score it with ros2 run continuum_control analyze <bag> '
                '(the newest directory under output_dir)')
OTHERS = ['recorder', 'trajectory', 'jacobian_estimator', 'controller']


def generate_launch_description():
    params_file = LaunchConfiguration('params_file')
    plant = LaunchConfiguration('plant')
    path = LaunchConfiguration('path')
    timing = LaunchConfiguration('timing')
    output_dir = LaunchConfiguration('output_dir')
    namespace = LaunchConfiguration('namespace')
    run_id = LaunchConfiguration('run_id')
    args = [
        DeclareLaunchArgument('params_file', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'config', 'defaults.yaml']),
            description='params file (node: ros__parameters:) for every node'),
        DeclareLaunchArgument('plant', default_value='surrogate',
                              choices=list(PARAMS['plant'].choices),
                              description='simulated plant'),
        DeclareLaunchArgument('path', default_value='circle',
                              choices=list(PARAMS['path'].choices),
                              description='reference path'),
        DeclareLaunchArgument('timing', default_value='lockstep',
                              choices=list(PARAMS['timing'].choices),
                              description='lockstep (deterministic) or realtime'),
        DeclareLaunchArgument('output_dir', default_value='bags',
                              description='directory of the recorder\'s bags'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node (default the root)'),
        DeclareLaunchArgument('run_id', default_value=f'launch-{new_token()[:12]}',
                              description='identity of the run (statuses of another run '
                              'are dropped)'),
    ]

    def node(executable, overrides):
        if executable != 'recorder':
            overrides = dict(overrides, run_id=run_id)
        return Node(package=PACKAGE, executable=executable, name=executable, output='screen',
                    emulate_tty=True, namespace=namespace, parameters=[params_file, overrides])

    nodes = [
        node('recorder', {'plant': plant, 'path': path, 'timing': timing,
                          'output_dir': output_dir}),
        node('trajectory', {'path': path, 'timing': timing}),
        node('jacobian_estimator', {'timing': timing}),
        node('controller', {'path': path, 'timing': timing, 'exit_when_done': True}),
        node('plant', {'plant': plant, 'timing': timing, 'wait_for_nodes': OTHERS}),
    ]
    controller = nodes[3]
    end = RegisterEventHandler(OnProcessExit(
        target_action=controller,
        on_exit=[LogInfo(msg=DONE_MESSAGE), EmitEvent(event=Shutdown(reason='run done'))]))
    return LaunchDescription(args + nodes + [end])
