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
A run's data in one call.

Every per-step signal as named columns, a pandas DataFrame, one CSV file per signal (``analyze
--csv DIR``).

    from continuum_control.analysis import load_run
    run = load_run('bags/sample')
    cols = signal_columns(run)       # {'t': (N,), 'tip.x_lat': (N,), ...}
    df = to_dataframe(run)           # pandas (optional: pip install pandas)
    write_csv(run, 'out/')           # out/tip.csv, out/tensions.csv, ...

The signals (:data:`SIGNALS`), each with the step ``k`` and the time ``t`` [s] of its rows
(row k: measurement k and the answer to it, as ``core.loop.RunLog``): ``tip`` (measured,
[m], the task's names: ``x_lat``, ``x_ax``, or ``x``, ``y``, ``z``), ``tip_true``,
``reference`` (NaN while probing), ``actuators`` ([m], the actuators' names),
``tensions`` ([N]), ``tensions_true``, ``tensions_predicted``, ``command`` (the increment
[m] answered to row k), ``command_task`` (its planned tip motion [m]), ``status`` (phase:
0 probe / 1 track, the controller's ``StepCode``, the estimator's ``EstimatorCode``,
backbone load [N], QP solve time [s]). A signal the run does not have (the true tensions
of a real robot) is left out. Units: SI, as recorded.
"""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

#: signal name -> (RunLog field, column names: 'task' / 'actuator' / a tuple)
SIGNALS: dict[str, tuple[str, Any]] = {
    'tip': ('x', 'task'),
    'tip_true': ('x_true', 'task'),
    'reference': ('x_d', 'task'),
    'actuators': ('y', 'actuator'),
    'tensions': ('tau', 'actuator'),
    'tensions_true': ('tau_true', 'actuator'),
    'tensions_predicted': ('tau_pred', 'actuator'),
    'command': ('dy', 'actuator'),
    'command_task': ('dx_cmd', 'task'),
}
#: the ``status`` signal's columns: name -> RunLog field
STATUS = {'phase': 'phase', 'step_code': 'qp_code', 'estimator_code': 'est_code',
          'backbone_load': 't_bb', 'qp_time': 'qp_time'}


def signals(run) -> dict[str, dict[str, np.ndarray]]:
    """
    Every signal of ``run`` (an ``analysis.runs.Run`` or a ``core.loop.RunLog``).

    Name -> {column: (N,)}, each starting with ``k`` and ``t`` [s].
    """
    log = getattr(run, 'log', run)
    cfg = log.cfg
    names = {'task': list(cfg.task_names), 'actuator': list(cfg.actuator_names)}
    base = {'k': np.asarray(log.k), 't': np.asarray(log.t, dtype=float)}
    out: dict[str, dict[str, np.ndarray]] = {}
    for sig, (attr, cols) in SIGNALS.items():
        a = getattr(log, attr, None)
        if a is None:
            continue
        a = np.asarray(a, dtype=float).reshape(len(log.t), -1)
        labels = names[cols] if isinstance(cols, str) else list(cols)
        if len(labels) != a.shape[1]:
            labels = [f'{attr}{i}' for i in range(a.shape[1])]
        out[sig] = {**base, **{c: a[:, i] for i, c in enumerate(labels)}}
    out['status'] = {**base, **{c: np.asarray(getattr(log, f)) for c, f in STATUS.items()}}
    return out


def signal_columns(run) -> dict[str, np.ndarray]:
    """All signals as one table: ``k``, ``t`` and ``<signal>.<column>`` (N,) each."""
    out: dict[str, np.ndarray] = {}
    for sig, cols in signals(run).items():
        for c, v in cols.items():
            out[c if c in ('k', 't') else f'{sig}.{c}'] = v
    return out


def to_dataframe(run):
    """:func:`signal_columns` as a ``pandas.DataFrame`` indexed by the step ``k``."""
    try:
        import pandas as pd  # optional: not a dependency of the package
    except ImportError:
        raise ImportError('to_dataframe needs pandas (pip install pandas); '
                          'signal_columns(run) gives the same columns as numpy arrays') from None
    return pd.DataFrame(signal_columns(run)).set_index('k')


def write_csv(run, directory: str | Path) -> list[Path]:
    """
    One CSV per signal in ``directory`` (made if needed).

    ``<signal>.csv``, a header row of column names, one row per step (NaN as empty). Returns the
    files written.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    files = []
    for sig, cols in signals(run).items():
        f = d / f'{sig}.csv'
        rows = np.column_stack([np.asarray(v, dtype=float) for v in cols.values()])
        ints = [c in ('k', 'phase', 'step_code', 'estimator_code') for c in cols]
        with f.open('w', newline='') as fh:
            w = csv.writer(fh)
            w.writerow(list(cols))
            for r in rows:
                w.writerow(['' if not np.isfinite(v) else (int(v) if i else repr(float(v)))
                            for v, i in zip(r, ints)])
        files.append(f)
    return files


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Return a file of :func:`write_csv` back: column -> (N,) float (empty: NaN)."""
    with Path(path).open(newline='') as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    return {c: np.array([float(r[i]) if r[i] != '' else np.nan for r in body])
            for i, c in enumerate(head)}


__all__ = ['SIGNALS', 'STATUS', 'read_csv', 'signal_columns', 'signals', 'to_dataframe',
           'write_csv']
