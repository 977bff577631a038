"""Read a recorded run (rosbag2 MCAP) into numpy arrays, with no ROS install.

``load(path)`` takes a rosbag2 directory (``metadata.yaml`` + ``*.mcap``), a directory
holding ``*.mcap`` files without ``metadata.yaml`` (a recorder that crashed) or a bare
``.mcap`` file, and returns a :class:`Bag`: one :class:`TopicSeries` per recorded topic,
each a set of numpy columns, one row per message in recording order.

Readers (``load(..., reader=...)``; ``'auto'`` tries them in this order):

- ``'fast'``: a record scanner of its own. It walks the MCAP file once, record by record
  (chunks are decompressed: none, zstd, lz4), and groups the messages of each chunk by
  channel with numpy. A file cut mid-write (no footer, a half-written chunk) is read up
  to the cut: the complete records of the cut chunk are salvaged.
- ``'rosbags'``: ``rosbags.rosbag2.Reader`` (uses the MCAP index); refuses cut files.
- ``'mcap'``: the ``mcap`` library's ``StreamReader`` record by record, up to the cut.

Decoding (the same for every reader): messages are decoded in batches of ``BATCH`` per
topic. Messages of a batch that share their CDR layout (same length, same strings and
sequence lengths: every ``PointStamped``, ``JointState`` or ``Path`` one node publishes)
are decoded together: the numeric fields are gathered by offset from the stacked bytes.
The layout comes from walking one message with the field definitions of the rosbags
typestore (``Stores.ROS2_JAZZY``) and is checked against every row (messages that
differ get their own layout). ``DiagnosticArray`` (key/value strings of any length) is
parsed slot by slot, vectorised over the batch. A message the walker cannot lay out
(big-endian CDR, ...) is normalised through rosbags' ``deserialize_cdr``. Types the
typestore lacks are registered from the message definition stored in the bag.

Columns are keyed by field path: ``'point.x'`` (N,), ``'position'`` (N, n) for a float64
sequence, ``'poses[].pose.position.x'`` (N, M) for a field inside a sequence of messages.
Strings go to ``TopicSeries.strings`` (object arrays: one str, or tuple of str, per row).
Rows whose sequences are shorter than others are NaN-padded. Times are integer
nanoseconds: ``log_time`` when the recorder wrote it, ``stamp`` the ``header.stamp``.

Topic names in the bag are absolute (``/joint_states``, or ``/ns/joint_states`` under a
namespace); :meth:`Bag.get` takes the names of the topic table (``topics.TOPICS``).
"""
from __future__ import annotations

import io
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from .. import topics as topic_table

MCAP_MAGIC = b'\x89MCAP0\r\n'
BATCH = 8192
"""Messages per topic decoded together (bounds the raw bytes held in memory)."""
READERS = ('auto', 'fast', 'rosbags', 'mcap')

_NS = 1_000_000_000


class BagError(Exception):
    """A path that is not a readable bag. ``str()`` is one line naming the path."""


class BagWarning(UserWarning):
    """A bag that loads only in part: truncated, missing metadata, undecodable topics."""


# --------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------

