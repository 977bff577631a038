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
What the scores may trust of a bag's rows (issue #9).

That is the measurement the nodes used, the duplicates, the values that cannot be scored and a bag
read in part:

- :func:`pick_used`: of several ``tip`` / ``joint_states`` messages with one stamp, the
  one the controller used (its status keys ``x_used`` / ``tau_used``, exact), else the
  first received;
- :func:`duplicate_note`: the stamps with several messages, per topic (count, how many
  differ, the first steps);
- :func:`unscorable`: rows whose values are not finite or outside any physical range are
  set NaN (not scored) and counted, one note per series;
- :func:`partial_note` / :func:`file_gap_note`: a bag not read whole (what was
  recovered), the steps missing between the files of a bag continued by a restarted
  recorder.
"""
from __future__ import annotations

from typing import Iterable

import numpy as np

from .. import wire

#: |component| of a tip position beyond this is no measurement of the robot [m]
TIP_RANGE_M = 10.0
#: |tension| beyond this is no measurement of a tendon [N]
TENSION_RANGE_N = 1e4
#: |joint position| beyond this is no measurement [m]
POSITION_RANGE_M = 10.0
_STEPS_SHOWN = 5


def _steps(stamps: np.ndarray, rate: float) -> str:
    ks = wire.steps_of(np.asarray(stamps, dtype=np.int64), rate)
    shown = ', '.join(str(int(k)) for k in ks[:_STEPS_SHOWN])
    return shown + (', ...' if len(ks) > _STEPS_SHOWN else '')


def _groups(stamp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return (order, starts, counts) of the messages grouped by stamp.

    The recording order is kept within a group.
    """
    order = np.argsort(stamp, kind='stable')
    s = stamp[order]
    starts = np.flatnonzero(np.concatenate([[True], s[1:] != s[:-1]])) if len(s) else \
        np.zeros(0, dtype=np.int64)
    counts = np.diff(np.concatenate([starts, [len(s)]]))
    return order, starts, counts


def _matrix(series, keys: Iterable[str]) -> np.ndarray:
    cols = [np.asarray(series.fields[k], dtype=float).reshape(len(series), -1)
            for k in keys if k in series.fields]
    return np.concatenate(cols, axis=1) if cols else np.zeros((len(series), 0))


def pick_used(rows, series, used: np.ndarray | None, keys: Iterable[str]) -> int:
    """
    Set ``rows.pick[series.name]`` to the message of ``series`` each row uses.

    Per row, that is the message whose ``keys`` equal ``used`` (N, w) exactly among those with the
    row's stamp, else the first one. Returns the rows whose used measurement is not among the
    recorded ones.
    """
    if series is None or series.stamp is None or not len(series):
        return 0
    idx = rows.idx(series)   # (first received)
    if used is None:
        return 0
    values = _matrix(series, keys)
    order, starts, counts = _groups(series.stamp)
    dup = counts > 1
    if not dup.any():
        return 0
    s = series.stamp[order]
    gstamp = s[starts[dup]]
    where = np.searchsorted(rows.stamps, gstamp)
    absent = 0
    idx = idx.copy()
    for g, r in zip(np.flatnonzero(dup), where):
        if r >= rows.n or rows.stamps[r] != s[starts[g]]:
            continue
        u = used[r]
        if not np.isfinite(u).all() or values.shape[1] != len(u):
            continue
        cand = order[starts[g]:starts[g] + counts[g]]
        hit = cand[np.all(values[cand] == u, axis=1)]
        if len(hit):
            idx[r] = hit[0]
        else:
            absent += 1
    rows.pick[series.name] = idx
    return absent


def duplicate_note(bag, names: Iterable[str], rate: float, used: Iterable[str] = ()
                   ) -> str | None:
    """
    Return one note on the stamps with several messages of the per-step topics ``names``.

    ``names`` are table names. Per topic the note gives the stamps, how many of them differ and the
    first steps.
    """
    parts = []
    for name in names:
        s = bag.get(name)
        if s is None or s.stamp is None or len(s) < 2:
            continue
        order, starts, counts = _groups(s.stamp)
        dup = np.flatnonzero(counts > 1)
        if not len(dup):
            continue
        values = _matrix(s, sorted(s.fields))
        differ = 0
        for g in dup:
            block = values[order[starts[g]:starts[g] + counts[g]]]
            same = (block == block[0]) | (np.isnan(block) & np.isnan(block[0]))
            differ += int(not same.all())
        st = s.stamp[order][starts[dup]]
        parts.append(f'{name} {len(dup)} stamp(s) ({differ} with differing messages; '
                     f'steps {_steps(st, rate)})')
    if not parts:
        return None
    how = ('scored the message the controller used (x_used / tau_used) where it says, '
           'else the first received' if used else 'scored the first received')
    return 'duplicate stamps (several messages with one stamp): ' + '; '.join(parts) + \
        f': {how}'


