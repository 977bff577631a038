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
``launch/bringup.launch.py`` through the real launch stack, end to end.

On a ROS 2 install ``launch`` and ``launch_ros`` are there; in the pip venv they come from
``../shared/launchkit`` (ROS 2 Jazzy's own launch, launch_ros, built for these wheels;
``CC_LAUNCHKIT`` names another copy). Each launch runs in its own process the way
``ros2 launch`` runs it (``LaunchService.run``), against a package prefix made in the
test's directory (ament index entry, ``share/continuum_control/{launch,config}``, and
``lib/continuum_control/<executable>`` scripts that start this checkout's modules with this
Python), so the test does not depend on how the package was installed (pip venv, colcon).
launch_ros hands each node its overrides through its own temporary params file, so the
nodes see exactly what they see under ``ros2 launch``.

The plan (which node gets which override, the checks before start, the exit rules) is
tested in milliseconds in ``test_launch_plan.py``.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import textwrap
import time

from continuum_control import launch_plan
from continuum_control.core import params, paramsfile
from continuum_control.executables import NODES
import numpy as np
import procs  # test/procs.py
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'launch' / 'bringup.launch.py'
HARDWARE_LAUNCH = ROOT / 'launch' / 'hardware.launch.py'
#: a launch that has not ended by then is a hang (a slow machine is far faster)
HANG = 600.0

RUNNER = textwrap.dedent("""
    import sys
    import rclpy  # noqa: F401  (the message libraries of launch_ros find rclpy's)
    from launch import LaunchService
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    args = [tuple(a.split(':=', 1)) for a in sys.argv[2:]]
    ls = LaunchService()
    ls.include_launch_description(IncludeLaunchDescription(
        PythonLaunchDescriptionSource(sys.argv[1]), launch_arguments=args))
    sys.exit(ls.run())
""")


def _kit() -> Path | None:
    """Return the launchkit, or None where launch_ros is installed (a ROS 2 install)."""
    try:
        import launch_ros  # noqa: F401
        return None
    except ImportError:
        pass
    kit = Path(os.environ.get('CC_LAUNCHKIT') or ROOT.parent / 'shared' / 'launchkit')
    if not (kit / 'python' / 'launch_ros').is_dir():
        if os.environ.get('CI'):
            pytest.fail(f'no launch_ros and no launchkit at {kit}: CI must test the launch '
                        'file with the real launch stack')
        pytest.skip(f'no launch_ros installed and no launchkit at {kit}')
    return kit


@pytest.fixture(scope='module')
def launch_env(tmp_path_factory):
    """
    Return the environment of a launch.

    It holds the prefix (ament index, share/, lib/) and the paths of the launch stack.
    """
    pytest.importorskip('rclpy')
    kit = _kit()
    prefix = tmp_path_factory.mktemp('prefix')
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True)
    (index / 'continuum_control').write_text('')
    share = prefix / 'share' / 'continuum_control'
    share.mkdir()
    (share / 'launch').symlink_to(ROOT / 'launch')
    (share / 'config').symlink_to(ROOT / 'config')
    lib = prefix / 'lib' / 'continuum_control'
    lib.mkdir(parents=True)
    for name, exe in NODES.items():
        script = lib / name
        script.write_text(f'#!{sys.executable}\nimport sys\nfrom {exe.module} import '
                          f'{exe.function}\nsys.exit({exe.function}())\n')
        script.chmod(0o755)
    env = dict(os.environ)
    paths = [str(ROOT)] + ([str(kit / 'python')] if kit else [])
    env['PYTHONPATH'] = os.pathsep.join([*paths, *filter(None, [env.get('PYTHONPATH')])])
    if kit:
        env['LD_LIBRARY_PATH'] = os.pathsep.join(
            [str(kit / 'lib'), *filter(None, [env.get('LD_LIBRARY_PATH')])])
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        [str(prefix), sys.prefix, *filter(None, [env.get('AMENT_PREFIX_PATH')])])
    env['ROS_LOG_DIR'] = str(tmp_path_factory.mktemp('roslog'))
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _start(env, out: Path, *args: str, launch: Path = LAUNCH) -> subprocess.Popen:
    out.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(
        [sys.executable, '-c', RUNNER, str(launch), *args], cwd=out, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)