@dataclass
class TopicSeries:
    """Every message of one topic, decoded into columns (row i = i-th message in time).

    name: recorded topic name (absolute); msgtype: ``pkg/msg/Type``;
    log_time: (N,) int64 [ns] recording time; fields: numeric columns by field path,
    (N,) or (N, ...) arrays; strings: string fields by path, (N,) object arrays (str, or a
    tuple of str for a string sequence or a string inside a sequence of messages);
    values / present: ``DiagnosticArray`` only: status key -> (N,) UTF-8 bytes array
    (numpy ``S``) and (N,) bool (the message has the key); keys of the second and later
    statuses of a message are prefixed ``'<status name>/'``; qos: offered QoS as recorded.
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

    @property
    def count(self) -> int:
        return len(self)

    @property
    def stamp(self) -> np.ndarray | None:
        """(N,) int64 [ns]: ``header.stamp`` (``clock`` for a Clock), None if the type has
        neither."""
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
        """(N, len(names)) float: ``prefix.x``, ``prefix.y``, ... side by side (a
        ``(N, M)`` field inside a message sequence gives (N, M, len(names)))."""
        return np.stack([np.asarray(self.column(f'{prefix}.{n}'), dtype=float)
                         for n in names], axis=-1)

    def text(self, key: str, row: int = -1) -> str | tuple | None:
        """A string field of one message (default: the last one)."""
        col = self.strings.get(key)
        if col is None or len(col) == 0:
            return None
        return col[row]

    # --- DiagnosticArray key/values ---------------------------------------------------
    def has_value(self, key: str) -> bool:
        return self.present is not None and key in self.present and bool(self.present[key].any())

    def value_text(self, key: str) -> np.ndarray | None:
        """(N,) object array of the value strings of ``key`` (None where a message lacks
        it), or None when no message has the key."""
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
        """(N,) float: a numeric status value, NaN where absent or not a number; None if no
        message has the key."""
        if self.values is None or key not in self.values:
            return None
        return _parse_floats(self.values[key], self.present[key])

    def value_vector(self, key: str, width: int | None = None) -> np.ndarray | None:
        """(N, width) float from comma-separated values (``'1.0,2.0,3.0'``); rows that are
        absent, empty or of another width are NaN. ``width`` defaults to the most common
        one. None if no message has the key."""
        if self.values is None or key not in self.values:
            return None
        return _parse_vectors(self.values[key], self.present[key], width)


@dataclass
class Bag:
    """A loaded bag.

    path: what was opened; files: the MCAP files read; reader: the reader that read it
    (``'fast'``, ``'rosbags'`` or ``'mcap'``); topics: recorded name -> :class:`TopicSeries`;
    types: recorded name -> msgtype (also for topics not decoded); counts: recorded name ->
    messages read; metadata: ``metadata.yaml`` as a dict (None if absent); truncated: a
    file ended before its footer; warnings: what did not load and why.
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

    @property
    def namespace(self) -> str:
        """The namespace of the table's topics in this bag (``''`` at the root)."""
        return _namespace(self.types)

    def resolve(self, name: str) -> str | None:
        """Recorded name of a topic-table name (``'tip'`` -> ``'/tip'`` or ``'/ns/tip'``),
        or None if the bag has no such topic. Absolute names are taken as they are."""
        return _resolve(name, self.types, self.namespace)

    def get(self, name: str) -> TopicSeries | None:
        """The series of a topic-table name (or an absolute name); None if not recorded
        (or recorded but not decoded)."""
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
    """What a bag holds, without decoding it (:func:`inspect`).

    types / counts: recorded name -> msgtype / message count; start_ns, end_ns: first and
    last recording time [ns]; missing: topic-table names not recorded.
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

    def format(self) -> str:
        """A table for people: topic, type, count, then what is missing."""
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
        for msg in self.warnings:
            lines.append(f'warning: {msg}')
        return '\n'.join(lines)


# --------------------------------------------------------------------------------------
# topic-name resolution
# --------------------------------------------------------------------------------------

def _namespace(recorded: Iterable[str]) -> str:
    table = sorted((t.name for t in topic_table.TOPICS if not t.name.startswith('/')),
                   key=len, reverse=True)
    votes: dict[str, int] = {}
    for rec in recorded:
        for name in table:
            if rec.endswith('/' + name):
                ns = rec[:-len(name) - 1]
                votes[ns] = votes.get(ns, 0) + 1
                break
    if not votes:
        return ''
    return max(sorted(votes), key=lambda ns: (votes[ns], -len(ns)))


def _resolve(name: str, recorded: Iterable[str], ns: str) -> str | None:
    rec = set(recorded)
    if name.startswith('/'):
        return name if name in rec else None
    for cand in (f'{ns}/{name}', f'/{name}'):
        if cand in rec:
            return cand
    return None


# --------------------------------------------------------------------------------------
# CDR layout walker
# --------------------------------------------------------------------------------------

_PRIM = {
    'bool': ('u1', 1), 'byte': ('u1', 1), 'char': ('u1', 1), 'octet': ('u1', 1),
    'int8': ('i1', 1), 'uint8': ('u1', 1), 'int16': ('<i2', 2), 'uint16': ('<u2', 2),
    'int32': ('<i4', 4), 'uint32': ('<u4', 4), 'int64': ('<i8', 8), 'uint64': ('<u8', 8),
    'float32': ('<f4', 4), 'float64': ('<f8', 8),
}
_BASE, _NAME, _ARRAY, _SEQ = 1, 2, 3, 4
_U32 = struct.Struct('<I')


class _Unsupported(Exception):
    """A message the walker cannot lay out (big-endian, wstring, ...)."""


class _Layout:
    """Where the fields of one serialized message are.

    leaves: (key, idx, offset, dtype, count, scalar) per numeric field; idx is the element
    index inside the innermost sequence of messages (None outside one); offset from the
    start of the raw bytes (the 4-byte encapsulation header included).
    strings: (key, idx, value). spans: byte ranges of string lengths, string bytes and
    sequence lengths: two messages with equal bytes there share the layout.
    """

    __slots__ = ('leaves', 'strings', 'spans', '_sidx')

    def __init__(self) -> None:
        self.leaves: list[tuple[str, int | None, int, str, int, bool]] = []
        self.strings: list[tuple[str, int | None, object]] = []
        self.spans: list[tuple[int, int]] = []
        self._sidx: np.ndarray | None = None

    @property
    def struct_index(self) -> np.ndarray:
        if self._sidx is None:
            parts = [np.arange(a, b) for a, b in self.spans]
            self._sidx = np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)
        return self._sidx


def _walk(store, msgtype: str, raw: bytes) -> _Layout:
    """Lay out one CDR message (plain little-endian CDR, as ROS 2 writes) from its type."""
    if len(raw) < 4 or raw[0] != 0 or raw[1] != 1:
        raise _Unsupported('not plain little-endian CDR')
    lay = _Layout()
    pos = _walk_msg(store, msgtype, raw, 4, '', None, lay)
    if pos > len(raw):
        raise struct.error(f'message shorter than its layout ({len(raw)} < {pos} bytes)')
    return lay


def _align(pos: int, size: int) -> int:
    return 4 + ((pos - 4 + size - 1) // size) * size


def _read_string(raw: bytes, pos: int, lay: _Layout) -> tuple[str, int]:
    pos = _align(pos, 4)
    (n,) = _U32.unpack_from(raw, pos)
    end = pos + 4 + n
    if end > len(raw):
        raise struct.error('string runs past the end of the message')
    lay.spans.append((pos, end))
    return bytes(raw[pos + 4:end - 1 if n else end]).decode('utf-8', 'replace'), end


def _walk_msg(store, msgtype: str, raw: bytes, pos: int, prefix: str, idx: int | None,
              lay: _Layout) -> int:
    try:
        fields = store.fielddefs[msgtype][1]
    except KeyError:
        raise _Unsupported(f'unknown type {msgtype}') from None
    for fname, (ntype, desc) in fields:
        key = prefix + fname
        if ntype == _NAME:
            pos = _walk_msg(store, desc, raw, pos, key + '.', idx, lay)
        elif ntype == _BASE:
            base = desc[0]
            if base == 'string':
                text, pos = _read_string(raw, pos, lay)
                lay.strings.append((key, idx, text))
            elif base in _PRIM:
                dt, size = _PRIM[base]
                pos = _align(pos, size)
                lay.leaves.append((key, idx, pos, dt, 1, True))
                pos += size
            else:
                raise _Unsupported(f'{key}: {base}')
        elif ntype in (_ARRAY, _SEQ):
            (etype, edesc), length = desc
            if ntype == _SEQ:
                pos = _align(pos, 4)
                if pos + 4 > len(raw):
                    raise struct.error('sequence length past the end of the message')
                lay.spans.append((pos, pos + 4))
                (length,) = _U32.unpack_from(raw, pos)
                pos += 4
            if etype == _BASE and edesc[0] in _PRIM:
                dt, size = _PRIM[edesc[0]]
                if length:
                    pos = _align(pos, size)
                lay.leaves.append((key, idx, pos, dt, int(length), False))
                pos += size * length
            elif etype == _BASE and edesc[0] == 'string':
                texts = []
                for _ in range(length):
                    text, pos = _read_string(raw, pos, lay)
                    texts.append(text)
                lay.strings.append((key, idx, tuple(texts)))
            elif etype == _NAME:
                if idx is None:
                    sub = key + '[].'
                else:  # nested sequences: the outer index becomes literal
                    sub = key.replace('[]', f'[{idx}]', 1) + '[].'
                for i in range(length):
                    pos = _walk_msg(store, edesc, raw, pos, sub, i, lay)
            else:
                raise _Unsupported(f'{key}: {edesc}')
        else:
            raise _Unsupported(f'{key}: node type {ntype}')
        if pos > len(raw):
            raise struct.error(f'{key}: past the end of the message')
    return pos


# --------------------------------------------------------------------------------------
# batch decoders: (store, msgtype, buf (B,) uint8, offsets (n,), lengths (n,), problems)
#   -> (fields, strings, values | None, present | None, keep (n,) bool)
# --------------------------------------------------------------------------------------

class _Pieces:
    """Values of one batch, piece by piece: (rows, idx, values) per key (``keep``: which
    numeric field paths to keep; None: all)."""

    def __init__(self, keep: Callable[[str], bool] | None = None) -> None:
        self.keep = keep
        self.num: dict[str, list[tuple[np.ndarray, int | None, np.ndarray]]] = {}
        self.txt: dict[str, list[tuple[np.ndarray, object]]] = {}

    def add_layout(self, lay: _Layout, rows: np.ndarray, block: np.ndarray) -> None:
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


def _decode_generic(store, msgtype, buf, offsets, lengths, problems, keep=None):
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
                lay = _walk(store, msgtype, raw)
            except _Unsupported:
                try:
                    raw = _normalised(store, msgtype, raw)
                    lay = _walk(store, msgtype, raw)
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
    """Vectorised CDR reading of n messages at once: base (n,) offsets into buf, pos (n,)
    positions inside each message, end (n,) message lengths, ok (n,) still parseable."""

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


def _decode_diagnostics(store, msgtype, buf, offsets, lengths, problems, keep=None):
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
    strs = {k: np.zeros(n, dtype='S1') for k in ('status.name', 'status.message',
                                                  'status.hardware_id')}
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


_DECODERS: dict[str, Callable] = {
    'diagnostic_msgs/msg/DiagnosticArray': _decode_diagnostics,
}


# --------------------------------------------------------------------------------------
# collecting messages
# --------------------------------------------------------------------------------------

class _Topic:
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
        dec = _DECODERS.get(self.msgtype, _decode_generic)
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


class _Collector:
    """Receives the messages of any reader and decodes them in batches."""

    def __init__(self, store, wanted: Callable[[str], bool], decode: bool = True,
                 batch: int = BATCH, fields: Mapping[str, Sequence[str]] | None = None
                 ) -> None:
        self.store = store
        self.wanted = wanted
        self.fields = fields
        self.decode = decode
        self.batch = batch
        self.topics: dict[str, _Topic] = {}
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.first: int | None = None
        self.last: int | None = None
        self.notes: list[str] = []

    def reset(self) -> None:
        self.__init__(self.store, self.wanted, self.decode, self.batch,  # type: ignore[misc]
                      self.fields)

    def topic(self, name: str, msgtype: str, msgdef: str, fmt: str, qos: str
              ) -> tuple[_Topic | None, str]:
        """(accumulator, or None if the topic is not decoded; the key it is counted as)."""
        key = name if self.types.get(name, msgtype) == msgtype else f'{name}#{msgtype}'
        acc = self.topics.get(key)
        if acc is not None:
            return acc, key
        self.types[key] = msgtype
        self.counts.setdefault(key, 0)
        if not self.wanted(name) or not self.decode:
            return None, key
        if not _ensure_type(self.store, msgtype, msgdef, fmt, self.notes):
            return None, key
        acc = self.topics[key] = _Topic(key, msgtype, qos, True, _field_filter(self.fields, name))
        return acc, key

    def _times(self, lo: int, hi: int) -> None:
        if self.first is None or lo < self.first:
            self.first = lo
        if self.last is None or hi > self.last:
            self.last = hi

    def add_one(self, acc: _Topic | None, key: str, log_time: int, raw) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1
        self._times(log_time, log_time)
        if acc is not None:
            acc.add_one(raw, log_time)
            if acc.pending >= self.batch:
                acc.flush(self.store)

    def add_block(self, acc: _Topic | None, key: str, data: bytes, lengths: np.ndarray,
                  times: np.ndarray) -> None:
        if not len(lengths):
            return
        self.counts[key] = self.counts.get(key, 0) + len(lengths)
        self._times(int(times.min()), int(times.max()))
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


def _ensure_type(store, msgtype: str, msgdef: str, fmt: str, notes: list[str]) -> bool:
    if msgtype in store.fielddefs:
        return True
    try:
        from rosbags.typesys import get_types_from_idl, get_types_from_msg

        if fmt == 'idl' or msgdef.lstrip().startswith('=' * 10 + '\nIDL'):
            types = get_types_from_idl(msgdef)
        else:
            types = get_types_from_msg(msgdef, msgtype)
        store.register(types)
        return msgtype in store.fielddefs
    except Exception as exc:  # noqa: BLE001 - any parse failure: the topic is skipped
        notes.append(f'type {msgtype} is not known and its definition could not be '
                     f'parsed ({exc}); its topic is counted, not decoded')
        return False


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


# --------------------------------------------------------------------------------------
# sources
# --------------------------------------------------------------------------------------

@dataclass
class _Source:
    path: Path
    files: list[Path]
    metadata: dict | None
    notes: list[str]


def _is_mcap(p: Path) -> bool:
    try:
        with open(p, 'rb') as f:
            return f.read(8) == MCAP_MAGIC
    except OSError:
        return False


def _locate(path: str | Path) -> _Source:
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or directory')
    notes: list[str] = []
    if p.is_file():
        if p.name == 'metadata.yaml':
            return _locate(p.parent)
        if not _is_mcap(p):
            raise BagError(f'{p}: not an MCAP file (expected a rosbag2 directory or a .mcap)')
        return _Source(p, [p], None, notes)
    meta_path = p / 'metadata.yaml'
    metadata = None
    files: list[Path] = []
    if meta_path.exists():
        import yaml

        try:
            doc = yaml.safe_load(meta_path.read_text(encoding='utf-8')) or {}
            metadata = doc.get('rosbag2_bagfile_information', doc)
            if not isinstance(metadata, dict):
                raise ValueError('not a mapping')
        except Exception as exc:  # noqa: BLE001 - fall back to the files themselves
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            notes.append(f'metadata.yaml is unreadable ({first}); reading the .mcap files')
            metadata = None
        if metadata is not None:
            storage = metadata.get('storage_identifier', 'mcap')
            if storage not in ('mcap', '', None):
                raise BagError(f'{p}: storage {storage!r} is not supported (MCAP only)')
            for rel in metadata.get('relative_file_paths') or []:
                fp = p / rel
                if fp.exists():
                    files.append(fp)
                else:
                    notes.append(f'{rel} is listed in metadata.yaml but missing')
    if not files:
        files = sorted(f for f in p.glob('*.mcap') if f.is_file())
        if not files:
            raise BagError(f'{p}: not a bag (no metadata.yaml and no .mcap file in it)')
        if not meta_path.exists():
            notes.append('no metadata.yaml (the recording did not finish?): '
                         'reading the .mcap files directly')
    bad = [f for f in files if not _is_mcap(f)]
    if bad and len(bad) == len(files):
        raise BagError(f'{p}: not a bag ({bad[0].name} is not an MCAP file)')
    for f in bad:
        notes.append(f'{f.name} is not an MCAP file: skipped')
    return _Source(p, [f for f in files if f not in bad], metadata, notes)


# --------------------------------------------------------------------------------------
# reader 1: own MCAP scanner
# --------------------------------------------------------------------------------------

def _decompress(compression: str, data: bytes, partial: bool) -> bytes:
    if compression in ('', 'none'):
        return data
    if compression == 'zstd':
        try:
            from compression import zstd  # type: ignore[import-not-found]
        except ImportError:
            from backports import zstd  # type: ignore[import-not-found,no-redef]
        if partial:
            return zstd.ZstdDecompressor().decompress(data)
        return zstd.decompress(data)
    if compression == 'lz4':
        import lz4.frame

        if partial:
            return lz4.frame.LZ4FrameDecompressor().decompress(data)
        return lz4.frame.decompress(data)
    raise ValueError(f'unsupported chunk compression {compression!r}')


def _rd_str(rec: io.BytesIO) -> str:
    (ln,) = struct.unpack('<I', rec.read(4))
    return rec.read(ln).decode('utf-8', 'replace')


def _rd_map(rec: io.BytesIO) -> dict[str, str]:
    (ln,) = struct.unpack('<I', rec.read(4))
    end = rec.tell() + ln
    out = {}
    while rec.tell() < end:
        k = _rd_str(rec)
        out[k] = _rd_str(rec)
    return out


class _Channels:
    """Schemas and channels of one MCAP file, mapped to the collector's topics."""

    def __init__(self, col: _Collector) -> None:
        self.col = col
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.map: dict[int, tuple[_Topic | None, str]] = {}
        self.pending: dict[int, tuple[str, int, str, str]] = {}
        self.other_encodings: set[str] = set()

    def schema(self, sid: int, name: str, encoding: str, data) -> None:
        if isinstance(data, (bytes, bytearray, memoryview)):
            data = bytes(data).decode('utf-8', 'replace')
        self.schemas[sid] = (name, 'idl' if encoding == 'ros2idl' else 'msg', data)
        for cid, (topic, s, enc, qos) in list(self.pending.items()):
            if s == sid:
                del self.pending[cid]
                self.channel(cid, topic, s, enc, qos)

    def channel(self, cid: int, topic: str, sid: int, encoding: str, qos: str) -> None:
        if cid in self.map:
            return
        if sid not in self.schemas:
            self.pending[cid] = (topic, sid, encoding, qos)
            return
        name, fmt, data = self.schemas[sid]
        if encoding != 'cdr':
            self.other_encodings.add(f'{topic} ({encoding})')
            self.col.types.setdefault(topic, name)
            self.map[cid] = (None, topic)
            return
        self.map[cid] = self.col.topic(topic, name, data, fmt, qos)

    def schema_record(self, body) -> None:
        (sid,) = struct.unpack_from('<H', body, 0)
        rec = io.BytesIO(bytes(body[2:]))
        name = _rd_str(rec)
        enc = _rd_str(rec)
        (ln,) = struct.unpack('<I', rec.read(4))
        self.schema(sid, name, enc, rec.read(ln))

    def channel_record(self, body) -> None:
        cid, sid = struct.unpack_from('<HH', body, 0)
        rec = io.BytesIO(bytes(body[4:]))
        topic = _rd_str(rec)
        enc = _rd_str(rec)
        meta = _rd_map(rec)
        self.channel(cid, topic, sid, enc, meta.get('offered_qos_profiles', ''))


