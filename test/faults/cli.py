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
Fault probes of the command line and the config handling (issue #9 item 5).

No traceback, no silent misread. Every refusal must be one short line on stderr with exit code 2,
before anything starts; every ``--config`` section that rcl would apply to a node applies, and two
sections that give one parameter different values are refused.

The probes call the real entry points (``main(argv)``) in this process, except the
node's own ``--ros-args --params-file`` (one process probe, two short node starts).
"""
from __future__ import annotations

import contextlib
import io
from pathlib import Path
import subprocess
import sys
import time
import traceback
from typing import Callable, Sequence

from . import check, Outcome, probe

AREA = 'cli'
ROOT = Path(__file__).resolve().parents[2]

#: longest stderr a refusal may print [characters] (the messages cut values to ~80)
MAX_ERR = 400


# --------------------------------------------------------------------------------------
# helpers (test_cli_errors.py uses them too)
# --------------------------------------------------------------------------------------

def run_main(main: Callable, argv: Sequence[str]) -> tuple[object, str, str | None]:
    """
    ``main(argv)`` with stdout/stderr captured.

    Exit code, stderr, the exception's last line when it raised instead of returning.
    """
    err, out = io.StringIO(), io.StringIO()
    code: object = None
    raised = None
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(list(argv))
        except SystemExit as e:
            code = e.code
        except Exception as e:  # a traceback is what the probes look for
            raised = f'{type(e).__name__}: {str(e)[:120]}'
            traceback.print_exc(file=err)
    return code, err.getvalue(), raised


def refusal(code: object, err: str, raised: str | None, mention: Sequence[str] = ()
            ) -> Outcome:
    """
    Return the safe outcome of a bad input.

    Exit 2, one line on stderr (short, no traceback) that names each of ``mention``.
    """
    lines = [ln for ln in err.splitlines() if ln.strip()]
    first = lines[0] if lines else ''
    if raised:
        return check(False, f'raised {raised}')
    ok = (code == 2 and len(lines) == 1 and 'Traceback' not in err and len(err) <= MAX_ERR
          and all(m in err for m in mention))
    missing = [m for m in mention if m not in err]
    return check(ok, f'exit {code}, {len(lines)} stderr line(s), {len(err)} chars'
                 + (f', missing {missing}' if missing else '') + f': {first[:140]}')


def refused(main: Callable, argv: Sequence[str], mention: Sequence[str] = ()) -> Outcome:
    return refusal(*run_main(main, argv), mention=mention)


def bomb_text(levels: int = 9, width: int = 9, flow: bool = False) -> str:
    """
    Return a billion-laughs document (``width ** levels`` nodes once expanded).

    ``flow``: one flow sequence (a ``--set`` value); else a params file whose controller section
    holds the anchors as parameters and ``tau_max`` as the last alias.
    """
    if flow:
        parts = ['&a0 [' + ', '.join(['lol'] * width) + ']']
        for i in range(1, levels):
            parts.append(f'&a{i} [' + ', '.join([f'*a{i - 1}'] * width) + ']')
        return '[' + ', '.join(parts) + ']'
    lines = ['controller:', '  ros__parameters:',
             '    l0: &a0 [' + ', '.join(['"lol"'] * width) + ']']
    for i in range(1, levels):
        lines.append(f'    l{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * width) + ']')
    lines.append(f'    tau_max: *a{levels - 1}')
    return '\n'.join(lines) + '\n'


def section(node: str, **values) -> str:
    body = ''.join(f'    {k}: {v}\n' for k, v in values.items())
    return f'{node}:\n  ros__parameters:\n{body}'


#: the bad params files: name -> (what it is, how to write it into a directory)
FILES: dict[str, tuple[str, Callable[[Path], Path]]] = {}


def _file(name: str, what: str):
    def deco(fn: Callable[[Path], str | bytes | None]):
        def make(d: Path) -> Path:
            p = d / f'{name}.yaml'
            data = fn(p)
            if isinstance(data, bytes):
                p.write_bytes(data)
            elif isinstance(data, str):
                p.write_text(data, encoding='utf-8')
            return p
        FILES[name] = (what, make)
        return fn
    return deco


_file('malformed', 'malformed YAML')(lambda p: 'controller:\n  ros__parameters:\n'
                                               '    tau_max: [2.0\n')
_file('deep', 'nested 5000 levels deep')(
    lambda p: 'controller:\n  ros__parameters:\n    tau_max: ' + '[' * 5000 + ']' * 5000 + '\n')
_file('bomb', 'a billion-laughs alias bomb')(lambda p: bomb_text())
_file('binary', 'binary bytes')(lambda p: bytes(range(256)) * 16)
_file('top-list', 'a list where the mapping of node names belongs')(
    lambda p: '- controller\n- plant\n')
_file('section-scalar', 'a scalar where a node section belongs')(lambda p: 'controller: 5\n')
_file('params-list', 'a ros__parameters that is a list')(
    lambda p: 'controller:\n  ros__parameters: [tau_max, 2.0]\n')
_file('empty', 'an empty file')(lambda p: '')
_file('utf16', 'UTF-16 text')(
    lambda p: section('controller', tau_max=2.0).encode('utf-16'))
_file('big', 'a 10 MB file')(lambda p: section('controller', tau_max=2.0)
                             + '# padding\n' * 1_000_000)
_file('typo-section', 'a section that names no node (contoller)')(
    lambda p: section('contoller', tau_max=2.0))
_file('unknown-key', 'a key that is not a parameter (tau_mx)')(
    lambda p: section('controller', tau_mx=2.0))
_file('duplicate-key', 'tau_max given twice in one section (YAML keeps the later)')(
    lambda p: section('controller', tau_max=2.0) + '    tau_max: 3.5\n')
_file('long-value', 'a 400 kB list as a value')(
    lambda p: section('controller', tau_max='[' + ', '.join(['0.5'] * 80_000) + ']'))


@_file('directory', 'a directory')
def _directory(p: Path) -> None:
    p.mkdir()


#: what each refusal must name besides the file
MENTION = {'typo-section': ('contoller',), 'directory': ('is a directory',),
           'unknown-key': ('tau_mx',), 'params-list': ('ros__parameters',),
           'long-value': ('tau_max',), 'duplicate-key': ('tau_max', 'given twice')}


def _bringup():
    from continuum_control import bringup
    return bringup.main


def _config_probe(name: str) -> None:
    what, make = FILES[name]

    @probe(AREA, f'config-{name}', f'bringup --config with {what}: one line naming the '
           'file, exit 2, nothing started')
    def run(tmp: Path) -> Outcome:
        f = make(tmp)
        out = tmp / 'bags'
        t0 = time.monotonic()
        res = refused(_bringup(), ['--config', str(f), '--out', str(out), '--path', 'circle'],
                      mention=(f.name, *MENTION.get(name, ())))
        ms = (time.monotonic() - t0) * 1e3
        if out.exists():
            return check(False, f'{out} was created; ' + res.observed)
        return check(res.ok, f'{res.observed} [{ms:.0f} ms]')


for _name in FILES:
    _config_probe(_name)


# --------------------------------------------------------------------------------------
# numeric options and output directories
# --------------------------------------------------------------------------------------

def _option_probe(name: str, argv: Sequence[str], mention: str, expected: str,
                  main: Callable[[], Callable] = _bringup) -> None:
    @probe(AREA, name, expected)
    def run(tmp: Path) -> Outcome:
        args = [a.replace('{tmp}', str(tmp)) for a in argv]
        return refused(main(), args, mention=(mention,))


for _opt, _val in (('--duration', 'nan'), ('--duration', 'inf'), ('--timeout', 'nan'),
                   ('--stall', 'nan'), ('--stall', '-1'), ('--rate', 'nan'),
                   ('--start-timeout', 'inf')):
    _option_probe(f'bringup{_opt}-{_val}', [_opt, _val, '--out', '{tmp}/bags'], _opt,
                  f'bringup {_opt} {_val}: refused with the rule, exit 2 (a NaN watchdog '
                  'would be off)')
_option_probe('bringup--gain-step-nan', ['--gain-step', '1.0', 'nan', '--out', '{tmp}/b'],
              '--gain-step', 'bringup --gain-step 1 nan: refused, exit 2')


def _out_file(tmp: Path) -> str:
    (tmp / 'afile').write_text('x')
    return str(tmp / 'afile')


@probe(AREA, 'bringup--out-regular-file', 'bringup --out FILE: one line, exit 2, nothing '
       'started')
def _out_regular(tmp: Path) -> Outcome:
    return refused(_bringup(), ['--out', _out_file(tmp), '--path', 'circle'], ('--out',))


@probe(AREA, 'bringup--out-under-a-file', 'bringup --out FILE/sub: one line, exit 2')
def _out_under(tmp: Path) -> Outcome:
    return refused(_bringup(), ['--out', _out_file(tmp) + '/sub', '--path', 'circle'],
                   ('--out',))


@probe(AREA, 'bringup--out-unwritable', 'bringup --out in a directory nobody can write '
       '(/proc/self): one line, exit 2, before any process starts')
def _out_unwritable(tmp: Path) -> Outcome:
    return refused(_bringup(), ['--out', '/proc/self/bags', '--path', 'circle'], ('--out',))


# --------------------------------------------------------------------------------------
# sections as rcl applies them, conflicts
# --------------------------------------------------------------------------------------

def _configs(tmp: Path, text: str, *extra: str):
    from continuum_control import bringup

    f = tmp / 'p.yaml'
    f.write_text(text)
    args = bringup.make_parser().parse_args(['--config', str(f), '--path', 'circle', *extra])
    return bringup.build_configs(args)[0][0]


@probe(AREA, 'star-section-applies', '/**: tau_max 2.9 applies (the controller runs with '
       '2.9, not the default 3.0)')
def _star(tmp: Path) -> Outcome:
    cfg = _configs(tmp, section('/**', tau_max=2.9))
    return check(cfg['tau_max'] == 2.9, f'tau_max = {cfg["tau_max"]}')


@probe(AREA, 'wildcard-node-section-applies', '/**/controller: and /*: sections apply to '
       'the node they match')
def _wild(tmp: Path) -> Outcome:
    cfg = _configs(tmp, section('/**/controller', tau_max=2.9) + section('/*', laps=2.0))
    return check(cfg['tau_max'] == 2.9 and cfg['laps'] == 2.0,
                 f'tau_max = {cfg["tau_max"]}, laps = {cfg["laps"]}')


@probe(AREA, 'namespaced-section', '/ns/controller: applies to the graph in /ns and is '
       'refused (applies to no node) for the graph in /')
def _ns(tmp: Path) -> Outcome:
    from continuum_control.cli import config as cli_config

    f = tmp / 'p.yaml'
    f.write_text(section('/ns/controller', tau_max=2.9))
    got = cli_config.file_values(f, '/ns')
    code, err, raised = run_main(_bringup(), ['--config', str(f), '--out', str(tmp / 'b')])
    res = refusal(code, err, raised, ('/ns/controller', 'no node'))
    return check(got == {'tau_max': 2.9} and res.ok, f'in /ns: {got}; in /: {res.observed}')


@probe(AREA, 'conflict-between-nodes', 'controller: tau_max 2.0 beside recorder: tau_max '
       '3.5 is refused naming both sections and values (was: ran with 3.5)')
def _conflict_nodes(tmp: Path) -> Outcome:
    f = tmp / 'p.yaml'
    f.write_text(section('controller', tau_max=2.0) + section('recorder', tau_max=3.5))
    return refused(_bringup(), ['--config', str(f), '--out', str(tmp / 'b')],
                   ("'controller'", "'recorder'", '2.0', '3.5', 'tau_max'))


@probe(AREA, 'conflict-star-and-node', '/**: tau_max 3.5 and controller: tau_max 2.0 (both '
       'apply to /controller) is refused naming both (rcl would keep the later one)')
def _conflict_star(tmp: Path) -> Outcome:
    f = tmp / 'p.yaml'
    f.write_text(section('controller', tau_max=2.0) + section('/**', tau_max=3.5))
    return refused(_bringup(), ['--config', str(f), '--out', str(tmp / 'b')],
                   ("'controller'", "'/**'", '2.0', '3.5'))


@probe(AREA, 'set-yaml-bomb', '--set tau_max=<billion laughs>: refused quickly with a '
       'short message, exit 2')
def _set_bomb(tmp: Path) -> Outcome:
    t0 = time.monotonic()
    res = refused(_bringup(), ['--set', 'tau_max=' + bomb_text(flow=True),
                               '--out', str(tmp / 'b')], ('--set tau_max',))
    return check(res.ok, f'{res.observed} [{(time.monotonic() - t0) * 1e3:.0f} ms]')


# --------------------------------------------------------------------------------------
# the other commands
# --------------------------------------------------------------------------------------

def _loop():
    from continuum_control.cli.loop import main
    return main


def _paper():
    from continuum_control.analysis.paper import main
    return main


def _analyze():
    from continuum_control.analysis.cli import main
    return main


def _report():
    from continuum_control.analysis.report import main
    return main


def _replay():
    from continuum_control.nodes.replay_node import main
    return main


def _topic():
    from continuum_control.cli.topic import main
    return main


@probe(AREA, 'loop-config-malformed', 'loop --config malformed.yaml: one line, exit 2')
def _loop_malformed(tmp: Path) -> Outcome:
    f = FILES['malformed'][1](tmp)
    return refused(_loop(), ['--config', str(f), '--quiet'], (f.name,))


_option_probe('loop--tip-noise-nan', ['--tip-noise', 'nan', '--quiet'], '--tip-noise',
              'loop --tip-noise nan: refused, exit 2', _loop)
_option_probe('paper_compare--tip-noise-inf', ['--tip-noise', 'inf', '--in-process'],
              '--tip-noise', 'paper_compare --tip-noise inf: one line, exit 2', _paper)
_option_probe('report--dpi-nan', ['nosuchbag', '--dpi', 'nan'], '--dpi',
              'report --dpi nan: one line, exit 2', _report)
_option_probe('replay--rate-nan', ['nosuchbag', '--rate', 'nan'], '--rate',
              'replay --rate nan: one line, exit 2 (was: a traceback)', _replay)
_option_probe('topic--timeout-nan', ['echo', 'tip', '--timeout', 'nan'], '--timeout',
              'topic echo --timeout nan: one line, exit 2', _topic)
_option_probe('topic--spin-time-nan', ['list', '--spin-time', 'nan'], '--spin-time',
              'topic list --spin-time nan: one line, exit 2 (was: no wait at all)', _topic)


@probe(AREA, 'paper_compare-config-bomb', 'paper_compare --config bomb.yaml: one line, '
       'exit 2')
def _paper_bomb(tmp: Path) -> Outcome:
    f = FILES['bomb'][1](tmp)
    return refused(_paper(), ['--config', str(f), '--in-process'], (f.name,))


@probe(AREA, 'paper_compare--out-regular-file', 'paper_compare --out FILE (graph runs): one '
       'line, exit 2, before bringup starts')
def _paper_out(tmp: Path) -> Outcome:
    return refused(_paper(), ['--out', _out_file(tmp)], ('--out',))


@probe(AREA, 'analyze--figures-regular-file', 'analyze BAG --figures FILE: one line, exit 2')
def _analyze_figures(tmp: Path) -> Outcome:
    return refused(_analyze(), [str(tmp / 'nosuchbag'), '--figures', _out_file(tmp)],
                   ('--figures',))


@probe(AREA, 'report--output-directory', 'report BAG -o DIR: one line, exit 2')
def _report_dir(tmp: Path) -> Outcome:
    return refused(_report(), [str(tmp / 'nosuchbag'), '-o', str(tmp)], ('--output',))


# --------------------------------------------------------------------------------------
# a node's own --ros-args --params-file (real processes)
# --------------------------------------------------------------------------------------

def node_refusal(tmp: Path, text: str, node: str = 'controller') -> tuple[Outcome, str]:
    """
    Start ``node`` as ``ros2 run`` does (``python -m``) with a params file holding ``text``.

    The outcome of its refusal (exit 2, one line of ours, no traceback).
    """
    from continuum_control.executables import EXECUTABLES

    f = tmp / f'{node}-{abs(hash(text)) % 10_000}.yaml'
    f.write_text(text)
    try:
        p = subprocess.run([sys.executable, '-m', EXECUTABLES[node].module, '--ros-args',
                            '--params-file', str(f)], cwd=ROOT, capture_output=True,
                           text=True, timeout=60)
    except subprocess.TimeoutExpired:
        return check(False, f'{node} still running after 60 s with {f.name}'), ''
    return refusal(p.returncode, p.stderr, None, (f.name,)), p.stderr


@probe(AREA, 'node-params-file', 'controller --ros-args --params-file with malformed YAML, '
       'conflicting sections or a list as ros__parameters: one line each, exit 2 (was: '
       'exit 0 with an rcl error, or ran with the later value)', processes=True)
def _node_files(tmp: Path) -> Outcome:
    seen = []
    for what, text in (('malformed', 'controller:\n  ros__parameters:\n    tau_max: [2.0\n'),
                       ('conflict', section('controller', tau_max=2.0)
                        + section('/**', tau_max=2.5)),
                       ('params-list', 'controller:\n  ros__parameters: [1, 2]\n')):
        res, _ = node_refusal(tmp, text)
        if not res.ok:
            return check(False, f'{what}: {res.observed}')
        seen.append(f'{what}: {res.observed.split(".yaml: ", 1)[-1][:45]}')
    return check(True, '; '.join(seen))
