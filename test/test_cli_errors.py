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
Bad command lines and config files: one line on stderr, exit code 2, no traceback.

This holds for every command; params-file sections apply as rcl applies them; conflicts are
refused.

The cases are those of the fault suite (``test/faults/cli.py``), run here against every
command that reads them, through the real entry points (``main(argv)``; a subprocess for
the console-script path).
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

from continuum_control.cli import config as cli_config
from continuum_control.core import params, paramsfile
from continuum_control.core.params import ConfigError
from faults.cli import bomb_text, FILES, MENTION, refusal, run_main, section
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _main(command: str):
    if command == 'bringup':
        from continuum_control.bringup import main
    elif command == 'loop':
        from continuum_control.cli.loop import main
    elif command == 'paper_compare':
        from continuum_control.analysis.paper import main
    elif command == 'analyze':
        from continuum_control.analysis.cli import main
    elif command == 'report':
        from continuum_control.analysis.report import main
    elif command == 'replay':
        from continuum_control.nodes.replay_node import main
    else:
        from continuum_control.cli.topic import main
    return main


def assert_refused(command: str, argv, *mention: str) -> str:
    code, err, raised = run_main(_main(command), argv)
    res = refusal(code, err, raised, mention)
    assert res.ok, f'{command} {" ".join(map(str, argv))[:200]}: {res.observed}'
    return err


# --------------------------------------------------------------------------------------
# config files, for every command that takes --config
# --------------------------------------------------------------------------------------

CONFIG_ARGS = {'bringup': ['--path', 'circle'], 'loop': ['--quiet', '--path', 'circle'],
               'paper_compare': ['--in-process']}


@pytest.mark.parametrize('command', sorted(CONFIG_ARGS))
@pytest.mark.parametrize('case', sorted(FILES))
def test_a_bad_config_file_is_one_line_and_exit_2(command, case, tmp_path):
    f = FILES[case][1](tmp_path)
    out = tmp_path / 'bags'
    extra = ['--out', str(out)] if command == 'bringup' else []
    assert_refused(command, ['--config', str(f), *CONFIG_ARGS[command], *extra],
                   f.name, *MENTION.get(case, ()))
    assert not out.exists()


@pytest.mark.parametrize('command', sorted(CONFIG_ARGS))
def test_a_yaml_bomb_in_set_is_refused_short(command):
    err = assert_refused(command, ['--set', 'tau_max=' + bomb_text(flow=True),
                                   *CONFIG_ARGS[command]], '--set tau_max', 'YAML nodes')
    assert len(err) < 200


def test_a_huge_value_gives_a_short_message():
    big = '[' + ', '.join(['0.5'] * 1500) + ']'
    err = assert_refused('loop', ['--set', f'tau_max={big}', '--quiet'], 'tau_max',
                         'expected float')
    assert len(err) < 300
    err = assert_refused('loop', ['--set', f'tau_max={"x" * 20_000}', '--quiet'], 'tau_max')
    assert len(err) < 300 and 'characters' in err


def test_a_parameter_set_twice_with_different_values_is_refused():
    assert_refused('loop', ['--set', 'tau_max=2', '--set', 'tau_max=2.5', '--quiet'],
                   '--set tau_max', 'given twice')
    assert cli_config.parse_set(['tau_max=2', 'tau_max=2.0']) == {'tau_max': 2.0}