_HDR = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQ')


def _scan_chunk(content: bytes, ch: _Channels) -> bool:
    """Feed the records of a chunk's content; False if it ends inside a record."""
    cids: list[int] = []
    starts: list[int] = []
    ends: list[int] = []
    times: list[int] = []
    unpack_hdr, unpack_msg = _HDR.unpack_from, _MSG.unpack_from
    pos, n = 0, len(content)
    complete = True
    while pos < n:
        if pos + 9 > n:
            complete = False
            break
        op, ln = unpack_hdr(content, pos)
        end = pos + 9 + ln
        if end > n:
            complete = False
            break
        if op == 0x05:
            cid, _seq, lt = unpack_msg(content, pos + 9)
            cids.append(cid)
            starts.append(pos + 31)
            ends.append(end)
            times.append(lt)
        elif op == 0x03:
            ch.schema_record(memoryview(content)[pos + 9:end])
        elif op == 0x04:
            ch.channel_record(memoryview(content)[pos + 9:end])
        pos = end
    if not cids:
        return complete
    _emit(np.frombuffer(content, dtype=np.uint8), np.asarray(cids, dtype=np.int64),
          np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64),
          np.asarray(times, dtype=np.uint64).astype(np.int64), ch)
    return complete


def _emit(buf: np.ndarray, cid_a: np.ndarray, st_a: np.ndarray, end_a: np.ndarray,
          t_a: np.ndarray, ch: _Channels) -> None:
    """Hand the messages of one chunk (payload spans [st, end) of buf) to their topics."""
    ln_a = end_a - st_a
    for cid in np.unique(cid_a):
        target = ch.map.get(int(cid))
        if target is None:
            continue
        sel = np.flatnonzero(cid_a == cid)
        lens = ln_a[sel]
        acc, key = target
        if acc is None:  # counted only
            ch.col.add_block(None, key, b'', lens, t_a[sel])
            continue
        cum = np.cumsum(lens)
        idx = np.repeat(st_a[sel] - (cum - lens), lens) + np.arange(int(cum[-1]))
        ch.col.add_block(acc, key, buf[idx].tobytes(), lens, t_a[sel])


