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
Run supervision: one run from its start to its score.

Wait until the graph is up, follow the controller's run state with a progress line, start a node
that died again (or end the run with the reason), end the run (done, a failed probe, a fault, a
stall, the time limit), stop every node and score the bag.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import sys
import time
from typing import Any, Mapping

from continuum_control.bringup.config import ESTIMATOR_STATE
from continuum_control.bringup.graph import ENDPOINTS, START_ORDER
from continuum_control.bringup.observer import Observer
from continuum_control.bringup.processes import (
    BringupError,
    NodeProcess,
    prepare_run,
    PreparedRun,
    start_process,
    stop_all,
)
from continuum_control.core import params
from continuum_control.core.loop import total_steps, tracking_steps
from continuum_control.core.params import Config
from continuum_control.core.paths import path_for

#: the recorder's exit code when its bag cannot be written (nodes/recorder_node.py)
EXIT_WRITE_ERROR = 3
#: restarts of one node in one run before the run fails (``--max-restarts``)
DEFAULT_MAX_RESTARTS = 3
#: the shortest stall [s] the bringup acts on: the controller's run state
#: (``controller/phase``) comes at most once a second (``PHASE_PERIOD``) while it steps
MIN_STALL = 2.5
#: the plant's exit code when it cannot go on (nodes/plant_node.py: an unstable simulation)
EXIT_PLANT_FAILED = 4


#: wall time [s] a recorder may write nothing while the graph goes on (at least 4 flush
#: periods) before the bringup restarts it
RECORDER_SILENT = 15.0
#: steps the graph must make meanwhile (a stalled graph gives the recorder nothing to do)
RECORDER_SILENT_STEPS = 50


class RecorderWatch:
    """
    The watch for a recorder that writes nothing while the graph goes on.

    Such a recorder's newest bag file stops growing (every flush commits what came) while the
    controller's steps advance. Seen once in CI (1 of 7 clean-clone runs): a recorder restarted
    after a SIGKILL subscribed to every topic and then received nothing but its own run_config for
    27 s. Restarting it again is what a person watching would do; the bag says so in its notes.

    ``bag``: the run's bag directory; ``silent``: [s] (see :data:`RECORDER_SILENT`). :meth:`check`
    with the wall time [s] and the controller's step returns the reason to restart it, or None.
    """

    def __init__(self, bag: Path, silent: float = RECORDER_SILENT,
                 steps: int = RECORDER_SILENT_STEPS):
        self.bag = Path(bag)
        self.silent = float(silent)
        self.steps = int(steps)
        self.reset(None, -1)

    def reset(self, now: float | None, step: int) -> None:
        """Start watching again (a recorder (re)started at ``now`` [s], step ``step``)."""
        self.size: tuple | None = None
        self.since = now
        self.step0 = int(step)

    def _newest(self) -> tuple:
        try:
            files = sorted(self.bag.glob('*.mcap'), key=lambda f: f.stat().st_mtime_ns)
            return (files[-1].name, files[-1].stat().st_size) if files else ('', 0)
        except OSError:
            return ('', 0)

    def check(self, now: float, step: int) -> str | None:
        cur = self._newest()
        if self.since is None or cur != self.size:
            self.size, self.since, self.step0 = cur, now, int(step)
            return None
        if now - self.since >= self.silent and step - self.step0 >= self.steps:
            return (f'the recorder wrote nothing to {cur[0] or "its bag"} for '
                    f'{now - self.since:.0f} s while the graph made {step - self.step0} '
                    'steps')
        return None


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
    #: what the bag lost (``analysis.runs.lost_messages``): a run with any is failed
    lost: list[str] = field(default_factory=list)


def observer_error(e: BaseException) -> str:
    """Return the reason of a run the observer's exception ended."""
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


def auto_timeout(cfg: Config, steps: int) -> float:
    """
    Return the wall-clock limit of a run [s].

    Realtime: the simulated time plus 60 s; lockstep: at least 20 steps/s plus 60 s.
    """
    if cfg['timing'] == 'realtime':
        return steps / float(cfg['rate']) + 60.0
    return steps / 20.0 + 60.0