def test_an_unknown_parameter_is_refused_with_a_suggestion(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text(section('controller', tau_mx=2.0))
    err = assert_refused('loop', ['--config', str(f), '--quiet'], 'tau_mx', 'unknown')
    assert 'did you mean tau_max' in err


def test_the_console_script_path_refuses_a_bomb_in_one_line(tmp_path):
    f = FILES['bomb'][1](tmp_path)
    p = subprocess.run([sys.executable, '-m', 'continuum_control.bringup', '--config', str(f),
                        '--out', str(tmp_path / 'bags')], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    res = refusal(p.returncode, p.stderr, None, (f.name,))
    assert res.ok, res.observed
    assert not (tmp_path / 'bags').exists()


# --------------------------------------------------------------------------------------
# numeric options: one shared type, finite and in range
# --------------------------------------------------------------------------------------

NUMERIC = [
    ('bringup', ['--duration', 'nan']), ('bringup', ['--duration', 'inf']),
    ('bringup', ['--duration', '-1']), ('bringup', ['--timeout', 'nan']),
    ('bringup', ['--timeout', '-5']), ('bringup', ['--timeout', 'inf']),
    ('bringup', ['--stall', 'nan']), ('bringup', ['--stall', '0']),
    ('bringup', ['--start-timeout', 'nan']), ('bringup', ['--rate', 'nan']),
    ('bringup', ['--rate', '-100']), ('bringup', ['--rate', 'fast']),
    ('bringup', ['--max-steps', '1e3']), ('bringup', ['--delay', '-1']),
    ('bringup', ['--tip-noise', 'nan']), ('bringup', ['--tension-noise', 'inf']),
    ('bringup', ['--backlash', '-0.1']), ('bringup', ['--gain-step', 'nan', '2']),
    ('loop', ['--tip-noise', 'nan']), ('paper_compare', ['--tip-noise', 'inf']),
    ('report', ['bag', '--dpi', 'nan']), ('report', ['bag', '--dpi', '5']),
    ('replay', ['bag', '--rate', 'nan']), ('replay', ['bag', '--rate', '-1']),
    ('replay', ['bag', '--delay', 'inf']),
    ('topic', ['echo', 'tip', '--timeout', 'nan']), ('topic', ['hz', 'tip', '--window', '0']),
    ('topic', ['echo', 'tip', '--count', '-1']), ('topic', ['list', '--spin-time', 'nan']),
    ('topic', ['echo', 'tip', '--truncate-length', 'inf']),
]


@pytest.mark.parametrize('command,argv', NUMERIC, ids=[f'{c}{" ".join(a)}' for c, a in NUMERIC])
def test_a_bad_number_is_one_line_and_exit_2(command, argv, tmp_path):
    option = next(a for a in argv if a.startswith('--'))
    extra = ['--out', str(tmp_path / 'b')] if command == 'bringup' else []
    assert_refused(command, [*argv, *extra], option, repr(argv[argv.index(option) + 1]))


def test_the_number_type_states_the_rule():
    t = cli_config.number(0.0, 10.0, low_open=True)
    assert t('2.5') == 2.5 and t('10') == 10.0
    for bad, rule in (('0', '(0, 10]'), ('nan', 'finite'), ('1e400', 'finite'),
                      ('11', '(0, 10]'), ('x' * 500, 'expected a finite number')):
        with pytest.raises(Exception) as e:
            t(bad)
        assert rule in str(e.value) and len(str(e.value)) < 150
    assert cli_config.number(1, integer=True)('7') == 7
    with pytest.raises(Exception, match='integer'):
        cli_config.number(1, integer=True)('7.5')


def test_good_options_still_parse():
    from continuum_control import bringup

    a = bringup.make_parser().parse_args(['--duration', '2.5', '--timeout', '30',
                                          '--stall', '5', '--rate', '200'])
    assert (a.duration, a.timeout, a.stall, a.rate) == (2.5, 30.0, 5.0, 200.0)


# --------------------------------------------------------------------------------------
# output paths
# --------------------------------------------------------------------------------------

def test_out_that_cannot_be_a_directory_is_refused_before_anything_starts(tmp_path):
    f = tmp_path / 'afile'
    f.write_text('x')
    for out in (f, f / 'sub', Path('/proc/self/bags')):
        assert_refused('bringup', ['--out', str(out), '--path', 'circle'], '--out')
        assert_refused('paper_compare', ['--out', str(out)], '--out')
    assert_refused('analyze', [str(tmp_path / 'nobag'), '--figures', str(f)], '--figures')
    assert_refused('report', [str(tmp_path / 'nobag'), '-o', str(tmp_path)], '--output')
    assert_refused('report', [str(tmp_path / 'nobag'), '-o', str(f / 'r.html')], '--output')
    assert f.read_text() == 'x'


def test_a_fifo_as_config_is_refused_without_blocking(tmp_path):
    import os

    fifo = tmp_path / 'fifo.yaml'
    os.mkfifo(fifo)
    assert_refused('loop', ['--config', str(fifo), '--quiet'], 'fifo.yaml',
                   'not a regular file')
    assert_refused('replay', ['bag', '--ros-args', '--params-file', str(fifo)],
                   'fifo.yaml', 'not a regular file')


def test_out_check_accepts_a_new_directory_and_creates_nothing(tmp_path):
    assert cli_config.check_out_dir(tmp_path / 'a' / 'b') == tmp_path / 'a' / 'b'
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not hasattr(sys, 'getrefcount') or __import__('os').geteuid() == 0,
                    reason='root writes into a read-only directory')
def test_a_read_only_out_is_refused(tmp_path):
    ro = tmp_path / 'ro'
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert_refused('bringup', ['--out', str(ro / 'bags')], '--out', 'cannot write')
    finally:
        ro.chmod(0o755)


# --------------------------------------------------------------------------------------
# sections as rcl applies them; conflicts refused
# --------------------------------------------------------------------------------------

def _write(tmp_path: Path, text: str) -> Path:
    f = tmp_path / 'p.yaml'
    f.write_text(text)
    return f


def test_star_and_wildcard_sections_apply(tmp_path):
    f = _write(tmp_path, section('/**', laps=2.0) + section('/**/controller', tau_max=2.9)
               + section('/*', tau_min=0.4) + section('plant', seed=7))
    assert cli_config.file_values(f) == {'laps': 2.0, 'tau_max': 2.9, 'tau_min': 0.4, 'seed': 7}
    per_node = paramsfile.load_yaml(f)
    assert per_node['plant'] == {'laps': 2.0, 'tau_min': 0.4, 'seed': 7}
    assert per_node['controller'] == {'laps': 2.0, 'tau_max': 2.9, 'tau_min': 0.4}


def test_nested_namespaces_and_names_apply_in_their_namespace(tmp_path):
    f = _write(tmp_path, 'ns:\n  controller:\n    ros__parameters:\n      tau_max: 2.9\n'
               + section('/ns/*', laps=2.0))
    assert cli_config.file_values(f, '/ns') == {'tau_max': 2.9, 'laps': 2.0}
    with pytest.raises(ConfigError, match="'ns/controller' applies to no node"):
        cli_config.file_values(f)


def test_the_same_value_in_two_sections_is_no_conflict(tmp_path):
    f = _write(tmp_path, section('controller', tau_max=2.0) + section('recorder', tau_max=2)
               + section('/**', rate=100.0))
    assert cli_config.file_values(f) == {'tau_max': 2.0, 'rate': 100.0}


@pytest.mark.parametrize('text,names', [
    (section('controller', tau_max=2.0) + section('recorder', tau_max=3.5),
     ("'controller'", "'recorder'", '2.0', '3.5')),
    (section('/**', tau_max=3.5) + section('controller', tau_max=2.0),
     ("'/**'", "'controller'", 'both apply to node /controller')),
    (section('controller', tau_max=2.0) + section('/controller', tau_max=2.5),
     ("'controller'", "'/controller'")),
    (section('plant', rate=100.0) + section('trajectory', rate=200.0),
     ("'plant'", "'trajectory'", 'rate')),
], ids=['two-nodes', 'star-and-node', 'two-spellings', 'rate-per-node'])
def test_conflicting_sections_are_refused_naming_both(tmp_path, text, names):
    f = _write(tmp_path, text)
    assert_refused('bringup', ['--config', str(f), '--out', str(tmp_path / 'b')], *names)


def test_a_run_params_file_reads_back_as_its_config(tmp_path):
    from continuum_control import bringup

    cfg = params.validate({'tau_max': 2.7, 'laps': 2.0})
    f = tmp_path / 'params.yaml'
    import yaml
    f.write_text(yaml.safe_dump(bringup.params_document(cfg, tmp_path, 'r', ['recorder'])))
    assert params.validate(cli_config.file_values(f)) == cfg


def test_sections_apply_as_rclpy_applies_them(tmp_path, ros_context):
    """Our reading of a (conflict-free) file matches the overrides rclpy gives a node."""
    import rclpy
    from rclpy.node import Node

    text = (section('/**', laps=2.0) + section('/**/controller', tau_max=2.9)
            + section('/*', tau_min=0.4) + section('/ns/controller', seed=3)
            + 'ns:\n  plant:\n    ros__parameters:\n      backlash: 0.001\n'
            + section('/ns/*', rate=50.0) + section('controller', path_size=0.05))
    f = _write(tmp_path, text)
    ctx = rclpy.context.Context()
    rclpy.init(args=['x', '--ros-args', '--params-file', str(f)], context=ctx)
    try:
        sections = paramsfile.read_sections(f)
        for ns in ('/', '/ns'):
            for name in ('controller', 'plant'):
                node = Node(name, namespace=ns, context=ctx)
                try:
                    theirs = {k: p.value for k, p in node._parameter_overrides.items()}
                finally:
                    node.destroy_node()
                ours, _ = paramsfile.node_values(sections, paramsfile.fqn(name, ns))
                assert ours == theirs, (ns, name)
    finally:
        rclpy.try_shutdown(context=ctx)


def test_section_names_rcl_refuses_are_refused(tmp_path):
    f = _write(tmp_path, section('/**/c*', tau_max=2.0))
    assert_refused('loop', ['--config', str(f), '--quiet'], 'c*', 'not a node name')


# --------------------------------------------------------------------------------------
# a node's --ros-args --params-file
# --------------------------------------------------------------------------------------

def test_params_files_are_checked_with_the_node_name_and_remaps(tmp_path):
    f = _write(tmp_path, section('/x/ctl', tau_max=2.0) + section('/**', tau_max=2.5))
    argv = ['prog', '--ros-args', '--params-file', str(f)]
    cli_config.check_params_files(argv, 'controller')                 # /controller: fine
    with pytest.raises(ConfigError, match="'/x/ctl' but 2.5 in section '/\\*\\*'"):
        cli_config.check_params_files([*argv, '-r', '__ns:=/x', '-r', '__node:=ctl'],
                                      'controller')
    assert cli_config.params_files(['p', '--params-file', 'a', '--ros-args', '--params-file',
                                    'b', '--', '--params-file', 'c']) == ['b']
    with pytest.raises(ConfigError, match='no such file'):
        cli_config.check_params_files(['p', '--ros-args', '--params-file',
                                       str(tmp_path / 'none.yaml')])


def test_node_of_names_the_executable_of_a_node_class():
    from continuum_control.nodes.controller_node import ControllerNode

    assert cli_config.node_of(ControllerNode) == 'controller'
    assert cli_config.node_of(lambda: None) is None


@pytest.mark.ros
def test_a_node_refuses_a_bad_params_file_in_one_line(tmp_path):
    from faults.cli import node_refusal

    res, err = node_refusal(tmp_path, bomb_text())
    assert res.ok, res.observed
    assert 'YAML nodes' in err


@pytest.mark.processes
@pytest.mark.parametrize('sig, word', [(2, 'interrupted'), (15, 'terminated')])
@pytest.mark.parametrize('name', ['analyze', 'report', 'bringup'])
def test_commands_stop_on_a_signal_in_their_imports_with_one_line(tmp_path, name, sig, word):
    """
    Check that a signal in a command's imports stops it with one line.

    Issue 22: Ctrl-C (or SIGTERM) from the first import on gives one line, exit 130 (143 for
    SIGTERM to analyze / report, which have nothing to finalise; the bringup's is 130 always), no
    traceback; SIGINT inherited as ignored (a background job) too.
    """
    import signal

    from continuum_control.quiet import COMMANDS
    from test_node_signals import _wait_mapped

    module, term_code = COMMANDS[name]
    code = 130 if sig == 2 else term_code
    args = [sys.executable, '-m', module]
    if name != 'bringup':
        args.append(str(ROOT / 'bags' / 'sample'))
    if name != 'analyze':
        args += ['--out', str(tmp_path / 'out')]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        assert _wait_mapped(proc.pid, '/numpy/')
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, (out, err)
    assert err.strip().splitlines()[-1] == f'{name}: {word}' and 'Traceback' not in err, err


def test_an_output_directory_that_is_a_dangling_link_is_refused_in_one_line(tmp_path):
    """
    Check that an ``--out`` that is a dangling symbolic link is refused in one line.

    Issue 22: ``--out`` as a symbolic link to nothing was a FileExistsError from deep in the
    bringup; now one line naming the link and its target, exit 2 before anything.
    """
    link = tmp_path / 'out'
    link.symlink_to(tmp_path / 'gone')
    with pytest.raises(cli_config.ConfigError, match='a symbolic link to .*gone, which does '
                       'not exist'):
        cli_config.check_out_dir(link)
    (tmp_path / 'gone').mkdir()
    assert cli_config.check_out_dir(link) == link       # a link to a directory is fine