def _scan_chunk_indexed(content: bytes, index: list[tuple[int, np.ndarray]],
                        ch: _Channels) -> bool:
    """Feed a chunk's records using its MessageIndex records (vectorised). Returns False
    when the index does not match the content (the caller then scans it record by record).
    """
    buf = np.frombuffer(content, dtype=np.uint8)
    n = len(buf)
    cids = np.concatenate([np.full(len(e), c, dtype=np.int64) for c, e in index])
    entries = np.concatenate([e for _, e in index]).astype(np.int64)
    times, off = entries[:, 0], entries[:, 1]
    if len(off) == 0 or off.min() < 0 or off.max() + 31 > n:
        return False
    if not np.all(buf[off] == 0x05):
        return False
    reclen = np.ascontiguousarray(buf[off[:, None] + np.arange(1, 9)]).view('<u8')[:, 0]
    reclen = reclen.astype(np.int64)
    end = off + 9 + reclen
    chan = np.ascontiguousarray(buf[off[:, None] + np.arange(9, 11)]).view('<u2')[:, 0]
    if end.max() > n or reclen.min() < 22 or not np.array_equal(chan.astype(np.int64), cids):
        return False
    order = np.argsort(off, kind='stable')
    so, se = off[order], end[order]
    if np.any(so[1:] < se[:-1]):  # overlapping records: not a valid index
        return False
    gap_lo = np.concatenate([[0], se])
    gap_hi = np.concatenate([so, [n]])
    for lo, hi in zip(gap_lo[gap_hi > gap_lo], gap_hi[gap_hi > gap_lo]):
        pos = int(lo)
        while pos + 9 <= hi:  # schema / channel records between the messages
            op, ln = _HDR.unpack_from(content, pos)
            e = pos + 9 + ln
            if e > hi:
                return False
            if op == 0x03:
                ch.schema_record(memoryview(content)[pos + 9:e])
            elif op == 0x04:
                ch.channel_record(memoryview(content)[pos + 9:e])
            pos = e
    _emit(buf, cids, off + 31, end, times, ch)
    return True