def run_one(cfg: Config, observer: Observer, out: Path, run_name: str, *, record: bool,
            launcher: str, timeout: float | None, start_timeout: float, stall: float,
            progress: Progress, env: Mapping[str, str],
            max_restarts: int = DEFAULT_MAX_RESTARTS, namespace: str = '',
            prepared: PreparedRun | None = None, before_stop=None,
            enable: bool = False, robot_sim: str | None = None) -> RunResult:
    """
    Start the graph for one configuration, wait for the end, stop it, score the bag.

    A node that dies mid-run is started again (at most ``max_restarts`` times per node):
    the plant resumes from its state file, the recorder continues the bag in its next
    file; each restart is printed, written into the node's log and noted in the result.
    A node that exits for a bad configuration (2), a recorder that cannot write its bag
    (3), or one past its restarts ends the run with the reason. ``namespace``: every
    node's (and the observer's); the run gets a new ``run_id``. ``prepared``: the run's
    processes, started (held) by :func:`prepare_run` with the same arguments (released
    here); ``before_stop()``: called once the run is over, before its nodes stop (the
    bringup prepares the next run there).
    """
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
    sim = None
    bag = out / run_name if record else None
    procs = prepared.procs
    restarts: dict[str, int] = {}
    notes: list[str] = []
    observer.reset(total, tracking_steps(cfg, path_for(cfg)), run_id, m=cfg.m, n=cfg.n_act)
    limit = timeout if timeout is not None else auto_timeout(cfg, total)
    ok, reason = False, ''
    watch = RecorderWatch(bag, max(RECORDER_SILENT, 4.0 * _flush_period(params_file))) \
        if record else None
    try:
        if robot_sim:   # before the graph: the plant waits for the robot's sensors
            sim = _start_robot_sim(cfg, robot_sim, prepared, launcher, env)
        prepared.release()
        # every node's endpoints, and our own run-state subscription matched (or we would
        # miss "done"), within --start-timeout
        _wait_graph(procs, observer, start_timeout)
        progress.show(f'[{path}] graph up ({time.monotonic() - t0:.1f} s), running', True)
        if cfg['require_enable']:
            service = observer.node.resolve_service_name('controller/enable')
            if enable:
                ok, text = observer.trigger('controller/enable', start_timeout)
                progress.show(f'[{path}] {service}: {text}', True)
                notes.append(f'enabled by the bringup (--enable): {text}' if ok else
                             f'--enable: {service} did not enable the robot: {text}')
            else:
                progress.show(f'[{path}] the controller holds until {service} is called '
                              '(std_srvs/srv/Trigger; or run with --enable)', True)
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
                if p.name == 'recorder' and watch is not None:
                    watch.reset(None, observer.step)
                continue
            deaf = watch.check(now, observer.step) if watch is not None else None
            rec = procs.get('recorder')
            if deaf and rec is not None and rec.alive:
                note = f'{deaf}: stopped, to be restarted'
                notes.append(note)
                progress.show(f'[{path}] {note}', True)
                rec.stop()
                watch.reset(None, observer.step)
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
        if sim is not None:   # the robot last: the graph no longer commands it
            sim.stop(grace=5.0)
        for f in (state_file, state_file.with_name(ESTIMATOR_STATE)):
            try:
                f.unlink()
            except OSError:
                pass
    res = RunResult(run_name, path, bag, ok, reason, observer.step + 1, observer.total,
                    time.monotonic() - t0, observer_failed=observer_failed)
    res.notes.extend(notes)
    if record:
        _keep_result(res)
        _score(res)
        if res.ok and res.lost:   # a gap in the recording is a defect, not a note
            res.ok = False
            res.reason = (f'{res.reason.splitlines()[0] if res.reason else "ended"}, but the '
                          'bag lost messages: ' + '; '.join(res.lost))
            res.notes[:] = notes
            _keep_result(res)
            _score(res)
    return res


def _keep_result(res: RunResult) -> None:
    """
    Record the bringup's word on the run into its closed bag (``bag.supervisor``).

    A run it ended failed is failed for whoever reads the bag later.
    """
    if res.bag is None or not (res.bag / 'metadata.yaml').exists():
        return
    # start-up cost: the bag package only when a run was recorded
    from continuum_control.bag.supervisor import record_result

    try:
        record_result(res.bag, res.ok, res.reason.splitlines()[0] if res.reason else '',
                      res.steps, res.total)
    except Exception as e:  # noqa: BLE001 - the bag stays as the recorder closed it
        res.notes.append(f'could not add the bringup result to the bag: {e}')


def _start_robot_sim(cfg: Config, plant: str, prepared: PreparedRun, launcher: str,
                     env: Mapping[str, str]) -> NodeProcess:
    """
    Start ``--robot-sim``: the simulated lab robot (``nodes/robot_sim_node.py``).

    It runs for a run of ``plant = hardware``, in the root namespace (the driver's place), with the
    plant's parameters and ``sim_plant`` in ``robot_sim.yaml`` of the run directory; its log is
    ``logs/robot_sim.log``.
    """
    import yaml  # start-up cost: only with --robot-sim

    if cfg['plant'] != 'hardware':
        raise BringupError(f"--robot-sim drives plant = hardware; this run's plant is "
                           f'{cfg["plant"]} (give --plant hardware or a hardware --config)')
    values = {p.name: (list(cfg[p.name]) if isinstance(cfg[p.name], tuple) else cfg[p.name])
              for p in params.node_params(params.PLANT)}
    values['sim_plant'] = plant
    path = prepared.run_dir / 'robot_sim.yaml'
    path.write_text(yaml.safe_dump({'/**/robot_sim': {'ros__parameters': values}},
                                   sort_keys=False), encoding='utf-8')
    return start_process('robot_sim', path, prepared.log_dir, launcher, env, namespace='')


def _flush_period(params_file: Path) -> float:
    """Return the recorder's ``flush_period`` [s] in the run's parameters file (0.5 if unset)."""
    import yaml  # start-up cost: read once per run

    try:
        doc = yaml.safe_load(Path(params_file).read_text(encoding='utf-8')) or {}
        for key, sec in doc.items():
            if str(key).rstrip('/').endswith('recorder') and isinstance(sec, dict):
                return float((sec.get('ros__parameters') or {}).get('flush_period', 0.5))
    except (OSError, yaml.YAMLError, AttributeError, TypeError, ValueError):
        pass
    return 0.5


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
    """
    Wait until every node of ``procs`` (started together) is in the graph.

    Each must show every endpoint of :data:`ENDPOINTS` in the graph, and the observer's
    ``controller/phase`` subscription must be matched. Raises :class:`BringupError` naming the node
    when one exits meanwhile, or, after ``timeout`` [s], naming each node (and what of it) that is
    not there yet.
    """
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
    res.lost = runs.lost_messages(run)
