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
The results of reading a bag.

They are :class:`TopicSeries`, :class:`Bag`, :class:`BagInfo` and :class:`RawMessage`.

Columns are keyed by field path: ``'point.x'`` (N,), ``'position'`` (N, n) for a float64 sequence,
``'poses[].pose.position.x'`` (N, M) for a field inside a sequence of messages. Strings go to
``TopicSeries.strings`` (object arrays: one str, or tuple of str, per row). Rows whose sequences
are shorter than others are NaN-padded. Times are integer nanoseconds: ``log_time`` when the
recorder wrote it, ``stamp`` the ``header.stamp``.

Topic names in the bag are absolute (``/joint_states``, or ``/ns/joint_states`` under a namespace);
:meth:`Bag.get` takes the names of the topic table (``topics.TOPICS``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .names import namespace as _namespace
from .names import resolve as _resolve
from .. import topics as topic_table

_NS = 1_000_000_000


@dataclass
class TopicSeries:
    """
    Every message of one topic, decoded into columns (row i = i-th message in time).

    ``name``: recorded topic name (absolute); ``msgtype``: ``pkg/msg/Type``; ``log_time``: (N,)
    int64 [ns] recording time; ``fields``: numeric columns by field path, (N,) or (N, ...) arrays;
    ``strings``: string fields by path, (N,) object arrays (str, or a tuple of str for a string
    sequence or a string inside a sequence of messages); ``values`` / ``present``:
    ``DiagnosticArray`` only: status key -> (N,) UTF-8 bytes array (numpy ``S``) and (N,) bool (the
    message has the key); keys of the second and later statuses of a message are prefixed
    ``'<status name>/'``; ``qos``: offered QoS as recorded.
    """

    name: str
    msgtype: str
    log_time: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    strings: dict[str, np.ndarray] = field(default_factory=dict)
    values: dict[str, np.ndarray] | None = None
    present: dict[str, np.ndarray] | None = None
    qos: str = ''

    def __len__(self) -> int:
        return int(len(self.log_time))

    def select(self, keep: np.ndarray) -> 'TopicSeries':
        """Return the messages where ``keep`` (N,) bool is true, every column alike."""
        keep = np.asarray(keep, dtype=bool)

        def cut(d):
            return None if d is None else {k: v[keep] for k, v in d.items()}

        return TopicSeries(self.name, self.msgtype, self.log_time[keep], cut(self.fields),
                           cut(self.strings), cut(self.values), cut(self.present), self.qos)

    @property
    def count(self) -> int:
        return len(self)

    @property
    def stamp(self) -> np.ndarray | None:
        """
        The (N,) int64 [ns] stamps: ``header.stamp`` (``clock`` for a Clock).

        None if the type has neither.
        """
        for prefix in ('header.stamp', 'clock'):
            sec = self.fields.get(prefix + '.sec')
            nsec = self.fields.get(prefix + '.nanosec')
            if sec is not None and nsec is not None:
                return _to_ns(sec, nsec)
        return None

    @property
    def time(self) -> np.ndarray:
        """(N,) int64 [ns]: the stamp if there is one, else the recording time."""
        s = self.stamp
        return self.log_time if s is None else s

    def column(self, key: str) -> np.ndarray:
        """One numeric column; KeyError naming the topic and the keys it has."""
        try:
            return self.fields[key]
        except KeyError:
            raise KeyError(f'{self.name}: no field {key!r} (has {", ".join(self.fields)})'
                           ) from None

    def vec(self, prefix: str, names: Sequence[str] = ('x', 'y', 'z')) -> np.ndarray:
        """
        Return ``prefix.x``, ``prefix.y``, ... side by side as (N, len(names)) float.

        A ``(N, M)`` field inside a message sequence gives (N, M, len(names)).
        """
        return np.stack([np.asarray(self.column(f'{prefix}.{n}'), dtype=float)
                         for n in names], axis=-1)

    def text(self, key: str, row: int = -1) -> str | tuple | None:
        """Return a string field of one message (default: the last one)."""
        col = self.strings.get(key)
        if col is None or len(col) == 0:
            return None
        return col[row]

    # --- DiagnosticArray key/values ---------------------------------------------------
    def value_text(self, key: str) -> np.ndarray | None:
        """
        Return the value strings of ``key``, (N,) object array (None where a message lacks it).

        None when no message has the key.
        """
        if self.values is None or key not in self.values:
            return None
        out = np.empty(len(self), dtype=object)
        pres = self.present[key]
        if pres.any():  # decode each distinct text once
            uniq, inv = np.unique(self.values[key][pres], return_inverse=True)
            texts = np.empty(len(uniq), dtype=object)
            texts[:] = [v.decode('utf-8', 'replace') for v in uniq.tolist()]
            out[pres] = texts[inv.ravel()]
        return out

    def value_float(self, key: str) -> np.ndarray | None:
        """
        Return a numeric status value as (N,) float, NaN where absent or not a number.

        None if no message has the key.
        """
        if self.values is None or key not in self.values:
            return None
        return _parse_floats(self.values[key], self.present[key])

    def value_vector(self, key: str, width: int | None = None) -> np.ndarray | None:
        """
        Return (N, width) float from comma-separated values (``'1.0,2.0,3.0'``).

        Rows that are absent, empty or of another width are NaN. ``width`` defaults to the most
        common one. None if no message has the key.
        """
        if self.values is None or key not in self.values:
            return None
        return _parse_vectors(self.values[key], self.present[key], width)


@dataclass
class Bag:
    """
    A loaded bag.

    ``path``: what was opened; ``files``: the MCAP files read; ``reader``: the reader that read it
    (``'fast'``, ``'rosbags'`` or ``'mcap'``); ``topics``: recorded name -> :class:`TopicSeries`;
    ``types``: recorded name -> msgtype (also for topics not decoded); ``counts``: recorded name ->
    messages read; ``metadata``: ``metadata.yaml`` as a dict (None if absent); ``truncated``: a
    file ended before its footer; ``warnings``: what did not load and why; ``partial``: the bag was
    not read whole (a file cut, damaged or without a summary, a listed file missing: the warnings
    say which).
    """

    path: Path
    files: list[Path]
    reader: str
    topics: dict[str, TopicSeries]
    types: dict[str, str]
    counts: dict[str, int]
    metadata: dict | None
    truncated: bool = False
    warnings: list[str] = field(default_factory=list)
    partial: bool = False
    spans: list = field(default_factory=list)   # per file: (name, first, last [ns], count)

    @property
    def namespace(self) -> str:
        """The namespace of the table's topics in this bag (``''`` at the root)."""
        return _namespace(self.types)

    def resolve(self, name: str) -> str | None:
        """
        Return the recorded name of a topic-table name (``'tip'`` -> ``'/tip'`` or ``'/ns/tip'``).

        None if the bag has no such topic. Absolute names are taken as they are.
        """
        return _resolve(name, self.types, self.namespace)

    def get(self, name: str) -> TopicSeries | None:
        """
        Return the series of a topic-table name (or an absolute name).

        None if not recorded (or recorded but not decoded).
        """
        rec = self.resolve(name)
        return None if rec is None else self.topics.get(rec)

    def has(self, name: str) -> bool:
        s = self.get(name)
        return s is not None and len(s) > 0

    def missing(self, names: Iterable[str] | None = None) -> list[str]:
        """Topic-table names (default: all of ``topics.TOPICS``) with no message here."""
        names = [t.name for t in topic_table.TOPICS] if names is None else list(names)
        return [n for n in names if not self.has(n)]

    @property
    def start_ns(self) -> int | None:
        ts = [int(s.log_time.min()) for s in self.topics.values() if len(s)]
        return min(ts) if ts else None

    @property
    def end_ns(self) -> int | None:
        ts = [int(s.log_time.max()) for s in self.topics.values() if len(s)]
        return max(ts) if ts else None


@dataclass
class BagInfo:
    """
    What a bag holds, without decoding it (:func:`inspect`).

    ``types`` / ``counts``: recorded name -> msgtype / message count; ``start_ns``, ``end_ns``:
    first and last recording time [ns]; ``missing``: topic-table names not recorded.
    """

    path: Path
    files: list[Path]
    reader: str
    types: dict[str, str]
    counts: dict[str, int]
    start_ns: int | None
    end_ns: int | None
    metadata: dict | None
    truncated: bool
    warnings: list[str]
    missing: list[str]
    namespace: str
    partial: bool = False   # not read whole (see :attr:`Bag.partial`)

    def format(self) -> str:  # noqa: A003 (as str.format)
        """Return a table for people: topic, type, count, then what is missing."""
        lines = [f'bag: {self.path}',
                 f'files: {", ".join(p.name for p in self.files)}  (read with {self.reader})']
        if self.start_ns is not None and self.end_ns is not None:
            lines.append(f'time: {self.start_ns / _NS:.3f} .. {self.end_ns / _NS:.3f} s '
                         f'({(self.end_ns - self.start_ns) / _NS:.3f} s)')
        w = max([len(n) for n in self.types] + [5])
        wt = max([len(t) for t in self.types.values()] + [4])
        lines.append(f'{"topic":<{w}}  {"type":<{wt}}  {"count":>8}')
        for name in sorted(self.types):
            lines.append(f'{name:<{w}}  {self.types[name]:<{wt}}  '
                         f'{self.counts.get(name, 0):>8d}')
        lines.append('missing: ' + (', '.join(self.missing) if self.missing else 'none'))
        if self.truncated:
            lines.append('truncated: yes (read up to the cut)')
        elif self.partial:
            lines.append('partial: yes (see the warnings)')
        for msg in self.warnings:
            lines.append(f'warning: {msg}')
        return '\n'.join(lines)


@dataclass(frozen=True)
class RawMessage:
    """
    One recorded message as it is in the bag.

    ``topic``: absolute name; ``msgtype``; ``log_time`` [ns]; ``data``: serialized CDR bytes;
    ``qos``: offered QoS profiles, as recorded.
    """

    topic: str
    msgtype: str
    log_time: int
    data: bytes
    qos: str = ''


def _to_ns(sec: np.ndarray, nsec: np.ndarray) -> np.ndarray:
    s = np.asarray(sec)
    n = np.asarray(nsec)
    if s.dtype.kind == 'f' or n.dtype.kind == 'f':  # NaN-padded: keep what is finite
        good = np.isfinite(s) & np.isfinite(n)
        out = np.full(s.shape, np.iinfo(np.int64).min, dtype=np.int64)
        out[good] = s[good].astype(np.int64) * _NS + n[good].astype(np.int64)
        return out
    return s.astype(np.int64) * _NS + n.astype(np.int64)


def _parse_floats(col: np.ndarray, present: np.ndarray) -> np.ndarray:
    out = np.full(len(col), np.nan)
    rows = np.flatnonzero(present & (np.char.str_len(col) > 0) if len(col) else present)
    if not len(rows):
        return out
    try:
        out[rows] = col[rows].astype(float)
    except ValueError:
        for r in rows:
            try:
                out[r] = float(col[r])
            except ValueError:
                pass
    return out


def _parse_vectors(col: np.ndarray, present: np.ndarray, width: int | None) -> np.ndarray:
    n = len(col)
    has = present & (np.char.str_len(col) > 0) if n else present
    widths = np.zeros(n, dtype=np.int64)
    if has.any():
        widths[has] = np.char.count(col[has], b',') + 1
    if width is None:
        if not has.any():
            return np.full((n, 0), np.nan)
        vals, cnt = np.unique(widths[has], return_counts=True)
        width = int(vals[np.argmax(cnt)])
    out = np.full((n, width), np.nan)
    rows = np.flatnonzero(has & (widths == width))
    if not len(rows):
        return out
    try:  # fast path: the rows joined by commas, parsed in C
        flat = _parse_csv(col[rows])
        if flat.size != len(rows) * width:
            raise ValueError('count')
        out[rows] = flat.reshape(len(rows), width)
    except ValueError:
        for r in rows:
            try:
                out[r] = np.array(col[r].split(b','), dtype='S').astype(float)
            except ValueError:
                pass
    return out


def _parse_csv(col: np.ndarray) -> np.ndarray:
    """
    Return all numbers of an ``S`` array of comma-separated texts, in order.

    No Python objects are made per value: the fixed-width bytes are joined with commas, NULs
    dropped.
    """
    n = len(col)
    if n == 0:
        return np.zeros(0)
    w = col.dtype.itemsize
    raw = np.frombuffer(np.ascontiguousarray(col).tobytes(), dtype=np.uint8).reshape(n, w)
    flat = np.concatenate([raw, np.full((n, 1), ord(','), dtype=np.uint8)], axis=1).ravel()
    flat = flat[flat != 0]
    import warnings as _w

    with _w.catch_warnings():
        _w.simplefilter('error')  # a malformed part: ValueError/DeprecationWarning, no guess
        try:
            return np.fromstring(flat[:-1].tobytes(), dtype=float, sep=',')
        except DeprecationWarning as exc:
            raise ValueError(str(exc)) from None
