"""The parameter table: the single source of truth for every tunable.

Each entry has a default, a unit, a description, a valid range (or a set of choices) and
the nodes that declare it. The table feeds three things:

- :func:`validate`, which every entry point (in-process loop, ROS nodes, bringup) calls;
  it refuses a value out of range or a broken relation (``tau_min < tau_max`` ...) with
  a :class:`ConfigError` whose message names the value and the rule;
- the ROS parameter descriptors (``continuum_control.nodes.common``);
- ``config/defaults.yaml`` (``node: ros__parameters:``), which a test checks against it.

Units are SI (m, N, s). Per-step quantities (``s_max``, ``dy_max``, ``ref_spacing``) are
per control step; the step ``rate`` turns them into speeds.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from .paths import PATHS
from .plants import PLANTS

ACTUATOR_NAMES = ('insertion', 'tendon_left', 'tendon_right')
TASK_NAMES = ('x_lat', 'x_ax')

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
    """One tunable.

    ``default`` is a float, int, bool, str or a tuple of floats (an array, one value per
    actuator unless ``length`` says otherwise). ``low``/``high`` bound every element
    (inclusive). ``read_only`` params cannot change while a node runs.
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
    length: int | None = None  # fixed array length; None with a tuple default = n_act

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
    Param('max_steps', 0, 'steps', 'stop after this many tracking steps (0: one pass '
          'of the path times laps)', 0, 10_000_000, nodes=(TRAJECTORY, CONTROLLER)),
    # --- robot geometry and plant ---------------------------------------------------
    Param('backbone_length', 0.280, 'm', 'backbone length L (home tendon coordinate)',
          0.01, 5.0),
    Param('plant', 'surrogate', '', 'simulated plant: surrogate (the paper, linear) or '
          'mechanics (planar tendon-driven rod on an insertion stage)',
          choices=tuple(PLANTS), nodes=(PLANT,)),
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
    Param('stage_stiffness', 15.0, 'N/m', 'mechanics: insertion stage preload spring k_i',
          0.0, 1e7, nodes=(PLANT,)),
    # --- disturbances (all off by default) -----------------------------------------
    Param('tip_noise', 0.0, 'm', 'tip measurement noise, Gaussian sigma', 0.0, 0.01,
          nodes=(PLANT,)),
    Param('tension_noise', 0.0, 'N', 'tension sensor noise, Gaussian sigma', 0.0, 1.0,
          nodes=(PLANT,)),
    Param('delay_steps', 0, 'steps', 'measurement delay (tip and tensions)', 0, 1000,
          nodes=(PLANT,)),
    Param('backlash', 0.0, 'm', 'tendon dead band taken up after each reversal', 0.0, 0.01,
          nodes=(PLANT,)),
    Param('wall_enabled', False, '', 'a wall (a line in the task plane) the tip cannot cross',
          nodes=(PLANT,)),
    Param('wall_point', (0.06, 0.0), 'm', 'a point on the wall [x_lat, x_ax]', -1.0, 1.0,
          nodes=(PLANT,), length=2),
    Param('wall_normal', (-1.0, 0.0), '', 'wall normal, pointing into the free side',
          -1.0, 1.0, nodes=(PLANT,), length=2),
    Param('gain_step_time', -1.0, 's', 'time of a step change of the plant gains '
          '(negative: never)', -1.0, 1e6, nodes=(PLANT,)),
    Param('gain_step_factor', 1.0, '', 'factor applied to the plant tip gains at '
          'gain_step_time (mechanics: bending compliance)', 0.1, 10.0, nodes=(PLANT,)),
    Param('seed', 0, '', 'random seed of the noise', 0, 2**31 - 1, nodes=(PLANT,)),
    # --- reference path --------------------------------------------------------------
    Param('path', 'circle', '', 'reference path (paper table 2)',
          choices=tuple(PATHS), nodes=(TRAJECTORY, CONTROLLER)),
    Param('path_size', 0.080, 'm', 'circle radius, pentagon circumradius, square side',
          0.001, 1.0, nodes=(TRAJECTORY, CONTROLLER)),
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
          -10.0, 0.0, read_only=False, nodes=(CONTROLLER,)),
    Param('travel_max', (0.100, 0.020, 0.020), 'm', 'actuator travel above home, y - y0',
          0.0, 10.0, read_only=False, nodes=(CONTROLLER,)),
    Param('stiffness', (90.0, 400.0, 400.0), 'N/m', 'controller tension stiffness diag(K) '
          '(the paper); replaced by the measured K when estimate_stiffness is on',
          0.0, 1e7, nodes=(CONTROLLER, ESTIMATOR)),
    Param('estimate_stiffness', False, '', 'measure K by the probe and update it online',
          nodes=(CONTROLLER, ESTIMATOR)),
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
)

PARAMS: dict[str, Param] = {p.name: p for p in TABLE}


