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
What the nodes drop is visible and recorded (issue #9).

The plant's and the trajectory's ``<node>/config`` report carries their counts, and ``analyze``
names, per node, what the last statuses and reports of a bag say (gate counts, drops, OSQP resets,
intruders).
"""
import json

from continuum_control.analysis import bagio, cli, runs
from continuum_control.analysis.rejections import node_rejections, rejection_notes
from continuum_control.core import params
from continuum_control.core.gates import Implausible
from continuum_control.core.loop import run_closed_loop
from continuum_control.nodes.guard import BadInputGuard
import numpy as np
import pytest
import yaml


class _Log:

    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)


def test_guard_report_keys_only_when_something_was_dropped():
    g = BadInputGuard(_Log())
    assert g.report_keys() == {}
    g.drop('tip', 'non-finite value nan')
    assert g.report_keys() == {'dropped': 'tip=1'}
    g.reject('command', Implausible('command_step', 'dy[0] = 1e+300 m beyond the step limit'))
    g.reject('command', Implausible('command_travel', 'actuator 1 would move to 9 m'))
    assert g.report_keys() == {
        'rejected': 'command_step=1,command_travel=1',
        'rejected_last': 'command: command_travel: actuator 1 would move to 9 m',
        'dropped': 'command=2,tip=1'}


# ------------------------------------------------------------------ a bag that says so

def _log():
    return run_closed_loop(params.validate({'path': 'square', 'max_steps': 60,
                                            'jacobian_init': 'surrogate'}))


def _report(node, **keys):
    doc = {'node': node, 'section': node, 'params': {}, 'matched': {},
           'instance': f'{node}-1', 'run_id': 'r1', **keys}
    return yaml.safe_dump(doc, sort_keys=False)


def _bag_with(tmp_path, log, ctrl=None, est=None, reports=None):
    """
    Write the run bag of ``log`` with extra status keys and config reports.

    ``write_run_bag`` of ``log`` with extra keys on the last controller / estimator
    status and ``<node>/config`` reports (``{node: [text, ...]}``) recorded at the end.
    """
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    src = runs.write_run_bag(tmp_path / 'src', log)
    est_last, ctrl_last = list(runs.run_statuses(log))[-1]
    for st, keys in ((ctrl_last, ctrl), (est_last, est)):
        for k, v in (keys or {}).items():
            setattr(st, k, v)
    stamp = int(round(int(log.k[-1]) * 1e9 / float(log.cfg['rate'])))
    store = bagio.typestore()
    String = store.types['std_msgs/msg/String']
    dst = tmp_path / 'run'
    with Reader(src) as r, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.topic: w.add_connection(c.topic, c.msgtype, typestore=store)
                 for c in r.connections}
        for node in reports or {}:
            conns[f'/{node}/config'] = w.add_connection(f'/{node}/config', 'std_msgs/msg/String',
                                                        typestore=store)
        last = {t: max(tt for c, tt, _ in r.messages() if c.topic == t)
                for t in ('/controller/status', '/jacobian_estimator/status')}
        t_end = 0
        for c, t, raw in r.messages():
            t_end = max(t_end, t)
            if c.topic == '/controller/status' and t == last[c.topic] and ctrl:
                raw = runs.encode_status(stamp, ctrl_last)
            if c.topic == '/jacobian_estimator/status' and t == last[c.topic] and est:
                raw = runs.encode_status(stamp, est_last)
            w.write(conns[c.topic], t, raw)
        for node, texts in (reports or {}).items():
            for i, text in enumerate(texts):   # the last one is what counts
                w.write(conns[f'/{node}/config'], t_end + 1 + i,
                        store.serialize_cdr(String(data=text), 'std_msgs/msg/String'))
    return dst


def test_analyze_names_what_each_node_rejected(tmp_path):
    log = _log()
    bag = _bag_with(
        tmp_path, log,
        ctrl={'rejected': 'tip_jump=2,tip_workspace=1',
              'rejected_last': 'tip: tip_workspace: x = 1e+300 m outside the workspace',
              'qp_resets': 1, 'intruders': '/stray@tip'},
        est={'rejected': 'jacobian_gain=1', 'rejected_last': 'controller/status: '
             'jacobian_gain: |J0| 1e+300', 'intruders': '/stray@tip,/stray@command'},
        reports={'plant': [_report('plant'),   # an older report: superseded
                           _report('plant', rejected='command_step=1',
                                   rejected_last='command: command_step: dy[0] = 1e+300 m',
                                   dropped='command=2', intruders='/stray@command')],
                 'trajectory': [_report('trajectory', dropped='tip=1')],
                 'controller': [_report('controller', intruders='/stray@tip')]})
    run = runs.load_run(bag, warn=False)
    notes = [n for n in run.notes if n.split(' ')[0] in
             ('controller', 'jacobian_estimator', 'plant', 'trajectory')]
    assert notes == [
        'controller rejected 3 input(s): tip_jump=2, tip_workspace=1 (last: tip: '
        'tip_workspace: x = 1e+300 m outside the workspace); set OSQP up again 1 time(s); '
        'saw intruders on the inputs: /stray@tip',
        'jacobian_estimator rejected 1 input(s): jacobian_gain=1 (last: controller/status: '
        'jacobian_gain: |J0| 1e+300); saw intruders on the inputs: /stray@command, '
        '/stray@tip',
        'plant refused 1 command(s): command_step=1 (last: command: command_step: dy[0] = '
        '1e+300 m); dropped 2 message(s) in all: command=2; saw intruders on the inputs: '
        '/stray@command',
        'trajectory dropped 1 message(s) in all: tip=1']
    r = run.rejections
    assert r['controller']['rejected'] == {'tip_jump': 2, 'tip_workspace': 1}
    assert r['controller']['qp_resets'] == 1
    assert r['plant']['dropped'] == {'command': 2}
    assert r['trajectory']['rejected'] == {} and r['trajectory']['intruders'] == []
    # the JSON carries the numbers
    doc = json.loads(json.dumps(cli.run_summary(run)))
    assert doc['rejections']['plant']['rejected'] == {'command_step': 1}
    assert doc['rejections']['jacobian_estimator']['intruders'] == ['/stray@command',
                                                                    '/stray@tip']


def test_a_clean_bag_has_no_rejection_note(tmp_path):
    log = _log()
    bag = _bag_with(tmp_path, log, reports={'plant': [_report('plant')],
                                            'trajectory': [_report('trajectory')]})
    run = runs.load_run(bag, warn=False)
    assert run.rejections == {}
    assert not [n for n in run.notes if 'rejected' in n or 'refused' in n or 'intruders' in n]


def test_a_stray_status_does_not_speak_for_the_owner_and_garbage_is_named(tmp_path):
    log = _log()
    # the last status has another instance than the controller announces: not read
    bag = _bag_with(tmp_path, log, ctrl={'rejected': 'tip_jump=5', 'instance': 'other'},
                    reports={'controller': [_report('controller')],
                             'plant': [_report('plant', rejected='command_step=x',
                                               dropped='command=1')]})
    run = runs.load_run(bag, warn=False)
    assert 'controller' not in run.rejections
    note = [n for n in run.notes if n.startswith('plant ')]
    assert note == ['plant dropped 1 message(s) in all: command=1; rejected unreadable '
                    "('command_step=x')"]


def test_notes_of_nothing_are_none():
    assert rejection_notes({}) == []
    assert node_rejections(bagio.Bag(path=None, files=[], reader='', topics={}, types={},
                                     counts={}, metadata=None)) == {}


# ------------------------------------------------------------------ round trip (ROS)

def test_the_plant_and_trajectory_reports_count_what_a_stray_sent(ros_context, tmp_path):
    """
    A stray node sends one command of 1e300 (the plant refuses it) and one tip of 1e300.

    The plant's latched report counts the refusal, the run recorded by the recorder names it in the
    analysis.
    """
    pytest.importorskip('rclpy')
    from conftest import spin_until
    from continuum_control.nodes import protocol
    from continuum_control.nodes.common import qos_for_topic, stamp_from_step, step_from_stamp
    from continuum_control.nodes.graph import InProcessGraph
    from continuum_control.nodes.recorder_node import RecorderNode
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    cfg = params.validate({'path': 'square', 'max_steps': 120, 'jacobian_init': 'surrogate',
                           'measurement_timeout': 2.0})
    rate = cfg['rate']

    class Stray(Node):

        def __init__(self, context, plant):
            super().__init__('stray', context=context)
            self.plant = plant
            self.pubs = {t: protocol.publisher(self, t) for t in ('tip', 'command')}
            self.sub = protocol.subscription(self, 'tip', self._on_tip)
            self.reports = {}
            self.report_subs = [self.create_subscription(
                String, f'{n}/config', lambda m, n=n: self.reports.__setitem__(n, m.data),
                qos_for_topic(f'{n}/config')) for n in ('plant', 'trajectory')]
            self.sent = {'command': 0, 'tip': 0}

        def _on_tip(self, msg):
            k = step_from_stamp(msg.header.stamp, rate)
            if msg.point.x > 1.0:
                return   # its own
            # the command must be the first for its step: sent until the plant refused one
            if 20 <= k < 40 and self.plant.refused == 0 and self.sent['command'] < 20:
                self.pubs['command'].publish(protocol.command_msg(
                    stamp_from_step(k, rate), [1e300, 0.0, 0.0]))
                self.sent['command'] += 1
            if k == 50 and not self.sent['tip']:
                self.pubs['tip'].publish(protocol.point_msg(stamp_from_step(k + 1, rate),
                                                            [1e300, 0.0]))
                self.sent['tip'] += 1

    overrides = [Parameter('output_dir', value=str(tmp_path)),
                 Parameter('run_name', value='stray'), Parameter('flush_period', value=0.2)]
    for name, v in cfg.items():
        overrides.append(Parameter(name, value=[float(e) for e in v] if isinstance(v, tuple)
                                   else v))
    g = InProcessGraph(cfg, ros_context, sections=(params.TRAJECTORY, params.ESTIMATOR,
                                                   params.CONTROLLER))
    rec = RecorderNode(context=ros_context, parameter_overrides=overrides)
    g.executor.add_node(rec)
    stray = None
    try:
        assert spin_until(g.executor, lambda: all(
            rec.count_publishers(rec.resolve_topic_name(t)) > 0 for t in
            ('command', 'controller/status', 'jacobian_estimator/status', 'reference_path')),
            timeout=20)
        plant = g.start(params.PLANT)
        stray = Stray(ros_context, plant)
        g.executor.add_node(stray)
        assert g.run(60), f'graph did not finish: last step {g.monitor.last_step}'
        assert stray.sent['tip'] == 1 and plant.refused == 1, (stray.sent, plant.refused)
        # the reports follow within their poll period (0.1 s)
        assert spin_until(g.executor, lambda: 'command_step' in stray.reports.get('plant', '')
                          and 'tip' in stray.reports.get('trajectory', ''), timeout=5)
        n_steps = g.monitor.last_step + 1
        assert spin_until(g.executor, lambda: rec.stats.get('/tip', 0) >= n_steps, timeout=10)
        spin_until(g.executor, lambda: False, timeout=0.5)   # the last report recorded
    finally:
        if stray is not None:
            g.executor.remove_node(stray)
            stray.destroy_node()
        g.executor.remove_node(rec)
        rec.destroy_node()
        g.close()

    plant_doc = yaml.safe_load(stray.reports['plant'])
    assert plant_doc['rejected'] == 'command_step=1'
    assert plant_doc['rejected_last'].startswith('command: command_step: dy[0] = 1e+300')
    assert plant_doc['dropped'] == 'command=1'
    assert '/stray@command' in plant_doc['intruders']
    assert plant_doc['params'] and plant_doc['instance'] and plant_doc['run_id']  # kept
    traj_doc = yaml.safe_load(stray.reports['trajectory'])
    assert 'tip=' in traj_doc['dropped'] and '/stray@tip' in traj_doc['intruders']
    # recorded, and named by the analysis
    run = runs.load_run(tmp_path / 'stray', warn=False)
    notes = '\n'.join(run.notes)
    assert 'plant refused 1 command(s): command_step=1' in notes, notes
    assert 'trajectory dropped' in notes, notes
    assert 'controller rejected' in notes and 'tip_workspace=1' in notes, notes
    assert run.rejections['plant']['rejected'] == {'command_step': 1}
    assert np.isfinite(run.score.deviation.mean)
