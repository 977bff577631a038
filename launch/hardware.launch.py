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
Launch the graph on a lab's robot behind its standard topics (``plant: hardware``).

    ros2 launch continuum_control hardware.launch.py [params_file:=my_robot.yaml]
    ros2 launch continuum_control hardware.launch.py robot_sim:=surrogate enable:=true

``bringup.launch.py`` with the hardware defaults: ``params_file`` the package's
``config/hardware_example.yaml`` (edit a copy for your robot: topics, joint names,
scales, the tracker's frame and transform; docs/HARDWARE.md), ``namespace``
``/continuum`` (the driver owns ``/joint_states``: the graph's own topics go in a
namespace of their own). ``robot_sim``: no robot, a simulated one behind the same topics
(the plant it simulates: surrogate, mechanics or mujoco). ``enable``: ``true`` starts the
robot enabled; by default (``require_enable`` in the example) nothing moves until
``ros2 service call /continuum/controller/enable std_srvs/srv/Trigger``. ``path``,
``output_dir`` and ``run_id`` as in ``bringup.launch.py``. The run ends as there: the
controller exits when the path is done, any node that ends before ends the launch with
its reason.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'continuum_control'
#: the arguments handed to bringup.launch.py as given (its own defaults when not)
PASSED = ('params_file', 'namespace', 'robot_sim', 'enable', 'path', 'output_dir')


def generate_launch_description():
    args = [
        DeclareLaunchArgument('params_file', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'config', 'hardware_example.yaml']),
            description="the robot's params file (plant = hardware)"),
        DeclareLaunchArgument('namespace', default_value='/continuum',
                              description="namespace of the graph (not the driver's)"),
        DeclareLaunchArgument('robot_sim', default_value='', description=(
            'no robot: a simulated one behind the same topics (surrogate, mechanics, '
            'mujoco)')),
        DeclareLaunchArgument('enable', default_value='false',
                              description='true: the robot enabled at start'),
        DeclareLaunchArgument('path', default_value='',
                              description="reference path (default: the params file's)"),
        DeclareLaunchArgument('output_dir', default_value='',
                              description="directory of the bags (default: the file's)"),
    ]
    graph = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(
            os.path.join(os.path.dirname(os.path.abspath(__file__)), 'bringup.launch.py')),
        launch_arguments=[(name, LaunchConfiguration(name)) for name in PASSED])
    return LaunchDescription(args + [graph])