def _finish(proc: subprocess.Popen, timeout: float = HANG) -> tuple[int, str]:
    try:
        text, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        text, _ = proc.communicate()
        pytest.fail(f'the launch hung for {timeout:.0f} s:\n{text[-4000:]}')
    return proc.returncode, text


def _launch(env, out: Path, *args: str) -> tuple[int, str]:
    return _finish(_start(env, out, f'output_dir:={out / "bags"}', *args))


def _bag(out: Path) -> Path:
    bags = [d for d in (out / 'bags').iterdir() if d.is_dir()]
    assert len(bags) == 1, bags
    return bags[0]


def _lost_by_asyncio(text: str) -> set[str]:
    """
    Return the pids whose exit status launch's asyncio child watcher lost.

    Launch names such a pid in "Unknown child process pid P, will report returncode 255": another
    waitpid reaped it first, a race inside launch / asyncio seen under heavy load, about 1 in 30
    launches at a load of 5. Launch then says the process died with 255, which is no exit of the
    node's.
    """
    return set(re.findall(r'Unknown child process pid (\d+), will report returncode 255',
                          text))


def _deaths(text: str) -> list[str]:
    """Return the 'process has died' lines of ``text``, but those of :func:`_lost_by_asyncio`."""
    lost = _lost_by_asyncio(text)
    return [ln for ln in text.splitlines() if 'process has died' in ln
            and not any(f'[pid {p}, exit code 255' in ln for p in lost)]


def _clean_end(code: int, text: str) -> None:
    """Exit 0, the run done, every node ended cleanly."""
    assert code == 0, text[-4000:]
    assert launch_plan.DONE_MESSAGE in text, text[-4000:]
    assert 'process has died' not in text, text[-4000:]
    assert 'Traceback' not in text, text[-4000:]
    assert text.count('process has finished cleanly') == len(launch_plan.NODES), text[-3000:]


def _score(bag: Path):
    from continuum_control.analysis import runs

    run = runs.load_run(bag, warn=False)
    assert run.missing == [], run.notes
    return run


@pytest.mark.processes
def test_launch_defaults_runs_records_and_scores_the_circle(launch_env, tmp_path):
    """
    Check that the launch with no argument runs, records and scores the circle.

    It runs the package's defaults.yaml, the surrogate on the circle: the README's scores
    (deviation mean 0.004 mm), every node's end clean.
    """
    code, text = _launch(launch_env, tmp_path)
    _clean_end(code, text)
    run = _score(_bag(tmp_path))
    cfg = run.cfg
    assert (cfg['plant'], cfg['path'], cfg['timing']) == ('surrogate', 'circle', 'lockstep')
    s = run.score
    assert s.converged and s.tension_violations == 0
    assert f'{s.deviation.mean:.3f}' == '0.004', s.deviation
    # the plant waited for the four others (its wait_for_nodes survived launch_ros's file)
    assert 'waiting for the graph before publishing measurement 0' in text


@pytest.mark.processes
def test_launch_path_argument_overrides_the_file(launch_env, tmp_path):
    code, text = _launch(launch_env, tmp_path, 'path:=pentagon')
    _clean_end(code, text)
    run = _score(_bag(tmp_path))
    assert run.cfg['path'] == 'pentagon' and run.score.converged


@pytest.mark.processes
def test_launch_custom_params_file_holds_where_no_argument_is_given(launch_env, tmp_path):
    """
    Check that a custom params file holds where no argument is given.

    A user's file (mechanics plant with measured K, square, a lower tau_max, 200 steps) with
    no plant/path argument: the file's values run, on every node, in a namespace.
    """
    cfg = params.validate({'plant': 'mechanics', 'estimate_stiffness': True,
                           'path': 'square', 'tau_max': 2.8, 'max_steps': 200})
    f = tmp_path / 'mine.yaml'
    f.write_text(yaml.safe_dump({f'/**/{n}': s for n, s in
                                 paramsfile.to_yaml_sections(cfg).items()}))
    code, text = _launch(launch_env, tmp_path, f'params_file:={f}', 'namespace:=labA')
    _clean_end(code, text)
    bag = _bag(tmp_path)
    run = _score(bag)
    assert (run.cfg['plant'], run.cfg['path'], run.cfg['tau_max']) == ('mechanics', 'square',
                                                                       2.8)
    assert run.score.steps == 200 and run.score.converged
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    names = {t['topic_metadata']['name'] for t in info['topics_with_message_count']}
    assert {'/labA/tip', '/labA/command'} <= names and '/tip' not in names, names


