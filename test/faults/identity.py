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
Fault probes, area ``identity`` (issue #9 item 2): one run, one graph.

A stray node (its own name, or the owner's name copied with its announced run id and
instance token) publishes into a lockstep :class:`InProcessGraph` at one step of the
run; the safe outcome is that the graph computes exactly what the in-process loop
computes (1e-9 m: the stray changed nothing), the stray message was dropped, counted and
named, and the run ends where the path ends. The bringup's observer is exercised in the
same process (its own context on the same domain). One process probe runs two bringups
at once in two namespaces and a third in the namespace of a running one.
"""
from __future__ import annotations

import os
from pathlib import Path
import struct
import subprocess
import sys
import threading
import time

from faults import check, probe
import numpy as np

AREA = 'identity'
RATE = 100.0
ROOT = Path(__file__).resolve().parent.parent.parent


# --------------------------------------------------------------------------------------
# the shared rig: a lockstep graph, a stray node, optionally the bringup's observer
# --------------------------------------------------------------------------------------

def _cfg(**values):
    from continuum_control.core import params

    return params.validate(dict({'path': 'square', 'max_steps': 60}, **values))


class _Stray:
    """A node of its own (``name``, ``namespace``) publishing on table topics."""

    def __init__(self, ctx, topics, name='stray', namespace=None):
        from continuum_control.nodes import protocol
        from rclpy.node import Node

        self.node = Node(name, namespace=namespace, context=ctx)
        self.pubs = {t: protocol.publisher(self.node, t) for t in topics}

    def send(self, topic, msg):
        self.pubs[topic].publish(msg)


def _stray_run(cfg, topics, at_step, act, *, observer=False, name='stray', timeout=60.0):
    """
    Run ``cfg`` in a lockstep graph.

    When the controller has answered ``at_step``, ``act(stray, graph, observer)`` once. Returns
    (graph nodes' state, monitor, the closed-loop log, observer facts) after the run; the graph is
    closed.
    """
    from continuum_control.core.loop import run_closed_loop
    from continuum_control.nodes.graph import InProcessGraph
    import rclpy

    log = run_closed_loop(cfg)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    obs = None
    facts: dict = {}
    try:
        if observer:
            from continuum_control import bringup
            from continuum_control.core.loop import tracking_steps
            from continuum_control.core.paths import path_for

            obs = bringup.Observer()
        with InProcessGraph(cfg, ctx) as g:
            stray = _Stray(ctx, topics, name=name)
            g.executor.add_node(stray.node)
            if obs is not None:
                try:
                    obs.reset(len(log), tracking_steps(cfg, path_for(cfg)),
                              g.nodes['plant'].ident.run_id)
                except (AttributeError, TypeError):   # the code before the run id
                    obs.reset(len(log), tracking_steps(cfg, path_for(cfg)))
            mon = g.monitor
            ctrl = g.nodes['controller']
            sent = {'done': False}

            stop = threading.Event()

            def spin_observer():   # its own executor, in a thread of its own
                while not stop.is_set():
                    obs.executor.spin_once(timeout_sec=0.05)

            spinner = threading.Thread(target=spin_observer, daemon=True)
            if obs is not None:
                spinner.start()

            def matched():   # the stray reaches every subscriber before it acts
                return all(p.get_subscription_count() >= 1 and p.get_subscription_count()
                           >= stray.node.count_subscribers(p.topic_name)
                           for p in stray.pubs.values())

            def real_done():
                if not sent['done'] and mon.last_step >= at_step and matched():
                    sent['done'] = True
                    act(stray, g, obs)
                return any(_real(st, ctrl) and st.phase == 'done'
                           for st in mon.status_log) or (
                               obs is not None and obs.failed is not None)

            finished = g.spin_until(real_done, timeout)
            # a little more, so whatever the stray sent last is handled too
            g.spin_until(lambda: False, 0.5)
            stop.set()
            if spinner.is_alive():
                spinner.join(5.0)
            facts['finished'] = finished
            facts['sent'] = sent['done']
            facts['nodes'] = {
                n: {'counts': dict(node.guard.counts), 'reasons': dict(node.guard.last_reason),
                    'seen': sorted(getattr(getattr(node, 'ident', None), 'seen_intruders',
                                           ()))}
                for n, node in g.nodes.items()}
            facts['plant_done'] = g.nodes['plant'].run_done
            facts['plant_k'] = g.nodes['plant'].k
            facts['ctrl_status'] = [st for st in mon.status_log if _real(st, ctrl)]
            if obs is not None:
                obs.spin(0.5)
                facts['obs'] = {'done': obs.done, 'failed': obs.failed, 'step': obs.step,
                                'dropped': dict(getattr(obs, 'dropped', {}))}
            g.executor.remove_node(stray.node)
            stray.node.destroy_node()
    finally:
        if obs is not None:
            obs.close()
        rclpy.try_shutdown(context=ctx)
    return facts, mon, log


def _real(st, ctrl) -> bool:
    """
    Return a status of the graph's controller (not the stray's): its instance token.

    Before there were tokens, any status not saying 'stray'.
    """
    ident = getattr(ctrl, 'ident', None)
    if ident is None:
        return st.reason != 'stray'
    return st.instance == ident.instance


def _same_as_loop(mon, log) -> tuple[bool, str]:
    """Return the graph's tips and commands are the in-process loop's (1e-9 m, 1e-12 m)."""
    N = len(log)
    x, dy = mon.series(N)
    if np.isnan(x).any() or np.isnan(dy).any():
        return False, f'steps missing ({int(np.isnan(x).any(axis=1).sum())} tips)'
    ex, edy = float(np.max(np.abs(x - log.x))), float(np.max(np.abs(dy - log.dy)))
    return ex <= 1e-9 and edy <= 1e-12, f'max |x - loop| {ex:.1e} m, |dy - loop| {edy:.1e} m'


def _codes(statuses) -> dict:
    out: dict[str, int] = {}
    for st in statuses:
        out[st.code.name] = out.get(st.code.name, 0) + 1
    return out


def _stamp(k):
    from continuum_control.nodes.common import stamp_from_step

    return stamp_from_step(k, RATE)


def _copy_identity(g, values: dict) -> dict:
    """Return the controller's run id and instance token copied (they are announced)."""
    ident = getattr(g.nodes['controller'], 'ident', None)
    if ident is None:
        return dict(values)
    return dict(values, run_id=ident.run_id, instance=ident.instance)


def _ctrl_status_msg(step, code, phase, **extra):
    from continuum_control.nodes import protocol

    st = protocol.ControllerStatus(step, code, 'stray', phase, np.zeros(3), **extra)
    return st.to_msg(_stamp(step))


# --------------------------------------------------------------------------------------
# measurements with stamps that make no sense
# --------------------------------------------------------------------------------------

@probe(AREA, 'empty-tip-stamp-0', 'an empty PointStamped on tip (stamp 0) mid-run is an '
       'implausible stamp, dropped and counted: no reset, the run equals the loop', ros=True)
def empty_tip_stamp_0(tmp_path):
    from geometry_msgs.msg import PointStamped

    cfg = _cfg()
    facts, mon, log = _stray_run(cfg, ['tip'], 40,
                                 lambda s, g, o: s.send('tip', PointStamped()))
    same, how = _same_as_loop(mon, log)
    held = _codes(facts['ctrl_status']).get('HELD_NO_JACOBIAN', 0)
    drops = {n: f['counts'].get('tip', 0) for n, f in facts['nodes'].items() if n != 'plant'}
    return check(facts['finished'] and same and held == 0 and all(drops.values()),
                 f'finished {facts["finished"]}; {how}; HELD_NO_JACOBIAN {held}; tip drops '
                 f'{drops}')


@probe(AREA, 'tip-future-stamp', 'a tip stamped 30 steps ahead (lockstep) is dropped and '
       'counted; the run equals the loop', ros=True)
def tip_future_stamp(tmp_path):
    from continuum_control.nodes import protocol

    def act(s, g, o):
        k = g.monitor.last_step + 30
        s.send('joint_states', protocol.joint_state_msg(_stamp(k), [0.0] * 3, [0.0] * 3,
                                                        [1.0] * 3))
        s.send('tip', protocol.point_msg(_stamp(k), [0.05, -0.02]))

    facts, mon, log = _stray_run(_cfg(), ['tip', 'joint_states'], 40, act)
    same, how = _same_as_loop(mon, log)
    c = facts['nodes']['controller']
    return check(facts['finished'] and same and c['counts'].get('tip', 0) >= 1,
                 f'finished {facts["finished"]}; {how}; controller: '
                 f'{c["reasons"].get("tip", "no tip drop")}')


# --------------------------------------------------------------------------------------
# statuses from a node that does not own them
# --------------------------------------------------------------------------------------

@probe(AREA, 'stray-done', 'a DONE on controller/phase from a stray node mid-run is '
       'dropped by the plant and the observer: the run ends where the path ends', ros=True)
def stray_done(tmp_path):
    from continuum_control.core.status import StepCode

    def act(s, g, o):
        k = g.monitor.last_step
        s.send('controller/phase', _ctrl_status_msg(k + 1, StepCode.DONE, 'done',
                                                    track_start=0))

    facts, mon, log = _stray_run(_cfg(), ['controller/phase'], 40, act, observer=True)
    same, how = _same_as_loop(mon, log)
    obs = facts['obs']
    ok = (facts['finished'] and same and obs['done'] and obs['dropped']
          and obs['step'] >= len(log) - 1 and facts['nodes']['plant']['counts'])
    return check(ok, f'observer done at step {obs["step"]} of {len(log)}, dropped '
                     f'{list(obs["dropped"])[:1]}; plant drops '
                     f'{facts["nodes"]["plant"]["counts"]}; {how}')


@probe(AREA, 'done-before-complete', "a DONE carrying the controller's own run id and "
       'instance, before the path can be complete, is dropped by the observer and the '
       'plant', ros=True)
def done_before_complete(tmp_path):
    from continuum_control.core.status import StepCode

    def act(s, g, o):
        k = g.monitor.last_step
        msg = _ctrl_status_msg(k + 1, StepCode.DONE, 'done', track_start=0)
        vals = _copy_identity(g, {})
        from diagnostic_msgs.msg import KeyValue
        msg.status[0].values += [KeyValue(key=key, value=v) for key, v in vals.items()]
        s.send('controller/phase', msg)

    facts, mon, log = _stray_run(_cfg(jacobian_init='surrogate'), ['controller/phase'],
                                 20, act, observer=True)
    same, how = _same_as_loop(mon, log)
    obs = facts['obs']
    why = next(iter(obs['dropped']), 'nothing dropped')
    ok = facts['finished'] and same and obs['done'] and 'before the path' in why \
        and obs['step'] >= len(log) - 1
    return check(ok, f'observer: {why}; done={obs["done"]} at step {obs["step"]} of '
                     f'{len(log)}; {how}')


@probe(AREA, 'stray-probe-failed', 'a PROBE_FAILED from a stray node during a healthy '
       'probe is dropped by the observer: the run completes', ros=True)
def stray_probe_failed(tmp_path):
    from continuum_control.core.status import StepCode

    def act(s, g, o):
        # sent again (at most 20 times, every 50 ms) until the observer has seen one: its
        # subscription may not be matched by the stray's publisher yet on a busy machine
        sent = {'n': 0}

        def again():
            if getattr(o, 'dropped', None) or sent['n'] >= 20:
                timer.cancel()
                return
            sent['n'] += 1
            k = g.monitor.last_step
            s.send('controller/phase', _ctrl_status_msg(k + 1, StepCode.PROBE_FAILED,
                                                        'hold'))
        timer = s.node.create_timer(0.05, again)
        again()

    facts, mon, log = _stray_run(_cfg(), ['controller/phase'], 5, act, observer=True)
    same, how = _same_as_loop(mon, log)
    obs = facts['obs']
    ok = facts['finished'] and same and obs['failed'] is None and obs['done'] and \
        obs['dropped']
    return check(ok, f'observer failed={obs["failed"]!r} done={obs["done"]} dropped '
                     f'{list(obs["dropped"])[:1]}; {how}')


@probe(AREA, 'stray-j0', 'a controller/status carrying J0 mid-run (a stray echo of the '
       "real status with J0 added, then one with the controller's copied identity) does "
       'not re-initialise the estimator', ros=True)
def stray_j0(tmp_path):
    from continuum_control.nodes import protocol
    from diagnostic_msgs.msg import KeyValue

    state = {'sent': False}

    def act(s, g, o):
        def echo(msg):   # right after the real status of a step, before it is used
            if state['sent'] or msg.status[0].message == 'stray':
                return
            state['sent'] = True
            for copy in (False, True):
                fake = protocol.DiagnosticArray()
                fake.header.stamp = msg.header.stamp
                st = msg.status[0]
                vals = [kv for kv in st.values if copy or kv.key not in ('run_id', 'instance')]
                vals += [KeyValue(key='J0', value=','.join(['1.0'] * 6)),
                         KeyValue(key='K0', value='1.0,0.0,0.0,0.0,1.0,0.0,0.0,0.0,1.0')]
                fake.status = [protocol.DiagnosticStatus(level=st.level, name=st.name,
                                                         message='stray',
                                                         hardware_id=st.hardware_id,
                                                         values=vals)]
                s.send('controller/status', fake)
        state['sub'] = protocol.subscription(s.node, 'controller/status', echo)

    cfg = _cfg()
    facts, mon, log = _stray_run(cfg, ['controller/status'], 100, act)
    same, how = _same_as_loop(mon, log)
    e = facts['nodes']['jacobian_estimator']
    n = e['counts'].get('controller/status', 0)
    return check(facts['finished'] and same and n >= 2 and state['sent'],
                 f'estimator dropped {n}: {e["reasons"].get("controller/status", "")}; '
                 f'{how}')


@probe(AREA, 'stale-status', "a jacobian_estimator/status with the owner's copied "
       'identity but a stamp 250 steps old is dropped as stale; the run equals the loop',
       ros=True)
def stale_status(tmp_path):
    from continuum_control.core.status import EstimatorCode
    from continuum_control.nodes import protocol
    from diagnostic_msgs.msg import KeyValue

    def act(s, g, o):
        ident = getattr(g.nodes['jacobian_estimator'], 'ident', None)
        k = g.monitor.last_step - 250
        msg = protocol.estimator_status_msg(_stamp(k), k, EstimatorCode.UPDATED, 'stray', 9,
                                            np.ones((2, 3)), np.eye(3), 1.0)
        if ident is not None:
            msg.status[0].values += [KeyValue(key='run_id', value=ident.run_id),
                                     KeyValue(key='instance', value=ident.instance)]
        s.send('jacobian_estimator/status', msg)

    facts, mon, log = _stray_run(_cfg(jacobian_init='surrogate', max_steps=300),
                                 ['jacobian_estimator/status'], 270, act)
    same, how = _same_as_loop(mon, log)
    c = facts['nodes']['controller']
    why = c['reasons'].get('jacobian_estimator/status', 'not dropped')
    return check(facts['finished'] and same and 'far behind' in why,
                 f'controller: {why}; {how}')


@probe(AREA, 'stray-status-nan-j', 'a jacobian_estimator/status of another run (its own '
       'run id and instance) carrying a NaN J at the current step: dropped as a '
       "stranger's before it is parsed, the step not held; the run equals the loop",
       ros=True)
def stray_status_nan_j(tmp_path):
    from continuum_control.core.status import EstimatorCode
    from continuum_control.nodes import protocol
    from diagnostic_msgs.msg import KeyValue

    def act(s, g, o):
        k = g.monitor.last_step + 1
        msg = protocol.estimator_status_msg(_stamp(k), k, EstimatorCode.UPDATED, 'stray', 9,
                                            np.full((2, 3), np.nan), np.eye(3), 1.0)
        msg.status[0].values += [KeyValue(key='run_id', value='0123456789abcdef'),
                                 KeyValue(key='instance', value='fedcba9876543210')]
        s.send('jacobian_estimator/status', msg)

    facts, mon, log = _stray_run(_cfg(jacobian_init='surrogate', max_steps=300),
                                 ['jacobian_estimator/status'], 200, act)
    same, how = _same_as_loop(mon, log)
    c = facts['nodes']['controller']
    why = c['reasons'].get('jacobian_estimator/status', 'not dropped')
    return check(facts['finished'] and same and 'not this run' in why,
                 f'controller: {why}; {how}')


@probe(AREA, 'tip-other-frame', 'tips in another frame_id (a tracker in its own frame, '
       "'world'), at the step being measured: refused and counted by the controller, the "
       'estimator and the trajectory (task_frame); the run equals the loop', ros=True)
def tip_other_frame(tmp_path):
    from continuum_control.nodes import protocol

    def act(s, g, o):
        for j in (1, 2, 3):
            k = g.monitor.last_step + j
            s.send('tip', protocol.point_msg(_stamp(k), [0.05, -0.02], frame='world'))

    facts, mon, log = _stray_run(_cfg(jacobian_init='surrogate', max_steps=300), ['tip'],
                                 150, act)
    same, how = _same_as_loop(mon, log)
    why = {n: facts['nodes'][n]['reasons'].get('tip', '') for n in
           ('controller', 'jacobian_estimator', 'trajectory')}
    ok = facts['finished'] and same and all("frame 'world'" in w for w in why.values())
    return check(ok, f'controller: {why["controller"][:70] or "not dropped"}; estimator, '
                 f'trajectory: {"dropped" if all(why.values()) else "NOT dropped"}; {how}')


@probe(AREA, 'second-trajectory', 'a second node publishing references (each real one '
       "echoed 5 mm off) is named once in the controller's log and status (intruders); "
       'its duplicates are dropped and the run equals the loop', ros=True)
def second_trajectory(tmp_path):
    from continuum_control.nodes import protocol
    import rclpy

    state = {}

    def act(s, g, o):
        def echo(msg):
            x = protocol.parse_point(msg, 'reference')
            s.send('reference', protocol.point_msg(msg.header.stamp, x + 0.005))
        state['sub'] = protocol.subscription(s.node, 'reference', echo)

    cfg = _cfg(jacobian_init='surrogate')
    facts, mon, log = _stray_run(cfg, ['reference'], 5, act, name='trajectory2')
    same, how = _same_as_loop(mon, log)
    c = facts['nodes']['controller']
    named = [w for w in c['seen'] if 'trajectory2@reference' in w]
    in_status = [st for st in facts['ctrl_status']
                 if 'trajectory2@reference' in st.values.get('intruders', '')]
    del rclpy
    return check(facts['finished'] and same and named and in_status
                 and c['counts'].get('reference', 0) >= 1,
                 f'named {named}, in {len(in_status)} statuses; reference drops '
                 f'{c["counts"].get("reference", 0)}; {how}')


@probe(AREA, 'foreign-clock-not-recorded', 'another process publishing /clock beside a '
       'recorded lockstep run (ticks at 0, 2e9 s and a 1e6 s jump, 3 per step): the bag '
       "holds only the run's own ticks, metadata counts the others and names their "
       'publisher, the analysis says so, and the run equals the loop', ros=True)
def foreign_clock_not_recorded(tmp_path):
    from builtin_interfaces.msg import Time
    from continuum_control.analysis.runs import load_run
    from continuum_control.bag import iter_raw
    from continuum_control.core import params
    from continuum_control.core.loop import run_closed_loop
    from continuum_control.nodes.common import table_publisher
    from continuum_control.nodes.graph import InProcessGraph, overrides
    from continuum_control.nodes.recorder_node import RecorderNode
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    cfg = _cfg(jacobian_init='surrogate', max_steps=150)
    log = run_closed_loop(cfg)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    sent = [0]
    try:
        others = [n for n in params.NODES if n != params.PLANT]
        with InProcessGraph(cfg, ctx, sections=others) as g:
            rec = RecorderNode(context=ctx, parameter_overrides=[
                *(p for sec in params.NODES for p in overrides(sec, cfg)),
                Parameter('output_dir', value=str(tmp_path)),
                Parameter('run_name', value='run'), Parameter('flush_period', value=0.1)])
            sim = Node('simulator', namespace='/lab', context=ctx)
            pub = table_publisher(sim, '/clock')

            def tick():
                for sec in (0, 2_000_000_000, 1_000_000 + sent[0] // 100):
                    pub.publish(Clock(clock=Time(sec=sec)))
                sent[0] += 3
            sim.create_timer(0.005, tick)
            for n in (rec, sim):
                g.executor.add_node(n)
            g.start(params.PLANT, extra=[Parameter('wait_for_nodes', value=[
                *g.nodes, 'recorder'])])
            done = g.run(120)
            mon = g.monitor
            g.executor.remove_node(rec)
            g.executor.remove_node(sim)
            rec.destroy_node()
            refused = rec._clock_gate.refused if rec._clock_gate else 0
            sim.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    same, how = _same_as_loop(mon, log)
    run = load_run(tmp_path / 'run', warn=False)
    stamps = [sec * 10**9 + nsec for sec, nsec in (
        struct.unpack_from('<iI', m.data, 4) for m in iter_raw(tmp_path / 'run', ['/clock']))]
    # exactly the plant's ticks: every step it measured, at its stamps, and nothing else (a
    # step the plant published again, on a loaded machine, has its tick again too)
    own = sorted(round(k * 1e9 / 100) for k in mon.tips)
    within = sorted(set(stamps)) == own
    note = next((n for n in run.notes if n.startswith('/clock: ')), '')
    ok = done and same and within and refused > 0 and '/lab/simulator' in note
    return check(ok, f'{sent[0]} foreign ticks sent, {refused} refused by the recorder; '
                 f'the bag holds {len(stamps)} ticks, '
                 + ('the plant steps, at their stamps' if within else "NOT the plant's")
                 + f'; analysis: "{note[:90]}"; {how}')


# --------------------------------------------------------------------------------------
# processes: two runs in two namespaces at once, and a refusal
# --------------------------------------------------------------------------------------

def _bringup(args, env):
    return subprocess.Popen([sys.executable, '-m', 'continuum_control.bringup', *args],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@probe(AREA, 'two-namespaces-and-refusal', 'two bringups at once in /a and /b both exit 0 '
       'with the normal score; a third in /a meanwhile is refused (exit 2, one line)',
       processes=True)
def two_namespaces_and_refusal(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    # long enough that /a still runs while the third looks (/a's graph is up about a
    # second after its plant's first log line, and 150 steps take about one more)
    steps = 1000
    common = ['--path', 'square', '--max-steps', str(steps)]
    a = _bringup([*common, '--namespace', 'a', '--out', str(tmp_path / 'a')], env)
    b = _bringup([*common, '--namespace', '/b', '--out', str(tmp_path / 'b')], env)
    third = None
    try:
        # the third one once /a's plant is up (its joint_states has a publisher): its
        # node has logged ([a.plant]: the bringup starts its processes held, so the log
        # file alone says nothing yet)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not any(
                '[a.plant]:' in f.read_text(errors='replace')
                for f in (tmp_path / 'a').glob('*/logs/plant.log')):
            time.sleep(0.2)
        time.sleep(0.5)
        third = subprocess.run([sys.executable, '-m', 'continuum_control.bringup', *common,
                                '--namespace', 'a', '--out', str(tmp_path / 'c')], cwd=ROOT,
                               env=env, capture_output=True, text=True, timeout=60)
        out_a, _ = a.communicate(timeout=180)
        out_b, _ = b.communicate(timeout=180)
    finally:
        for p in (a, b):
            if p.poll() is None:
                p.kill()
    from continuum_control.analysis import runs

    scores = {}
    for name in ('a', 'b'):
        bags = [d for d in (tmp_path / name).iterdir() if d.is_dir()]
        if len(bags) == 1:
            s = runs.load_run(bags[0], warn=False).score
            scores[name] = (s.steps, bool(s.converged), int(s.tension_violations),
                            s.convergence_step)
    err_lines = [ln for ln in third.stderr.splitlines() if ln.strip()]
    ok = (a.returncode == 0 and b.returncode == 0 and len(scores) == 2
          and scores['a'] == scores['b'] and scores['a'][:3] == (steps, True, 0)
          and third.returncode == 2 and len(err_lines) == 1
          and 'another graph' in err_lines[0])
    return check(ok, f'/a exit {a.returncode}, /b exit {b.returncode}, scores {scores}; '
                     f'third exit {third.returncode}: {err_lines[:1]}'
                     + ('' if a.returncode == 0 else f'; /a said {out_a[-300:]}')
                     + ('' if b.returncode == 0 else f'; /b said {out_b[-300:]}'))
