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
The bringup: real processes on the test's isolated domain, a bag read back and scored.

Also covered: a bad configuration; Ctrl-C; the launch file.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from continuum_control import topics as topic_table
from continuum_control.core import params
from continuum_control.core.probe import probe_step_count
import procs  # noqa: E402 - test/procs.py
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent


def _processes_using(text: str) -> list[int]:
    """Return the PIDs whose command line mentions ``text`` (the run's params file)."""
    return list(procs.processes_using(text))


def _wait_for_messages(out: Path, topic: str, count: int, timeout: float) -> bool:
    """Wait until a bag under ``out`` has ``count`` messages on ``topic`` on disk."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for meta in out.glob('*/metadata.yaml'):
            try:
                info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
            except (OSError, yaml.YAMLError, KeyError, TypeError):
                continue
            for t in info.get('topics_with_message_count') or []:
                if t['topic_metadata']['name'] == '/' + topic and t['message_count'] >= count:
                    return True
        time.sleep(0.1)
    return False


def _bringup(args, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    return subprocess.Popen([sys.executable, '-m', 'continuum_control.bringup', *args],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kw)


def _bringup_run(args, timeout: float = 150) -> tuple[int, str]:
    """Run bringup to its end: (exit code, output); killed if it outlives ``timeout`` [s]."""
    proc = _bringup(args)
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, out


@pytest.mark.processes
def test_bringup_runs_the_graph_as_processes_and_scores_the_bag(tmp_path):
    pytest.importorskip('rclpy')
    from continuum_control.analysis import runs

    code, out = _bringup_run(['--path', 'square', '--max-steps', '150', '--out', str(tmp_path)])
    assert code == 0, out
    bags = [d for d in tmp_path.iterdir() if d.is_dir() and not d.name.endswith('.logs')]
    assert len(bags) == 1, out
    bag = bags[0]
    assert not _processes_using(str(tmp_path)), 'processes left behind'
    # the params file every node started with: all sections, the recorder's bag location
    doc = yaml.safe_load((bag / 'params.yaml').read_text())  # a run is one directory
    # keyed /**/<node>: the file applies in any namespace
    doc = {k[len('/**/'):] if k.startswith('/**/') else k: v for k, v in doc.items()}
    assert set(doc) == {*params.NODES, 'recorder'}
    run_ids = {doc[n]['ros__parameters']['run_id'] for n in params.NODES}
    assert len(run_ids) == 1 and bag.name in run_ids.pop()
    assert doc['recorder']['ros__parameters']['run_name'] == bag.name
    assert doc['trajectory']['ros__parameters']['path'] == 'square'
    assert doc['controller']['ros__parameters']['max_steps'] == 150
    logs = {p.stem for p in (bag / 'logs').iterdir()}
    assert logs == {'recorder', 'trajectory', 'jacobian_estimator', 'controller', 'plant'}
    # the bag: every topic of the table, every step from 0, scored from the bag alone
    run = runs.load_run(bag, warn=False)
    assert run.missing == [], run.notes
    cfg = run.cfg
    P = probe_step_count(cfg)
    assert cfg['path'] == 'square' and cfg['max_steps'] == 150
    # issue 12: the run configuration is what the four nodes reported, every step recorded
    assert set(run.meta['run']['config_sources']) == set(params.NODES), run.meta['run']
    assert not [n for n in run.notes if 'missing steps' in n], run.notes
    assert run.log.k[0] == 0 and len(run.log) == P + 150 + 1   # probe, tracking, done row
    assert int(run.log.tracking.sum()) == 150
    s = run.score
    assert s.steps == 150 and s.converged and s.tension_violations == 0
    assert s.status_counts.get('SOLVED', 0) + s.status_counts.get('RECOVERING', 0) == 150
    # the printed table is that score
    assert 'scores (read back from the bags)' in out and 'converged at step' in out
    assert f'{s.convergence_step}' in out


@pytest.mark.processes
def test_bringup_exits_1_when_the_score_from_the_bag_fails(tmp_path):
    """
    15 tracking steps cannot converge (21 steps below 2 mm).

    The run completes, the bag scores FAILED, one FAILED line names the run and the reason, exit
    code 1.
    """
    pytest.importorskip('rclpy')
    code, out = _bringup_run(['--path', 'square', '--max-steps', '15', '--out', str(tmp_path)])
    assert code == 1, out
    assert 'scores (read back from the bags)' in out
    assert 'FAILED: square: never converged' in out
    assert not _processes_using(str(tmp_path)), 'processes left behind'


def test_bringup_refuses_a_bad_configuration_with_one_message(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'continuum_control.bringup', '--set',
                           'tau_max=0.2', '--out', str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert 'tau_min < tau_max' in proc.stderr and 'Traceback' not in proc.stderr
    assert list(tmp_path.iterdir()) == []            # nothing started, nothing written
    proc = subprocess.run([sys.executable, '-m', 'continuum_control.bringup', '--set',
                           'no_such_thing=1'], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and 'no_such_thing: unknown parameter' in proc.stderr


def test_configuration_merges_file_options_and_set(tmp_path):
    from continuum_control import bringup

    base = params.validate({'path': 'circle', 'tau_max': 2.8, 'laps': 2.0})
    run_file = tmp_path / 'old.params.yaml'      # a run's own params file as --config
    run_file.write_text(yaml.safe_dump(bringup.params_document(
        base, tmp_path, 'old', ['recorder', 'controller'])))
    args = bringup.make_parser().parse_args([
        '--config', str(run_file), '--plant', 'mechanics', '--estimate-stiffness',
        '--duration', '2.5', '--delay', '3', '--gain-step', '1.5', '2.0',
        '--set', 'tau_max=2.5', '--set', 'dy_max=[0.002, 0.001, 0.001]'])
    cfgs, notes = bringup.build_configs(args)
    assert [c['path'] for c in cfgs] == ['circle', 'pentagon', 'square']
    c = cfgs[0]
    assert c['plant'] == 'mechanics' and c['estimate_stiffness'] is True
    assert c['tau_max'] == 2.5 and c['laps'] == 2.0            # --set over the file
    assert c['dy_max'] == (0.002, 0.001, 0.001)
    assert c['max_steps'] == 250                               # 2.5 s at 100 Hz
    # the plant's delay is not handed to the controller: the probe measures it
    assert c['delay_steps'] == 3 and c['probe_settle'] == 0 and c['measurement_delay'] == -1
    assert (c['gain_step_time'], c['gain_step_factor']) == (1.5, 2.0)
    assert not any('probe_settle' in n for n in notes)
    bad = bringup.make_parser().parse_args(['--config', str(run_file), '--set', 'tau0=[1.0]'])
    with pytest.raises(params.ConfigError, match='tau0'):
        bringup.build_configs(bad)


def test_bringup_help_names_every_option():
    proc = subprocess.run([sys.executable, '-m', 'continuum_control.bringup', '--help'],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for opt in ('--plant', '--path', '--timing', '--rate', '--duration', '--max-steps',
                '--tip-noise', '--tension-noise', '--delay', '--backlash', '--wall',
                '--gain-step', '--estimate-stiffness', '--set', '--config', '--out',
                '--no-record', 'examples:'):
        assert opt in proc.stdout, opt


def test_bringup_path_takes_every_path_and_refuses_a_3d_path_on_a_planar_config(tmp_path):
    from continuum_control import bringup
    from continuum_control.core.paths import PATHS

    for name in (*PATHS, 'all'):
        assert bringup.make_parser().parse_args(['--path', name]).path == name
    args = bringup.make_parser().parse_args(['--path', 'tilted_circle'])
    with pytest.raises(params.ConfigError, match='path = tilted_circle: a 3-D path, needs '
                       'task_space = spatial'):
        bringup.build_configs(args)
    proc = subprocess.run([sys.executable, '-m', 'continuum_control.bringup', '--path',
                           'helix', '--out', str(tmp_path)], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr
    assert 'path = helix: a 3-D path, needs task_space = spatial' in proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.processes
def test_ctrl_c_stops_the_graph_keeps_the_bag_and_exits_130(tmp_path):
    pytest.importorskip('rclpy')
    from continuum_control.analysis import runs

    proc = _bringup(['--path', 'circle', '--max-steps', '5000', '--out', str(tmp_path)])
    lines = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if 'running' in line:
                break
        assert any('running' in ln for ln in lines), ''.join(lines)
        # Ctrl-C once the bag holds some steps (the recorder commits every 0.5 s)
        assert _wait_for_messages(tmp_path, 'tip', 20, 60.0), ''.join(lines)
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, ''.join(lines) + rest
    assert 'interrupted' in rest
    assert not _processes_using(str(tmp_path)), 'processes left behind'
    bag = next(d for d in tmp_path.iterdir() if d.is_dir() and not d.name.endswith('.logs'))
    assert (bag / 'metadata.yaml').exists()
    run = runs.load_run(bag, warn=False)
    assert len(run.log) > 10 and run.log.k[0] == 0


def test_endpoint_table_matches_the_topic_table():
    from continuum_control import bringup

    for node, (subs, pubs) in bringup.ENDPOINTS.items():
        for t in (*subs, *pubs):
            assert t in topic_table.BY_NAME, (node, t)
        for t in pubs:
            assert topic_table.BY_NAME[t].publisher == node, (node, t)


def test_orders_and_endpoints_derived_from_the_topic_table_are_the_hand_written_ones():
    """
    Check that the orders and endpoints derived from the topic table are the hand-written ones.

    bringup.graph derives them from topics.py; these literals are what they were when written by
    hand (a change shows in the params files, the progress line, the errors).
    """
    from continuum_control.bringup import graph

    assert graph.START_ORDER == ('recorder', 'trajectory', 'jacobian_estimator',
                                 'controller', 'plant')
    assert graph.STOP_ORDER == ('plant', 'controller', 'jacobian_estimator', 'trajectory',
                                'recorder')
    assert graph.ENDPOINTS == {
        'recorder': (topic_table.SUBSCRIPTIONS['recorder'], ('run_config',)),
        'trajectory': (topic_table.SUBSCRIPTIONS['trajectory'],
                       ('reference', 'reference_path')),
        'jacobian_estimator': (topic_table.SUBSCRIPTIONS['jacobian_estimator'],
                               ('jacobian_estimator/status', 'jacobian', 'stiffness')),
        'controller': (topic_table.SUBSCRIPTIONS['controller'],
                       ('command', 'controller/status', 'controller/phase')),
        'plant': (topic_table.SUBSCRIPTIONS['plant'],
                  ('joint_states', 'tip', 'ground_truth/tip', 'ground_truth/joint_states',
                   'backbone_load', 'backbone_shape', '/clock')),
    }
    assert list(graph.ENDPOINTS) == list(graph.START_ORDER)
    # every publisher of the table is a node of the graph, and every table topic is
    # published by one: the endpoints cover the whole table
    table = topic_table.TOPICS + topic_table.RUN_STATE
    assert {t.publisher for t in table} == set(graph.START_ORDER)
    assert sorted(t for _, pubs in graph.ENDPOINTS.values() for t in pubs) == sorted(
        t.name for t in table)
    # the rule's ends: the recorder publishes no pair of the start gate, the plant the most
    pairs = topic_table.matched_pairs()
    count = {n: sum(p == n for p, _, _ in pairs) for n in graph.START_ORDER}
    assert [count[n] for n in graph.START_ORDER] == sorted(count.values())
    assert count['recorder'] == 0 and count['plant'] == max(count.values())


@pytest.mark.processes
def test_bringup_fails_a_run_locked_out_by_a_gate_instead_of_waiting(tmp_path):
    """
    Check that the bringup fails a run a gate locked out instead of waiting.

    The surrogate driven below tension_sensor_min (measurements 10 steps late, the controller
    assumes none): before, every later measurement was refused, the graph held and the bringup
    waited for its time limit (90 s, step 27868 of 600). Now the controller's FAULT_REFUSED ends
    the run at step 213: exit 1, the reason names the gate.
    """
    pytest.importorskip('rclpy')
    code, out = _bringup_run(['--path', 'circle', '--max-steps', '600',
                              '--set', 'delay_steps=10', '--set', 'jacobian_init=surrogate',
                              '--timeout', '80', '--out', str(tmp_path)])
    assert code == 1, out
    assert 'circle: FAILED (controller fault at step 213: every measurement refused' in out
    assert 'tension_range: tension 1 = -1.93 N outside the sensor range' in out
    assert 'time limit' not in out
    assert not _processes_using(str(tmp_path)), 'processes left behind'


def test_a_config_file_setting_what_the_bringup_sets_per_run_is_told(tmp_path):
    """
    Check that ``--config`` settings the bringup sets per run are not taken, with a note.

    Issue 22: ``output_dir`` / ``run_name`` / ``run_id`` in ``--config`` were replaced
    silently; they are still not taken (the bringup sets them for every run), and a note
    says so.
    """
    from continuum_control import bringup
    from continuum_control.bringup.config import build_configs

    f = tmp_path / 'mine.yaml'
    f.write_text('recorder:\n  ros__parameters:\n    output_dir: /elsewhere\n'
                 '    run_name: fixed\nplant:\n  ros__parameters:\n    run_id: abc\n'
                 '    tau_max: 2.5\n')
    args = bringup.make_parser().parse_args(['--config', str(f), '--path', 'square'])
    cfgs, notes = build_configs(args)
    assert cfgs[0]['tau_max'] == 2.5
    note = [n for n in notes if 'not taken' in n]
    assert note and 'output_dir (--out)' in note[0] and 'run_id' in note[0] \
        and 'run_name' in note[0], notes
    args = bringup.make_parser().parse_args(['--path', 'square'])
    assert not [n for n in build_configs(args)[1] if 'not taken' in n]


def test_a_run_that_requires_enable_moves_once_the_bringup_enables_it(tmp_path):
    """
    Issue #23 item 4: ``require_enable`` holds every step until ``~/enable``.

    The bringup's ``--enable`` calls it once the graph is up and says so; the run completes.
    """
    pytest.importorskip('rclpy')
    code, out = _bringup_run(['--path', 'square', '--max-steps', '150', '--set',
                              'jacobian_init=surrogate', '--set', 'require_enable=true',
                              '--enable', '--out', str(tmp_path)])
    assert code == 0, out
    assert '/controller/enable: enabled: the robot moves from the next step' in out
    assert not _processes_using(str(tmp_path)), 'processes left behind'


def test_the_hardware_example_runs_against_the_simulated_robot_in_one_command(tmp_path):
    """
    Check that the hardware example runs against the simulated robot in one command.

    Issue #23: ``--robot-sim`` starts the simulated lab robot beside a hardware run (the example's
    topics, enable, a namespace of its own): the graph drives it to the end of the path (or, on a
    loaded machine, its probe measures a delay past probe_max_delay and the run ends FAILED,
    saying so), and no process is left (the robot stopped last). How well it tracks in realtime
    depends on the load (docs/HARDWARE.md).
    """
    pytest.importorskip('rclpy')
    code, out = _bringup_run(['--config', str(ROOT / 'config' / 'hardware_example.yaml'),
                              '--namespace', '/hw_test', '--enable', '--robot-sim',
                              '--path', 'square', '--max-steps', '150',
                              '--out', str(tmp_path)])
    assert 'enabled: the robot moves' in out, out[-3000:]
    # the run ends by itself: the path done, or (realtime on a loaded machine: the chain's
    # delay past probe_max_delay) a failed probe, said and scored FAILED, never as fine
    probe_failed = 'probe failed: ' in out
    assert 'done (path complete)' in out or probe_failed, out[-3000:]
    if probe_failed:
        assert code == 1 and 'FAILED' in out, out[-2000:]
    assert code in (0, 1), out[-2000:]          # 1: the scores (realtime, load)
    logs = next(tmp_path.glob('*/logs'))
    assert 'robot_sim: surrogate plant' in (logs / 'robot_sim.log').read_text()
    assert not _processes_using(str(tmp_path)), 'processes left behind'
