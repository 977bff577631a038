"""Run the node graph: every node its own process, recorded to a bag, scored from the bag.

``python -m continuum_control.bringup`` (console script ``bringup``; ``python3 dev.py run``
runs it on the paper's three paths). For each path:

1. the configuration (``--config`` file, default the package's ``config/defaults.yaml``,
   then the options, then ``--set NAME=VALUE``) is validated with ``params.validate``;
   a broken rule prints one message and exits with code 2;
2. a run is one directory, ``<out>/<run>/``: the run's params file (``params.yaml``: one
   ``ros__parameters`` section per node, the ``recorder`` section with ``output_dir`` and
   ``run_name``), each node's log (``logs/<node>.log``) and the bag's files (the recorder
   writes ``metadata.yaml`` and ``<run>_0.mcap`` into it; rosbag2 tools and our reader
   ignore the other files);
3. the nodes start all at once, exactly as ``ros2 run`` starts them (through
   ``ros2 run continuum_control NAME --ros-args --params-file F`` when ``ros2`` is on the
   PATH, else the executable ``<prefix>/lib/continuum_control/NAME`` (the colcon install
   of ``AMENT_PREFIX_PATH``, else the venv's ``sys.prefix``), else
   ``python -m``): recorder, trajectory, jacobian_estimator, controller, plant; the graph
   is up once every node's publishers and subscriptions are in it (a small rclpy node in
   this process checks, within ``--start-timeout``, and names a node that does not come
   up). The recorder still has everything from step 0: the plant's start gate holds
   measurement 0 until every (publisher, topic, subscriber) pair of the graph, and this
   process's ``controller/phase`` subscription, is matched. The processes start held
   (``nodes/run.py`` ``HOLD_ENV``: their modules imported, not yet in the graph): the next
   run's while the previous one stops and is scored; a run releases them when it starts;
4. a progress line shows steps done / total and steps/s until the controller reports done
   (or a failed probe, a process that died, no progress, or the time limit);
   a node that dies meanwhile is started again (``--max-restarts`` per node, default 3;
   the plant resumes from its state file, the recorder continues the bag in its next
   file), the restart printed, in the node's log and in the run's notes;
5. every process is stopped (SIGINT to its process group, wait, then SIGTERM, SIGKILL;
   the nodes but the recorder at once, then the recorder): the recorder finalises the bag
   on SIGINT; nothing is left running, also after an error, and also when the bringup
   itself is killed (each node gets SIGTERM from the kernel, ``PR_SET_PDEATHSIG``, and
   watches the bringup's PID, see ``start_process``);
6. the bag is read back (``continuum_control.analysis.runs``) and scored with
   ``core.scoring``; the table of every run is printed at the end.

Ctrl-C at any moment stops the graph the same way and exits with code 130. Exit codes: 0
every run completed and passed, 1 a run failed (stopped early, a controller fault such as
FAULT_REFUSED, or its score from the bag failed: never converged, held for more than 5 %
of its tracking steps, its probe failed, a tendon slack or a tension far beyond a bound,
a verdict limit exceeded ten times over;
one ``FAILED: <run>: <reason>`` line each on stderr), 2 bad configuration, 130 interrupted.
A degraded run (converged, but past a verdict limit: docs/METHOD.md section 7) prints
``DEGRADED: <run>: <reason>`` on stderr and counts as passed, unless ``--strict``.
An exception inside the observer (its ``spin_once`` or a callback) ends the run the same
way: ``FAILED: <run>: observer error: ...``, the nodes stopped, the bag finalised and the
score of what was recorded printed, exit code 1 (the next run gets a new observer).
"""
from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from continuum_control import topics as topic_table
from continuum_control import wire
from continuum_control.executables import EXECUTABLES, find_executable, package_prefix
from continuum_control.cli import config as cli_config
from continuum_control.bag.locate import RUN_LOGS, RUN_PARAMS
from continuum_control.core import identity, params, paramsfile
from continuum_control.core.loop import total_steps, tracking_steps
from continuum_control.core.params import Config, ConfigError
from continuum_control.core.paths import PATHS, SHAPES, path_for
from continuum_control.core.plants import PLANTS
from continuum_control.core.status import StepCode

PACKAGE = 'continuum_control'

#: executable name (``ros2 run continuum_control NAME``) -> module (``python -m``)
MODULES = {name: e.module for name, e in EXECUTABLES.items()}
START_ORDER = ('recorder', 'trajectory', 'jacobian_estimator', 'controller', 'plant')
STOP_ORDER = ('plant', 'controller', 'jacobian_estimator', 'trajectory', 'recorder')

#: (subscriptions, publications) each node must show in the graph before the next starts
ENDPOINTS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    'recorder': (topic_table.SUBSCRIPTIONS['recorder'], ('run_config',)),
    'trajectory': (topic_table.SUBSCRIPTIONS['trajectory'], ('reference', 'reference_path')),
    'jacobian_estimator': (topic_table.SUBSCRIPTIONS['jacobian_estimator'],
                           ('jacobian_estimator/status', 'jacobian', 'stiffness')),
    'controller': (topic_table.SUBSCRIPTIONS['controller'], ('command', 'controller/status',
                                                             'controller/phase')),
    'plant': (topic_table.SUBSCRIPTIONS['plant'], ('joint_states', 'tip', 'ground_truth/tip',
                                                   'ground_truth/joint_states', 'backbone_load',
                                                   'backbone_shape', '/clock')),
}

EXIT_OK, EXIT_FAILED, EXIT_CONFIG, EXIT_INTERRUPTED = 0, 1, 2, 130
#: the recorder's exit code when its bag cannot be written (nodes/recorder_node.py)
EXIT_WRITE_ERROR = 3
#: restarts of one node in one run before the run fails (``--max-restarts``)
DEFAULT_MAX_RESTARTS = 3
#: the shortest stall [s] the bringup acts on: the controller's run state
#: (``controller/phase``) comes at most once a second (``PHASE_PERIOD``) while it steps
MIN_STALL = 2.5
#: the plant's exit code when it cannot go on (nodes/plant_node.py: an unstable simulation)
EXIT_PLANT_FAILED = 4
#: the plant's state file in the run directory (removed when the run ends)
PLANT_STATE = 'plant.state'


