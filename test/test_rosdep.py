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
package.xml's rosdep keys resolve (against a vendored excerpt of rosdistro's rules).

What has no key is installed by the install section (docs/ROS2.md).
"""
from pathlib import Path
import re
import xml.etree.ElementTree as ET

import yaml

ROOT = Path(__file__).resolve().parent.parent
KEYS = yaml.safe_load((ROOT / 'test' / 'data' / 'rosdep_keys.yaml').read_text())
DEPENDS = ('depend', 'build_depend', 'exec_depend', 'test_depend', 'buildtool_depend',
           'build_export_depend', 'doc_depend')


def _keys() -> list[str]:
    root = ET.parse(ROOT / 'package.xml').getroot()
    return [e.text.strip() for tag in DEPENDS for e in root.iter(tag)]


def _install_section() -> str:
    """docs/ROS2.md, where the README sends a ROS 2 user."""
    return (ROOT / 'docs' / 'ROS2.md').read_text()


def test_every_package_xml_key_has_a_rosdistro_rule():
    keys = _keys()
    assert 'rclpy' in keys and 'python3-numpy' in keys
    known = set(KEYS['ros_packages']) | set(KEYS['rules'])
    assert [k for k in keys if k not in known] == []
    for gone in ('python3-osqp-pip', 'python3-mcap-pip'):   # no such rule in rosdistro
        assert gone not in keys


def test_pip_only_dependencies_are_installed_by_the_readme():
    section = _install_section()
    pip = [line for line in section.splitlines() if line.startswith('pip install')]
    assert len(pip) == 1, pip
    names = pip[0].split('#')[0].split()[2:]
    for dep in KEYS['pip_only']:
        assert dep in names, dep
    # the figures and their tests import matplotlib: collection must not depend on rosdep
    assert 'matplotlib' in names, names
    # and package.xml says so too
    xml = (ROOT / 'package.xml').read_text()
    comment = re.search(r'pip-only[^>]*-->', xml, re.S).group(0)
    for dep in KEYS['pip_only']:
        assert dep in comment, dep
    # pip-world requirements name them (the same distributions)
    reqs = (ROOT / 'requirements.txt').read_text().split()
    for dep in KEYS['pip_only']:
        assert dep in reqs, dep


def test_the_install_section_runs_rosdep_from_the_workspace():
    section = _install_section()
    assert 'rosdep install --from-paths src -y --ignore-src' in section
    assert section.index('pip install') < section.index('rosdep install')


#: the ROS packages the code may import (a module of these is a ROS package's)
ROS_IMPORTS = re.compile(r'^(rclpy|launch|launch_ros|ros2launch|ament_index_python|'
                         r'\w+_msgs|\w+_srvs|\w+_interfaces)$')


def test_every_imported_ros_package_is_in_package_xml():
    """
    Check that every imported ROS package is a dependency in package.xml.

    Every ROS package imported anywhere in the package and the launch files (also the optional
    ones inside functions, as tf2_msgs) is a dependency of package.xml.
    """
    import ast

    imported = set()
    for path in [*(ROOT / 'continuum_control').rglob('*.py'), *(ROOT / 'launch').glob('*.py')]:
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and node.module
                     and not node.level else [])
            imported |= {n.split('.')[0] for n in names if ROS_IMPORTS.match(n.split('.')[0])}
    assert {'rclpy', 'std_srvs', 'launch_ros', 'tf2_msgs'} <= imported, imported
    assert sorted(imported - set(_keys())) == []
