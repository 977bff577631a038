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
Batch decoders: many CDR messages of one type into numpy columns at once.

Signature: ``(store, msgtype, buf (B,) uint8, offsets (n,), lengths (n,), problems,
keep=None) -> (fields, strings, values | None, present | None, kept (n,) bool)``.

- :func:`decode_generic`: messages that share their CDR layout (same length, same strings
  and sequence lengths) are decoded together, the numeric fields gathered by offset from
  the stacked bytes (layouts from :func:`.layout.walk`, checked against every row);
- :func:`decode_diagnostics`: ``DiagnosticArray`` (key/value strings of any length),
  slot by slot, vectorised over the batch.

A message the walker cannot lay out (big-endian CDR, ...) is normalised through rosbags'
``deserialize_cdr``. :data:`DECODERS` maps a msgtype to its decoder (default generic).
"""
from __future__ import annotations

import struct
from typing import Callable

import numpy as np

from .layout import Layout, Unsupported, walk


class _Pieces:
    """
    Values of one batch, piece by piece.

    Per key, the pieces are (rows, idx, values). ``keep``: which numeric field paths to keep (None:
    all).
    """

    def __init__(self, keep: Callable[[str], bool] | None = None) -> None:
        self.keep = keep
        self.num: dict[str, list[tuple[np.ndarray, int | None, np.ndarray]]] = {}
        self.txt: dict[str, list[tuple[np.ndarray, object]]] = {}

    def add_layout(self, lay: Layout, rows: np.ndarray, block: np.ndarray) -> None:
        n = len(rows)
        keep = self.keep
        for key, idx, off, dt, count, scalar in lay.leaves:
            if keep is not None and not keep(key):
                continue
            nbytes = np.dtype(dt).itemsize * count
            vals = np.ascontiguousarray(block[:, off:off + nbytes]).view(dt).reshape(n, count)
            self.num.setdefault(key, []).append((rows, idx, vals[:, 0] if scalar else vals))
        grouped: dict[str, dict[int, object]] = {}
        for key, idx, text in lay.strings:
            if idx is None:
                self.txt.setdefault(key, []).append((rows, text))
            else:
                grouped.setdefault(key, {})[idx] = text
        for key, by_idx in grouped.items():
            self.txt.setdefault(key, []).append((rows, tuple(by_idx[i] for i in sorted(by_idx))))


def _assemble_num(n: int, pieces: list[tuple[np.ndarray, int | None, np.ndarray]]
                  ) -> np.ndarray:
    """One (n, ...) column from pieces; NaN (as float) where a row or cell has no value."""
    with_idx = pieces[0][1] is not None
    inner = max((p[2].shape[1:] for p in pieces), key=lambda s: (len(s), s))
    m = max(p[1] for p in pieces) + 1 if with_idx else None
    shape = (n,) + ((m,) if with_idx else ()) + tuple(inner)
    covered = sum(len(p[0]) for p in pieces)
    same = all(p[2].shape[1:] == inner and p[2].dtype == pieces[0][2].dtype for p in pieces)
    if same and covered == n * (m or 1):
        if not with_idx and len(pieces) == 1 and len(pieces[0][0]) == n and \
                np.array_equal(pieces[0][0], np.arange(n)):
            return pieces[0][2]
        out = np.empty(shape, dtype=pieces[0][2].dtype)
    else:
        out = np.full(shape, np.nan)
    for rows, idx, vals in pieces:
        if vals.shape[1:] != inner:
            pad = np.full((len(rows),) + tuple(inner), np.nan)
            pad[(slice(None),) + tuple(slice(0, s) for s in vals.shape[1:])] = vals
            vals = pad
        if with_idx:
            out[rows, idx] = vals
        else:
            out[rows] = vals
    return out


def _object_column(n: int, pieces: list[tuple[np.ndarray, object]]) -> np.ndarray:
    out = np.empty(n, dtype=object)
    for rows, value in pieces:
        fill = np.empty(len(rows), dtype=object)
        fill.fill(value)
        out[rows] = fill
    return out


def _rows_block(buf: np.ndarray, offsets: np.ndarray, length: int, rows: np.ndarray
                ) -> np.ndarray:
    """(len(rows), length) uint8: the bytes of some messages of one length, stacked."""
    off = offsets[rows]
    if len(off) and np.all(off == off[0] + np.arange(len(off)) * length):
        return buf[off[0]:off[0] + len(off) * length].reshape(len(off), length)
    return buf[off[:, None] + np.arange(length)[None, :]]


def _normalised(store, msgtype: str, raw: bytes) -> bytes:
    """Re-serialise a message through rosbags (big-endian or odd CDR -> plain LE CDR)."""
    return bytes(store.serialize_cdr(store.deserialize_cdr(raw, msgtype), msgtype))


def decode_generic(store, msgtype, buf, offsets, lengths, problems, keep=None):
    n = len(offsets)
    pieces = _Pieces(keep)
    keep = np.ones(n, dtype=bool)
    for length in np.unique(lengths):
        length = int(length)
        rows = np.flatnonzero(lengths == length)
        block = _rows_block(buf, offsets, length, rows)
        todo = np.arange(len(rows))
        templates = 0
        while len(todo):
            first = int(todo[0])
            raw = block[first].tobytes()
            try:
                lay = walk(store, msgtype, raw)
            except Unsupported:
                try:
                    raw = _normalised(store, msgtype, raw)
                    lay = walk(store, msgtype, raw)
                    pieces.add_layout(lay, rows[first:first + 1],
                                      np.frombuffer(raw, dtype=np.uint8)[None, :])
                except Exception as exc:  # noqa: BLE001 - reported, the row is dropped
                    problems.append(f'{type(exc).__name__}: {exc}')
                    keep[rows[first]] = False
                todo = todo[1:]
                continue
            except (struct.error, IndexError, ValueError, UnicodeError) as exc:
                problems.append(f'{type(exc).__name__}: {exc}')
                keep[rows[first]] = False
                todo = todo[1:]
                continue
            templates += 1
            if templates > 32:  # every message differs: one layout per message
                match = np.array([0])
            else:
                sidx = lay.struct_index
                match = np.flatnonzero((block[todo][:, sidx] == block[first, sidx]).all(axis=1))
            sel = todo[match]
            pieces.add_layout(lay, rows[sel], block[sel])
            todo = np.delete(todo, match)
    kept = np.flatnonzero(keep)
    if len(kept) < n:  # renumber the rows to the kept ones
        remap = np.full(n, -1)
        remap[kept] = np.arange(len(kept))
        pieces.num = {k: [(remap[r], i, v) for r, i, v in ps] for k, ps in pieces.num.items()}
        pieces.txt = {k: [(remap[r], v) for r, v in ps] for k, ps in pieces.txt.items()}
    nk = len(kept)
    fields = {k: _assemble_num(nk, ps) for k, ps in pieces.num.items()}
    strings = {k: _object_column(nk, ps) for k, ps in pieces.txt.items()}
    return fields, strings, None, None, keep


class _Cursor:
    """
    Vectorised CDR reading of n messages at once.

    ``base``: (n,) offsets into ``buf``; ``pos``: (n,) positions inside each message; ``end``: (n,)
    message lengths; ``ok``: (n,) still parseable.
    """

    def __init__(self, buf: np.ndarray, base: np.ndarray, end: np.ndarray) -> None:
        self.buf = buf
        self.base = base.astype(np.int64)
        self.end = end.astype(np.int64)
        self.pos = np.full(len(base), 4, dtype=np.int64)
        self.ok = self.end >= 4

    def _bytes(self, rows: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
        idx = (self.base[rows] + at)[:, None] + np.arange(width)[None, :]
        return self.buf[np.minimum(idx, len(self.buf) - 1)]

    def align(self, rows: np.ndarray, a: int) -> None:
        p = self.pos[rows]
        self.pos[rows] = 4 + ((p - 4 + a - 1) // a) * a

    def u32(self, rows: np.ndarray) -> np.ndarray:
        self.align(rows, 4)
        at = self.pos[rows]
        bad = at + 4 > self.end[rows]
        self.ok[rows[bad]] = False
        v = np.ascontiguousarray(self._bytes(rows, at, 4)).view('<u4')[:, 0].astype(np.int64)
        v[bad] = 0
        self.pos[rows] = at + 4
        return v

    def i32(self, rows: np.ndarray) -> np.ndarray:
        return self.u32(rows).astype(np.uint32).view(np.int32)

    def u8(self, rows: np.ndarray) -> np.ndarray:
        at = self.pos[rows]
        bad = at + 1 > self.end[rows]
        self.ok[rows[bad]] = False
        v = self.buf[np.minimum(self.base[rows] + at, len(self.buf) - 1)].astype(np.int16)
        self.pos[rows] = at + 1
        return v

    def string(self, rows: np.ndarray) -> np.ndarray:
        """(len(rows),) numpy ``S`` array of the next CDR string of each message."""
        ln = self.u32(rows)
        at = self.pos[rows]
        bad = (at + ln > self.end[rows]) | (ln > 1 << 20)
        self.ok[rows[bad]] = False
        ln = np.where(bad, 0, ln)
        text = np.maximum(ln - 1, 0)
        width = int(text.max()) if len(text) else 0
        if width == 0:
            out = np.zeros(len(rows), dtype='S1')
        else:
            blk = self._bytes(rows, at, width)
            blk = np.where(np.arange(width)[None, :] < text[:, None], blk, 0).astype(np.uint8)
            out = np.ascontiguousarray(blk).view(f'S{width}')[:, 0]
        self.pos[rows] = at + ln
        return out


def decode_diagnostics(store, msgtype, buf, offsets, lengths, problems, keep=None):
    """``diagnostic_msgs/msg/DiagnosticArray``, slot by slot over the whole batch."""
    n = len(offsets)
    head = buf[np.minimum(offsets[:, None] + np.arange(2)[None, :], max(len(buf) - 1, 0))] \
        if n else np.zeros((0, 2), np.uint8)
    odd = np.flatnonzero((lengths < 4) | (head[:, 0] != 0) | (head[:, 1] != 1))
    if len(odd):  # rare: rewrite those messages as plain LE CDR, then decode all together
        raws = [buf[o:o + ln].tobytes() for o, ln in zip(offsets, lengths)]
        for i in odd:
            try:
                raws[i] = _normalised(store, msgtype, raws[i])
            except Exception as exc:  # noqa: BLE001 - reported; the row fails below
                problems.append(f'{type(exc).__name__}: {exc}')
                raws[i] = b''
        lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
        offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        buf = np.frombuffer(b''.join(raws), dtype=np.uint8)
    c = _Cursor(buf, offsets, lengths)
    every = np.arange(n)
    sec = c.i32(every)
    nsec = c.u32(every).astype(np.uint32)
    frame = c.string(every)
    nstat = c.u32(every)
    level = np.full(n, -1, dtype=np.int16)
    strs = {k: np.zeros(n, dtype='S1')
            for k in ('status.name', 'status.message', 'status.hardware_id')}
    vals: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for s in range(int(nstat[c.ok].max()) if c.ok.any() else 0):
        rows = every[c.ok & (nstat > s)]
        if not len(rows):
            break
        lv = c.u8(rows)
        name = c.string(rows)
        message = c.string(rows)
        hwid = c.string(rows)
        nkv = c.u32(rows)
        if s == 0:
            level[rows] = lv
            for k, v in (('status.name', name), ('status.message', message),
                         ('status.hardware_id', hwid)):
                if v.dtype.itemsize > strs[k].dtype.itemsize:
                    strs[k] = strs[k].astype(v.dtype)
                strs[k][rows] = v
        prefix = None if s == 0 else name
        live = c.ok[rows]
        for j in range(int(nkv[live].max()) if live.any() else 0):
            sel = (nkv > j) & c.ok[rows]
            r = rows[sel]
            if not len(r):
                break
            key = c.string(r)
            value = c.string(r)
            if prefix is not None:
                key = np.char.add(np.char.add(prefix[sel], b'/'), key)
            good = c.ok[r]
            for u in np.unique(key[good]):
                m = good & (key == u)
                vals.setdefault(u.decode('utf-8', 'replace'), []).append((r[m], value[m]))
    keep = c.ok.copy()
    if not keep.all():
        problems.extend(['message shorter than its strings / sequences'] * int((~keep).sum()))
    kept = np.flatnonzero(keep)
    values: dict[str, np.ndarray] = {}
    present: dict[str, np.ndarray] = {}
    for key, pieces in vals.items():
        width = max(p[1].dtype.itemsize for p in pieces)
        col = np.zeros(n, dtype=f'S{width}')
        pres = np.zeros(n, dtype=bool)
        for r, v in pieces:
            col[r] = v
            pres[r] = True
        values[key] = col[kept]
        present[key] = pres[kept]

    def obj(a: np.ndarray) -> np.ndarray:  # decode each distinct text once
        uniq, inv = np.unique(a[kept], return_inverse=True)
        texts = np.empty(len(uniq), dtype=object)
        texts[:] = [v.decode('utf-8', 'replace') for v in uniq.tolist()]
        return texts[inv.ravel()]

    fields = {'header.stamp.sec': sec[kept], 'header.stamp.nanosec': nsec[kept],
              'status.level': level[kept]}
    strings = {'header.frame_id': obj(frame), **{k: obj(v) for k, v in strs.items()}}
    return fields, strings, values, present, keep


DECODERS: dict[str, Callable] = {
    'diagnostic_msgs/msg/DiagnosticArray': decode_diagnostics,
}