def normalise_namespace(ns: str | None) -> str:
    """``''`` (the root) or ``/a/b`` (leading slash, no trailing one). ValueError when
    it is not a valid ROS namespace."""
    ns = (ns or '').strip()
    if ns in ('', '/'):
        return ''
    ns = '/' + ns.strip('/')
    for part in ns[1:].split('/'):
        if not part or not (part[0].isalpha() or part[0] == '_') or not all(
                c.isalnum() or c == '_' for c in part):
            raise ValueError(f'namespace {ns!r}: each part must be letters, digits and _, '
                             'not starting with a digit')
    return ns


#: wall time [s] the bringup looks for another graph in its namespace before starting
IN_USE_WAIT = 2.0


class BringupError(RuntimeError):
    """A run that could not start or finish (the message says which node and why)."""


class Interrupted(BaseException):
    """Ctrl-C or SIGTERM: stop the graph, keep the bag, exit 130."""


# --------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------

def default_config_file() -> Path:
    """The package's ``config/defaults.yaml``: the installed share directory when there
    is one, else the source tree next to this module."""
    candidates = []
    try:
        # optional: ament_index_python, only when installed
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / 'config'
                          / 'defaults.yaml')
    except Exception:  # not an ament install (pip / venv): fall through
        pass
    candidates.append(Path(__file__).resolve().parent.parent / 'config' / 'defaults.yaml')
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'config' / 'defaults.yaml')
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError('config/defaults.yaml of the package not found (looked in '
                      + ', '.join(str(c) for c in candidates) + '); pass --config FILE')


def option_values(args: argparse.Namespace) -> tuple[dict[str, Any], list[str]]:
    """The table values the command-line options ask for, and notes for the user."""
    v: dict[str, Any] = {}
    notes: list[str] = []
    for opt, name in (('plant', 'plant'), ('timing', 'timing'), ('rate', 'rate'),
                      ('tip_noise', 'tip_noise'), ('tension_noise', 'tension_noise'),
                      ('backlash', 'backlash'), ('max_steps', 'max_steps')):
        val = getattr(args, opt)
        if val is not None:
            v[name] = val
    if args.delay is not None:
        v['delay_steps'] = args.delay
    if args.wall:
        v['wall_enabled'] = True
    if args.gain_step is not None:
        v['gain_step_time'], v['gain_step_factor'] = args.gain_step
    if args.estimate_stiffness:
        v['estimate_stiffness'] = True
    return v, notes


def build_configs(args: argparse.Namespace) -> tuple[list[Config], list[str]]:
    """One validated :class:`Config` per path, and notes. Raises :class:`ConfigError`."""
    opts, notes = option_values(args)
    # the file, the options, --set; every rule, before anything starts
    base = cli_config.build_config(args, opts, default_file=default_config_file)
    if args.duration is not None:
        if args.max_steps is not None:
            raise ConfigError('--duration and --max-steps: give one of them')
        steps = max(1, int(math.ceil(args.duration * float(base['rate']) - 1e-9)))
        base = base.with_(max_steps=steps)
        notes.append(f'--duration {args.duration:g} s at {base["rate"]:g} Hz: '
                     f'{steps} tracking steps')
    paths = list(SHAPES) if args.path == 'all' else [args.path]
    return [base.with_(path=p) for p in paths], notes


def params_document(cfg: Mapping[str, Any], output_dir: str | Path, run_name: str,
                    wait_for: Sequence[str] = (), run_id: str = '') -> dict:
    """The params file of one run: every node's section of the table, plus ``recorder``
    (the whole table, ``output_dir``, ``run_name``); ``wait_for``: the plant's
    ``wait_for_nodes`` (the nodes it waits for before measurement 0); ``run_id``: the
    run's identity, on every control node. Each section is keyed ``/**/<node>`` (the node
    in any namespace: the file applies under ``-r __ns:=/NS`` too; rcl's wildcard)."""
    doc = paramsfile.to_yaml_sections(cfg, recorder=True)
    doc['recorder']['ros__parameters'].update(output_dir=str(output_dir), run_name=run_name)
    if wait_for:
        doc[params.PLANT]['ros__parameters']['wait_for_nodes'] = list(wait_for)
    if run_id:
        for node in params.NODES:
            doc[node]['ros__parameters']['run_id'] = run_id
    return {f'/**/{node}': section for node, section in doc.items()}


# --------------------------------------------------------------------------------------
# processes
# --------------------------------------------------------------------------------------

def node_command(name: str, params_file: Path, launcher: str = 'auto', namespace: str = ''
                 ) -> list[str]:
    """The command that starts executable ``name`` as ``ros2 run`` would.

    ``launcher``: auto (ros2 if on PATH, else the installed executable, else python -m),
    ros2, exe or module; ``namespace``: the node's namespace (``-r __ns:=NS``).
    """
    ros_args = ['--ros-args', '--params-file', str(params_file)]
    if namespace:
        ros_args += ['-r', f'__ns:={namespace}']
    if launcher in ('auto', 'ros2'):
        ros2 = shutil.which('ros2')
        if ros2:
            return [ros2, 'run', PACKAGE, name, *ros_args]
        if launcher == 'ros2':
            raise BringupError('--launcher ros2: no ros2 executable on PATH')
    if launcher in ('auto', 'exe'):
        exe = find_executable(name)
        if exe:
            return [exe, *ros_args]
        if launcher == 'exe':
            where = [p for p in (package_prefix(), sys.prefix) if p]
            raise BringupError(f'--launcher exe: no executable {name} in '
                               + ' or '.join(str(Path(p) / 'lib' / PACKAGE) for p in where))
    return [sys.executable, '-m', MODULES[name], *ros_args]


