#!/usr/bin/env python3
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
Regenerate the parts of the docs that come from the tables.

The parameter table (docs/PARAMETERS.md), the topic table (docs/GRAPH.md), config/defaults.yaml,
the hardware example and the spatial robots' config files (config/spatial_*.yaml, from
:data:`SPATIAL_CONFIGS`). A test fails when they are stale.

    python3 dev.py exec python tools/update_docs.py
"""
from __future__ import annotations

import copy
from pathlib import Path
import re

from continuum_control import topics
from continuum_control.core import params, paramsfile
import yaml

ROOT = Path(__file__).resolve().parents[1]
START, END = '<!-- params-table:start -->', '<!-- params-table:end -->'
T_START, T_END = '<!-- topics-table:start -->', '<!-- topics-table:end -->'
QOS = {
    kind: (f'reliable, {topics.QOS_DURABILITY[kind].replace("_", " ")}, '
           f'keep last {topics.QOS_DEPTH[kind]}')
    for kind in (topics.STATE, topics.LATCHED, topics.CLOCK)}


def topics_table() -> str:
    lines = ['| topic | type | QoS | from | meaning |', '|---|---|---|---|---|']
    for t in (*topics.TOPICS, *topics.RUN_STATE, *topics.RECORDED):
        lines.append(f'| `{t.name}` | `{t.type}` | {QOS[t.qos]} | {t.publisher} | '
                     f'{t.description} |')
    return '\n'.join(lines)


YAML_HEADER = ('# Defaults of every node, generated from continuum_control/core/params.py '
               '(the table).\n# Form: /**/node: ros__parameters: (the node in any namespace),\n'
               '# pass with --ros-args --params-file. A test checks it.\n')


def _fill(text: str, start: str, end: str, body: str) -> str:
    block = f'{start}\n{body}\n{end}'
    return re.sub(re.escape(start) + '.*?' + re.escape(end), lambda _: block, text, flags=re.S)


#: the docs holding a generated table (the marked block of each is rewritten)
TABLE_DOCS = ('docs/PARAMETERS.md', 'docs/GRAPH.md')


def readme_text(text: str) -> str:
    """``text`` with its generated tables (parameters, topics) current."""
    text = _fill(text, START, END, params.markdown_table())
    return _fill(text, T_START, T_END, topics_table())


def defaults_yaml() -> str:
    sections = paramsfile.to_yaml_sections(params.validate(), recorder=True)
    return YAML_HEADER + yaml.safe_dump({f'/**/{n}': s for n, s in sections.items()},
                                        sort_keys=False, default_flow_style=None)


def _spatial(angles: tuple[float, ...]) -> dict:
    """
    Return the spatial robot with tendons at ``angles`` [deg] on the mechanics plant.

    Every per-actuator array with the planar robot's values for the stage and for each tendon; the
    square 80 mm wide, 20 mm below the home tip (reachable inside the tension limits with the
    measured K: docs/METHOD.md section 9, benchmarks/bench_spatial.py).
    """
    nt = len(angles)
    na = nt + 1
    return {
        'task_space': 'spatial', 'tendon_angles': list(angles), 'plant': 'mechanics',
        'estimate_stiffness': True, 'tau0': [1.65] * na,
        'plant_stiffness': [90.0] + [400.0] * nt, 'stiffness': [90.0] + [400.0] * nt,
        'dy_max': [0.001] * na, 'dy_min': [-0.001] * na,
        'travel_min': [-0.1] + [-0.02] * nt, 'travel_max': [0.1] + [0.02] * nt,
        'probe_delta': [0.0005] + [0.00002] * nt, 'probe_delta_max': [0.01] + [0.002] * nt,
        'actuator_step_max': [0.01] + [0.002] * nt,
        'path': 'square', 'path_size': 0.08, 'path_center': [0.0, 0.0, -0.02],
    }


#: the spatial robots' params files: file name -> (what it is, the values that differ
#: from the table's defaults); ``main`` writes each in the form of config/defaults.yaml
SPATIAL_CONFIGS = {
    'spatial_4tendon.yaml': ('four tendons at 0, 90, 180, 270 degrees',
                             _spatial((0.0, 90.0, 180.0, 270.0))),
    'spatial_3tendon.yaml': ('three tendons at 90, 210, 330 degrees',
                             _spatial((90.0, 210.0, 330.0))),
}


def spatial_yaml(name: str) -> str:
    """
    Return the text of ``config/<name>`` (a key of :data:`SPATIAL_CONFIGS`).

    Every node's parameters, as config/defaults.yaml, with the spatial robot's values.
    """
    what, values = SPATIAL_CONFIGS[name]
    sections = paramsfile.to_yaml_sections(params.validate(values), recorder=True)
    header = (f'# The spatial robot: {what}, on the mechanics plant, the tip in 3-D\n'
              '# (docs/METHOD.md section 9). Generated by tools/update_docs.py from its\n'
              "# SPATIAL_CONFIGS (edit there); every node's parameters, as defaults.yaml.\n"
              '# pass with --config, or --ros-args --params-file. A test checks it.\n')
    return header + yaml.safe_dump({f'/**/{n}': s for n, s in sections.items()},
                                   sort_keys=False, default_flow_style=None)


#: config/hardware_example.yaml: a lab's robot behind its standard topics (plant = hardware)
HARDWARE_VALUES = {
    'plant': 'hardware', 'timing': 'realtime', 'rate': 100.0,
    'hw_command_topic': '/tendon_controller/commands',
    'hw_joint_states_topic': '/joint_states',
    'hw_tracker_topic': '/mocap/tip_marker/pose',
    'hw_joint_names': 'stage_joint, tendon_left_joint, tendon_right_joint',
    'tracker_frame': 'mocap',
    # the mocap frame: its origin 0.30 m above the base, turned 90 degrees about z
    'tracker_translation': [0.0, 0.0, 0.3],
    'tracker_rotation': [0.0, 0.0, 0.7071067811865476, 0.7071067811865476],
    'tip_offset': [0.0, 0.0, 0.005],
    'max_age': 0.05,
    'require_enable': True,
    'occlusion_max': 0.5,
}
HARDWARE_HEADER = """\
# A lab's tendon robot behind its standard topics (plant = hardware; docs/HARDWARE.md).
# The plant node drives it: absolute actuator positions as
# std_msgs/Float64MultiArray on hw_command_topic (a ros2_control
# forward_command_controller, joints in hw_joint_names order, hw_position_scale m per
# joint unit), positions and
# efforts (the tensions, hw_effort_scale N per unit) from the driver's /joint_states by
# joint name, the tip from a tracker's geometry_msgs/PoseStamped (tracker_frame) through
# the fixed transform tracker_translation / tracker_rotation (x, y, z, w) and tip_offset.
# Realtime only; a sensor older than max_age [s] at a tick: no measurement that step.
# require_enable: nothing moves before the controller's ~/enable (bringup --enable calls
# it once the graph is up); ~/hold and ~/resume hold the robot and let it go on.
# occlusion_max [s]: the tracker lost, the controller tracks on its prediction that long.
# Run the graph in a namespace of its own: the driver owns /joint_states, e.g.
#   python3 dev.py exec bringup --config config/hardware_example.yaml --namespace /continuum \\
#     --enable
# or, on a ROS 2 install: ros2 launch continuum_control hardware.launch.py [enable:=true]
# Without a robot, first start the simulated one (its section is the last of this file):
#   python3 dev.py exec robot_sim --ros-args --params-file config/hardware_example.yaml
# Generated by tools/update_docs.py from its HARDWARE_VALUES (edit there); every node's
# parameters, as defaults.yaml. A test checks it.
"""


#: the simulated lab robot's own parameters (nodes/robot_sim_node.py) in the example
ROBOT_SIM_VALUES = {'sim_plant': 'surrogate', 'joint_rate': 200.0, 'tracker_rate': 120.0,
                    'tracker_latency': 0.005, 'tracker_jitter': 0.001}


def hardware_yaml() -> str:
    """
    Return the text of config/hardware_example.yaml.

    Every node's parameters, and a section for the simulated robot (robot_sim: the plant's
    parameters and its own).
    """
    sections = paramsfile.to_yaml_sections(params.validate(HARDWARE_VALUES), recorder=True)
    sections['robot_sim'] = {'ros__parameters': {
        **copy.deepcopy(sections['plant']['ros__parameters']), **ROBOT_SIM_VALUES}}
    return HARDWARE_HEADER + yaml.safe_dump({f'/**/{n}': s for n, s in sections.items()},
                                            sort_keys=False, default_flow_style=None)


def main() -> None:
    for name in TABLE_DOCS:
        doc = ROOT / name
        doc.write_text(readme_text(doc.read_text()))
    (ROOT / 'config' / 'defaults.yaml').write_text(defaults_yaml())
    for name in SPATIAL_CONFIGS:
        (ROOT / 'config' / name).write_text(spatial_yaml(name))
    (ROOT / 'config' / 'hardware_example.yaml').write_text(hardware_yaml())
    print(', '.join(TABLE_DOCS) + ', config/defaults.yaml, config/hardware_example.yaml '
          'and config/' + ', config/'.join(SPATIAL_CONFIGS) + ' regenerated')


if __name__ == '__main__':
    main()