@pytest.mark.processes
@pytest.mark.parametrize('config, args, path', [
    ('spatial_4tendon.yaml', ('path:=helix',), 'helix'),
    ('spatial_3tendon.yaml', (), 'square'),
])
def test_launch_spatial_files_record_the_spatial_run(launch_env, tmp_path, config, args, path):
    """
    Check that both shipped spatial files run and record the spatial run.

    Each runs the file's robot (4 or 3 tendons, mechanics plant) without plant:=, the recorder
    configured (it records the spatial run).
    """
    f = ROOT / 'config' / config
    code, text = _launch(launch_env, tmp_path, f'params_file:={f}', *args)
    _clean_end(code, text)
    run = _score(_bag(tmp_path))
    cfg = run.cfg
    assert cfg.spatial and cfg['plant'] == 'mechanics' and cfg['path'] == path
    assert cfg.n_tendons == (4 if '4' in config else 3)
    s = run.score
    assert s.converged and s.tension_violations == 0 and s.deviation.mean < 0.2, s.deviation


@pytest.mark.processes
def test_hardware_launch_runs_the_graph_against_a_simulated_lab_robot(launch_env, tmp_path):
    """
    Check that the hardware launch runs the graph against a simulated lab robot.

    The launch is hardware.launch.py with the shipped hardware example, robot_sim:=surrogate and
    enable:=true: the simulated robot in the root namespace behind its standard topics, the graph
    in /continuum (plant = hardware, realtime), the run done, recorded and the robot moved; every
    process ends cleanly. (How well it tracks depends on the machine's load in realtime:
    benchmarks/bench_hardware.py measures the chain.)
    """
    code, text = _finish(_start(launch_env, tmp_path, f'output_dir:={tmp_path / "bags"}',
                                'robot_sim:=surrogate', 'enable:=true',
                                launch=HARDWARE_LAUNCH))
    assert 'Traceback' not in text, text[-4000:]
    if code == 1 and 'controller ended (exit code 1) before the run was done' in text \
            and 'probe' in text.split('controller ended (exit code 1)', 1)[1]:
        # realtime on a loaded machine: the chain's delay past probe_max_delay. The launch
        # ends with the controller's reason, as it must; nothing more to check of the run
        return
    assert code == 0, text[-4000:]
    assert launch_plan.DONE_MESSAGE in text, text[-4000:]
    assert 'robot_sim: surrogate plant' in text, text[-3000:]
    assert text.count('process has finished cleanly') == len(launch_plan.NODES) + 1, \
        text[-3000:]
    from continuum_control.analysis import runs

    bag = _bag(tmp_path)
    run = runs.load_run(bag, warn=False)
    assert (run.cfg['plant'], run.cfg['timing']) == ('hardware', 'realtime')
    assert run.cfg['require_enable'] is False
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    names = {t['topic_metadata']['name'] for t in info['topics_with_message_count']}
    assert {'/continuum/tip', '/continuum/command'} <= names and '/tip' not in names, names
    x = run.log.x[run.log.tracking]
    lateral = x[np.isfinite(x[:, 0]), 0]   # (a realtime bag may miss steps under load)
    assert len(lateral) > 10 and float(np.ptp(lateral)) > 0.001   # it moved the robot


@pytest.mark.processes
def test_launch_refuses_a_bad_argument_before_any_node_starts(launch_env, tmp_path):
    code, text = _launch(launch_env, tmp_path, 'path:=helix')
    assert code == 1, text
    assert 'path = helix: a 3-D path, needs task_space = spatial' in text
    assert 'process started' not in text
    code, text = _launch(launch_env, tmp_path, 'plant:=spring')
    assert code == 1 and 'launch argument plant:=spring: not one of' in text, text


@pytest.mark.processes
def test_a_node_that_ends_early_ends_the_launch_with_its_reason(launch_env, tmp_path):
    """
    The recorder cannot write its bag (output_dir is a file).

    It exits, the launch ends at once with exit 1 and the recorder's reason, and no node is left.
    """
    blocker = tmp_path / 'not_a_dir'
    blocker.write_text('')
    t0 = time.monotonic()
    code, text = _finish(_start(launch_env, tmp_path, f'output_dir:={blocker}'))
    assert code == 1, text[-3000:]
    assert 'recorder ended (exit code' in text and 'before the run was done' in text, text
    assert launch_plan.DONE_MESSAGE not in text
    assert time.monotonic() - t0 < HANG