@dataclass
class NodeProcess:
    """One node's process (its own process group) and its log file."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    log_file: Any = None
    #: started held (``nodes.run.HOLD_ENV``): it waits for :meth:`release`
    held: bool = False
    #: monotonic time of the stop signal (:meth:`interrupt`), None before
    interrupted: float | None = None

    @property
    def alive(self) -> bool:
        return self.popen.poll() is None

    def release(self) -> None:
        """A held node goes on (``go`` on its stdin): ``rclpy.init``, its node."""
        if not self.held:
            return
        self.held = False
        try:
            self.popen.stdin.write(b'go\n')
            self.popen.stdin.close()
        except (OSError, ValueError, AttributeError):
            pass   # it died meanwhile: the supervision sees it

    def interrupt(self) -> None:
        """Send the stop signal (SIGINT, and SIGCONT for a stopped node) without waiting."""
        if self.interrupted is None and self.alive:
            self.interrupted = time.monotonic()
            self._signal(signal.SIGINT)
            self._signal(signal.SIGCONT)  # a stopped (SIGSTOP) node must see it too

    def _signal(self, sig: int) -> None:
        try:
            os.killpg(self.popen.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def stop(self, grace: float = 10.0, term_grace: float = 3.0) -> int | None:
        """SIGINT, wait ``grace`` [s]; SIGTERM, wait ``term_grace``; SIGKILL. Returns the
        exit code. The whole process group is signalled (``ros2 run`` and its child). A
        node still held (never released: not in the graph, nothing to finalise) is killed."""
        if self.held and self.alive:
            self._signal(signal.SIGKILL)
            try:
                self.popen.wait(5.0)
            except subprocess.TimeoutExpired:
                pass
        if self.alive:
            self.interrupt()
            grace = max(0.0, grace - (time.monotonic() - (self.interrupted or 0.0))) \
                if self.interrupted is not None else grace
            try:
                self.popen.wait(grace)
            except subprocess.TimeoutExpired:
                self._signal(signal.SIGTERM)
                try:
                    self.popen.wait(term_grace)
                except subprocess.TimeoutExpired:
                    self._signal(signal.SIGKILL)
                    self.popen.wait(5.0)
        # whatever the leader did, nothing of its group may outlive it
        self._signal(signal.SIGKILL)
        if self.popen.stdin is not None:
            try:
                self.popen.stdin.close()
            except OSError:
                pass
        if self.log_file is not None:
            self.log_file.close()
            self.log_file = None
        return self.popen.returncode

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors='replace').splitlines()
        except OSError:
            return ''
        return '\n'.join(text[-lines:])


#: ``prctl`` option: the signal the kernel sends a process when its parent dies
PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int):
    """A ``preexec_fn``: the child gets SIGTERM when this (the parent) process dies, even
    by SIGKILL (Linux ``PR_SET_PDEATHSIG``; elsewhere nothing: the node's own supervisor
    watch still stops it). A parent already gone before the call ends the child."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        libc = None

    def preexec() -> None:
        if libc is not None and sys.platform.startswith('linux'):
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)
    return preexec


def start_process(name: str, params_file: Path, log_dir: Path, launcher: str,
                  env: Mapping[str, str], extra_args: Sequence[str] = (),
                  restart: int = 0, namespace: str = '', hold: bool = False
                  ) -> NodeProcess:
    """Start one node in its own session (process group), output to its log file.

    The node does not outlive this process: the kernel signals it when we die
    (``PR_SET_PDEATHSIG``), and the node itself watches us (``SUPERVISOR_ENV`` in its
    environment, see :class:`continuum_control.nodes.run.SupervisorWatch`), which also
    covers a node under a wrapper (``ros2 run``). ``extra_args``: more ``--ros-args``
    (e.g. ``-p name:=value``); ``restart`` > 0: a restart, appended to the same log;
    ``namespace``: the node's ROS namespace ('' = the root); ``hold``: the process
    imports its modules, then waits for :meth:`NodeProcess.release` before it joins the
    graph (``nodes.run.HOLD_ENV``)."""
    # start-up cost: rclpy (nodes.run) only when nodes start
    from continuum_control.nodes.run import HOLD_ENV, SUPERVISOR_ENV, supervisor_token

    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f'{name}.log'
    log_file = open(log_path, 'a' if restart else 'w', encoding='utf-8')
    cmd = node_command(name, params_file, launcher, namespace) + list(extra_args)
    if restart:
        log_file.write(f'\n[bringup] restart {restart} of {name} at '
                       f'{time.strftime("%H:%M:%S")}\n')
    log_file.write('$ ' + ' '.join(cmd) + '\n')
    log_file.flush()
    child_env = dict(env)
    child_env[SUPERVISOR_ENV] = supervisor_token()
    child_env.pop(HOLD_ENV, None)
    if hold:
        child_env[HOLD_ENV] = '1'
    popen = subprocess.Popen(cmd, stdin=subprocess.PIPE if hold else subprocess.DEVNULL,
                             stdout=log_file, stderr=subprocess.STDOUT, env=child_env,
                             start_new_session=True,
                             preexec_fn=_die_with_parent(os.getpid()))
    return NodeProcess(name, popen, log_path, log_file, held=hold)


# --------------------------------------------------------------------------------------
# the observer: graph checks and the controller's status
# --------------------------------------------------------------------------------------