def _records(fpath: Path):
    """Top-level events of one MCAP file, in file order, up to a cut.

    Yields ('chunk', content, partial, index), ('message', body), ('schema', body),
    ('channel', body), then exactly one of ('footer',) or ('cut', where). ``index`` lists
    the chunk's MessageIndex records as (channel id, (k, 2) uint64 [log_time, offset]).
    """
    size = fpath.stat().st_size
    with open(fpath, 'rb') as f:
        if f.read(8) != MCAP_MAGIC:
            raise BagError(f'{fpath}: not an MCAP file')
        pending: list = []  # [content, partial, index] of the last chunk, until its indexes
        while True:
            head = f.read(9)
            if len(head) < 9:
                if pending:
                    yield ('chunk', *pending)
                yield ('cut', f'a record header at byte {f.tell() - len(head)}'
                       if head else 'the end of the file')
                return
            op, ln = _HDR.unpack(head)
            at = f.tell()
            if op == 0x07 and pending:
                body = f.read(ln)
                if len(body) == ln and ln >= 6:
                    (rl,) = struct.unpack_from('<I', body, 2)
                    if 6 + rl <= ln and rl % 16 == 0:
                        (cid,) = struct.unpack_from('<H', body, 0)
                        pending[2].append((cid, np.frombuffer(body, dtype='<u8', count=rl // 8,
                                                              offset=6).reshape(-1, 2)))
                continue
            if pending:
                yield ('chunk', *pending)
                pending = []
            if op not in (0x02, 0x03, 0x04, 0x05, 0x06):
                if at + ln > size:
                    yield ('cut', f'a record at byte {at - 9}')
                    return
                f.seek(ln, 1)
                continue
            if ln > size:
                yield ('cut', f'a record at byte {at - 9} (bad length)')
                return
            body = f.read(ln)
            short = len(body) < ln
            if op == 0x06:
                try:
                    (clen,) = struct.unpack_from('<I', body, 28)
                    comp = body[32:32 + clen].decode('ascii', 'replace')
                    (rlen,) = struct.unpack_from('<Q', body, 32 + clen)
                except struct.error:
                    yield ('cut', f'a chunk header at byte {at - 9}')
                    return
                data = body[40 + clen:40 + clen + rlen]
                partial = short or len(data) < rlen
                try:
                    content = _decompress(comp, data, partial)
                except Exception as exc:  # noqa: BLE001 - a broken chunk ends the file
                    yield ('cut', f'a chunk at byte {at - 9} ({type(exc).__name__}: {exc})')
                    return
                if partial:
                    yield ('chunk', content, True, [])
                    yield ('cut', f'a chunk at byte {at - 9} (its complete records were read)')
                    return
                pending = [content, False, []]
            elif short:
                yield ('cut', f'a record at byte {at - 9}')
                return
            elif op == 0x02:
                yield ('footer',)
                return
            else:
                yield ({0x03: 'schema', 0x04: 'channel', 0x05: 'message'}[op], body)


