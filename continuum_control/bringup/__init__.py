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
Run the node graph: every node its own process, recorded to a bag, scored from the bag.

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
   watches the bringup's PID, see ``processes.start_process``);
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

The package, one concern a module (their names are re-exported here: ``bringup.X``):
``graph`` (the nodes: their modules, the start and stop orders, the endpoints each shows
in the graph, from ``topics.py``), ``config`` (each run's configuration, params file and
directory), ``processes`` (the node processes: started, held, released, stopped),
``observer`` (the rclpy node that watches the graph and the controller's run state),
``supervision`` (one run: the graph up, restarts, its end, its score), ``cli`` (the
options and :func:`main`); ``__main__`` runs :func:`main`.
"""
from __future__ import annotations

import sys  # noqa: F401  (bringup.sys, as when the bringup was one module)

# first of all: a Ctrl-C during the imports (nothing started yet) is one line and exit
# 130, no traceback (continuum_control.quiet); main() takes the signals over before it
# starts anything, and gives them back to it after
from continuum_control import quiet  # noqa: F401
# the private helpers the tests and benchmarks reach as bringup._name are imported with
# the public names (_on_signal, _die_with_parent, _no_restart, ...)
from continuum_control.bringup.cli import (  # noqa: F401
    _on_signal, EPILOG, EXIT_CONFIG, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, IN_USE_WAIT,
    Interrupted, main, make_parser)
from continuum_control.bringup.config import (
    build_configs, default_config_file, normalise_namespace, option_values, params_document,
    PLANT_STATE, unique_run_name, write_run_dir)
from continuum_control.bringup.graph import ENDPOINTS, MODULES, PACKAGE, START_ORDER, STOP_ORDER
from continuum_control.bringup.observer import Observer
from continuum_control.bringup.processes import (  # noqa: F401
    _die_with_parent, BringupError, node_command, NodeProcess, PR_SET_PDEATHSIG, prepare_run,
    PreparedRun, start_process, stop_all)
from continuum_control.bringup.supervision import (  # noqa: F401
    _no_restart, _score, _wait_graph, _wait_started, auto_timeout, DEFAULT_MAX_RESTARTS,
    EXIT_PLANT_FAILED, EXIT_WRITE_ERROR, MIN_STALL, observer_error, Progress, run_one,
    RunResult)

__all__ = [
    # graph
    'PACKAGE', 'MODULES', 'START_ORDER', 'STOP_ORDER', 'ENDPOINTS',
    # config
    'PLANT_STATE', 'normalise_namespace', 'default_config_file', 'option_values',
    'build_configs', 'params_document', 'unique_run_name', 'write_run_dir',
    # processes
    'BringupError', 'node_command', 'NodeProcess', 'PR_SET_PDEATHSIG', 'start_process',
    'stop_all', 'PreparedRun', 'prepare_run',
    # observer
    'Observer',
    # supervision
    'EXIT_WRITE_ERROR', 'EXIT_PLANT_FAILED', 'DEFAULT_MAX_RESTARTS', 'MIN_STALL',
    'RunResult', 'observer_error', 'Progress', 'auto_timeout', 'run_one',
    # cli
    'EXIT_OK', 'EXIT_FAILED', 'EXIT_CONFIG', 'EXIT_INTERRUPTED', 'IN_USE_WAIT',
    'Interrupted', 'EPILOG', 'make_parser', 'main',
]