@pytest.mark.processes
def test_a_controller_fault_ends_the_launch_with_exit_1_and_the_reason(launch_env, tmp_path):
    """
    Check that a controller fault ends the launch with exit 1 and the reason.

    The surrogate read below tension_sensor_min (measurements 10 steps late, the controller
    assumes none): the controller's FAULT_REFUSED at step 213 held the launch for ever; now the
    controller ends (exit_when_done: exit 1) and the launch with it.
    """
    cfg = params.validate({'delay_steps': 10, 'jacobian_init': 'surrogate', 'max_steps': 600})
    f = tmp_path / 'late.yaml'
    f.write_text(yaml.safe_dump({f'/**/{n}': s for n, s in
                                 paramsfile.to_yaml_sections(cfg).items()}))
    code, text = _launch(launch_env, tmp_path, f'params_file:={f}')
    assert code == 1, text[-3000:]
    assert 'controller ended (exit code 1) before the run was done: fatal: the run failed: ' \
        in text, text[-3000:]
    assert 'tension_range' in text and launch_plan.DONE_MESSAGE not in text
    assert (_bag(tmp_path) / 'metadata.yaml').exists()   # the bag closed


def _wait_for(proc: subprocess.Popen, lines: list[str], needle: str, timeout: float) -> bool:
    """
    Read the launch's output into ``lines`` until ``needle`` shows or the launch ends.

    Return True when ``needle`` showed, False when the launch ended or ``timeout`` passed.
    """
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if not sel.select(timeout=1.0):
            continue
        line = proc.stdout.readline()
        if not line:
            return False
        lines.append(line)
        if needle in line:
            return True
    return False


_descendants = procs.descendants


def _nodes_importing(pid: int) -> bool:
    """
    Tell whether every node process of the launch ``pid`` is past the interpreter's start-up.

    Past it, numpy is mapped (imported after the package's quiet start-up is in place), so a
    signal now lands in code of ours.
    """
    nodes = []
    for p in _descendants(pid):
        words = procs.cmdline(p)
        if words is None:
            return False
        if any('lib/continuum_control/' in w for w in words):
            m = procs.maps(p)
            if m is None:
                return False
            nodes.append(m)
    return len(nodes) == len(launch_plan.NODES) and all('_multiarray_umath' in m for m in nodes)


def _wait_until(cond, timeout: float, poll: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(poll)
    return False


@pytest.mark.processes
@pytest.mark.parametrize('phase, needle, sigints', [
    ('start-up', '[plant-5]: process started with pid', 1),
    ('probe', 'waiting for the graph before publishing measurement 0', 2),
    ('tracking', 'probe complete at step', 1),
    ('tracking', 'probe complete at step', 2),
])
def test_ctrl_c_at_any_phase_ends_every_node_cleanly(launch_env, tmp_path, phase, needle,
                                                     sigints):
    """
    Check that a terminal's Ctrl-C at any phase ends every node cleanly.

    A terminal's Ctrl-C is SIGINT to the whole process group (launch and every node), once or
    twice; every node exits 0 (no 'process has died'), no traceback, the bag closed.
    """
    proc = _start(launch_env, tmp_path, f'output_dir:={tmp_path / "bags"}')
    lines: list[str] = []
    try:
        assert _wait_for(proc, lines, needle, HANG), ''.join(lines)[-3000:]
        if phase == 'start-up':   # the nodes' imports, not the interpreter's own start-up
            _wait_for(proc, lines, 'never shows', 0.2)   # (site, .pth files: no code of ours)
            assert _wait_until(lambda: _nodes_importing(proc.pid), HANG), ''.join(lines)
        if phase == 'tracking':   # well inside tracking
            _wait_for(proc, lines, 'never shows', 1.0)
        for i in range(sigints):
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.3)
        code, rest = _finish(proc)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    text = ''.join(lines) + rest
    lost = _lost_by_asyncio(text)
    assert _deaths(text) == [], text[-4000:]
    assert 'Traceback' not in text and 'KeyboardInterrupt' not in text, text[-4000:]
    started = text.count('process started with pid')
    assert text.count('process has finished cleanly') + len(lost) == started, text[-4000:]
    bags = list((tmp_path / 'bags').glob('*/metadata.yaml')) if (tmp_path / 'bags').exists() \
        else []
    if phase == 'tracking':
        assert bags, text[-3000:]