def _read_fast(src: _Source, col: _Collector) -> tuple[bool, list[str]]:
    """Every message of every file, in one pass per file; reads up to a cut."""
    truncated = False
    notes: list[str] = []
    for fpath in src.files:
        ch = _Channels(col)
        size = fpath.stat().st_size
        footer = False
        cut = None
        for ev in _records(fpath):
            kind = ev[0]
            if kind == 'chunk':
                _, content, partial, index = ev
                if index and not partial and _scan_chunk_indexed(content, index, ch):
                    continue
                if not _scan_chunk(content, ch) and not partial:
                    cut = 'a chunk with an incomplete record'
            elif kind == 'message':
                cid, _seq, lt = _MSG.unpack_from(ev[1], 0)
                target = ch.map.get(cid)
                if target is not None:
                    col.add_one(target[0], target[1], lt, ev[1][22:])
            elif kind == 'schema':
                ch.schema_record(ev[1])
            elif kind == 'channel':
                ch.channel_record(ev[1])
            elif kind == 'footer':
                footer = True
            else:
                cut = ev[1]
        if ch.other_encodings:
            notes.append('not CDR, not decoded: ' + ', '.join(sorted(ch.other_encodings)))
        if not footer:
            truncated = True
            notes.append(f'{fpath.name} is truncated (no footer; {size} bytes, cut in '
                         f'{cut or "the end of the file"}): loaded the messages before the cut')
    return truncated, notes


@dataclass(frozen=True)
class RawMessage:
    """One recorded message as it is in the bag: topic (absolute name), msgtype,
    log_time [ns], data (serialized CDR bytes), qos (offered QoS profiles, as recorded)."""

    topic: str
    msgtype: str
    log_time: int
    data: bytes
    qos: str = ''


def iter_raw(path: str | Path, topics: Iterable[str] | None = None):
    """The recorded messages one by one, serialized, in file (recording) order, up to any
    cut (the replay node's source). ``topics``: table or absolute names (default: all).
    Raises :class:`BagError` for a path that is not a bag."""
    src = _locate(path)
    want = _wanted(topics)
    for fpath in src.files:
        schemas: dict[int, str] = {}
        chans: dict[int, tuple[str, str, str] | None] = {}
        pend: dict[int, tuple[str, int, str, str]] = {}

        def schema(body) -> None:
            (sid,) = struct.unpack_from('<H', body, 0)
            rec = io.BytesIO(bytes(body[2:]))
            schemas[sid] = _rd_str(rec)
            for cid, (topic, s, enc, qos) in list(pend.items()):
                if s == sid:
                    del pend[cid]
                    chans[cid] = (topic, schemas[sid], qos) if enc == 'cdr' and want(topic) \
                        else None

        def channel(body) -> None:
            cid, sid = struct.unpack_from('<HH', body, 0)
            rec = io.BytesIO(bytes(body[4:]))
            topic = _rd_str(rec)
            enc = _rd_str(rec)
            qos = _rd_map(rec).get('offered_qos_profiles', '')
            if sid not in schemas:
                pend[cid] = (topic, sid, enc, qos)
                return
            chans[cid] = (topic, schemas[sid], qos) if enc == 'cdr' and want(topic) else None

        def message(content, pos: int, end: int):
            cid, _seq, lt = _MSG.unpack_from(content, pos)
            ch = chans.get(cid)
            if ch is not None:
                return RawMessage(ch[0], ch[1], lt, bytes(content[pos + 22:end]), ch[2])
            return None

        for ev in _records(fpath):
            kind = ev[0]
            if kind == 'chunk':
                content = ev[1]
                pos, n = 0, len(content)
                while pos + 9 <= n:
                    op, ln = _HDR.unpack_from(content, pos)
                    end = pos + 9 + ln
                    if end > n:
                        break
                    if op == 0x05:
                        m = message(content, pos + 9, end)
                        if m is not None:
                            yield m
                    elif op == 0x03:
                        schema(memoryview(content)[pos + 9:end])
                    elif op == 0x04:
                        channel(memoryview(content)[pos + 9:end])
                    pos = end
            elif kind == 'message':
                m = message(ev[1], 0, len(ev[1]))
                if m is not None:
                    yield m
            elif kind == 'schema':
                schema(ev[1])
            elif kind == 'channel':
                channel(ev[1])


