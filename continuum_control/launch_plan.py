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
What ``launch/bringup.launch.py`` gives each node, decided here without ``launch``.

The launch file only turns the launch arguments into strings and hands them to
:func:`plan`; everything it decides (which node gets which override, what a bad argument
or a params file that breaks a rule says, how a node's exit ends the launch) is here, so
that a test checks it in milliseconds and ``ros2 launch`` and the tests run the same code.

Rules:

- a launch argument (``plant``, ``path``, ``timing``, ``output_dir``) overrides the params
  file only when it is given (an empty string is "not given": the file's value, else the
  table's default); it goes to every node that declares the parameter;
- the params file and the given arguments are checked together, before any node starts
  (one :class:`~continuum_control.core.params.ConfigError`, e.g. ``path:=helix`` with a
  planar file);
- the recorder gets the whole table as the graph will run it (the file's values merged
  over every node's section, the arguments on top), so a file without a ``recorder``
  section records what the other nodes run; plus ``output_dir`` when given and always
  ``run_name`` (empty: a new bag directory; a run's own ``params.yaml`` names its bag,
  which a new launch must not reuse);
- the controller ends itself when the path is done (``exit_when_done``); the plant waits
  for the four others before its first measurement (``wait_for_nodes``); every control node
  carries the launch's ``run_id``;
- ``robot_sim`` (a simulated plant's name, ``plant = hardware`` only): the simulated lab
  robot is started too (:data:`ROBOT_SIM`, in the root namespace, as a driver's topics
  are), with the params file and ``sim_plant``; ``enable`` (``true``): the operator
  enables the robot at start (the controller's ``require_enable`` off).
"""
from __future__ import annotations

import re
from typing import Any

from continuum_control.core import params, paramsfile
from continuum_control.core.params import ConfigError, PARAMS

#: the nodes of the graph, in the order the launch starts them (the plant last: it waits)
NODES = ('recorder', 'trajectory', 'jacobian_estimator', 'controller', 'plant')
#: the launch arguments that are table parameters (given: they override the file)
TABLE_ARGUMENTS = ('plant', 'path', 'timing')
#: the simulated lab robot's node (``robot_sim``: started beside the graph when given)
ROBOT_SIM = 'robot_sim'
#: the launch's truth values
_TRUE, _FALSE = ('true', '1', 'yes', 'on'), ('false', '0', 'no', 'off', '')
#: printed when the run ends (the controller exited 0: the path is done)
DONE_MESSAGE = ('run done: score it with ros2 run continuum_control analyze <bag> '
                '(the newest directory under output_dir)')

_ANSI = re.compile(r'\x1b\[[0-9;]*[A-Za-z]')


def _plain(value: Any) -> Any:
    """Return a value as launch_ros takes it (a list for a tuple)."""
    return list(value) if isinstance(value, tuple) else value


def plan(params_file: str, *, namespace: str = '', run_id: str = '',
         output_dir: str = '', run_name: str = '', robot_sim: str = '', enable: str = '',
         **arguments: str) -> dict[str, dict[str, Any]]:
    """
    Return the parameter overrides of each node of :data:`NODES` (``{node: {name: value}}``).

    They are given after ``params_file`` on its command line.

    ``params_file``: the ``node: ros__parameters:`` file every node is given; ``namespace``: the
    nodes' namespace ('' for the root); ``arguments``: the launch arguments of
    :data:`TABLE_ARGUMENTS` as strings ('' = not given); ``robot_sim``: '' or the plant simulated
    behind a lab robot's interfaces (then the plan has a :data:`ROBOT_SIM` entry); ``enable``:
    'true' to start enabled. Raises :class:`ConfigError` (one message) for an unknown argument, a
    value outside a parameter's choices, or a params file that, with the given arguments, breaks a
    rule.
    """
    unknown = sorted(set(arguments) - set(TABLE_ARGUMENTS))
    if unknown:
        raise ConfigError(f'launch argument(s) {", ".join(unknown)}: not one of '
                          f'{", ".join(TABLE_ARGUMENTS)}')
    given = {k: v for k, v in arguments.items() if v not in ('', None)}
    for name, value in given.items():
        choices = PARAMS[name].choices
        if choices and value not in choices:
            raise ConfigError(f'launch argument {name}:={value}: not one of '
                              f'{", ".join(choices)}')
    if enable.strip().lower() not in _TRUE + _FALSE:
        raise ConfigError(f'launch argument enable:={enable}: not true or false')
    enabled = enable.strip().lower() in _TRUE
    if enabled:
        given['require_enable'] = False
    merged = paramsfile.file_values(params_file, namespace or None, what='params_file')
    merged.update(given)
    sims = [p for p in PARAMS['plant'].choices if p != 'hardware']
    if robot_sim and robot_sim not in sims:
        raise ConfigError(f'launch argument robot_sim:={robot_sim}: not one of '
                          f'{", ".join(sims)}')
    if robot_sim and merged.get('plant') != 'hardware':
        raise ConfigError(f'launch argument robot_sim:={robot_sim}: a simulated lab robot '
                          'is for plant = hardware (e.g. params_file:=.../hardware_example.yaml'
                          ', or hardware.launch.py)')
    try:
        cfg = params.validate(merged)
    except ConfigError as e:
        said = ', '.join(f'{k}:={v}' for k, v in given.items()) or 'no overriding argument'
        raise ConfigError(f'params_file {params.cut_path(params_file)} with {said}: {e}'
                          ) from None
    out: dict[str, dict[str, Any]] = {}
    for node in NODES:
        if node == 'recorder':
            values = {p.name: _plain(cfg[p.name]) for p in params.TABLE}
            if output_dir:
                values['output_dir'] = output_dir
            values['run_name'] = run_name
        else:
            values = {k: v for k, v in given.items() if node in PARAMS[k].nodes}
            if run_id:
                values['run_id'] = run_id
        out[node] = values
    if robot_sim:
        out[ROBOT_SIM] = {'sim_plant': robot_sim}
    out['controller']['exit_when_done'] = True
    out['plant']['wait_for_nodes'] = [n for n in NODES if n != 'plant']
    return out


def exit_reason(node: str, returncode: int | None, last_lines: list[str]) -> str:
    """
    Return the one line that ends a launch whose ``node`` exited before the run was done.

    The line gives its exit code and the last thing it printed (colour codes removed).
    """
    said = next((_ANSI.sub('', line).strip() for line in reversed(last_lines)
                 if _ANSI.sub('', line).strip()), '')
    code = 'killed by signal %d' % -returncode if returncode is not None and returncode < 0 \
        else f'exit code {returncode}'
    return (f'{node} ended ({code}) before the run was done'
            + (f': {said}' if said else ''))


def exit_ends_run_ok(node: str, returncode: int | None) -> bool:
    """
    Return whether ``node`` exiting with ``returncode`` is the run's normal end.

    It is asked while the launch is not yet shutting down. Only the controller's exit with code 0
    (the path done) is one.
    """
    return node == 'controller' and returncode == 0


class LaunchFailed(RuntimeError):
    """
    Raised from the launch file's exit handler.

    ``launch`` logs it, shuts every node down and ``ros2 launch`` exits 1.
    """