class Config(dict):
    """Validated parameter values with attribute access (``cfg.tau_min``).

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
        return len(self['tau0'])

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
        """A validated copy with some values changed."""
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
        raise ConfigError(f'{p.name} = {value!r}: expected {kind.replace("_", " ")} '
                          f'({p.description})') from None


def _check_range(p: Param, value: Any) -> list[str]:
    errs: list[str] = []
    if p.choices is not None and value not in p.choices:
        errs.append(f'{p.name} = {value!r}: must be one of {", ".join(p.choices)}')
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
    """The rules between values. With ``only``, a rule is checked only when every value
    it involves is in ``only`` (a node checks the rules over what it declares)."""

    def has(*names: str) -> bool:
        return only is None or all(nm in only for nm in names)

    errs: list[str] = []
    n = len(c['tau0'])
    for p in TABLE:
        if p.kind == 'float_array' and (p.length is not None or has(p.name, 'tau0')):
            want = p.length if p.length is not None else n
            if len(c[p.name]) != want:
                errs.append(f'{p.name} has {len(c[p.name])} values: needs {want}'
                            + ('' if p.length else ' (one per actuator, as tau0)'))
    if errs:
        return errs
    if has('tau_min', 'tau_max') and not c['tau_min'] < c['tau_max']:
        errs.append(f'tau_min = {c["tau_min"]:g} N, tau_max = {c["tau_max"]:g} N: '
                    'rule tau_min < tau_max')
    for i in range(n):
        lo, hi = c['travel_min'][i], c['travel_max'][i]
        if has('travel_min', 'travel_max') and not lo < hi:
            errs.append(f'travel_min[{i}] = {lo:g} m, travel_max[{i}] = {hi:g} m: '
                        'rule y_min < y_max')
        t0 = c['tau0'][i]
        if i > 0 and has('tau0', 'tau_min', 'tau_max') and \
                not c['tau_min'] <= t0 <= c['tau_max']:
            errs.append(f'tau0[{i}] = {t0:g} N: rule tau_min <= tau0 <= tau_max '
                        '(the tendons start taut and under their limit)')
    if has('wall_normal') and float(np.linalg.norm(c['wall_normal'])) < 1e-9:
        errs.append('wall_normal = (0, 0): rule ||wall_normal|| > 0')
    return errs


def validate(values: Mapping[str, Any] | None = None, *, base: Mapping[str, Any] | None = None,
             only: Iterable[str] | None = None) -> Config:
    """Merge ``values`` over ``base`` (default: the table's defaults) and check every rule.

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
            errs.append(f'{name}: unknown parameter')
            continue
        try:
            merged[name] = _coerce(p, value)
        except ConfigError as e:
            errs.append(str(e))
    for p in TABLE:
        errs.extend(_check_range(p, merged[p.name]))
    if not errs:
        errs.extend(_check_relations(merged, None if only is None else frozenset(only)))
    if errs:
        raise ConfigError('invalid configuration:\n  ' + '\n  '.join(errs))
    return Config(merged)


def node_params(node: str) -> tuple[Param, ...]:
    """The parameters one node declares."""
    return tuple(p for p in TABLE if node in p.nodes)


def load_yaml(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a ``node: ros__parameters:`` file into ``{node: {name: value}}``.

    ``/**`` (every node) is merged under each node's own section; ``/**/node`` (the node
    in any namespace, as the bringup writes them) is the section ``node``.
    """
    import yaml

    with open(path, encoding='utf-8') as f:
        data = yaml.safe_load(f) or {}
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: expected a mapping of node names')
    out: dict[str, dict[str, Any]] = {}
    common = (data.get('/**') or {}).get('ros__parameters', {}) or {}
    for node, section in data.items():
        if node == '/**':
            continue
        if not isinstance(section, dict) or 'ros__parameters' not in section:
            raise ConfigError(f'{path}: section {node!r} has no ros__parameters')
        name = node[len('/**/'):] if node.startswith('/**/') else node.lstrip('/')
        out[name] = {**common, **(section['ros__parameters'] or {})}
    return out


def config_from_yaml(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Config:
    """One validated :class:`Config` from every section of a params file plus overrides."""
    merged: dict[str, Any] = {}
    for section in load_yaml(path).values():
        merged.update(section)
    merged.update(overrides or {})
    return validate(merged)


def to_yaml_sections(cfg: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """``{node: {'ros__parameters': {...}}}`` for writing a params file from a config."""
    out = {}
    for node in NODES:
        vals = {}
        for p in node_params(node):
            v = cfg[p.name]
            vals[p.name] = list(v) if isinstance(v, tuple) else v
        out[node] = {'ros__parameters': vals}
    return out


def markdown_table() -> str:
    """The parameter table as Markdown (the README embeds it; a test keeps it current)."""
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