def unscorable(a: np.ndarray, limit: float, what: str, rows_stamps: np.ndarray,
               rate: float, present: np.ndarray | None = None
               ) -> tuple[np.ndarray, str | None]:
    """
    Return ``a`` (N, w) with the rows that cannot be scored set NaN, and one note counting them.

    A row cannot be scored when a value is not finite, or beyond ``limit`` in magnitude (no
    physical measurement); the note is None when there is none. ``present`` (N,): rows that have a
    message (default: any finite or infinite value; rows of NaN without a message are not counted).
    """
    a = np.array(a, dtype=float)
    if a.ndim == 1:
        flat = a.reshape(-1, 1)
    else:
        flat = a.reshape(len(a), -1)
    if present is None:
        present = ~np.isnan(flat).all(axis=1)
    with np.errstate(invalid='ignore'):
        nonfinite = present & ~np.isfinite(flat).all(axis=1)
        out = present & ~nonfinite & (np.abs(flat) > limit).any(axis=1)
    bad = nonfinite | out
    if not bad.any():
        return a, None
    ex = flat[bad][0]
    shown = ', '.join(fmt_value(v) for v in ex)
    flat[bad] = np.nan
    note = (f'{int(bad.sum())} row(s) of {what} not scored: {int(nonfinite.sum())} not '
            f'finite, {int(out.sum())} beyond {limit:g} (no physical value); first at step(s) '
            f'{_steps(rows_stamps[bad], rate)} ({shown})')
    return flat.reshape(a.shape), note


def fmt_value(v: float, nd: int = 3) -> str:
    """Return a number for people: ``inf`` / ``nan`` as such, no 300-digit floats."""
    try:
        v = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not np.isfinite(v):
        return 'nan' if np.isnan(v) else ('inf' if v > 0 else '-inf')
    if v != 0 and (abs(v) >= 1e6 or abs(v) < 10.0 ** -nd):
        return f'{v:.{nd + 1}g}'
    return f'{v:.{nd}f}'


def partial_note(bag, rows_stamps: np.ndarray, rate: float) -> str | None:
    """Return what was recovered of a bag not read whole (None for a whole one)."""
    if not getattr(bag, 'partial', False):
        return None
    files = ', '.join(f.name for f in bag.files) or str(bag.path)
    n = sum(bag.counts.values())
    if len(rows_stamps):
        ks = wire.steps_of(np.asarray(rows_stamps[[0, -1]], dtype=np.int64), rate)
        what = f'steps {int(ks[0])}-{int(ks[-1])} ({len(rows_stamps)} rows)'
    else:
        what = 'no step'
    return (f'partial bag: {files} not read whole (see the notes above); recovered '
            f'{n} messages, {what}: the scores are of what was recovered')


def file_gap_note(bag, ctrl, rate: float) -> str | None:
    """
    Return a note of the steps and recording time missing between consecutive files of a bag.

    Such files come from a recorder restarted into ``<run>_1.mcap``. None for one file.
    """
    spans = [s for s in getattr(bag, 'spans', []) if s[1] is not None]
    if len(spans) < 2:
        return None
    parts = []
    for a, b in zip(spans, spans[1:]):
        gap_s = (int(b[1]) - int(a[2])) / 1e9
        txt = f'{a[0]} -> {b[0]}: {gap_s:.3f} s'
        if ctrl is not None and len(ctrl) and ctrl.stamp is not None:
            before = ctrl.stamp[ctrl.log_time <= a[2]]
            after = ctrl.stamp[ctrl.log_time >= b[1]]
            if len(before) and len(after):
                k0 = int(wire.steps_of(np.array([before.max()]), rate)[0])
                k1 = int(wire.steps_of(np.array([after.min()]), rate)[0])
                missing = max(0, k1 - k0 - 1)
                txt += f', {missing} step(s) missing'
                if missing:
                    txt += f' ({k0 + 1}-{k1 - 1})'

        parts.append(txt)
    return 'the bag continues in a next file (a restarted recorder): ' + '; '.join(parts)
