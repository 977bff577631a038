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
A plant whose physics comes from MuJoCo (issue 19).

A tendon-driven rod of spacer disks with inertia, damping, tendons that go slack on their own,
contact and gravity.

The model is generated from the configuration as MJCF (:func:`mjcf`, pure Python: no
model file to keep in sync; the bringup saves it in the run directory as
:data:`MODEL_FILE`, which MuJoCo's viewer opens: ``python -m mujoco.viewer --mjcf F``).
Frame base: z along the straight backbone, x toward 0 degrees, y toward 90 (METHOD.md
section 9). The model (METHOD.md section 10):

- the insertion stage: a body of ``stage_mass`` [kg] on a slide joint along z, with the
  stage's preload spring ``stage_stiffness`` [N/m], driven by a position servo;
- the backbone: ``disks`` bodies of ``disk_mass`` [kg] (a thin disk of ``disk_radius``
  [m]: inertia m R^2 / 4 about a diameter, m R^2 / 2 about the axis) every
  ``ds = backbone_length / disks`` along it (disk i at ``i ds``), each joined to the one
  below by hinges halfway between them (the stage for the first: at ``ds / 2``) of
  rotational stiffness ``EI / ds`` (``bending_stiffness`` EI [N m^2]; about y only for
  the planar pair in the planar task without gravity out of its plane, about x and y
  otherwise) and, spatial, a hinge about z of ``GJ / ds`` (``torsional_stiffness``);
  Kelvin-Voigt damping ``bending_damping / ds`` [N m s/rad] on each bending hinge and
  ``bending_damping * GJ / EI / ds`` on each torsion hinge;
- one spatial tendon per actuator tendon, through a site at ``tendon_offset`` r in its
  direction on the stage and on every disk (in the plane of the disk's joint), ending at
  the tip disk (length L - ds / 2 at home);
- a position servo per tendon on its length, stiffness ``servo_stiffness`` [N/m],
  damping ``servo_damping`` [N s/m], first-order lag ``servo_time_constant`` [s], whose
  force can only pull (``forcerange = [-inf, 0]``): the tension ``-force`` is never
  negative; a tendon whose servo would push is slack (tension 0, :attr:`slack`);
- the tip: a site on the last disk's centre; the wall: a plane geom the disks touch (the
  disk centres, and the tip, stay ``disk_radius`` from it); gravity 9.81 m/s^2 along
  ``gravity_direction`` when ``gravity`` is on.

Actuator coordinates as every plant: ``y = [y_i, y_1 .. y_nt]``, home ``[0, L .. L]``.
Tendon j's servo target length is ``l0 - tau0_j / k_s - (y_j - L)`` (``l0`` its length
at home; pulling, ``y_j`` up, shortens it; at home its tension is ``tau0_j``); the
stage's target is ``y_i``. The
measured insertion "tension" is the stage's preload spring, ``tau0_i + k_i q_i`` [N]
(``q_i`` the slide's position: what a load cell on the spring reads).
Each control step integrates ``1 / rate`` of simulated time, ``round(1 / (rate *
sim_timestep))`` MuJoCo steps (implicitfast). MuJoCo's own warnings of an unstable
simulation (bad accelerations, NaN) stop the plant with :class:`PlantUnstable`, never a
NaN measurement.

``mujoco`` is imported only here, and only when a plant is built (:func:`load_mujoco`).
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from .params import ConfigError
from .plant_rules import (  # noqa: F401
    config_problems,
    Rod,
    stability_margins,
    STABLE_RATIO,
    STAGE_SERVO_STIFFNESS,
)
from .quasistatic import _config, Plant, PlantFailure
from .robot import SPATIAL, to_xyz

#: the generated model's file name in a run directory
MODEL_FILE = 'mujoco_model.xml'
#: standard gravity [m/s^2]
G = 9.81


class PlantUnstable(PlantFailure):
    """MuJoCo reported the simulation unstable (NaN, huge accelerations)."""


def load_mujoco():
    """
    Return the ``mujoco`` module.

    A :class:`~.params.ConfigError` naming the fix when it is not installed.
    """
    try:
        import mujoco  # optional: mujoco, only for the MuJoCo plant
    except ImportError as e:
        raise ConfigError(f'plant = mujoco needs the mujoco package ({e}): pip install '
                          'mujoco (requirements.lock pins the version)') from None
    return mujoco


def _f(v: float) -> str:
    return repr(float(v))


def _v(a) -> str:
    return ' '.join(_f(x) for x in a)


def bending_planar(cfg: Mapping) -> bool:
    """
    Return True when the model bends in the x-z plane only (one hinge per disk).

    The planar pair in the planar task, gravity (if on) in that plane.
    """
    d = np.asarray(cfg.tendon_dirs)
    g = np.asarray(cfg['gravity_direction'], dtype=float)
    return (cfg['task_space'] != SPATIAL and len(d) == 2 and abs(d[0, 1]) < 1e-12
            and abs(d[1, 1]) < 1e-12 and not (cfg['gravity'] and abs(g[1]) > 0.0))


def substeps(cfg: Mapping) -> int:
    """Return the MuJoCo steps per control step: ``1 / (rate * sim_timestep)`` rounded."""
    return max(1, int(round(1.0 / (float(cfg['rate']) * float(cfg['sim_timestep'])))))


def _wall_geom(cfg) -> str:
    """
    Return the wall's MJCF geom: a plane through ``wall_point`` with normal ``wall_normal``.

    ``wall_point`` and ``wall_normal`` are in the task frame (relative to the home tip); the geom
    is in frame base.
    """
    p = to_xyz(np.asarray(cfg['wall_point'], float), cfg['task_space']) + \
        np.array([0.0, 0.0, float(cfg['backbone_length'])])
    nrm = to_xyz(np.asarray(cfg['wall_normal'], float), cfg['task_space'])
    nrm = nrm / np.linalg.norm(nrm)
    return (f'    <geom name="wall" type="plane" size="0 0 0.01" pos="{_v(p)}" '
            f'zaxis="{_v(nrm)}" contype="0" conaffinity="1" friction="0.1 0.005 0.0001" '
            'rgba="0.6 0.6 0.7 0.4"/>\n')


def mjcf(cfg: Mapping) -> str:
    """
    Return the MJCF model of the configuration ``cfg`` (a validated config).

    See the module docstring.

    Pure Python (no ``mujoco`` needed).
    """
    c = cfg
    rod = Rod.from_cfg(c)
    n, ds, m, R, r = rod.disks, rod.ds, rod.m, rod.R, rod.r
    EI, GJ, eta, ks, kv, tc = rod.EI, rod.GJ, rod.eta, rod.ks, rod.kv, rod.tc
    dirs = np.asarray(c.tendon_dirs)
    planar = bending_planar(c)
    wall = bool(c['wall_enabled'])
    g = np.zeros(3)
    if c['gravity']:
        gd = np.asarray(c['gravity_direction'], float)
        g = G * gd / np.linalg.norm(gd)
    m_stage, m_all = rod.m_stage, rod.m_all
    kv_stage = 2.0 * np.sqrt(STAGE_SERVO_STIFFNESS * m_all)   # critically damped
    names = c.actuator_names
    col = 'contype="1" conaffinity="0"' if wall else 'contype="0" conaffinity="0"'
    out = [f'<mujoco model="continuum_control_{len(dirs)}tendon">\n',
           "  <!-- generated by continuum_control.core.mujoco_plant.mjcf from the run's "
           'configuration; frame base, SI units -->\n',
           '  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>\n',
           f'  <option timestep="{_f(c["sim_timestep"])}" integrator="implicitfast" '
           f'gravity="{_v(g)}">\n',
           '    <flag energy="disable"' + ('' if wall else ' contact="disable"') + '/>\n',
           '  </option>\n',
           '  <worldbody>\n']
    if wall:
        out.append(_wall_geom(c))
    out.append('    <body name="stage" pos="0 0 0">\n'
               f'      <joint name="insertion" type="slide" axis="0 0 1" '
               f'stiffness="{_f(c["stage_stiffness"])}"/>\n'
               f'      <inertial pos="0 0 0" mass="{_f(m_stage)}" '
               f'diaginertia="{_v([m_stage * 1e-3] * 3)}"/>\n')
    for j, d in enumerate(dirs):
        out.append(f'      <site name="s{j}_0" pos="{_v([r * d[0], r * d[1], 0.0])}" '
                   'size="0.0005"/>\n')
    inertia = [0.25 * m * R * R, 0.25 * m * R * R, 0.5 * m * R * R]
    ind = '      '
    for i in range(1, n + 1):
        # joint i halfway between disk i-1 (the stage for i = 1) and disk i: the chain of
        # disk centres then follows a constant-curvature arc to second order in ds; the
        # tendons' guides lie in the joints' planes, so that a tendon's length is
        # L - ds / 2 - r (sum of the bending angles toward it) with no second-order term
        # (a tendon across a joint between two guides would cut its corner: a
        # compressive load that buckles the chain)
        pos = f'0 0 {_f(0.5 * ds)}' if i == 1 else f'0 0 {_f(ds)}'
        out.append(f'{ind}<body name="disk{i}" pos="{pos}">\n')
        axes = [('by', '0 1 0')] if planar else [('bx', '1 0 0'), ('by', '0 1 0')]
        for nm, ax in axes:
            out.append(f'{ind}  <joint name="{nm}{i}" type="hinge" axis="{ax}" '
                       f'stiffness="{_f(EI / ds)}" damping="{_f(eta / ds)}"/>\n')
        if not planar:
            out.append(f'{ind}  <joint name="tz{i}" type="hinge" axis="0 0 1" '
                       f'stiffness="{_f(GJ / ds)}" damping="{_f(eta * GJ / EI / ds)}"/>\n')
        h = 0.5 * ds
        out.append(f'{ind}  <inertial pos="0 0 {_f(h)}" mass="{_f(m)}" '
                   f'diaginertia="{_v(inertia)}"/>\n'
                   f'{ind}  <geom name="disk{i}" type="cylinder" pos="0 0 {_f(h)}" '
                   f'size="{_f(R)} {_f(min(0.001, 0.25 * ds))}" {col} '
                   'rgba="0.8 0.5 0.2 1"/>\n')
        for j, d in enumerate(dirs):   # the tendon guides: in the joint's plane
            out.append(f'{ind}  <site name="s{j}_{i}" pos="{_v([r * d[0], r * d[1], 0.0])}" '
                       'size="0.0005"/>\n')
        if i == n:
            out.append(f'{ind}  <site name="tip" pos="0 0 {_f(h)}" size="0.001"/>\n')
        ind += '  '
    for i in range(n, 0, -1):
        ind = ind[:-2]
        out.append(f'{ind}</body>\n')
    out.append('    </body>\n  </worldbody>\n  <tendon>\n')
    for j in range(len(dirs)):
        out.append(f'    <spatial name="{names[j + 1]}" width="0.0004">\n')
        out.extend(f'      <site site="s{j}_{i}"/>\n' for i in range(n + 1))
        out.append('    </spatial>\n')
    out.append('  </tendon>\n  <actuator>\n'
               f'    <position name="{names[0]}" joint="insertion" '
               f'kp="{_f(STAGE_SERVO_STIFFNESS)}" kv="{_f(kv_stage)}" '
               f'timeconst="{_f(tc)}"/>\n')
    for j in range(len(dirs)):
        out.append(f'    <position name="{names[j + 1]}" tendon="{names[j + 1]}" '
                   f'kp="{_f(ks)}" kv="{_f(kv)}" timeconst="{_f(tc)}" '
                   'forcelimited="true" forcerange="-1e9 0"/>\n')
    out.append('  </actuator>\n</mujoco>\n')
    return ''.join(out)


class MujocoPlant(Plant):
    """
    The MuJoCo tendon robot (see the module docstring).

    After each step: ``slack`` (nt,) flags (a tendon whose servo would push), ``sim_time`` [s].

    ``run_files(cfg)`` -> {file name: text}: what a run directory keeps of this plant
    (the generated model).
    """

    def __init__(self, cfg=None):
        c = _config(cfg)
        mj = load_mujoco()
        self._mj = mj
        self.xml = mjcf(c)
        self.model = mj.MjModel.from_xml_string(self.xml)
        self.data = mj.MjData(self.model)
        self.nsub = substeps(c)
        nt = len(c['tendon_angles'])
        self._nt = nt
        self.ks = float(c['servo_stiffness'])
        self.ki = float(c['stage_stiffness'])
        self._slide = self.model.jnt_qposadr[self.model.joint('insertion').id]
        self.EI = float(c['bending_stiffness'])
        self._tip_site = self.model.site('tip').id
        self._bodies = [self.model.body('stage').id] + [
            self.model.body(f'disk{i}').id for i in range(1, int(c['disks']) + 1)]
        self._bend_dofs = np.array([self.model.joint(j).id for j in range(self.model.njnt)
                                    if self.model.joint(j).name[:2] in ('bx', 'by')])
        self._gain_now = 1.0
        self.slack = (False,) * nt
        self._sim_k = 0
        self.settle_time = 0.0
        self._warn0 = None
        self._mj.mj_forward(self.model, self.data)
        #: the tendons' lengths at home, straight [m] (L - ds / 2: they end at the last
        #: joint's guides)
        self.len0 = self.data.ten_length.copy()
        super().__init__(c)

    @staticmethod
    def run_files(cfg: Mapping) -> dict[str, str]:
        return {MODEL_FILE: mjcf(_config(cfg))}

    # ------------------------------------------------------------------ state
    def reset(self):
        mj = self._mj
        mj.mj_resetData(self.model, self.data)
        self._sim_k = 0
        self._gain_now = 1.0
        self._set_gain(1.0)
        self._set_ctrl(self.y0)
        # the servos' lag starts at its target: the robot is at home, pre-tensioned
        self.data.act[:] = self.data.ctrl
        mj.mj_forward(self.model, self.data)
        if self.cfg['gravity']:
            self._settle()
        self._warn0 = self._warnings()
        return super().reset()

    def _settle(self, max_time: float = 5.0) -> None:
        """
        Integrate at home, gravity on, until the robot is at rest.

        At rest means every speed below 1e-6 m/s or rad/s; it integrates at most ``max_time`` [s]
        of simulated time. The time then starts again at 0.
        """
        mj, d = self._mj, self.data
        t = 0.0
        while t < max_time:
            mj.mj_step(self.model, d, nstep=self.nsub)
            t += self.dt
            if float(np.max(np.abs(d.qvel))) < 1e-6:
                break
        self.settle_time = t
        self._check('settling under gravity')
        d.time = 0.0

    def _warnings(self) -> np.ndarray:
        return np.array([w.number for w in self.data.warning])

    def _check(self, what: str) -> None:
        d = self.data
        bad = []
        mj = self._mj
        w = self._warnings()
        w0 = self._warn0 if self._warn0 is not None else np.zeros_like(w)
        for name in ('mjWARN_BADQACC', 'mjWARN_BADQVEL', 'mjWARN_BADQPOS', 'mjWARN_BADCTRL'):
            i = int(getattr(mj.mjtWarning, name))
            if w[i] > w0[i]:
                bad.append(name[7:].lower())
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
                and np.all(np.isfinite(d.actuator_force))):
            bad.append('NaN')
        if bad:
            raise PlantUnstable(
                f'MuJoCo simulation unstable ({", ".join(bad)}) at t = {d.time:.4f} s '
                f'while {what}: a smaller sim_timestep (now {self.model.opt.timestep:g} s) '
                'or more damping')

    def _set_ctrl(self, y: np.ndarray) -> None:
        ctrl = self.data.ctrl
        ctrl[0] = y[0]
        ctrl[1:] = self.len0 - self.tau0[1:] / self.ks - (np.asarray(y[1:]) - self.L)

    def _set_gain(self, gain: float) -> None:
        """Apply the gain step: the bending compliance times ``gain`` (as the mechanics plant)."""
        if gain == self._gain_now and gain == 1.0 and self._sim_k:
            return
        ds = self.L / int(self.cfg['disks'])
        self.model.jnt_stiffness[self._bend_dofs] = self.EI / gain / ds
        self._gain_now = gain

    # ------------------------------------------------------------------ physics
    def _model(self, y):
        mj, d = self._mj, self.data
        if self.k > self._sim_k:       # a step: integrate 1 / rate with the new targets
            g = self.gain
            if g != self._gain_now:
                self._set_gain(g)
            self._set_ctrl(y)
            mj.mj_step(self.model, d, nstep=self.nsub * (self.k - self._sim_k))
            self._sim_k = self.k
            self._check(f'step {self.k}')
        tip = d.site_xpos[self._tip_site].copy()
        tip[2] -= self.L
        x = tip if self.spatial else tip[[0, 2]]
        f = d.actuator_force
        tens = -f[1:]
        tau = np.empty(self.n_act)
        tau[0] = self.tau0[0] + self.ki * d.qpos[self._slide]
        tau[1:] = np.maximum(tens, 0.0)
        self.slack = tuple(bool(t <= 0.0) for t in tau[1:])
        return x, tau

    def _apply_wall(self, x):
        return x       # the wall is a geom: the rod touches it

    @property
    def sim_time(self) -> float:
        return float(self.data.time)

    def backbone(self, n: int = 21) -> np.ndarray:
        """
        Return the centre line (n, 3) [m], frame base.

        The stage and every disk's centre, resampled by arc length when ``n`` is not ``disks + 1``.
        """
        # the stage, then every disk's centre (its body's centre of mass; the last: the tip)
        d = self.data
        centres = np.vstack([d.xpos[self._bodies[:1]], d.xipos[self._bodies[1:]]])
        if len(centres) == n:
            return centres
        seg = np.linalg.norm(np.diff(centres, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        u = np.linspace(0.0, s[-1], n)
        return np.column_stack([np.interp(u, s, centres[:, a]) for a in range(3)])

    # ------------------------------------------------------------------ restart
    def save_state(self) -> dict:
        """
        Return what a restarted plant needs (``core.resume``).

        The base state and MuJoCo's qpos, qvel, act, ctrl, time and warning counts (the model is
        built again).
        """
        st = {k: v for k, v in vars(self).items()
              if k not in ('cfg', 'model', 'data', '_mj', 'xml')}
        d = self.data
        st['_mj_state'] = {'qpos': d.qpos.copy(), 'qvel': d.qvel.copy(),
                           'act': d.act.copy(), 'ctrl': d.ctrl.copy(),
                           'qacc_warmstart': d.qacc_warmstart.copy(), 'time': float(d.time)}
        return st

    def load_state(self, state: dict) -> None:
        state = dict(state)
        s = state.pop('_mj_state')
        self.__dict__.update(state)
        d = self.data
        for k in ('qpos', 'qvel', 'act', 'ctrl', 'qacc_warmstart'):
            getattr(d, k)[:] = s[k]
        d.time = s['time']
        self._set_gain(self._gain_now if self._gain_now != 1.0 else 1.0)
        self._mj.mj_forward(self.model, d)
        self._warn0 = self._warnings()
