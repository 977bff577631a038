"""ament_python package: builds with colcon on a ROS 2 Jazzy install and with pip in a venv."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'continuum_control'

# Every executable `ros2 run continuum_control NAME` starts (console script NAME).
EXECUTABLES = {
    # the node graph
    'plant': 'continuum_control.nodes.plant_node:main',
    'trajectory': 'continuum_control.nodes.trajectory_node:main',
    'controller': 'continuum_control.nodes.controller_node:main',
    'jacobian_estimator': 'continuum_control.nodes.estimator_node:main',
    'recorder': 'continuum_control.nodes.recorder_node:main',
    'replay': 'continuum_control.nodes.replay_node:main',
    # commands
    'bringup': 'continuum_control.bringup:main',
    'loop': 'continuum_control.cli.loop:main',
    'topic': 'continuum_control.cli.topic:main',
    'analyze': 'continuum_control.analysis.cli:main',
    'report': 'continuum_control.analysis.report:main',
    'paper_compare': 'continuum_control.analysis.paper:main',
}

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
    install_requires=['setuptools', 'numpy', 'osqp', 'PyYAML', 'rosbags', 'mcap'],
    zip_safe=True,
    maintainer='continuum_control maintainers',
    maintainer_email='continuum-control@example.com',
    description='Model-less QP control of tendon-driven continuum manipulators',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