# --------------------------------------------------------------------------------------
# reader 2: rosbags; reader 3: mcap StreamReader
# --------------------------------------------------------------------------------------

def _read_rosbags(src: _Source, col: _Collector) -> tuple[bool, list[str]]:
    """Every message through rosbags (intact bags); raises if rosbags refuses."""
    from rosbags.rosbag2 import Reader

    targets = [src.path] if (src.metadata is not None and src.path.is_dir()) else src.files
    for target in targets:
        with Reader(target) as reader:
            accs = {}
            for c in reader.connections:
                qos = ''
                ext = getattr(c, 'ext', None)
                if ext is not None and getattr(ext, 'offered_qos_profiles', None):
                    qos = repr(ext.offered_qos_profiles)
                fmt = getattr(getattr(c.msgdef, 'format', None), 'name', 'MSG').lower()
                accs[c.id] = col.topic(c.topic, c.msgtype, c.msgdef.data or '', fmt, qos)
            add = col.add_one
            for conn, t, raw in reader.messages():
                acc, key = accs[conn.id]
                add(acc, key, t, raw)
    return False, []


def _read_mcap_stream(src: _Source, col: _Collector) -> tuple[bool, list[str]]:
    """Every message record by record with the ``mcap`` library, up to any cut."""
    from mcap import records as R
    from mcap.stream_reader import StreamReader

    truncated = False
    notes: list[str] = []
    for fpath in src.files:
        ch = _Channels(col)
        size = fpath.stat().st_size
        footer = False
        with open(fpath, 'rb') as f:
            reader = StreamReader(f, emit_chunks=True, record_size_limit=None)
            try:
                for rec in reader.records:
                    at_eof = f.tell() >= size  # an intact file ends with its footer
                    if isinstance(rec, R.Chunk):
                        content = _decompress(rec.compression, rec.data, at_eof)
                        if not _scan_chunk(content, ch) or at_eof:
                            break
                    elif isinstance(rec, R.Message):
                        if at_eof:  # possibly cut short: drop it
                            break
                        target = ch.map.get(rec.channel_id)
                        if target is not None:
                            col.add_one(target[0], target[1], rec.log_time, rec.data)
                    elif isinstance(rec, R.Schema):
                        ch.schema(rec.id, rec.name, rec.encoding, rec.data)
                    elif isinstance(rec, R.Channel):
                        ch.channel(rec.id, rec.topic, rec.schema_id, rec.message_encoding,
                                   (rec.metadata or {}).get('offered_qos_profiles', ''))
                    elif isinstance(rec, R.Footer):
                        footer = True
            except Exception as exc:  # noqa: BLE001 - any failure: the file ends here
                if type(exc).__name__ not in ('EndOfFile',) and \
                        not isinstance(exc, (EOFError, struct.error)):
                    notes.append(f'{fpath.name}: stopped near byte {f.tell()}: '
                                 f'{type(exc).__name__}: {exc}')
        if ch.other_encodings:
            notes.append('not CDR, not decoded: ' + ', '.join(sorted(ch.other_encodings)))
        if not footer:
            truncated = True
            notes.append(f'{fpath.name} is truncated (no footer; {size} bytes): loaded the '
                         'messages before the cut')
    return truncated, notes


_READ = {'fast': _read_fast, 'rosbags': _read_rosbags, 'mcap': _read_mcap_stream}


# --------------------------------------------------------------------------------------
# public entry points
# --------------------------------------------------------------------------------------

def _table_name(rec: str) -> str | None:
    """The topic-table name a recorded name stands for (``topics.entry``)."""
    t = topic_table.entry(rec)
    return None if t is None else t.name.lstrip('/')


def _matches(rec: str, spec: str) -> bool:
    """Does a recorded topic name match a requested one (absolute, or a table name)?"""
    if spec.startswith('/'):
        return rec == spec
    table = _table_name(rec)
    if table is not None:
        return table == spec
    return rec == '/' + spec or rec.endswith('/' + spec)


def _wanted(topics: Iterable[str] | None) -> Callable[[str], bool]:
    if topics is None:
        return lambda name: True
    names = list(topics)
    return lambda rec: any(_matches(rec, n) for n in names)


def _field_filter(fields: Mapping[str, Sequence[str]] | None, rec: str
                  ) -> Callable[[str], bool] | None:
    if not fields:
        return None
    from fnmatch import fnmatchcase

    for spec, patterns in fields.items():
        if _matches(rec, spec):
            pats = list(patterns)
            return lambda key: any(fnmatchcase(key, p) for p in pats)
    return None


def _read(path: str | Path, topics: Iterable[str] | None, decode: bool, batch: int,
          reader: str, fields: Mapping[str, Sequence[str]] | None = None
          ) -> tuple[_Source, _Collector, str, bool, list[str]]:
    if reader not in READERS:
        raise ValueError(f'reader = {reader!r}: choose one of {", ".join(READERS)}')
    src = _locate(path)
    col = _Collector(_typestore(), _wanted(topics), decode=decode, batch=batch,
                     fields=fields)
    notes = list(src.notes)
    order = ['fast', 'rosbags', 'mcap'] if reader == 'auto' else [reader]
    failures: list[str] = []
    for name in order:
        try:
            truncated, more = _READ[name](src, col)
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - try the next reader
            first = str(exc).splitlines()[0] if str(exc) else ''
            failures.append(f'reader {name!r} failed ({type(exc).__name__}: {first})')
            col.reset()
            continue
        notes.extend(f + '; read with the next one' for f in failures)
        notes.extend(more)
        return src, col, name, truncated, notes
    raise BagError(f'{src.path}: unreadable: ' + '; '.join(failures))