class Observer:
    """A small rclpy node in this process (own context, no signal handlers): checks that
    nodes are in the graph and follows the controller's run state ``controller/phase``
    (latched, published when it changes and about once a second while steps are
    answered: progress, done, failure, late cycles; not ``controller/status``, which
    would cost a reception every step).

    ``namespace``: the graph's namespace (its node is ``<namespace>/bringup``). A run
    state counts only when it is of this run (``run_id`` of :meth:`reset`) and from the
    controller's announced instance (its latched ``controller/config``); a DONE only once
    the path can be complete (``track_start + n_track``), a PROBE_FAILED only before
    tracking started (``core/identity.py``); the others are counted in ``dropped``.
    ``step`` is the newest step answered that a run state said (once done: the last
    tracking step, ``total - 1``); ``last_status_time`` when the last one came (the
    bringup's stall check: it comes at least every ``PHASE_PERIOD`` while the graph
    steps).
    """

    def __init__(self, namespace: str = ''):
        import rclpy  # start-up cost: rclpy only for the observer
        # start-up cost: rclpy only for the observer
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node  # start-up cost: rclpy only for the observer
        # start-up cost: rclpy only for the observer
        from rclpy.signals import SignalHandlerOptions

        from continuum_control.nodes import protocol  # start-up cost: rclpy only for the observer
        # start-up cost: rclpy only for the observer
        from continuum_control.nodes.config import parse_report
        # start-up cost: rclpy only for the observer
        from continuum_control.nodes.qos import drop_default_event_handlers

        self._protocol = protocol
        self._parse_report = parse_report
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.namespace = normalise_namespace(namespace)
        self.node = Node('bringup', namespace=self.namespace or None, context=self.context)
        drop_default_event_handlers(
            self.node, getattr(self.node, '_parameter_event_publisher', None))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sub = protocol.subscription(self.node, 'controller/phase', self._on_status)
        self.sub_config = protocol.subscription(
            self.node, topic_table.config_topic(params.CONTROLLER), self._on_config)
        self.reset(0)

    def _on_config(self, msg) -> None:
        doc = self._parse_report(msg.data)
        if doc is not None:
            self.ids.on_report(params.CONTROLLER, doc)

    def reset(self, total: int, n_track: int | None = None, run_id: str = '', *,
              m: int = 2, n: int = 3) -> None:
        """Forget the previous run; ``total`` = steps the controller will answer (the
        nominal count); ``n_track``: tracking steps, with which ``total`` becomes
        ``track_start + n_track`` once the controller announces ``track_start`` (the
        probe's length depends on what it measures); ``m``, ``n``: the run's task
        coordinates and actuators (``cfg.m``, ``cfg.n_act``: the sizes of its statuses)."""
        self.total = total
        self.m, self.n = int(m), int(n)
        self.n_track = n_track
        self.track_start: int | None = None
        self.step = -1
        self.done = False
        self.failed: str | None = None
        self.fault: str | None = None   # FAULT_REFUSED: the controller holds for good
        self.last_status_time = time.monotonic()
        self.late_cycles = 0
        self.codes: dict[str, int] = {}
        self.first_time: float | None = None
        self.first_step = 0
        self.ids = identity.RunIdentity('bringup', run_id)   # this run's controller: its
        # report comes when it starts (latched)
        self.dropped: dict[str, int] = {}

    def trust(self, st) -> str | None:
        """Why the parsed status ``st`` is not trusted (None: it is)."""
        why = self.ids.status_problem(params.CONTROLLER, st.run_id, st.instance)
        if why:
            return why
        return identity.controller_status_problem(st, self.track_start, self.n_track)

    def _on_status(self, msg) -> None:
        try:
            st = self._protocol.parse_controller_status(msg, self.m, self.n)
        except Exception:  # a malformed status is the controller's problem, not ours
            return
        why = self.trust(st)
        if why is not None:
            n = self.dropped.get(why, 0)
            self.dropped[why] = n + 1
            if n == 0:
                print(f'[bringup] dropped a controller/phase: {why}', file=sys.stderr,
                      flush=True)
            return
        now = time.monotonic()
        self.last_status_time = now
        if self.first_time is None:
            self.first_time, self.first_step = now, st.step
        if st.phase in (wire.PHASE_PROBE, wire.PHASE_TRACK):
            self.step = max(self.step, st.step)
        self.late_cycles = st.late_cycles
        if st.track_start is not None:
            self.track_start = st.track_start
            if self.n_track is not None:
                self.total = st.track_start + self.n_track
        self.codes[st.code.name] = self.codes.get(st.code.name, 0) + 1
        if st.phase == wire.PHASE_DONE or st.code == StepCode.DONE:
            self.done = True
            # every tracking step answered (a DONE is trusted only then)
            self.step = max(self.step, self.total - 1)
        elif st.code == StepCode.PROBE_FAILED:
            self.failed = st.reason
        elif st.code == StepCode.FAULT_REFUSED:
            self.step = max(self.step, st.step)   # the step it faulted at (answered)
            self.fault = f'at step {st.step}: {st.reason}'

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def has_endpoints(self, node_name: str, subs: Sequence[str], pubs: Sequence[str]
                      ) -> list[str]:
        """The endpoints of ``node_name`` not in the graph yet (empty: all there)."""
        missing = []
        ns = self.namespace or '/'
        for kind, names, query in (('subscription', subs,
                                    self.node.get_subscriptions_info_by_topic),
                                   ('publisher', pubs, self.node.get_publishers_info_by_topic)):
            for t in names:
                infos = query(self.node.resolve_topic_name(t))
                if not any(i.node_name == node_name and i.node_namespace == ns
                           for i in infos):
                    missing.append(f'{kind} {t}')
        return missing

    def graph_in_use(self, wait: float) -> str | None:
        """What of another graph already uses this namespace on this domain (one line:
        our nodes, or table topics with publishers), looking for ``wait`` [s] (discovery
        takes a moment); None when nothing does."""
        deadline = time.monotonic() + wait
        while True:
            found = self._in_use()
            if found or time.monotonic() >= deadline:
                return found
            self.spin(0.1)

    def _in_use(self) -> str | None:
        ns = self.namespace or '/'
        ours = set(START_ORDER) | {'bringup'}
        names = [n for n, nns in self.node.get_node_names_and_namespaces()
                 if nns == ns and n in ours]
        names.remove(self.node.get_name())   # this observer (another bringup's stays)
        nodes = sorted(set(names))
        topics = []
        for t in topic_table.ALL_TOPICS:
            if t.name.startswith('/'):
                continue   # /clock: one for every namespace
            name = self.node.resolve_topic_name(t.name)
            if self.node.count_publishers(name):
                topics.append(name)
        if not nodes and not topics:
            return None
        parts = []
        if nodes:
            parts.append('nodes ' + ', '.join(f'{ns.rstrip("/")}/{n}' for n in nodes))
        if topics:
            parts.append('topics with publishers ' + ', '.join(topics[:6])
                         + (f' (+{len(topics) - 6} more)' if len(topics) > 6 else ''))
        return ('another graph already runs in namespace ' + ns + ' on ROS_DOMAIN_ID '
                + os.environ.get('ROS_DOMAIN_ID', '0') + ': ' + '; '.join(parts)
                + ' (stop it, or give this run another --namespace)')

    @property
    def rate(self) -> float:
        """Steps per second since the first status [1/s]."""
        if self.first_time is None or self.step <= self.first_step:
            return 0.0
        return (self.step - self.first_step) / max(1e-9, time.monotonic() - self.first_time)

    def close(self) -> None:
        import rclpy  # start-up cost: rclpy only for the observer

        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


# --------------------------------------------------------------------------------------
# one run
# --------------------------------------------------------------------------------------

@dataclass
class RunResult:
    """What happened to one run."""

    name: str
    path: str
    bag: Path | None
    ok: bool
    reason: str
    steps: int
    total: int
    wall: float
    score: Any = None
    notes: list[str] = field(default_factory=list)
    #: the bringup's observer raised (the run was stopped and scored from its bag)
    observer_failed: bool = False


