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
The parameter table: the single source of truth for every tunable.

Each entry has a default, a unit, a description, a valid range (or a set of choices) and
the nodes that declare it. The table feeds three things:

- :func:`validate`, which every entry point (in-process loop, ROS nodes, bringup) calls;
  it refuses a value out of range or a broken relation (``tau_min < tau_max`` ...) with
  a :class:`ConfigError` whose message names the value and the rule;
- the ROS parameter descriptors (``continuum_control.nodes.common``);
- ``config/defaults.yaml`` (``node: ros__parameters:``), which a test checks against it.

A params file is read by :mod:`continuum_control.core.paramsfile` (rcl's rules, with
limits), which imports this table; this module imports nothing of it.

Units are SI (m, N, s). Per-step quantities (``s_max``, ``dy_max``, ``ref_spacing``) are
per control step; the step ``rate`` turns them into speeds.
"""
from __future__ import annotations

from dataclasses import dataclass
import difflib
import re
from typing import Any, Iterable, Mapping

import numpy as np

from . import robot
from .paths import PATHS, SPATIAL_PATHS
from .plant_rules import config_problems, PLANT_NAMES

#: the planar robot's names (the default configuration); a configuration's own are
#: ``Config.actuator_names`` / ``Config.task_names``
ACTUATOR_NAMES = robot.PLANAR_ACTUATOR_NAMES
TASK_NAMES = robot.PLANAR_TASK_NAMES

PLANT = 'plant'
TRAJECTORY = 'trajectory'
CONTROLLER = 'controller'
ESTIMATOR = 'jacobian_estimator'
NODES = (PLANT, TRAJECTORY, CONTROLLER, ESTIMATOR)
ALL = NODES


class ConfigError(ValueError):
    """A parameter value or a relation between values breaks a rule of the table."""


@dataclass(frozen=True)
class Param:
    """
    One tunable.

    ``default`` is a float, int, bool, str or a tuple of floats (an array: ``length``
    values, or one per ``per``: ``actuator`` (as ``tau0``), ``tendon`` (as
    ``tendon_angles``) or ``task`` coordinate (m, from ``task_space``)). ``low``/``high``
    bound every element (inclusive). ``read_only`` params cannot change while a node runs.
    """

    name: str
    default: Any
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = True
    nodes: tuple[str, ...] = ALL
    length: int | None = None  # fixed array length; None with a tuple default: see per
    per: str = 'actuator'      # actuator | tendon | task: what the array has one value of
    #: a string without choices: the regular expression it must match whole
    pattern: str | None = None

    @property
    def kind(self) -> str:
        d = self.default
        if isinstance(d, bool):
            return 'bool'
        if isinstance(d, int):
            return 'int'
        if isinstance(d, float):
            return 'float'
        if isinstance(d, str):
            return 'str'
        return 'float_array'


TABLE: tuple[Param, ...] = (
    # --- timing --------------------------------------------------------------------
    Param('rate', 100.0, 'Hz', 'control step rate; the simulated time step is 1/rate',
          1.0, 5000.0),
    Param('timing', 'lockstep', '', 'lockstep: the plant advances one step per command and '
          'the controller waits for the Jacobian of the previous step (deterministic); '
          'realtime: the plant steps at a fixed rate', choices=('lockstep', 'realtime')),
    Param('measurement_timeout', 0.5, 's', 'wall time without a new measurement after '
          'which the controller stops commanding (lockstep: also the plant re-publish period)',
          0.01, 60.0, read_only=False, nodes=(PLANT, CONTROLLER)),
    Param('lockstep_wait', True, '', 'lockstep: the controller waits for the reference and '
          'the estimator status of each step however long while their nodes are there '
          '(no wall-clock timeout changes what a run computes); false: past '
          'measurement_timeout it goes on without them (the last Jacobian; HELD_STALE '
          'for want of a reference)', read_only=False, nodes=(CONTROLLER,)),
    Param('max_steps', 0, 'steps', 'stop after this many tracking steps (0: one pass '
          'of the path times laps)', 0, 10_000_000, nodes=(TRAJECTORY, CONTROLLER)),
    # --- robot geometry and plant ---------------------------------------------------
    Param('backbone_length', 0.280, 'm', 'backbone length L (home tendon coordinate)',
          0.01, 5.0),
    Param('task_space', robot.PLANAR, '', 'planar: the tip [x_lat, x_ax] in the bending '
          'plane (the paper); spatial: the tip [x, y, z] in 3-D (needs 3 or more tendons '
          'around the backbone)', choices=robot.TASK_SPACES),
    Param('tendon_angles', robot.PLANAR_PAIR, 'deg', 'direction phi_j of each tendon in the '
          'cross-section (0: +x, 90: +y); one per tendon, tau0 has one more value (the '
          'insertion stage)', -360.0, 360.0, nodes=(PLANT, CONTROLLER, ESTIMATOR),
          per='tendon'),
    Param('plant', 'surrogate', '', 'simulated plant: surrogate (the paper, linear), '
          'mechanics (tendon-driven rod on an insertion stage) or mujoco (a rod of disks '
          'with inertia, slack tendons and contact, simulated by MuJoCo); hardware: a real '
          'robot behind its standard topics (the hw_* and tracker_* parameters; realtime)',
          choices=PLANT_NAMES, nodes=(PLANT,)),
    Param('tau0', (1.65, 1.65, 1.65), 'N', 'tensions at home (pre-tension), '
          '[insertion, left, right]', 0.0, 100.0, nodes=(PLANT, CONTROLLER, ESTIMATOR)),
    Param('surrogate_kx', 20.0, 'm/m', 'surrogate lateral gain k_x (plant; and the nominal '
          'gain of the surrogate Jacobian initialisation)', 0.01, 1000.0,
          nodes=(PLANT, CONTROLLER, ESTIMATOR)),
    Param('surrogate_ky', 25.0, 'm/m', 'surrogate axial gain k_y (plant; and nominal)',
          0.01, 1000.0, nodes=(PLANT, CONTROLLER, ESTIMATOR)),
    Param('plant_stiffness', (90.0, 400.0, 400.0), 'N/m', 'surrogate plant tension '
          'stiffness diag(K): tau = tau0 + K (y - y0)', 0.0, 1e7, nodes=(PLANT,)),
    Param('tendon_offset', 0.005, 'm', 'mechanics: tendon offset r from the neutral axis',
          1e-5, 0.1, nodes=(PLANT,)),
    Param('bending_stiffness', 2.945e-3, 'N m^2', 'mechanics: backbone EI', 1e-7, 1e3,
          nodes=(PLANT,)),
    Param('axial_stiffness', 4.7e4, 'N', 'mechanics: backbone EA', 1.0, 1e9, nodes=(PLANT,)),
    Param('tendon_stiffness', 5.0e4, 'N/m', 'mechanics: tendon stiffness k_t', 1.0, 1e9,
          nodes=(PLANT,)),
    Param('stage_stiffness', 15.0, 'N/m', 'mechanics, mujoco: insertion stage preload '
          'spring k_i', 0.0, 1e7, nodes=(PLANT,)),
    # the MuJoCo robot (core/mujoco_plant.py; METHOD.md section 10); the backbone's
    # length, EI, the tendon offset and the stage spring are the rows above
    Param('disks', 20, '', 'mujoco: spacer disks (bodies) along the backbone, each joined '
          'to the one below by hinges of stiffness EI / (L / disks)', 2, 200, nodes=(PLANT,)),
    Param('disk_mass', 0.001, 'kg', 'mujoco: mass of each disk (a thin disk of disk_radius)',
          1e-6, 10.0, nodes=(PLANT,)),
    Param('disk_radius', 0.008, 'm', 'mujoco: disk radius (inertia; the wall contact); '
          'larger than tendon_offset', 1e-4, 0.5, nodes=(PLANT,)),
    Param('torsional_stiffness', 2.2e-3, 'N m^2', 'mujoco: backbone GJ (spatial: a hinge '
          'about the axis per disk, GJ / ds)', 1e-7, 1e3, nodes=(PLANT,)),
    Param('bending_damping', 4e-4, 'N m^2 s', 'mujoco: Kelvin-Voigt damping of the '
          'backbone, moment per curvature rate (each hinge: this / ds; torsion: times '
          'GJ / EI)', 0.0, 100.0, nodes=(PLANT,)),
    Param('servo_stiffness', 5.0e4, 'N/m', "mujoco: stiffness of each tendon's position "
          "servo on the tendon length (the tendon's elasticity with it)", 1.0, 1e8,
          nodes=(PLANT,)),
    Param('servo_damping', 0.0, 'N s/m', 'mujoco: damping of each tendon servo on the '
          "tendon's speed", 0.0, 1e6, nodes=(PLANT,)),
    Param('servo_time_constant', 0.002, 's', 'mujoco: first-order lag of every servo '
          '(stage and tendons) behind its commanded position', 1e-5, 1.0, nodes=(PLANT,)),
    Param('stage_mass', 0.05, 'kg', 'mujoco: moving mass of the insertion stage', 1e-4,
          100.0, nodes=(PLANT,)),
    Param('gravity', False, '', 'mujoco: gravity on (9.81 m/s^2 along gravity_direction); '
          "off: the paper's robot is for space", nodes=(PLANT,)),
    Param('gravity_direction', (0.0, 0.0, -1.0), '', 'mujoco: direction of gravity in frame '
          'base (z along the straight backbone; normalised)', -1.0, 1.0, nodes=(PLANT,),
          length=3),
    Param('sim_timestep', 0.001, 's', 'mujoco: integrator time step (implicitfast); 1 / '
          'rate must be a whole number of them, small enough for the robot (refused when '
          'not)', 1e-6, 0.1, nodes=(PLANT,)),
    # --- disturbances (all off by default) -----------------------------------------
    Param('tip_noise', 0.0, 'm', 'tip measurement noise, Gaussian sigma', 0.0, 0.01,
          nodes=(PLANT,)),
    Param('tension_noise', 0.0, 'N', 'tension sensor noise, Gaussian sigma', 0.0, 1.0,
          nodes=(PLANT,)),
    Param('delay_steps', 0, 'steps', 'measurement delay (tip and tensions)', 0, 1000,
          nodes=(PLANT,)),
    Param('backlash', 0.0, 'm', 'tendon dead band taken up after each reversal', 0.0, 0.01,
          nodes=(PLANT,)),
    Param('wall_enabled', False, '', 'a wall (a line in the task plane; a plane in 3-D) the '
          'tip cannot cross', nodes=(PLANT,)),
    Param('wall_point', (0.06, 0.0), 'm', 'a point on the wall, one value per task '
          'coordinate ([x_lat, x_ax] or [x, y, z])', -1.0, 1.0, nodes=(PLANT,), per='task'),
    Param('wall_normal', (-1.0, 0.0), '', 'wall normal, pointing into the free side (one '
          'value per task coordinate)', -1.0, 1.0, nodes=(PLANT,), per='task'),
    Param('gain_step_time', -1.0, 's', 'time of a step change of the plant gains '
          '(negative: never)', -1.0, 1e6, nodes=(PLANT,)),
    Param('gain_step_factor', 1.0, '', 'factor applied to the plant tip gains at '
          'gain_step_time (mechanics: bending compliance)', 0.1, 10.0, nodes=(PLANT,)),
    Param('seed', 0, '', 'random seed of the noise', 0, 2**31 - 1, nodes=(PLANT,)),
    # --- a robot we did not write (plant = hardware, issue #23) -------------------------
    Param('hw_command_topic', '/forward_position_controller/commands', '',
          'plant = hardware: where the absolute actuator positions go '
          '(std_msgs/Float64MultiArray, hw_joint_names order: a forward_command_controller)',
          nodes=(PLANT,), pattern=r'[A-Za-z0-9_/~{}]{1,200}'),
    Param('hw_joint_states_topic', '/joint_states', '', "plant = hardware: the driver's "
          'sensor_msgs/JointState (position, and effort as tensions unless hw_tension_topic), '
          'mapped by joint name', nodes=(PLANT,), pattern=r'[A-Za-z0-9_/~{}]{1,200}'),
    Param('hw_tracker_topic', '/tracker/pose', '', "plant = hardware: the tracker's "
          'geometry_msgs/PoseStamped of the tracked body', nodes=(PLANT,),
          pattern=r'[A-Za-z0-9_/~{}]{1,200}'),
    Param('hw_tension_topic', '', '', "plant = hardware: the load cells' own "
          'std_msgs/Float64MultiArray (one tension per actuator [N]); empty: the effort of '
          'hw_joint_states_topic', nodes=(PLANT,), pattern=r'[A-Za-z0-9_/~{}]{0,200}'),
    Param('hw_joint_names', '', '', "plant = hardware: the driver's joint names, one per "
          "actuator in the actuators' order, comma separated (the ros2_control joints); "
          'empty: the actuator names', nodes=(PLANT,), pattern=r'[A-Za-z0-9_/ ,.-]{0,1000}'),
    Param('hw_position_scale', 1.0, 'm/unit', 'plant = hardware: actuator displacement per '
          'joint position unit (a motor in rad: the drum radius)', 1e-9, 1e6, nodes=(PLANT,)),
    Param('hw_effort_scale', 1.0, 'N/unit', 'plant = hardware: tension per effort unit of '
          'the joint states', 1e-9, 1e9, nodes=(PLANT,)),
    Param('tracker_translation', (0.0, 0.0, 0.0), 'm', 'plant = hardware: the tracker '
          "frame's origin in the task frame (x = R p + t)", -100.0, 100.0, nodes=(PLANT,),
          length=3),
    Param('tracker_rotation', (0.0, 0.0, 0.0, 1.0), '', 'plant = hardware: the tracker '
          "frame's orientation in the task frame, quaternion (x, y, z, w)", -1.0, 1.0,
          nodes=(PLANT,), length=4),
    Param('tip_offset', (0.0, 0.0, 0.0), 'm', 'plant = hardware: the tip from the tracked '
          "body, in the body's frame", -10.0, 10.0, nodes=(PLANT,), length=3),
    Param('tracker_frame', '', '', "plant = hardware: the frame_id the tracker's poses "
          'must carry (another is refused and counted); empty: any', nodes=(PLANT,),
          pattern=r'[A-Za-z0-9_./-]{0,64}'),
    Param('hw_sample_age', 0.0, 's', 'plant = hardware: 0: each tick measures the newest '
          "samples (the tip later than the tensions by the tracker's latency and up to its "
          'period); > 0: the tip and the tensions both interpolated at this long before the '
          "tick, one constant delay for both (at least the tracker's latency + jitter + "
          'period; benchmarks/bench_hardware.py)', 0.0, 1.0, nodes=(PLANT,)),
    Param('max_age', 0.05, 's', 'plant = hardware: a sensor sample older than this at a '
          'tick is stale: no measurement goes out for that step (the controller holds, its '
          'status naming what is missing) until it is fresh again', 1e-3, 10.0,
          nodes=(PLANT,)),
    Param('actuator_step_max', (0.01, 0.002, 0.002), 'm/step', 'plant: largest |increment| '
          'an actuator takes in one step; a command beyond it (or one that leaves the travel) '
          "is refused and the plant holds (at least dy_max and the probe's largest push)",
          1e-9, 1.0, nodes=(PLANT,)),
    Param('shape_period', 10, 'steps', 'publish backbone_shape on every step k with k a '
          'multiple of this (and on the first step the plant publishes); 1: every step. '
          'The backbone figure draws the recorded shape nearest each moment',
          1, 1_000_000, nodes=(PLANT,)),
    # --- reference path --------------------------------------------------------------
    Param('path', 'circle', '', 'reference path (circle, pentagon, square: paper table 2; '
          'figure_eight; helix and tilted_circle: spatial only)',
          choices=tuple(PATHS), nodes=(TRAJECTORY, CONTROLLER)),
    Param('path_size', 0.080, 'm', 'circle / helix radius, pentagon circumradius, square '
          'side, figure-eight half width', 0.001, 1.0, nodes=(TRAJECTORY, CONTROLLER)),
    Param('path_center', (0.0, 0.0), 'm', 'centre of the path relative to the home tip, one '
          'value per task coordinate (spatial: [0, 0, -0.02] is the path 20 mm below the home '
          'tip, at a height of L - 0.02 above the base)', -1.0, 1.0,
          nodes=(TRAJECTORY, CONTROLLER), per='task'),
    Param('path_rotation', (0.0, 0.0, 0.0), 'deg', 'spatial: the path plane turned by roll, '
          'pitch, yaw (about x, then y, then z) from the cross-section plane x-y; '
          '[90, 0, 0] is the bending plane x-z of the planar robot. planar: must be 0',
          -360.0, 360.0, nodes=(TRAJECTORY, CONTROLLER), length=3),
    Param('path_tilt', 30.0, 'deg', "tilted_circle: the circle turned about its plane's "
          'first axis by this much', -89.0, 89.0, nodes=(TRAJECTORY, CONTROLLER)),
    Param('helix_pitch', 0.02, 'm', "helix: rise per turn along the path plane's normal "
          '(negative: descends)', -0.5, 0.5, nodes=(TRAJECTORY, CONTROLLER)),
    Param('ref_spacing', 0.0005, 'm/step', 'reference spacing along the path per step',
          1e-6, 0.01, nodes=(TRAJECTORY, CONTROLLER)),
    Param('laps', 1.0, '', 'passes around the path', 0.05, 1000.0,
          nodes=(TRAJECTORY, CONTROLLER)),
    # --- controller (QP, eq. 8-10) --------------------------------------------------------
    Param('tau_min', 0.3, 'N', 'slack bound: lowest admissible tendon tension', 0.0, 100.0,
          read_only=False, nodes=(CONTROLLER,)),
    Param('tau_max', 3.0, 'N', 'highest admissible tendon tension', 0.001, 1000.0,
          read_only=False, nodes=(CONTROLLER,)),
    Param('s_max', 0.001, 'm/step', 'step-size cap on the commanded tip motion', 1e-6, 0.1,
          read_only=False, nodes=(CONTROLLER,)),
    Param('lambda_x', 1.0, '', 'QP weight of tracking (dimensionless)', 0.0, 1e6,
          read_only=False, nodes=(CONTROLLER,)),
    Param('lambda_t', 0.01, '', 'QP weight of tension / backbone load', 0.0, 1e6,
          read_only=False, nodes=(CONTROLLER,)),
    Param('lambda_y', 0.01, '', 'QP weight of actuator smoothness', 0.0, 1e6,
          read_only=False, nodes=(CONTROLLER,)),
    Param('dy_max', (0.001, 0.001, 0.001), 'm/step', 'largest actuator increment per step',
          1e-9, 0.1, read_only=False, nodes=(CONTROLLER,)),
    Param('dy_min', (-0.001, -0.001, -0.001), 'm/step', 'most negative actuator increment',
          -0.1, -1e-9, read_only=False, nodes=(CONTROLLER,)),
    Param('travel_min', (-0.100, -0.020, -0.020), 'm', 'actuator travel below home, y - y0',
          -10.0, 0.0, read_only=False, nodes=(CONTROLLER, PLANT)),
    Param('travel_max', (0.100, 0.020, 0.020), 'm', 'actuator travel above home, y - y0',
          0.0, 10.0, read_only=False, nodes=(CONTROLLER, PLANT)),
    Param('stiffness', (90.0, 400.0, 400.0), 'N/m', 'controller tension stiffness diag(K) '
          '(the paper); replaced by the measured K when estimate_stiffness is on',
          0.0, 1e7, nodes=(CONTROLLER, ESTIMATOR)),
    Param('estimate_stiffness', False, '', 'measure K by the probe and update it online',
          nodes=(CONTROLLER, ESTIMATOR)),
    Param('occlusion_max', 0.0, 's', 'realtime: the tracker lost (joint states without a '
          'tip): track on the tip predicted from the last one seen (moved by J times the '
          "actuators' motion since) for up to this long, the steps marked predicted in the "
          'status; then hold (HELD_STALE) until it is back; 0: hold at once', 0.0, 10.0,
          nodes=(CONTROLLER,)),
    Param('require_enable', False, '', 'the controller commands nothing until its ~/enable '
          'service is called (a real robot: it must not move before the operator says so); '
          'false: enabled at start (the simulation)', nodes=(CONTROLLER,)),
    Param('task_frame', 'task', '', 'frame_id of the tip and reference points '
          '(PointStamped): a point in another frame is refused and counted (a tracker in its '
          'own frame, a stray publisher); empty: any frame is taken',
          nodes=(PLANT, TRAJECTORY, CONTROLLER, ESTIMATOR), pattern=r'[A-Za-z0-9_./-]{0,64}'),
    Param('jacobian_init', 'probe', '', 'initial Jacobian: probe (model-less, measured) or '
          'surrogate (finite differences of the surrogate map)',
          choices=('probe', 'surrogate'), nodes=(CONTROLLER, TRAJECTORY, ESTIMATOR)),
    Param('probe_delta', (0.0005, 0.00002, 0.00002), 'm', 'probe perturbation per actuator',
          1e-9, 0.01, nodes=(CONTROLLER, TRAJECTORY, ESTIMATOR)),
    Param('probe_samples', 5, '', 'measurements averaged on each side of the probe', 1, 100,
          nodes=(CONTROLLER, TRAJECTORY)),
    Param('probe_settle', 0, 'steps', 'steps waited after each probe move before sampling '
          '(the probe waits at least the measured delay)', 0, 1000,
          nodes=(CONTROLLER, TRAJECTORY)),
    Param('probe_samples_noisy', 40, '', 'measurements averaged on each probe sample when '
          'the probe finds the tip or tension sensors noisy (above 1 um or 0.1 mN)', 1, 10000,
          nodes=(CONTROLLER,)),
    Param('probe_noise_samples', 20, '', 'measurements at rest from which the probe takes '
          'the tip and tension noise', 2, 1000, nodes=(CONTROLLER,)),
    Param('probe_max_delay', 10, 'steps', 'longest measurement delay the probe looks for',
          0, 1000, nodes=(CONTROLLER,)),
    Param('probe_growth', 2.0, '', 'factor by which the probe grows a push that gave no '
          'clear answer (dead band, weak answer)', 1.1, 10.0, nodes=(CONTROLLER,)),
    Param('probe_delta_max', (0.01, 0.002, 0.002), 'm', 'largest cumulative probe push '
          'per actuator while growing it (the tension bounds limit it too)', 1e-9, 0.1,
          nodes=(CONTROLLER,)),
    Param('measurement_delay', -1, 'steps', 'delay of the measurements behind the commands: '
          '-1 = measured by the probe; the controller predicts across it and the estimator '
          'pairs across it', -1, 1000, nodes=(CONTROLLER, ESTIMATOR)),
    Param('tension_margin', 3.0, 'sigma', 'the tension bounds are tightened by this many '
          'standard deviations of the measured tension noise', 0.0, 20.0, read_only=False,
          nodes=(CONTROLLER,)),
    Param('qp_eps', 1e-6, '', 'OSQP absolute and relative tolerance', 1e-12, 1e-2,
          nodes=(CONTROLLER,)),
    Param('qp_max_iter', 4000, '', 'OSQP iteration limit', 10, 1_000_000, nodes=(CONTROLLER,)),
    Param('jacobian_max_age', 1.0, 's', 'Jacobian older than this is reported stale in the '
          'status (the controller keeps using it)', 0.01, 3600.0, read_only=False,
          nodes=(CONTROLLER,)),
    # plausibility gates on the inputs (issue #9; METHOD.md section 8)
    Param('workspace_factor', 4.0, 'L', 'tip, reference and actuator positions must lie '
          'within this many backbone lengths of home (a rod on a stage reaches about 2 L '
          'plus the insertion travel; the linear surrogate about 3.6 L)', 1.0, 1000.0,
          nodes=(CONTROLLER, ESTIMATOR)),
    Param('tip_jump_max', 0.25, 'm/step', 'a measured tip that moved more than this per step '
          'since the last accepted one is dropped', 1e-6, 100.0,
          nodes=(CONTROLLER, ESTIMATOR)),
    Param('tension_sensor_min', -0.5, 'N', 'lowest plausible tension reading (a tendon '
          'cannot push; the margin is for sensor noise)', -1000.0, 0.0,
          nodes=(CONTROLLER, ESTIMATOR)),
    Param('tension_sensor_max', 100.0, 'N', 'highest plausible tension reading (the sensor '
          'range, far above tau_max)', 0.001, 1e6, nodes=(CONTROLLER, ESTIMATOR)),
    Param('jacobian_gain_max', 1000.0, 'm/m', 'largest plausible spectral norm of J',
          1e-3, 1e9, nodes=(CONTROLLER, ESTIMATOR)),
    Param('jacobian_cond_max', 1e6, '', 'largest accepted condition number of J', 1.0, 1e12,
          nodes=(CONTROLLER, ESTIMATOR)),
    Param('stiffness_gain_max', 1e8, 'N/m', 'largest plausible spectral norm of K', 1e-3,
          1e12, nodes=(CONTROLLER, ESTIMATOR)),
    Param('model_scale_factor', 10.0, '', 'J and K are accepted only within this factor '
          '(spectral norms) of the probed J0 and K0', 1.0, 1e6,
          nodes=(CONTROLLER, ESTIMATOR)),
    # --- estimator (eq. 11-13 and section 6) ------------------------------------------
    Param('alpha_j', 0.15, '', 'Jacobian smoothing gain alpha_J', 0.0, 1.0, read_only=False,
          nodes=(ESTIMATOR,)),
    Param('dj_max', 0.035, '', 'Jacobian increment clip (normalised units)', 0.0, 10.0,
          read_only=False, nodes=(ESTIMATOR,)),
    Param('noise_floor', 1e-5, 'm', 'skip the J update when ||W dy|| is below this',
          0.0, 1.0, read_only=False, nodes=(ESTIMATOR,)),
    Param('alpha_k', 0.15, '', 'stiffness smoothing gain', 0.0, 1.0, read_only=False,
          nodes=(ESTIMATOR,)),
    Param('dk_max', 0.035, '', 'stiffness increment clip (normalised units)', 0.0, 10.0,
          read_only=False, nodes=(ESTIMATOR,)),
    Param('stiffness_noise_floor', 1e-3, 'N', 'skip the K update when ||W_K dy|| is below this',
          0.0, 100.0, read_only=False, nodes=(ESTIMATOR,)),
    Param('matrix_period', 1.0, 's', 'latched jacobian / stiffness: a changed J (K) is '
          'published at most once per this much simulated time (the first one at once; '
          'every revision is exact in jacobian_estimator/status); 0: on every change',
          0.0, 1e6, read_only=False, nodes=(ESTIMATOR,)),
)

PARAMS: dict[str, Param] = {p.name: p for p in TABLE}


class Config(dict):
    """
    Validated parameter values with attribute access (``cfg.tau_min``).

    Arrays are tuples here; :meth:`arr` returns one as a float numpy array.
    """

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None

    def arr(self, name: str) -> np.ndarray:
        return np.asarray(self[name], dtype=float)

    @property
    def n_act(self) -> int:
        """n: actuators (the insertion stage and the tendons)."""
        return len(self['tau0'])

    @property
    def n_tendons(self) -> int:
        return self.n_act - 1

    @property
    def m(self) -> int:
        """Task coordinates: 2 (planar) or 3 (spatial)."""
        return robot.task_dim(self['task_space'])

    @property
    def spatial(self) -> bool:
        return self['task_space'] == robot.SPATIAL

    @property
    def task_names(self) -> tuple[str, ...]:
        return robot.task_names(self['task_space'])

    @property
    def actuator_names(self) -> tuple[str, ...]:
        return robot.actuator_names(self.n_act)

    @property
    def tendon_dirs(self) -> np.ndarray:
        """(nt, 2) unit direction of each tendon in the cross-section."""
        return robot.tendon_directions(self['tendon_angles'])

    @property
    def dt(self) -> float:
        """Control step in [s]."""
        return 1.0 / float(self['rate'])

    @property
    def y0(self) -> np.ndarray:
        """Home actuator positions [m]: insertion 0, tendons at L."""
        y = np.full(self.n_act, float(self['backbone_length']))
        y[0] = 0.0
        return y

    def with_(self, **changes: Any) -> 'Config':
        """Return a validated copy with some values changed."""
        return validate({**self, **changes})


def defaults() -> Config:
    return Config({p.name: p.default for p in TABLE})


def _coerce(p: Param, value: Any) -> Any:
    kind = p.kind
    try:
        if kind == 'bool':
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ('true', 'false'):
                return value.lower() == 'true'
            raise TypeError
        if kind == 'int':
            if isinstance(value, bool) or float(value) != int(value):
                raise TypeError
            return int(value)
        if kind == 'float':
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if kind == 'str':
            if not isinstance(value, str):
                raise TypeError
            return value
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            raise TypeError
        out = tuple(float(v) for v in value)
        if any(isinstance(v, bool) for v in value):
            raise TypeError
        return out
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f'{p.name} = {short(value)}: expected {kind.replace("_", " ")} '
                          f'({p.description})') from None


def _check_range(p: Param, value: Any) -> list[str]:
    errs: list[str] = []
    if p.choices is not None and value not in p.choices:
        errs.append(f'{p.name} = {short(value)}: must be one of {", ".join(p.choices)}')
    if p.pattern is not None and isinstance(value, str) and not re.fullmatch(p.pattern, value):
        errs.append(f'{p.name} = {short(value)}: must match {p.pattern}')
    if p.low is None and p.high is None:
        return errs
    vals = value if isinstance(value, tuple) else (value,)
    for i, v in enumerate(vals):
        where = f'{p.name}[{i}]' if isinstance(value, tuple) else p.name
        if not np.isfinite(v):
            errs.append(f'{where} = {v}: must be finite')
        elif (p.low is not None and v < p.low) or (p.high is not None and v > p.high):
            errs.append(f'{where} = {v:g} {p.unit}'.rstrip() +
                        f': must be in [{p.low:g}, {p.high:g}]')
    return errs


def _check_relations(c: Mapping[str, Any], only: frozenset | None = None) -> list[str]:
    """
    Return the rules between values.

    With ``only``, a rule is checked only when every value it involves is in ``only`` (a node
    checks the rules over what it declares).
    """

    def has(*names: str) -> bool:
        return only is None or all(nm in only for nm in names)

    errs: list[str] = []
    n = len(c['tau0'])
    m = robot.task_dim(c['task_space'])
    sizes = {'actuator': ('tau0', n, ' (one per actuator, as tau0)'),
             'tendon': ('tau0', n - 1, ' (one per tendon: tau0 has one more, the insertion '
                        'stage)'),
             'task': ('task_space', m, f' (one per task coordinate: task_space = '
                      f'{c["task_space"]})')}
    for p in TABLE:
        if p.kind != 'float_array':
            continue
        if p.length is not None:
            if len(c[p.name]) != p.length:
                errs.append(f'{p.name} has {len(c[p.name])} values: needs {p.length}')
            continue
        other, want, why = sizes[p.per]
        if has(p.name, other) and len(c[p.name]) != want:
            errs.append(f'{p.name} has {len(c[p.name])} values: needs {want}{why}')
    if has('tau0') and n < 3:
        errs.append(f'tau0 has {n} values: needs 3 or more (the insertion stage and two or '
                    'more tendons)')
    if errs:
        return errs
    if has('tendon_angles', 'task_space'):
        errs.extend(robot.layout_problems(c['tendon_angles'], c['task_space']))
    if has('path', 'task_space') and c['path'] in SPATIAL_PATHS and \
            c['task_space'] != robot.SPATIAL:
        errs.append(f'path = {c["path"]}: a 3-D path, needs task_space = spatial')
    if has('path_rotation', 'task_space') and c['task_space'] != robot.SPATIAL and \
            any(v != 0.0 for v in c['path_rotation']):
        errs.append(f'path_rotation = {c["path_rotation"]}: the planar path lies in the '
                    'bending plane; rule path_rotation = (0, 0, 0) unless task_space = spatial')
    if has('helix_pitch') and c['path'] == 'helix' and c['helix_pitch'] == 0.0:
        errs.append('helix_pitch = 0: a helix needs a rise per turn (use circle for none)')
    if has('tau_min', 'tau_max') and not c['tau_min'] < c['tau_max']:
        errs.append(f'tau_min = {c["tau_min"]:g} N, tau_max = {c["tau_max"]:g} N: '
                    'rule tau_min < tau_max')
    for i in range(n):
        # (a node that does not declare the travel keeps its defaults, of another length)
        if has('travel_min', 'travel_max', 'tau0'):
            lo, hi = c['travel_min'][i], c['travel_max'][i]
            if not lo < hi:
                errs.append(f'travel_min[{i}] = {lo:g} m, travel_max[{i}] = {hi:g} m: '
                            'rule y_min < y_max')
        t0 = c['tau0'][i]
        if i > 0 and has('tau0', 'tau_min', 'tau_max') and \
                not c['tau_min'] <= t0 <= c['tau_max']:
            errs.append(f'tau0[{i}] = {t0:g} N: rule tau_min <= tau0 <= tau_max '
                        '(the tendons start taut and under their limit)')
    for name in ('dy_max', 'dy_min', 'probe_delta_max'):
        if has(name, 'actuator_step_max'):
            for i, (v, lim) in enumerate(zip(c[name], c['actuator_step_max'])):
                if abs(v) > lim:
                    errs.append(f'{name}[{i}] = {v:g} m, actuator_step_max[{i}] = {lim:g} m: '
                                f'rule |{name}| <= actuator_step_max (the plant refuses more)')
    if has('wall_normal') and float(np.linalg.norm(c['wall_normal'])) < 1e-9:
        errs.append(f'wall_normal = {c["wall_normal"]}: rule ||wall_normal|| > 0')
    if has('plant', 'timing') and c['plant'] == 'hardware' and c['timing'] != 'realtime':
        errs.append('plant = hardware: a real robot does not wait for the controller; rule '
                    'timing = realtime')
    if has('tracker_rotation') and float(np.linalg.norm(c['tracker_rotation'])) < 1e-6:
        errs.append(f'tracker_rotation = {c["tracker_rotation"]}: not a rotation (a unit '
                    'quaternion x, y, z, w)')
    if has('plant', *MUJOCO_RULE_NAMES) and c['plant'] == 'mujoco':
        errs.extend(config_problems(Config(c)))
    return errs


#: the values the MuJoCo plant's rules read (``plant_rules.config_problems``)
MUJOCO_RULE_NAMES = ('rate', 'sim_timestep', 'disks', 'backbone_length', 'disk_mass',
                     'disk_radius', 'tendon_offset', 'tendon_angles', 'servo_stiffness',
                     'bending_stiffness', 'torsional_stiffness', 'gravity',
                     'gravity_direction')


#: the per-task-coordinate arrays (``per='task'``): their table defaults are planar
TASK_ARRAYS = tuple(p.name for p in TABLE if p.kind == 'float_array' and p.length is None
                    and p.per == 'task')


def _lift_task_defaults(merged: dict) -> None:
    """
    Lift the per-task arrays left at their planar table defaults to 3-D.

    In a spatial configuration, a per-task array still at its (planar, 2-value) table default
    becomes the same point of the task frame, ``(x_lat, x_ax) -> (x, 0, z)``: a spatial file need
    not repeat the wall and the path centre it does not use.
    """
    for name in TASK_ARRAYS:
        v = merged[name]
        if isinstance(v, tuple) and v == PARAMS[name].default:
            merged[name] = spatial_default(name)


def spatial_default(name: str) -> tuple[float, ...]:
    """
    Return the 3-D value of a per-task array ``name`` left at its planar table default.

    ``name`` is one of :data:`TASK_ARRAYS`. The default maps as ``(x_lat, x_ax) -> (x, 0, z)``.
    """
    return tuple(float(a) for a in robot.to_xyz(np.array(PARAMS[name].default),
                                                robot.PLANAR))


def validate(values: Mapping[str, Any] | None = None, *, base: Mapping[str, Any] | None = None,
             only: Iterable[str] | None = None) -> Config:
    """
    Merge ``values`` over ``base`` (default: the table's defaults) and check every rule.

    Unknown names, wrong types, values out of range and broken relations are all refused
    with one :class:`ConfigError` listing each problem. ``only``: check the relations
    among these names only (a node's declared parameters; the rest are defaults it
    does not use).
    """
    merged = dict(base if base is not None else defaults())
    errs: list[str] = []
    for name, value in (values or {}).items():
        p = PARAMS.get(name)
        if p is None:
            close = difflib.get_close_matches(str(name), PARAMS, n=1)
            errs.append(f'{cut(str(name), 60)}: unknown parameter'
                        + (f' (did you mean {close[0]}?)' if close else ''))
            continue
        try:
            merged[name] = _coerce(p, value)
        except ConfigError as e:
            errs.append(str(e))
    if merged.get('task_space') == robot.SPATIAL:
        _lift_task_defaults(merged)
    for p in TABLE:
        errs.extend(_check_range(p, merged[p.name]))
    if not errs:
        errs.extend(_check_relations(merged, None if only is None else frozenset(only)))
    if errs:
        raise ConfigError('invalid configuration:\n  ' + '\n  '.join(errs))
    return Config(merged)


def node_params(node: str) -> tuple[Param, ...]:
    """Return the parameters one node declares."""
    return tuple(p for p in TABLE if node in p.nodes)


def markdown_table() -> str:
    """
    Return the parameter table as Markdown.

    It is embedded in docs/PARAMETERS.md; a test keeps it current.
    """
    lines = ['| name | default | unit | range | nodes | live | description |',
             '|---|---|---|---|---|---|---|']
    for p in TABLE:
        d = p.default
        if isinstance(d, tuple):
            default = ', '.join(f'{v:g}' for v in d)
        elif isinstance(d, bool):
            default = str(d).lower()
        else:
            default = f'{d:g}' if isinstance(d, float) else str(d)
        if p.choices:
            rng = ' / '.join(p.choices)
        elif p.low is not None:
            rng = f'[{p.low:g}, {p.high:g}]'
        else:
            rng = ''
        lines.append(f'| `{p.name}` | {default} | {p.unit} | {rng} | {", ".join(p.nodes)} | '
                     f'{"" if p.read_only else "yes"} | {p.description} |')
    return '\n'.join(lines)


# --------------------------------------------------------------------------------------
# values in messages, cut short (validation here, the params-file engine in paramsfile)
# --------------------------------------------------------------------------------------

#: longest value (its repr) an error message shows [characters]
MAX_SHOWN = 80


def short(value: Any, limit: int = MAX_SHOWN) -> str:
    """
    ``repr(value)`` cut to ``limit`` characters.

    Error messages stay short whatever the input; a value nested past any sense shows as ``<deeply
    nested>``.
    """
    try:
        text = reprlib_repr(value)
    except (RecursionError, ValueError):
        text = '<deeply nested>'
    return text if len(text) <= limit else text[:limit - 3] + '...'


def cut(text: str, limit: int = MAX_SHOWN) -> str:
    """``text`` cut to ``limit`` characters."""
    return text if len(text) <= limit else text[:limit - 3] + '...'


def cut_path(path: Any, limit: int = MAX_SHOWN) -> str:
    """Return a path cut to ``limit`` characters at its start (the file name stays)."""
    text = str(path)
    return text if len(text) <= limit else '...' + text[-(limit - 3):]


def reprlib_repr(value: Any) -> str:
    import reprlib

    r = reprlib.Repr()
    r.maxstring = r.maxother = MAX_SHOWN
    r.maxlist = r.maxtuple = r.maxdict = 8
    r.maxlevel = 4
    return r.repr(value)
