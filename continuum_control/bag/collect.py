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
The collector: receives the messages of any reader and decodes them in batches.

Each recorded topic gathers its raw bytes in segments (whole blocks from a chunk, or
single messages) and decodes them ``batch`` at a time with :data:`.decode.DECODERS`, so
the raw bytes held in memory stay bounded; :meth:`Collector.finish` returns one
:class:`.series.TopicSeries` per topic. Types the typestore lacks are registered from the
definition stored in the bag (:func:`.types.ensure_type`).
"""
from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np

from .decode import decode_generic, DECODERS
from .errors import BagError
from .msgtypes import ensure_type
from .names import field_filter
from .series import TopicSeries

BATCH = 8192
"""Messages per topic decoded together (bounds the raw bytes held in memory)."""


class TopicAccumulator:
    """Messages of one recorded topic, gathered in segments and decoded batch by batch."""

    def __init__(self, name: str, msgtype: str, qos: str, decodable: bool,
                 keep: Callable[[str], bool] | None = None) -> None:
        self.name, self.msgtype, self.qos = name, msgtype, qos
        self.keep = keep
        self.decodable = decodable
        self.segs: list[tuple[bytes, np.ndarray, np.ndarray]] = []
        self.pending = 0
        self.singles: list[bytes] = []
        self.single_t: list[int] = []
        self.parts: list[tuple] = []
        self.problems: list[str] = []

    def add_block(self, data: bytes, lengths: np.ndarray, times: np.ndarray) -> None:
        self._seal_singles()
        self.segs.append((data, lengths, times))
        self.pending += len(lengths)

    def add_one(self, raw: bytes, t: int) -> None:
        self.singles.append(raw if isinstance(raw, bytes) else bytes(raw))
        self.single_t.append(int(t))
        self.pending += 1

    def _seal_singles(self) -> None:
        if self.singles:
            lengths = np.fromiter(map(len, self.singles), dtype=np.int64,
                                  count=len(self.singles))
            self.segs.append((b''.join(self.singles), lengths,
                              np.asarray(self.single_t, dtype=np.int64)))
            self.singles, self.single_t = [], []

    def flush(self, store) -> None:
        self._seal_singles()
        if not self.segs:
            return
        data = b''.join(s[0] for s in self.segs)
        lengths = np.concatenate([s[1] for s in self.segs]).astype(np.int64)
        times = np.concatenate([s[2] for s in self.segs]).astype(np.int64)
        self.segs, self.pending = [], 0
        buf = np.frombuffer(data, dtype=np.uint8)
        offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        dec = DECODERS.get(self.msgtype, decode_generic)
        f, s, v, p, keep = dec(store, self.msgtype, buf, offsets, lengths, self.problems,
                               self.keep)
        # own copies: the batch buffer is released
        f = {k: np.array(a) if a.base is not None else a for k, a in f.items()}
        self.parts.append((times[keep], f, s, v, p))

    def series(self) -> TopicSeries:
        parts = self.parts
        log_time = (np.concatenate([p[0] for p in parts]) if parts
                    else np.zeros(0, dtype=np.int64))
        sizes = [len(p[0]) for p in parts]
        fields = _concat_parts(sizes, [p[1] for p in parts], 'num')
        strings = _concat_parts(sizes, [p[2] for p in parts], 'obj')
        values = present = None
        if any(p[3] is not None for p in parts):
            values = _concat_parts(sizes, [p[3] or {} for p in parts], 'bytes')
            present = _concat_parts(sizes, [p[4] or {} for p in parts], 'bool')
        order = np.argsort(log_time, kind='stable')
        if len(order) and np.any(order != np.arange(len(order))):
            log_time = log_time[order]
            fields = {k: v[order] for k, v in fields.items()}
            strings = {k: v[order] for k, v in strings.items()}
            if values is not None:
                values = {k: v[order] for k, v in values.items()}
                present = {k: v[order] for k, v in present.items()}
        return TopicSeries(self.name, self.msgtype, log_time, fields, strings, values,
                           present, self.qos)


def _concat_parts(sizes: list[int], dicts: list[dict], kind: str) -> dict[str, np.ndarray]:
    keys: list[str] = []
    for d in dicts:
        for k in d:
            if k not in keys:
                keys.append(k)
    out = {}
    for k in keys:
        arrs = []
        shapes = [d[k].shape[1:] for d in dicts if k in d]
        inner = max(shapes, key=lambda s: (len(s), s))
        uniform = all(s == inner for s in shapes) and all(k in d for d in dicts)
        for n, d in zip(sizes, dicts):
            a = d.get(k)
            if kind == 'obj':
                arrs.append(a if a is not None else np.full(n, None, dtype=object))
            elif kind == 'bytes':
                arrs.append(a if a is not None else np.zeros(n, dtype='S1'))
            elif kind == 'bool':
                arrs.append(a if a is not None else np.zeros(n, dtype=bool))
            elif uniform:
                arrs.append(a)
            else:
                pad = np.full((n,) + tuple(inner), np.nan)
                if a is not None:
                    pad[(slice(None),) + tuple(slice(0, s) for s in a.shape[1:])] = a
                arrs.append(pad)
        out[k] = np.concatenate(arrs) if len(arrs) > 1 else arrs[0]
    return out


class Collector:
    """Receives the messages of any reader and decodes them in batches."""

    def __init__(self, store, wanted: Callable[[str], bool], decode: bool = True,
                 batch: int = BATCH, fields: Mapping[str, Sequence[str]] | None = None
                 ) -> None:
        self.store = store
        self.wanted = wanted
        self.fields = fields
        self.decode = decode
        self.batch = batch
        self.topics: dict[str, TopicAccumulator] = {}
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.first: int | None = None
        self.last: int | None = None
        self.notes: list[str] = []
        self.partial = False   # a file of the bag was not read whole (a reader says)
        self.spans: list[list] = []   # per file read: [name, first, last, messages]

    def reset(self) -> None:
        self.__init__(self.store, self.wanted, self.decode, self.batch,  # type: ignore[misc]
                      self.fields)

    def topic(self, name: str, msgtype: str, msgdef: str, fmt: str, qos: str
              ) -> tuple[TopicAccumulator | None, str]:
        """(accumulator, or None if the topic is not decoded; the key it is counted as)."""
        key = name if self.types.get(name, msgtype) == msgtype else f'{name}#{msgtype}'
        acc = self.topics.get(key)
        if acc is not None:
            return acc, key
        self.types[key] = msgtype
        self.counts.setdefault(key, 0)
        if not self.wanted(name) or not self.decode:
            return None, key
        try:
            ensure_type(self.store, msgtype, msgdef, fmt)
        except BagError as exc:
            self.notes.append(f'{exc}; its topic is counted, not decoded')
            return None, key
        acc = self.topics[key] = TopicAccumulator(key, msgtype, qos, True,
                                                  field_filter(self.fields, name))
        return acc, key

    def begin_file(self, name: str) -> None:
        """Attribute the messages from now on to the file ``name`` (:attr:`spans`)."""
        self.spans.append([name, None, None, 0])

    def _times(self, lo: int, hi: int, n: int = 1) -> None:
        if self.spans:
            sp = self.spans[-1]
            sp[1] = lo if sp[1] is None else min(sp[1], lo)
            sp[2] = hi if sp[2] is None else max(sp[2], hi)
            sp[3] += n
        if self.first is None or lo < self.first:
            self.first = lo
        if self.last is None or hi > self.last:
            self.last = hi

    def add_one(self, acc: TopicAccumulator | None, key: str, log_time: int, raw) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1
        self._times(log_time, log_time)
        if acc is not None:
            acc.add_one(raw, log_time)
            if acc.pending >= self.batch:
                acc.flush(self.store)

    def add_block(self, acc: TopicAccumulator | None, key: str, data: bytes, lengths: np.ndarray,
                  times: np.ndarray) -> None:
        if not len(lengths):
            return
        self.counts[key] = self.counts.get(key, 0) + len(lengths)
        self._times(int(times.min()), int(times.max()), len(lengths))
        if acc is not None:
            acc.add_block(data, lengths, times)
            if acc.pending >= self.batch:
                acc.flush(self.store)

    def finish(self) -> tuple[dict[str, TopicSeries], list[str]]:
        notes = list(self.notes)
        out = {}
        for key, acc in self.topics.items():
            acc.flush(self.store)
            if acc.problems:
                notes.append(f'{key}: {len(acc.problems)} message(s) could not be decoded '
                             f'and were skipped (first: {acc.problems[0]})')
            out[key] = acc.series()
            acc.parts = []  # the batches are in the series now: release them
        self.topics = {}
        return out, notes