def observer_error(e: BaseException) -> str:
    """The reason of a run the observer's exception ended."""
    return f'observer error: {type(e).__name__}: {e}'


class Progress:
    """One progress line: on a terminal rewritten in place, else a line every ``period``."""

    def __init__(self, stream=sys.stdout, period: float = 5.0):
        self.stream = stream
        self.tty = hasattr(stream, 'isatty') and stream.isatty()
        self.period = period if not self.tty else 0.2
        self.last = 0.0
        self.width = 0

    def show(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self.last < self.period:
            return
        self.last = now
        if self.tty:
            pad = max(0, self.width - len(text))
            self.stream.write('\r' + text + ' ' * pad)
            self.width = len(text)
        else:
            self.stream.write(text + '\n')
        self.stream.flush()

    def end(self) -> None:
        if self.tty and self.width:
            self.stream.write('\n')
            self.stream.flush()
        self.width = 0


def _unique_run_name(out: Path, base: str) -> str:
    name, i = base, 1
    while (out / name).exists() or (out / f'{name}.params.yaml').exists():  # older layout
        name = f'{base}_{i}'
        i += 1
    return name


def auto_timeout(cfg: Config, steps: int) -> float:
    """Wall-clock limit of a run [s]: realtime the simulated time plus 60 s; lockstep at
    least 20 steps/s plus 60 s."""
    if cfg['timing'] == 'realtime':
        return steps / float(cfg['rate']) + 60.0
    return steps / 20.0 + 60.0


@dataclass
class PreparedRun:
    """A run's directory, params file and processes, started (held or not) but not yet
    in the graph (:func:`prepare_run`)."""

    name: str
    run_id: str
    run_dir: Path
    params_file: Path
    log_dir: Path
    state_file: Path
    extra: dict[str, list[str]]
    procs: dict[str, NodeProcess]

    def release(self) -> None:
        for p in self.procs.values():
            p.release()

    def discard(self) -> None:
        """Stop its processes (a run that is not going to run)."""
        stop_all(self.procs)


def prepare_run(cfg: Config, out: Path, run_name: str, *, record: bool, launcher: str,
                env: Mapping[str, str], namespace: str = '', hold: bool = False
                ) -> PreparedRun:
    """Write the run's params file and start every process of the run at once;
    ``hold``: each imports its modules, then waits for :meth:`PreparedRun.release`
    (the bringup starts the next run this way while the previous one ends)."""
    run_id = f'{run_name}-{identity.new_token()[:8]}'
    run_dir = out / run_name          # one directory: params, logs and the bag's files
    params_file = run_dir / RUN_PARAMS
    log_dir = run_dir / RUN_LOGS
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(params_file, 'w', encoding='utf-8') as f:
        f.write(f'# run {run_name}: written by continuum_control.bringup; start a node with\n'
                f'#   ros2 run {PACKAGE} NAME --ros-args --params-file {params_file.name}\n')
        # the nodes started together, and this process's observer (topics.OBSERVERS): the
        # plant holds measurement 0 until all of them are matched
        others = [n for n in START_ORDER if n != 'plant' and (record or n != 'recorder')]
        others.append('bringup')
        yaml.safe_dump(params_document(cfg, out, run_name, others, run_id), f,
                       sort_keys=False)
    # what the plant keeps of itself (the MuJoCo plant: its generated model, to open in
    # MuJoCo's viewer)
    for fname, text in PLANTS[cfg['plant']].run_files(cfg).items():
        (run_dir / fname).write_text(text, encoding='utf-8')
    state_file = run_dir / PLANT_STATE
    extra = {'plant': ['-p', f'state_file:={state_file}']}
    prep = PreparedRun(run_name, run_id, run_dir, params_file, log_dir, state_file, extra, {})
    try:
        # every process at once: the plant's start gate holds measurement 0 until every
        # (publisher, topic, subscriber) pair is matched, so the recorder has step 0
        for name in START_ORDER:
            if name == 'recorder' and not record:
                continue
            prep.procs[name] = start_process(name, params_file, log_dir, launcher, env,
                                             extra.get(name, ()), namespace=namespace,
                                             hold=hold)
    except BaseException:
        prep.discard()
        raise
    return prep


def run_one(cfg: Config, observer: Observer, out: Path, run_name: str, *, record: bool,
            launcher: str, timeout: float | None, start_timeout: float, stall: float,
            progress: Progress, env: Mapping[str, str],
            max_restarts: int = DEFAULT_MAX_RESTARTS, namespace: str = '',
            prepared: PreparedRun | None = None, before_stop=None) -> RunResult:
    """Start the graph for one configuration, wait for the end, stop it, score the bag.

    A node that dies mid-run is started again (at most ``max_restarts`` times per node):
    the plant resumes from its state file, the recorder continues the bag in its next
    file; each restart is printed, written into the node's log and noted in the result.
    A node that exits for a bad configuration (2), a recorder that cannot write its bag
    (3), or one past its restarts ends the run with the reason. ``namespace``: every
    node's (and the observer's); the run gets a new ``run_id``. ``prepared``: the run's
    processes, started (held) by :func:`prepare_run` with the same arguments (released
    here); ``before_stop()``: called once the run is over, before its nodes stop (the
    bringup prepares the next run there)."""
    path = cfg['path']
    total = total_steps(cfg, path_for(cfg))   # nominal: the probe announces its end
    t0 = time.monotonic()
    progress.show(f'[{path}] starting ' + ', '.join(
        n for n in START_ORDER if record or n != 'recorder'), True)
    if prepared is None:
        prepared = prepare_run(cfg, out, run_name, record=record, launcher=launcher,
                               env=env, namespace=namespace)
    run_id, log_dir = prepared.run_id, prepared.log_dir
    params_file, state_file, extra = prepared.params_file, prepared.state_file, prepared.extra
    bag = out / run_name if record else None
    procs = prepared.procs
    restarts: dict[str, int] = {}
    notes: list[str] = []
    observer.reset(total, tracking_steps(cfg, path_for(cfg)), run_id, m=cfg.m, n=cfg.n_act)
    limit = timeout if timeout is not None else auto_timeout(cfg, total)
    ok, reason = False, ''
    try:
        prepared.release()
        # every node's endpoints, and our own run-state subscription matched (or we would
        # miss "done"), within --start-timeout
        _wait_graph(procs, observer, start_timeout)
        progress.show(f'[{path}] graph up ({time.monotonic() - t0:.1f} s), running', True)
        while True:
            observer.spin(0.1)
            now = time.monotonic()
            total = observer.total
            progress.show(f'[{path}] step {max(observer.step + 1, 0)}/{total} '
                          f'({100.0 * max(observer.step + 1, 0) / max(total, 1):.0f} %), '
                          f'{observer.rate:.0f} steps/s')
            if observer.done:
                ok, reason = True, 'path complete'
                break
            if observer.failed:
                reason = f'probe failed: {observer.failed}'
                break
            if observer.fault:
                reason = f'controller fault {observer.fault}'
                break
            dead = [p for p in procs.values() if not p.alive]
            if dead:
                p = dead[0]
                refused = _no_restart(p, restarts.get(p.name, 0), max_restarts)
                if refused:
                    reason = (f'{p.name} exited with code {p.popen.returncode}{refused}; '
                              f'last lines of {p.log_path}:\n{p.tail()}')
                    break
                n = restarts[p.name] = restarts.get(p.name, 0) + 1
                note = (f'{p.name} exited with code {p.popen.returncode} at step '
                        f'{observer.step}: restarted ({n} of at most {max_restarts})')
                notes.append(note)
                progress.show(f'[{path}] {note}', True)
                p.stop()
                more = list(extra.get(p.name, ()))
                if p.name == 'recorder':
                    more += ['-p', 'append:=true']   # the same bag, its next file
                # (the graph is not paused meanwhile: a SIGSTOPped process can leave its
                # DDS shared-memory ports unusable; the bag has a gap the reader reports)
                procs[p.name] = start_process(p.name, params_file, log_dir, launcher, env,
                                              more, restart=n, namespace=namespace)
                _wait_started(procs[p.name], observer, start_timeout, progress, path)
                observer.last_status_time = time.monotonic()
                continue
            if now - observer.last_status_time > max(stall, MIN_STALL):
                reason = (f'no controller run state for {max(stall, MIN_STALL):g} s (graph '
                          f'stalled at step {observer.step}); see the logs in {log_dir}')
                break
            if now - t0 > limit:
                reason = f'time limit {limit:.0f} s reached at step {observer.step}'
                break
        if before_stop is not None:
            try:
                before_stop()
            except Exception as e:  # the next run fails to start; this one stops as usual
                print(f'[bringup] starting the next run: {type(e).__name__}: {e}',
                      file=sys.stderr, flush=True)
        total = observer.total
        progress.show(f'[{path}] step {max(observer.step + 1, 0)}/{total}, '
                      f'{observer.rate:.0f} steps/s: {reason.splitlines()[0]}', True)
        progress.end()
    except BringupError:
        raise
    except Exception as e:  # the observer's spin_once or a callback: end the run, score it
        ok, reason = False, observer_error(e)
        observer_failed = True
    else:
        observer_failed = False
    finally:
        progress.end()
        stop_all(procs)
        try:
            state_file.unlink()
        except OSError:
            pass
    res = RunResult(run_name, path, bag, ok, reason, observer.step + 1, observer.total,
                    time.monotonic() - t0, observer_failed=observer_failed)
    res.notes.extend(notes)
    if record:
        _score(res)
    return res


def _no_restart(p: NodeProcess, done: int, limit: int) -> str:
    """Why the dead node ``p`` is not started again ('' = restart it)."""
    code = p.popen.returncode
    if code == 2:
        return ' (a bad configuration: not restarted)'
    if p.name == 'recorder' and code == EXIT_WRITE_ERROR:
        return ' (the bag cannot be written: not restarted)'
    if p.name == 'plant' and code == EXIT_PLANT_FAILED:
        return ' (the plant failed: not restarted)'
    if done >= limit:
        return f' after {done} restarts (--max-restarts {limit}): not restarted'
    return ''


def _wait_graph(procs: Mapping[str, NodeProcess], observer: Observer, timeout: float
                ) -> None:
    """Wait until every node of ``procs`` (started together) shows every endpoint of
    :data:`ENDPOINTS` in the graph and the observer's ``controller/phase`` subscription
    is matched. :class:`BringupError` naming the node when one exits meanwhile, or, after
    ``timeout`` [s], naming each node (and what of it) that is not there yet."""
    deadline = time.monotonic() + timeout
    waiting = dict(procs)
    status_matched = False
    while True:
        for name, proc in list(waiting.items()):
            if not proc.alive:
                raise BringupError(f'{name} exited with code {proc.popen.returncode} during '
                                   f'start-up; last lines of {proc.log_path}:\n{proc.tail()}')
            subs, pubs = ENDPOINTS[name]
            if not observer.has_endpoints(name, subs, pubs):
                del waiting[name]
        status_matched = status_matched or observer.sub.get_publisher_count() >= 1
        if not waiting and status_matched:
            return
        if time.monotonic() > deadline:
            parts = [f'{name} did not show '
                     f'{", ".join(observer.has_endpoints(name, *ENDPOINTS[name]))} within '
                     f'{timeout:g} s; see {proc.log_path}' for name, proc in waiting.items()]
            if not status_matched:
                parts.append(f'timed out after {timeout:g} s waiting for the '
                             'controller/phase subscription of the bringup to match')
            raise BringupError('\n'.join(parts))
        observer.spin(0.05)


def _wait_started(proc: NodeProcess, observer: Observer, timeout: float, progress: Progress,
                  path: str) -> None:
    """Wait until ``proc``'s node shows every endpoint of :data:`ENDPOINTS` in the graph."""
    subs, pubs = ENDPOINTS[proc.name]
    progress.show(f'[{path}] starting {proc.name}', True)
    deadline = time.monotonic() + timeout
    while True:
        missing = observer.has_endpoints(proc.name, subs, pubs)
        if not missing:
            return
        if not proc.alive:
            raise BringupError(f'{proc.name} exited with code {proc.popen.returncode} during '
                               f'start-up; last lines of {proc.log_path}:\n{proc.tail()}')
        if time.monotonic() > deadline:
            raise BringupError(f'{proc.name} did not show {", ".join(missing)} within '
                               f'{timeout:g} s; see {proc.log_path}')
        observer.spin(0.05)


def stop_all(procs: Mapping[str, NodeProcess]) -> None:
    """Stop every process, the plant first (the others with it), the recorder last; never
    raises. Ctrl-C /
    SIGTERM are held back meanwhile (a second Ctrl-C must not leave processes behind)."""
    held = {}
    for s in (signal.SIGINT, signal.SIGTERM):
        try:
            held[s] = signal.signal(s, signal.SIG_IGN)
        except ValueError:  # not the main thread
            pass
    try:
        # the nodes but the recorder at once (in STOP_ORDER), then the recorder (it records
        # to the end and finalises the bag); a held (not released) node the same way
        first = [n for n in STOP_ORDER if n != 'recorder' and n in procs]
        for name in first:
            try:
                procs[name].interrupt()
            except Exception:  # stop() below tries again
                pass
        for name in [*first, *(n for n in STOP_ORDER if n == 'recorder' and n in procs)]:
            try:
                procs[name].stop(grace=15.0 if name == 'recorder' else 8.0)
            except Exception as e:  # keep stopping the others
                print(f'[bringup] stopping {name}: {type(e).__name__}: {e}', file=sys.stderr)
    finally:
        for s, h in held.items():
            signal.signal(s, h)


def _score(res: RunResult) -> None:
    """Score the run from its bag (analysis.runs.load_run); notes on failure."""
    if res.bag is None or not res.bag.exists():
        res.notes.append('no bag written')
        return
    try:
        # start-up cost: the bag analysis only when a run is read
        from continuum_control.analysis import runs
    except ImportError as e:
        res.notes.append(f'no scoring: continuum_control.analysis.runs unavailable ({e})')
        return
    try:
        run = runs.load_run(res.bag, name=res.path, warn=False)
    except Exception as e:  # a damaged bag must not hide the other runs' scores
        res.notes.append(f'could not read the bag back: {type(e).__name__}: {e}')
        return
    res.score = run.score
    res.notes.extend(run.notes)


# --------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------

EPILOG = """\
examples:
  ros2 run continuum_control bringup                   the three paths, lockstep, surrogate
  ros2 run continuum_control bringup --path circle --plant mechanics --estimate-stiffness
  ros2 run continuum_control bringup --path square --max-steps 300 --tip-noise 0.0002
  ros2 run continuum_control bringup --timing realtime --rate 250 --path pentagon
  ros2 run continuum_control bringup --set tau_max=2.5 --set lambda_t=0.05
  (pip / venv checkout: python3 dev.py run runs the three paths; any of the above
   works as python -m continuum_control.bringup OPTIONS)

what you get, per run, in --out (default bags/):
  <run>/                  one directory per run:
  <run>/metadata.yaml, <run>/<run>_0.mcap
                          the rosbag2 (MCAP) of every topic, readable with rosbags or ros2 bag
  <run>/params.yaml       the parameters every node started with (ros2 run ... --params-file)
  <run>/logs/             one log per node
and, at the end, the score table of every run, computed from the bags.

parameters: every tunable is in continuum_control/core/params.py (units SI: m, N, s; the
per-step ones are per control step). Look at config/defaults.yaml for names and defaults.
"""


def make_parser() -> argparse.ArgumentParser:
    num = cli_config.number
    p = cli_config.Parser(
        prog='bringup',
        description='Run the continuum robot control graph (plant, trajectory, Jacobian '
                    'estimator, controller, recorder), each node its own process, on one or '
                    'all reference paths; record each run to a bag and score it.',
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group('what to run')
    g.add_argument('--plant', choices=tuple(PLANTS),
                   help='simulated robot: surrogate (the paper\'s linear model) or mechanics '
                        '(tendon-driven rod); default from the config (surrogate)')
    g.add_argument('--path', choices=(*PATHS, 'all'), default='all',
                   help='reference path (helix and tilted_circle need a spatial --config); '
                        'all = the paper\'s circle, pentagon and square one after the other '
                        '(default)')
    g.add_argument('--timing', choices=('lockstep', 'realtime'),
                   help='lockstep: one plant step per command, deterministic (default); '
                        'realtime: the plant steps at --rate whatever the controller does')
    g.add_argument('--rate', type=num(0.0, low_open=True), metavar='HZ',
                   help='control step rate [Hz] (100)')
    length = g.add_mutually_exclusive_group()
    length.add_argument('--duration', type=num(0.0, 1e6, low_open=True),
                        metavar='S',
                        help='tracking time [s of simulated time] (default: one lap)')
    length.add_argument('--max-steps', type=num(0, integer=True), metavar='N',
                        help='tracking steps (default: one lap)')
    g.add_argument('--estimate-stiffness', action='store_true',
                   help='measure the tension stiffness K too (needed on the mechanics plant)')
    d = p.add_argument_group('disturbances (all off by default)')
    d.add_argument('--tip-noise', type=num(0.0), metavar='M', help='tip noise sigma [m]')
    d.add_argument('--tension-noise', type=num(0.0), metavar='N', help='tension noise sigma [N]')
    d.add_argument('--delay', type=num(0, integer=True), metavar='STEPS',
                   help='measurement delay [steps]')
    d.add_argument('--backlash', type=num(0.0), metavar='M', help='tendon backlash [m]')
    d.add_argument('--wall', action='store_true',
                   help='a wall the tip cannot cross (where: --set wall_point=[x,z], '
                        'wall_normal=[x,z])')
    d.add_argument('--gain-step', nargs=2, type=num(), metavar=('TIME', 'FACTOR'),
                   help='at TIME [s] multiply the plant gains by FACTOR')
    c = p.add_argument_group('configuration and output')
    cli_config.add_arguments(c, config_help='params file (node: ros__parameters: ...); '
                                            'default the package\'s config/defaults.yaml')
    c.add_argument('--out', default='bags', metavar='DIR',
                   help='directory of the bags, params files and logs (default bags)')
    c.add_argument('--no-record', action='store_true',
                   help='do not start the recorder (no bag, so no score)')
    c.add_argument('--strict', action='store_true',
                   help='exit 1 on a degraded run too (converged, but past a verdict limit; '
                        'it always prints DEGRADED: <run>: <reason>)')
    c.add_argument('--timeout', type=num(0.0, 1e6, low_open=True),
                   metavar='S',
                   help='wall-clock limit per run [s] (default: from the step count)')
    c.add_argument('--start-timeout', type=num(0.0, 3600.0, low_open=True),
                   default=60.0, metavar='S',
                   help='wall-clock limit for each node to come up [s] (default 60)')
    c.add_argument('--stall', type=num(0.0, 3600.0, low_open=True), default=30.0, metavar='S',
                   help='stop a run when the controller says nothing for this long [s] '
                        f'(default 30; at least {MIN_STALL:g}: its run state comes about once '
                        'a second while the graph steps)')
    c.add_argument('--max-restarts', type=int, default=DEFAULT_MAX_RESTARTS, metavar='N',
                   help='start a node that dies mid-run again, at most N times per node and '
                        f'run (0: never; the run then fails) (default {DEFAULT_MAX_RESTARTS})')
    c.add_argument('--namespace', default='', metavar='NS',
                   help='run the graph in this ROS namespace (two runs at once on one domain '
                        'need two namespaces; the bringup refuses to start where another '
                        'graph already uses the names; default the root)')
    c.add_argument('--launcher', choices=('auto', 'ros2', 'exe', 'module'), default='auto',
                   help='how to start nodes: auto = ros2 run if ros2 is on the PATH, else the '
                        'installed executable, else python -m (default auto)')
    return p


def _on_signal(signum, frame):
    raise Interrupted(signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (0 ok, 1 a run failed, 2 config, 130 Ctrl-C)."""
    args = make_parser().parse_args(argv)
    try:
        configs, notes = build_configs(args)
        out = cli_config.check_out_dir(args.out)
    except ConfigError as e:
        print(cli_config.error_line('bringup', e), file=sys.stderr)
        return EXIT_CONFIG
    try:
        namespace = normalise_namespace(args.namespace)
    except ValueError as e:
        print(f'bringup: --namespace: {e}', file=sys.stderr)
        return EXIT_CONFIG
    for n in notes:
        print(f'[bringup] {n}')
    env = dict(os.environ)
    env.setdefault('PYTHONUNBUFFERED', '1')
    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    results: list[RunResult] = []
    observer = None
    code = EXIT_OK
    stamp = time.strftime('%Y%m%d-%H%M%S')
    pending: list[PreparedRun] = []   # the next run's processes, held (at most one)

    def prepare(cfg: Config) -> PreparedRun:
        """The run of ``cfg``: its processes started held (they import meanwhile)."""
        name = _unique_run_name(out, f'{stamp}_{cfg["plant"]}_{cfg["timing"]}_{cfg["path"]}')
        return prepare_run(cfg, out, name, record=not args.no_record, launcher=args.launcher,
                           env=env, namespace=namespace, hold=True)

    try:
        # (the first run's processes start after the look: started during it, their
        # imports would load the machine of the graph that may be running there)
        observer = Observer(namespace)
        busy = observer.graph_in_use(IN_USE_WAIT)
        if busy:
            print(f'bringup: {busy}', file=sys.stderr, flush=True)
            return EXIT_CONFIG
        progress = Progress()
        for i, cfg in enumerate(configs):
            if observer is None:
                observer = Observer(namespace)
            prep = pending.pop() if pending else prepare(cfg)
            name = prep.name

            def before_stop(i: int = i) -> None:
                # the run is over: the next one's processes start (held) while this one
                # stops and is scored
                if i + 1 < len(configs) and not pending:
                    pending.append(prepare(configs[i + 1]))
            print(f'[bringup] run {name}: {cfg["path"]} on the {cfg["plant"]} plant, '
                  f'{cfg["timing"]} at {cfg["rate"]:g} Hz'
                  + (f', bag {out / name}' if not args.no_record else ', not recorded'),
                  flush=True)
            try:
                res = run_one(cfg, observer, out, name, record=not args.no_record,
                              launcher=args.launcher, timeout=args.timeout,
                              start_timeout=args.start_timeout, stall=args.stall,
                              progress=progress, env=env,
                              max_restarts=max(0, args.max_restarts), namespace=namespace,
                              prepared=prep, before_stop=before_stop)
            except BringupError as e:
                res = RunResult(name, cfg['path'], None, False, str(e), 0, 0, 0.0)
            results.append(res)
            state = 'done' if res.ok else 'FAILED'
            print(f'[bringup] {res.path}: {state} ({res.reason.splitlines()[0]}) after '
                  f'{res.steps}/{res.total} steps, {res.wall:.1f} s', flush=True)
            if not res.ok:
                print(res.reason, file=sys.stderr)
                code = EXIT_FAILED
            if res.observer_failed:
                print(f'FAILED: {res.path}: {res.reason.splitlines()[0]}', file=sys.stderr,
                      flush=True)
                # its context may be unusable: the next run gets a new one
                try:
                    observer.close()
                except Exception:
                    pass
                observer = None
            for n in res.notes:
                print(f'[bringup] {res.path}: {n}')
    except Interrupted:
        print('\n[bringup] interrupted: graph stopped, bag finalised', file=sys.stderr)
        code = EXIT_INTERRUPTED
    except Exception as e:  # the observer outside a run (its start): no run to stop
        print(f'FAILED: bringup: {observer_error(e)}', file=sys.stderr, flush=True)
        code = EXIT_FAILED
    finally:
        for prep in pending:   # a next run that will not run (interrupted, an error)
            prep.discard()
            shutil.rmtree(prep.run_dir, ignore_errors=True)   # ours, never used
        if observer is not None:
            try:
                observer.close()
            except Exception:
                pass
        for s, h in old.items():
            signal.signal(s, h)
    if args.no_record and results:
        print('[bringup] --no-record: no bags, so no scores')
    scored = {r.path if sum(x.path == r.path for x in results) == 1 else r.name: r.score
              for r in results if r.score is not None}
    if scored:
        # start-up cost: only when a run is scored
        from continuum_control.core.scoring import degraded_lines, failure_lines, format_table

        print('\nscores (read back from the bags):')
        print(format_table(scored))
        for r in results:
            if r.bag is not None:
                print(f'  {r.path}: {r.bag}')
        failed = failure_lines(scored)
        degraded = degraded_lines(scored)
        sys.stdout.flush()
        for line in failed + degraded:
            print(line, file=sys.stderr, flush=True)
        if (failed or (degraded and args.strict)) and code == EXIT_OK:
            code = EXIT_FAILED
    return code


if __name__ == '__main__':
    sys.exit(main())
