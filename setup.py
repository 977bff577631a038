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

"""ament_python package: builds with colcon on a ROS 2 Jazzy install and with pip in a venv."""
from glob import glob
import os
import runpy

from setuptools import find_packages, setup

package_name = 'continuum_control'
HERE = os.path.dirname(os.path.abspath(__file__))

# Every executable `ros2 run continuum_control NAME` starts (console script NAME): the
# package's table, read on its own (importing the package would import its dependencies,
# which a colcon or pip build may not have yet).
executables = runpy.run_path(os.path.join(HERE, package_name, 'executables.py'))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools', 'numpy', 'osqp', 'PyYAML', 'rosbags', 'mcap',
                      'mujoco'],
    zip_safe=True,
    maintainer='continuum_control maintainers',
    maintainer_email='continuum-control@example.com',
    description='Model-less QP control of tendon-driven continuum manipulators',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': executables['console_scripts'](),
    },
)
