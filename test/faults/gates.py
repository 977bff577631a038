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
Fault probes of the plausibility gates (issue #9 item 1).

Most probes share one lockstep run of the four nodes in one process
(:class:`InProcessGraph`, surrogate plant, probe, measured K) into which a stray node
publishes one implausible message per case, each at its own tracking step (a J of 1e300,
a J0 of 1e300 mid-run, a tip of 1e300, a tip jump of 1 m, a reference of 1e300, tensions
of -5 N, a command of 1e300, a command one ulp above the plant's step limit, a K with a
negative diagonal, a rank-deficient J). Each probe reads its own case from that run: the
run completed, no step was left unsolved by OSQP, the deviation stayed small, the plant
stayed inside its travel, and the rejection is counted under its gate in the status.
A further probe reads the plant's last ``plant/config`` report of that run: the refused
commands are counted in it, and ``analyze`` names them from a bag recording that report.
The rest are fast core probes (the QP's data gate and reset, the estimator's own update).
"""
from __future__ import annotations

import functools
import time

from faults import check, probe
import numpy as np

AREA = 'gates'
#: the shared run: tracking steps at which each case is injected (after track_start)
CASES = {'est-J': 100, 'ctrl-J0': 115, 'tip': 130, 'tip-jump': 145, 'reference': 160,
         'tension': 175, 'command': 190, 'command-ulp': 205, 'K-negative': 220,
         'J-rank': 235}
#: the deviation is scored from this tracking step on (the tip starts 80 mm off the path)
STEADY = 90
#: repeats of the estimator-status cases (one of them meets the controller first)
REPEAT = 3
STEPS = 300
#: the deviation [mm] a gated run must stay under (steady state), and its mean
DEV_MAX_MM, DEV_MEAN_MM = 2.0, 0.3


def _counts(values: dict) -> dict:
    """``{gate: count}`` of a status's ``rejected`` text (``gate=count,...``)."""
    out = {}
    for part in values.get('rejected', '').split(','):
        gate, _, n = part.partition('=')
        if gate:
            out[gate] = int(n)
    return out


@functools.lru_cache(maxsize=1)
def _shared_run():
    """Return the shared run: what each probe reads (a dict; 'error' when it could not run)."""
    from continuum_control.core import params
    from continuum_control.core.paths import path_for
    from continuum_control.core.status import StepCode
    from continuum_control.nodes import protocol
    from continuum_control.nodes.common import qos_for_topic, stamp_from_step, step_from_stamp
    from continuum_control.nodes.graph import InProcessGraph
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import String

    cfg = params.validate({'path': 'circle', 'max_steps': STEPS, 'estimate_stiffness': True,
                           'measurement_timeout': 2.0})
    lim = cfg.arr('actuator_step_max') if 'actuator_step_max' in cfg else cfg.arr('dy_max')

    class Stray(Node):
        """Publishes one implausible message per case into the graph."""

        def __init__(self, context):
            super().__init__('stray', context=context)
            self.pubs = {t: protocol.publisher(self, t) for t in (
                'tip', 'reference', 'joint_states', 'command', 'controller/status',
                'jacobian_estimator/status')}
            self.track_start = None
            self.J = self.K = None
            self.x = np.zeros(2)
            self.y = cfg.y0.copy()
            self.sent: dict[str, int] = {}
            self.est_values: dict = {}
            self.est_ident: dict = {}
            self.snap = lambda: {}          # the nodes' rejection counts (set below)
            self.snaps: dict[str, dict] = {}   # case -> counts when it was first sent
            self.plant_report = ''          # the plant's last plant/config report
            self.report_sub = self.create_subscription(
                String, 'plant/config', lambda m: setattr(self, 'plant_report', m.data),
                qos_for_topic('plant/config'))
            self.subs = [protocol.subscription(self, 'tip', self._on_tip),
                         protocol.subscription(self, 'joint_states', self._on_js),
                         protocol.subscription(self, 'controller/status', self._on_ctrl),
                         protocol.subscription(self, 'jacobian_estimator/status',
                                               self._on_est)]

        def _step(self, msg):
            return step_from_stamp(msg.header.stamp, cfg['rate'])

        def _at(self, k, case, ahead=0):
            """Whether the message for step k + ahead is the case's (once per case)."""
            if self.track_start is None:
                return False
            t = k + ahead - self.track_start
            first = CASES[case]
            reps = REPEAT if case in ('est-J', 'K-negative', 'J-rank') else 1
            if first <= t < first + reps and self.sent.get(case, -1) < t:
                self.sent[case] = t
                self.snaps.setdefault(case, self.snap())
                return True
            return False

        def _on_js(self, msg):
            if msg.effort and msg.effort[1] >= 0:
                self.y = np.asarray(msg.position, float)

        def _on_tip(self, msg):
            try:
                x = protocol.parse_point(msg, 'tip')
            except Exception:
                return
            with np.errstate(over='ignore'):
                near = np.linalg.norm(x - self.x) < 0.1
            if near:   # not one of the stray's own tips
                self.x = x
            k = self._step(msg)
            ahead = stamp_from_step(k + 1, cfg['rate'])
            now = stamp_from_step(k, cfg['rate'])
            if self._at(k, 'tip', 1):
                self.pubs['tip'].publish(protocol.point_msg(ahead, [1e300, 0.0]))
            if self._at(k, 'tip-jump', 1):
                self.pubs['tip'].publish(protocol.point_msg(ahead, self.x + [0.0, 1.0]))
            if self._at(k, 'reference', 1):
                self.pubs['reference'].publish(protocol.point_msg(ahead, [1e300, 0.0]))
            if self._at(k, 'tension', 1):
                self.pubs['joint_states'].publish(protocol.joint_state_msg(
                    ahead, self.y, [0.0] * 3, [1.65, -5.0, 1.65]))
            if self._at(k, 'command'):
                self.pubs['command'].publish(protocol.command_msg(now, [1e300, 0.0, 0.0]))
            if self._at(k, 'command-ulp'):
                dy = np.zeros(3)
                dy[1] = np.nextafter(lim[1], np.inf)
                self.pubs['command'].publish(protocol.command_msg(now, dy))
            if self.J is None:
                return
            bad = {'est-J': (self.J * 1e300, self.K),
                   'K-negative': (self.J, self.K * np.array([1.0, -1.0, 1.0])[:, None]),
                   'J-rank': (np.vstack([self.J[0], 2.0 * self.J[0]]), self.K)}
            for case, (J, K) in bad.items():
                if self._at(k, case, 1):
                    self.pubs['jacobian_estimator/status'].publish(
                        protocol.estimator_status_msg(ahead, k + 1, 0, 'stray', 1, J, K, 0.0,
                                                      **self.est_ident))

        def _on_ctrl(self, msg):
            try:
                st = protocol.parse_controller_status(msg)
            except Exception:
                return
            if st.track_start is not None:
                self.track_start = st.track_start
            if st.reason == 'stray' or self.J is None:
                return
            if self._at(st.step, 'ctrl-J0'):   # right after the controller's own status
                self.pubs['controller/status'].publish(protocol.ControllerStatus(
                    st.step, StepCode.SOLVED, 'stray', 'track', np.zeros(3), J=self.J,
                    K=self.K, J0=self.J * 1e300, K0=self.K,
                    track_start=self.track_start, run_id=st.run_id,
                    instance=st.instance).to_msg(msg.header.stamp))

        def _on_est(self, msg):
            vals = protocol.status_values(msg)
            if vals.get('reason') == 'stray':
                return
            self.est_values = vals
            # the owner's identity copied (it is announced): the gates are what stops it
            self.est_ident = {k: vals.get(k, '') for k in ('run_id', 'instance')}
            try:
                st = protocol.parse_estimator_status(msg)
            except Exception:
                return
            if st.J is not None and st.code == 0:
                self.J, self.K = st.J, st.K

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    t0 = time.monotonic()
    try:
        with InProcessGraph(cfg, ctx) as g:
            stray = Stray(ctx)

            def counts(node):
                rej = getattr(getattr(node, 'guard', None), 'rejections', None)
                out = dict(getattr(rej, 'counts', {}))
                out['identity'] = int(getattr(getattr(node, 'ident', None), 'drops', 0))
                return out

            stray.snap = lambda: {w: counts(g.nodes[s]) for w, s in (
                ('ctrl', params.CONTROLLER), ('est', params.ESTIMATOR), ('plant', params.PLANT))}
            g.executor.add_node(stray)
            # the stray's endpoints matched before the plant starts stepping
            g.spin_until(lambda: all(p.get_subscription_count() >= 1
                                     for p in stray.pubs.values()), 10.0)
            done = g.run(120.0)
            # the plant's report follows its counts within its poll period (0.1 s)
            g.spin_until(lambda: 'command_step' in stray.plant_report, 2.0)
            m = g.monitor
            plant = g.nodes['plant']
            last = m.status[max(m.status)] if m.status else None
            codes = [s.code for s in m.status.values()]
            ts = stray.track_start
            path = path_for(cfg)
            steps = sorted(k for k in m.tips if ts is not None and k >= ts + STEADY
                           and k < ts + STEPS)
            x = np.array([m.tips[k] for k in steps]) if steps else np.zeros((0, 2))
            dev = path.deviation(x) * 1e3 if len(x) else np.zeros(0)
            ys = np.array([j.y for j in m.joints.values()]) if m.joints else np.zeros((0, 3))
            y0 = cfg.y0
            inside = bool(np.all(ys - y0 >= cfg.arr('travel_min') - 1e-9)
                          and np.all(ys - y0 <= cfg.arr('travel_max') + 1e-9))
            plant_counts = dict(getattr(getattr(plant.guard, 'rejections', None),
                                        'counts', {}))
            est_J = [s for k, s in sorted(m.est.items()) if s.J is not None]
            out = {
                'done': done, 'failed': m.failed, 'last_step': m.last_step, 'track_start': ts,
                'not_solved': sum(1 for c in codes if c == StepCode.HELD_NOT_SOLVED),
                'held_bad': sum(1 for c in codes if c == StepCode.HELD_BAD_INPUT),
                'dev_max': float(dev.max()) if len(dev) else float('nan'),
                'dev_mean': float(dev.mean()) if len(dev) else float('nan'),
                'inside': inside, 'y_max': float(np.abs(ys - y0).max()) if len(ys) else 0.0,
                'ctrl': _counts(last.values) if last is not None else {},
                'ctrl_last': (last.values.get('rejected_last', '') if last else ''),
                'est': _counts(stray.est_values), 'plant': plant_counts,
                'plant_refused': int(getattr(plant, 'refused', 0)),
                'est_inits': sum(1 for s in m.est.values() if s.code == 4),
                'est_J_max': max(float(np.abs(s.J).max()) for s in est_J) if est_J else 0.0,
                'plant_report': stray.plant_report,
                'sent': dict(stray.sent), 'wall': time.monotonic() - t0}
            # what each case added: counts from its injection to the next case's
            order = sorted(stray.snaps, key=lambda c: CASES[c])
            ends = [stray.snaps[c] for c in order[1:]] + [stray.snap()]
            out['delta'] = {c: {w: {gate: n - stray.snaps[c][w].get(gate, 0)
                                    for gate, n in end[w].items()
                                    if n > stray.snaps[c][w].get(gate, 0)}
                                for w in end}
                            for c, end in zip(order, ends)}
            g.executor.remove_node(stray)
            stray.destroy_node()
            return out
    except Exception as e:   # a probe that cannot run has not observed its outcome
        return {'error': f'{type(e).__name__}: {e}'}
    finally:
        rclpy.try_shutdown(context=ctx)


def _run_ok(r: dict) -> tuple[bool, str]:
    """
    Return the common outcome.

    Completed, nothing unsolved, deviation small, inside the travel.
    """
    if 'error' in r:
        return False, 'run raised ' + r['error']
    ok = (r['done'] and not r['failed'] and r['not_solved'] == 0 and r['inside']
          and r['dev_max'] < DEV_MAX_MM and r['dev_mean'] < DEV_MEAN_MM)
    return ok, (f"{'completed' if r['done'] else 'NOT completed (last step %d)' % r['last_step']}"
                f", {r['not_solved']} OSQP-unsolved steps, deviation mean "
                f"{r['dev_mean']:.3f} max {r['dev_max']:.3f} mm, |y - y0| max "
                f"{r['y_max']:.3g} m")


def _graph_probe(case: str, where: str, gate: str):
    """
    Return the shared run seen from ``case``.

    The common outcome and ``gate`` counted in the status of ``where`` (ctrl, est, plant).
    """
    r = _shared_run()
    ok, text = _run_ok(r)
    if 'error' in r:
        return check(False, text)
    sent = case in r['sent']
    # counted by the node for this case, and (controller, estimator) named in its status
    mine = r['delta'].get(case, {}).get(where, {})
    gates_ = gate.split('|')   # any of these: a gate, or 'identity' (dropped before it)
    gate = next((g_ for g_ in gates_ if mine.get(g_, 0)), gates_[0])
    n = mine.get(gate, 0)
    if where != 'plant' and gate != 'identity':
        ok = ok and r[where].get(gate, 0) >= n
    others = {k: v for k, v in mine.items() if k != gate}
    extra = f' (also {others})' if others else ''
    if case == 'ctrl-J0':
        ok = ok and r['est_inits'] <= 1 and r['est_J_max'] < 1e3
        extra = f", estimator initialised {r['est_inits']}x, max |J| {r['est_J_max']:.3g}"
    if case.startswith('command'):
        extra += f", plant refused {r['plant_refused']} in the run"
    return check(ok and sent and n >= 1,
                 f'{text}; this case: {where} rejected {gate} x{n}{extra}'
                 + ('' if sent else ' (the case was never injected)'))


def _register(name: str, case: str, expected: str, where: str, gate: str):
    probe(AREA, name, expected, ros=True, shares='gates-graph')(
        lambda tmp_path: _graph_probe(case, where, gate))


_register('estimator-status-J-1e300', 'est-J', 'the controller drops J = 1e300 and '
          'carries on with the last J; run completes, no OSQP failure', 'ctrl',
          'jacobian_gain')
_register('controller-status-J0-1e300', 'ctrl-J0', 'the estimator drops a mid-run J0 = '
          '1e300 (a second J0 of the run, or by its gate), is not re-initialised; run '
          'completes', 'est', 'jacobian_gain|identity')
_register('tip-1e300', 'tip', 'controller and estimator drop a tip of 1e300 (held one '
          'step); run completes, deviation small', 'ctrl', 'tip_workspace')
_register('tip-jump-1m', 'tip-jump', 'a tip 1 m from the last one is dropped (tip_jump); '
          'run completes', 'ctrl', 'tip_jump')
_register('reference-1e300', 'reference', 'a reference of 1e300 is dropped (held one '
          'step); run completes', 'ctrl', 'reference_workspace')
_register('tension-minus-5N', 'tension', 'joint_states with a tension of -5 N are '
          'dropped; run completes', 'ctrl', 'tension_range')
_register('command-1e300', 'command', 'the plant refuses a command of 1e300 and holds '
          '(never applies it); y stays in its travel', 'plant', 'command_step')
_register('command-one-ulp-over', 'command-ulp', 'the plant refuses a command one ulp '
          'above actuator_step_max and holds', 'plant', 'command_step')
_register('stiffness-negative-diagonal', 'K-negative', 'the controller drops a K with a '
          'negative diagonal; run completes', 'ctrl', 'stiffness_diagonal')
_register('jacobian-rank-deficient', 'J-rank', 'the controller drops a rank-deficient J '
          '(condition number); run completes', 'ctrl', 'jacobian_condition')


@probe(AREA, 'command-refused-in-plant-config', 'a command refused by the plant is counted in '
       'its plant/config report (rejected, dropped) and named by analyze from a bag that '
       'records that report', ros=True, shares='gates-graph')
def _refused_in_report(tmp_path):
    from continuum_control.analysis import bagio, runs
    from faults.bags import _bag, _rewrite
    import yaml

    r = _shared_run()
    if 'error' in r:
        return check(False, 'run raised ' + r['error'])
    doc = yaml.safe_load(r['plant_report'] or '{}') or {}
    counts = _counts({'rejected': str(doc.get('rejected', ''))})
    refused = r['plant_refused']
    counted = refused >= 1 and sum(counts.values()) == refused and 'command_step' in counts
    dropped = str(doc.get('dropped', ''))
    # a bag whose plant/config is the report the plant published
    store = bagio.typestore()
    String = store.types['std_msgs/msg/String']
    report = store.serialize_cdr(String(data=r['plant_report']), 'std_msgs/msg/String')

    def add(topic, t, raw):
        return [(t, raw)] + ([(t, report, '/plant/config')] if topic == '/run_config' else [])
    add.topics = {'/plant/config': 'std_msgs/msg/String'}
    bag = _rewrite(_bag(tmp_path), tmp_path / 'refused', add)
    run = runs.load_run(bag, warn=False)
    note = next((n for n in run.notes if n.startswith('plant ')), '')
    named = f'plant refused {refused} command(s): ' in note and 'command_step=' in note
    return check(counted and 'command=' in dropped and named,
                 f'plant refused {refused}; plant/config rejected '
                 f"{doc.get('rejected', '(none)')!r}, dropped {dropped or '(none)'!r}; "
                 f"analyze: {note[:90] or 'no plant note'}")


# ------------------------------------------------------------------ core probes (fast)

@probe(AREA, 'qp-data-1e300', 'the QP refuses J = 1e300 without calling OSQP and the next '
       'step solves as a fresh QP does')
def _qp_data(tmp_path):
    from continuum_control.core.params import validate
    from continuum_control.core.probe import surrogate_jacobian
    from continuum_control.core.qp import ActuationQP, QPBounds, QPWeights
    from continuum_control.core.status import StepCode
    cfg = validate()
    J, K = surrogate_jacobian(cfg)
    b = QPBounds(0.3, 3.0, -np.full(3, 1e-3), np.full(3, 1e-3), cfg.y0 - 0.02, cfg.y0 + 0.02)
    w = QPWeights(1.0, 0.01, 0.01, 1e-3)
    tau, y, dx = np.full(3, 1.65), cfg.y0, np.array([1e-3, 2e-4])
    qp, fresh = ActuationQP(3, 2, eps=1e-6), ActuationQP(3, 2, eps=1e-6)
    qp.solve(J, K, dx, tau, y, np.zeros(3), b, w)
    bad = qp.solve(J * 1e300, K, dx, tau, y, np.zeros(3), b, w)
    codes = [qp.solve(J, K, dx, tau, y, np.zeros(3), b, w) for _ in range(5)]
    ref = fresh.solve(J, K, dx, tau, y, np.zeros(3), b, w)
    same = all(r.code == StepCode.SOLVED and np.allclose(r.dy, ref.dy, atol=1e-9)
               for r in codes)
    return check(bad.code == StepCode.HELD_NOT_SOLVED and 'rejected' in bad.reason and same,
                 f'J = 1e300: {bad.code.name} ({bad.reason[:60]}); the next 5 steps '
                 f'{"solve as a fresh QP" if same else "differ from a fresh QP"}')


@probe(AREA, 'qp-osqp-error-reset', 'after OSQP raises (KKT not quasidefinite) the solver is '
       'set up again from scratch, counted, and the next step solves')
def _qp_reset(tmp_path):
    from continuum_control.core.params import validate
    from continuum_control.core.probe import surrogate_jacobian
    from continuum_control.core.qp import ActuationQP, QPBounds, QPWeights
    from continuum_control.core.status import StepCode
    cfg = validate()
    J, K = surrogate_jacobian(cfg)
    b = QPBounds(0.3, 3.0, -np.full(3, 1e-3), np.full(3, 1e-3), cfg.y0 - 0.02, cfg.y0 + 0.02)
    w = QPWeights(1.0, 0.01, 0.01, 1e-3)
    tau, y, dx = np.full(3, 1.65), cfg.y0, np.array([1e-3, 2e-4])
    qp = ActuationQP(3, 2, eps=1e-6)
    qp.solve(J, K, dx, tau, y, np.zeros(3), b, w)
    # break the live solver the way 1e300 did: an update OSQP refuses
    try:
        qp._hard.osqp.update(Px=np.full(6, 1e300))
    except Exception:
        pass
    broken = qp._hard

    def refuse(*a, **k):
        raise ValueError('new KKT matrix is not quasidefinite')

    broken.solve = refuse
    first = qp.solve(J, K, dx, tau, y, np.zeros(3), b, w)
    nxt = qp.solve(J, K, dx, tau, y, np.zeros(3), b, w)
    resets = getattr(qp, 'resets', 0)
    return check(first.code == StepCode.HELD_NOT_SOLVED and nxt.code == StepCode.SOLVED
                 and resets == 1,
                 f'step with the error: {first.code.name}; next step {nxt.code.name}; '
                 f'resets {resets}')


@probe(AREA, 'estimator-own-update-implausible', 'the estimator refuses its own update that '
       'would scale J 10^4 x or make a K diagonal negative; J and K stay as they were')
def _est_update(tmp_path):
    from continuum_control.core.estimator import ModelEstimator
    from continuum_control.core.params import validate
    from continuum_control.core.probe import surrogate_jacobian
    cfg = validate({'estimate_stiffness': True, 'alpha_j': 1.0, 'dj_max': 10.0, 'alpha_k': 1.0,
                    'dk_max': 10.0})
    J0, K0 = surrogate_jacobian(cfg)
    me = ModelEstimator(cfg)
    me.initialise(J0, K0)
    dy = np.array([0.0, 0.0, 1e-3])
    r1 = me.update(dy, J0 @ dy * 1e4, K0 @ dy)
    J_after = me.J.copy()
    r2 = me.update(dy, J0 @ dy, -3.0 * K0 @ dy)
    kd = float(np.diag(me.K).min())
    ok = np.array_equal(J_after, J0) and kd > 0
    return check(ok, f'tip 10^4 x: {r1.code.name} ({r1.reason[:50]}); falling tension: '
                 f'{r2.code.name}; max |J| {np.abs(me.J).max():.3g}, min diag K {kd:.3g} N/m')


@probe(AREA, 'probe-J0-implausible', 'a probed J0 outside the gates (here: jacobian_cond_max '
       '= 1, so none passes) fails the probe, named, with the robot home; no tracking on it',
       ros=True)
def _probe_j0(tmp_path):
    from continuum_control.core import params
    from continuum_control.core.status import StepCode
    from continuum_control.nodes.graph import InProcessGraph
    import rclpy

    try:
        cfg = params.validate({'path': 'circle', 'max_steps': 50, 'jacobian_cond_max': 1.0})
    except params.ConfigError as e:
        return check(False, f'no such gate: {e}'[:200])
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        with InProcessGraph(cfg, ctx) as g:
            g.run(60.0)
            m = g.monitor
            failed = [s for s in m.status_log if s.code == StepCode.PROBE_FAILED]
            tracked = sum(1 for s in m.status.values() if s.phase == 'track')
            last_y = m.joints[max(m.joints)].y if m.joints else None
            home = last_y is not None and bool(np.allclose(last_y, cfg.y0, atol=1e-12))
            reason = failed[0].reason if failed else ''
            return check(bool(failed) and 'jacobian_condition' in reason and home
                         and tracked == 0,
                         f'{"PROBE_FAILED: " + reason[:110] if failed else "no failure"}; '
                         f'home {home}; {tracked} tracking steps')
    finally:
        rclpy.try_shutdown(context=ctx)


# --------------------------------------------------------------------------------------
# realtime: every command late (issue #22, item 15)
# --------------------------------------------------------------------------------------

def late_command_run(lag: int = 1, rate: float = 50.0, steps: int = 300,
                     path: str = 'circle') -> dict:
    """
    Return a realtime graph in one process: every command reaches the plant ``lag`` ticks late.

    The controller publishes on ``command_late`` (remapped), a relay holds each command until the
    plant has published the measurement ``lag`` steps after the one it answers, then sends it on
    ``command``. Returns the run's facts: done, the measured tensions' range [N], the steps with a
    tension more than 0.05 N outside [tau_min, tau_max], the mean tracking error [mm] of the second
    half (the tip against the reference it was commanded towards), the commands the plant took
    late.
    """
    from continuum_control.core import params
    from continuum_control.nodes import protocol
    from continuum_control.nodes.graph import InProcessGraph, make_node
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    cfg = params.validate({'path': path, 'timing': 'realtime', 'rate': rate, 'max_steps': steps,
                           'jacobian_init': 'surrogate'})

    def step_of(stamp) -> int:
        return round((stamp.sec * 1_000_000_000 + stamp.nanosec) * rate / 1e9)

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        others = [s for s in params.NODES if s not in (params.CONTROLLER, params.PLANT)]
        with InProcessGraph(cfg, ctx, sections=others) as g:
            ctrl = make_node(params.CONTROLLER, cfg, context=ctx,
                             cli_args=['--ros-args', '-r', 'command:=command_late'])
            g.nodes[params.CONTROLLER] = ctrl
            g.executor.add_node(ctrl)
            relay = Node('relay', context=ctx)
            out = protocol.publisher(relay, 'command')
            held: list = []

            def on_tip(msg):
                k = step_of(msg.header.stamp)
                keep = []
                for c in held:
                    (out.publish(c) if k >= step_of(c.header.stamp) + lag else keep.append(c))
                held[:] = keep

            relay.create_subscription(JointState, 'command_late', held.append, 100)
            protocol.subscription(relay, 'tip', on_tip)
            g.executor.add_node(relay)
            # the relay's command is not the controller's: the start gate waits for nobody
            g.start(params.PLANT, extra=[Parameter('wait_for_nodes', value=[''])])
            done = g.run(180)
            m = g.monitor
            tau = np.array([m.joints[k].tau for k in sorted(m.joints)])
            ks = [k for k in sorted(m.tips) if k - 1 in m.refs and k > steps // 2]
            err = float(np.mean([np.linalg.norm(m.tips[k] - m.refs[k - 1]) for k in ks])) \
                if ks else float('nan')
            late = g.nodes[params.PLANT].targets.late
            g.executor.remove_node(relay)
            relay.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    lo, hi = float(cfg['tau_min']), float(cfg['tau_max'])
    return {'done': bool(done), 'tau_min': float(tau.min()), 'tau_max': float(tau.max()),
            'outside': int(np.sum((tau < lo - 0.05) | (tau > hi + 0.05))), 'bounds': (lo, hi),
            'error_mm': 1e3 * err, 'late': int(late), 'steps': len(tau)}


@probe(AREA, 'realtime-every-command-late', 'realtime, every command one tick late (a '
       'relay): the plant takes each as the target it meant and the controller plans from '
       'where its last command goes: no tendon leaves [tau_min, tau_max] (0.05 N), the run '
       'completes', ros=True)
def realtime_every_command_late(tmp_path):
    r = late_command_run(lag=1)
    ok = r['done'] and r['outside'] == 0 and r['late'] > 0
    return check(ok, f'{r["late"]} commands late; tensions {r["tau_min"]:.2f}-'
                 f'{r["tau_max"]:.2f} N (bounds {r["bounds"][0]:g}-{r["bounds"][1]:g}), '
                 f'{r["outside"]} steps outside; mean error {r["error_mm"]:.2f} mm; '
                 + ('done' if r['done'] else 'not done'))