def load(path: str | Path, topics: Iterable[str] | None = None, *, batch: int = BATCH,
         reader: str = 'auto', fields: Mapping[str, Sequence[str]] | None = None,
         warn: bool = True) -> Bag:
    """Load a bag into numpy columns (see the module docstring).

    path: a rosbag2 directory, a directory of .mcap files, or one .mcap file.
    topics: topic-table names (``'tip'``) or absolute names to decode (default: all); the
    others are still counted. reader: ``'auto'``, ``'fast'``, ``'rosbags'`` or ``'mcap'``.
    fields: topic -> glob patterns of the numeric field paths to keep (e.g.
    ``{'backbone_shape': ['header.*', 'poses[].pose.position.*']}``); default: all.
    warn: also issue each note as a :class:`BagWarning`.
    Raises :class:`BagError` (one line) for a path that is not a readable bag.
    """
    src, col, used, truncated, notes = _read(path, topics, True, batch, reader, fields)
    series, more = col.finish()
    notes.extend(more)
    if not col.counts or not any(col.counts.values()):
        notes.append('the bag holds no messages')
    bag = Bag(path=src.path, files=src.files, reader=used, topics=series,
              types=dict(col.types), counts=dict(col.counts), metadata=src.metadata,
              truncated=truncated, warnings=notes)
    if warn:
        for msg in notes:
            warnings.warn(f'{src.path.name}: {msg}', BagWarning, stacklevel=2)
    return bag


def inspect(path: str | Path, *, warn: bool = False) -> BagInfo:
    """Topics, types and message counts of a bag, and the table topics it lacks (the
    messages are scanned, not decoded). Raises :class:`BagError` for a non-bag."""
    src, col, used, truncated, notes = _read(path, None, False, BATCH, 'auto')
    types, counts = dict(col.types), dict(col.counts)
    ns = _namespace(types)
    missing = [t.name for t in topic_table.TOPICS
               if (rec := _resolve(t.name, types, ns)) is None or counts.get(rec, 0) == 0]
    if warn:
        for msg in notes:
            warnings.warn(f'{src.path.name}: {msg}', BagWarning, stacklevel=2)
    return BagInfo(src.path, src.files, used, types, counts, col.first, col.last,
                   src.metadata, truncated, notes, missing, ns)


# --------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------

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
    """All numbers of an ``S`` array of comma-separated texts, in order (no Python
    objects per value: the fixed-width bytes are joined with commas, NULs dropped)."""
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


def serialize(store, msg, msgtype: str | None = None) -> bytes:
    """CDR bytes of a typestore message (helper for writers and tests)."""
    return bytes(store.serialize_cdr(msg, msgtype or msg.__msgtype__))


def typestore():
    """A rosbags typestore of ROS 2 Jazzy (what the loader decodes with)."""
    return _typestore()


# --------------------------------------------------------------------------------------
# encoding (writers: tests, benchmark, RunLog export)
# --------------------------------------------------------------------------------------

def encode_fixed(store, msgtype: str, template, columns: Mapping[str, np.ndarray], n: int
                 ) -> list[bytes]:
    """``n`` CDR messages that differ from ``template`` only in numeric fields.

    template: a typestore message fixing every string and sequence length; columns: field
    path (as in :attr:`TopicSeries.fields`) -> (n,) or (n, count) values; a field inside
    a sequence of messages (``'poses[].pose.position.x'``) takes (n, M) or (n,) (the same
    value for every element). Fields not given keep the template's value. Raises
    ValueError for a key that is not a numeric field of the type.
    """
    raw = serialize(store, template, msgtype)
    lay = _walk(store, msgtype, raw)
    block = np.tile(np.frombuffer(raw, dtype=np.uint8), (n, 1))
    known = {leaf[0] for leaf in lay.leaves}
    extra = set(columns) - known
    if extra:
        raise ValueError(f'{msgtype}: no numeric field {", ".join(sorted(extra))} in the '
                         f'template (has {", ".join(sorted(known))})')
    for key, idx, off, dt, count, _scalar in lay.leaves:
        if key not in columns:
            continue
        vals = np.asarray(columns[key])
        if idx is not None and vals.ndim >= 2 and (count == 1 or vals.ndim == 3):
            vals = vals[:, idx]
        vals = np.ascontiguousarray(np.broadcast_to(vals.reshape(n, -1), (n, count)), dtype=dt)
        block[:, off:off + vals.dtype.itemsize * count] = vals.view(np.uint8)
    flat = block.tobytes()
    size = block.shape[1]
    return [flat[i * size:(i + 1) * size] for i in range(n)]


def _cdr_string(out: bytearray, text: str) -> None:
    while len(out) % 4:
        out.append(0)
    data = text.encode('utf-8')
    out += _U32.pack(len(data) + 1)
    out += data
    out.append(0)


def encode_diagnostics(stamp_ns: int, statuses: Sequence[tuple[int, str, str, str,
                                                                Sequence[tuple[str, str]]]],
                       frame_id: str = '') -> bytes:
    """CDR bytes of a ``diagnostic_msgs/msg/DiagnosticArray``.

    stamp_ns: header stamp [ns]; statuses: (level, name, message, hardware_id,
    [(key, value), ...]) each. Byte-identical to rosbags' ``serialize_cdr`` (a test checks).
    """
    out = bytearray(b'\x00\x01\x00\x00')
    out += struct.pack('<iI', int(stamp_ns // _NS), int(stamp_ns % _NS))
    _cdr_string(out, frame_id)
    while len(out) % 4:
        out.append(0)
    out += _U32.pack(len(statuses))
    for level, name, message, hwid, values in statuses:
        out.append(int(level) & 0xFF)
        _cdr_string(out, name)
        _cdr_string(out, message)
        _cdr_string(out, hwid)
        while len(out) % 4:
            out.append(0)
        out += _U32.pack(len(values))
        for k, v in values:
            _cdr_string(out, k)
            _cdr_string(out, v)
    return bytes(out)
