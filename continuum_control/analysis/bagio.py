"""Read a recorded run (rosbag2 MCAP) into numpy arrays, with no ROS install.

``load(path)`` takes a rosbag2 directory (``metadata.yaml`` + ``*.mcap``), a directory
holding ``*.mcap`` files without ``metadata.yaml`` (a recorder that crashed) or a bare
``.mcap`` file, and returns a :class:`Bag`: one :class:`TopicSeries` per recorded topic,
each a set of numpy columns, one row per message in recording order.

How it reads:

1. ``rosbags`` (``rosbags.rosbag2.Reader``) hands out the serialized messages of an
   intact bag (it uses the MCAP index).
2. If ``rosbags`` refuses the bag (no footer after a crash, a file cut mid-write, no
   ``metadata.yaml``), the ``mcap`` library's streaming reader walks the file record by
   record up to the cut, and the cut chunk is salvaged record by record. A warning says
   what happened (:class:`BagWarning`, also kept in ``Bag.warnings``).
3. Messages are decoded in batches (``BATCH`` per topic). Messages of one batch that
   share their CDR layout (same length, same strings and sequence lengths: every
   fixed-layout message such as ``PointStamped`` or ``Path`` recorded by one node) are
   decoded together with numpy: the numeric fields are gathered by offset from the
   stacked bytes. The layout comes from walking one message with the field definitions
   of the rosbags typestore (``Stores.ROS2_JAZZY``), and is checked against every row.
   ``DiagnosticArray`` (key/value strings of varying length) has its own parser.
   Types the typestore lacks are registered from the message definition in the bag.

Columns are keyed by field path: ``'point.x'`` (N,), ``'position'`` (N, n) for a float64
sequence, ``'poses[].pose.position.x'`` (N, M) for a field inside a sequence of messages.
Strings go to ``TopicSeries.strings`` (object arrays, one str or tuple of str per row).
Rows whose sequences are shorter than others are padded with NaN. Times are integer
nanoseconds (``log_time`` = when the recorder wrote it; ``stamp`` = ``header.stamp``).

Topic names in the bag are absolute (``/joint_states``, or ``/ns/joint_states`` under a
namespace); :meth:`Bag.get` takes the names of the topic table (``topics.TOPICS``).
"""
from __future__ import annotations

import io
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from .. import topics as topic_table

MCAP_MAGIC = b'\x89MCAP0\r\n'
BATCH = 4096
"""Messages per topic decoded together (bounds the raw bytes held in memory)."""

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
    values: for ``DiagnosticArray`` only, status key -> (N,) object array of str, None
    where a message lacks the key (keys of the second and later statuses of a message
    are prefixed ``'<status name>/'``); qos: the offered QoS profiles as recorded.
    """

    name: str
    msgtype: str
    log_time: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    strings: dict[str, np.ndarray] = field(default_factory=dict)
    values: dict[str, np.ndarray] | None = None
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
    def value_text(self, key: str) -> np.ndarray | None:
        """(N,) object array of the value strings of ``key`` (None where absent), or None
        when no message has the key."""
        if self.values is None:
            return None
        return self.values.get(key)

    def value_float(self, key: str) -> np.ndarray | None:
        """(N,) float: a numeric status value, NaN where absent or not a number; None if no
        message has the key."""
        col = self.value_text(key)
        if col is None:
            return None
        return _parse_floats(col)

    def value_vector(self, key: str, width: int | None = None) -> np.ndarray | None:
        """(N, width) float from comma-separated values (``'1.0,2.0,3.0'``); rows that are
        absent or of another width are NaN. ``width`` defaults to the most common one."""
        col = self.value_text(key)
        if col is None:
            return None
        return _parse_vectors(col, width)


@dataclass
class Bag:
    """A loaded bag.

    path: what was opened; files: the MCAP files read; reader: ``'rosbags'`` or
    ``'mcap-stream'`` (the fallback); topics: recorded name -> :class:`TopicSeries`;
    types: recorded name -> msgtype (also for topics not decoded); counts: recorded
    name -> messages read; metadata: ``metadata.yaml`` as a dict (None if absent);
    truncated: a file ended before its footer; warnings: what did not load and why.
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
        ts = [int(s.log_time[0]) for s in self.topics.values() if len(s)]
        return min(ts) if ts else None

    @property
    def end_ns(self) -> int | None:
        ts = [int(s.log_time[-1]) for s in self.topics.values() if len(s)]
        return max(ts) if ts else None


@dataclass
class BagInfo:
    """What a bag holds, without decoding it (``inspect``).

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
            lines.append(f'{name:<{w}}  {self.types[name]:<{wt}}  {self.counts.get(name, 0):>8d}')
        lines.append('missing: ' + (', '.join(self.missing) if self.missing else 'none'))
        if self.truncated:
            lines.append('truncated: yes (loaded up to the cut)')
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


def _resolve(name: str, recorded: Mapping[str, str] | Iterable[str], ns: str) -> str | None:
    rec = set(recorded)
    if name.startswith('/'):
        return name if name in rec else None
    for cand in (f'{ns}/{name}', f'/{name}'):
        if cand in rec:
            return cand
    return None


# --------------------------------------------------------------------------------------
# CDR layout walker and batch decoder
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
    """A message the fast walker cannot lay out (big-endian, wstring, ...)."""


class _Layout:
    """Where the numeric fields of one serialized message are.

    leaves: (key, idx, offset, dtype, count, scalar); idx is the element index inside the
    innermost sequence of messages (None outside one); offset from the start of the raw
    bytes (including the 4-byte encapsulation header).
    strings: (key, idx, value); struct: byte positions (int array) of string lengths,
    string bytes and sequence lengths: two messages with equal bytes there share the
    layout.
    """

    __slots__ = ('leaves', 'strings', 'spans', 'size', '_sidx')

    def __init__(self) -> None:
        self.leaves: list[tuple[str, int | None, int, str, int, bool]] = []
        self.strings: list[tuple[str, int | None, str]] = []
        self.spans: list[tuple[int, int]] = []
        self.size = 0
        self._sidx: np.ndarray | None = None

    @property
    def struct_index(self) -> np.ndarray:
        if self._sidx is None:
            parts = [np.arange(a, b) for a, b in self.spans]
            self._sidx = (np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp))
        return self._sidx


def _walk(store, msgtype: str, raw: bytes) -> _Layout:
    """Lay out one CDR message (little-endian, as ROS 2 writes) by walking its type."""
    if len(raw) < 4 or raw[0] != 0 or raw[1] != 1:
        raise _Unsupported('not plain little-endian CDR')
    lay = _Layout()
    pos = _walk_msg(store, msgtype, raw, 4, '', None, lay)
    if pos > len(raw):
        raise struct.error(f'message shorter than its layout ({len(raw)} < {pos} bytes)')
    lay.size = len(raw)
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
    text = bytes(raw[pos + 4:end - 1 if n else end]).decode('utf-8', 'replace')
    return text, end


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
                    key = key.replace('[]', f'[{idx}]', 1)
                for i in range(length):
                    pos = _walk_msg(store, edesc, raw, pos, sub, i, lay)
            else:
                raise _Unsupported(f'{key}: {edesc}')
        else:
            raise _Unsupported(f'{key}: node type {ntype}')
        if pos > len(raw):
            raise struct.error(f'{key}: past the end of the message')
    return pos


class _Pieces:
    """Values of one batch, piece by piece: (rows, idx, values) per key."""

    def __init__(self) -> None:
        self.num: dict[str, list[tuple[np.ndarray, int | None, np.ndarray]]] = {}
        self.txt: dict[str, list[tuple[np.ndarray, object]]] = {}

    def add_layout(self, lay: _Layout, rows: np.ndarray, block: np.ndarray) -> None:
        for key, idx, off, dt, count, scalar in lay.leaves:
            nbytes = np.dtype(dt).itemsize * count
            raw = np.ascontiguousarray(block[:, off:off + nbytes])
            vals = raw.view(dt).reshape(len(rows), count)
            if scalar:
                vals = vals[:, 0]
            self.num.setdefault(key, []).append((rows, idx, vals))
        grouped: dict[str, dict[int, object]] = {}
        for key, idx, text in lay.strings:
            if idx is None:
                self.txt.setdefault(key, []).append((rows, text))
            else:
                grouped.setdefault(key, {})[idx] = text
        for key, by_idx in grouped.items():
            value = tuple(by_idx[i] for i in sorted(by_idx))
            self.txt.setdefault(key, []).append((rows, value))


def _assemble_num(n: int, pieces: list[tuple[np.ndarray, int | None, np.ndarray]]
                  ) -> np.ndarray:
    """One (n, ...) column from pieces; NaN (as float) where a row or cell has no value."""
    with_idx = pieces[0][1] is not None
    inner = max((p[2].shape[1:] for p in pieces), key=lambda s: (len(s), s))
    m = max(p[1] for p in pieces) + 1 if with_idx else None
    shape = (n,) + ((m,) if with_idx else ()) + tuple(inner)
    cells = n * (m or 1)
    covered = sum(len(p[0]) for p in pieces)
    same = all(p[2].shape[1:] == inner and p[2].dtype == pieces[0][2].dtype for p in pieces)
    if same and covered == cells:
        out = np.empty(shape, dtype=pieces[0][2].dtype)
    else:
        out = np.full(shape, np.nan)
    for rows, idx, vals in pieces:
        if vals.shape[1:] != inner:
            pad = np.full((len(rows),) + tuple(inner), np.nan)
            sl = tuple(slice(0, s) for s in vals.shape[1:])
            pad[(slice(None),) + sl] = vals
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


def _decode_generic(store, msgtype: str, raws: list[bytes], problems: list[str]
                    ) -> tuple[dict, dict, None, np.ndarray]:
    """Decode a batch of messages of one type: (fields, strings, None, kept-rows mask)."""
    n = len(raws)
    pieces = _Pieces()
    keep = np.ones(n, dtype=bool)
    lengths = np.fromiter((len(r) for r in raws), dtype=np.int64, count=n)
    for length in np.unique(lengths):
        rows = np.flatnonzero(lengths == length)
        block = np.frombuffer(b''.join([raws[i] for i in rows]), dtype=np.uint8
                              ).reshape(len(rows), int(length))
        todo = np.arange(len(rows))
        templates = 0
        while len(todo):
            first = todo[0]
            raw = raws[rows[first]]
            try:
                lay = _walk(store, msgtype, raw)
            except _Unsupported:
                try:  # normalise (big-endian ...) through rosbags and walk again
                    raw = bytes(store.serialize_cdr(store.deserialize_cdr(raw, msgtype),
                                                    msgtype))
                    lay = _walk(store, msgtype, raw)
                except Exception as exc:  # noqa: BLE001 - reported, row dropped
                    problems.append(f'{type(exc).__name__}: {exc}')
                    keep[rows[first]] = False
                    todo = todo[1:]
                    continue
                pieces.add_layout(lay, rows[first:first + 1],
                                  np.frombuffer(raw, dtype=np.uint8)[None, :])
                todo = todo[1:]
                continue
            except (struct.error, IndexError, ValueError) as exc:
                problems.append(f'{type(exc).__name__}: {exc}')
                keep[rows[first]] = False
                todo = todo[1:]
                continue
            templates += 1
            if templates > 16:  # every message differs: one layout per message
                match = np.array([0])
            else:
                sidx = lay.struct_index
                sub = block[todo]
                match = np.flatnonzero((sub[:, sidx] == block[first, sidx]).all(axis=1))
            sel = todo[match]
            pieces.add_layout(lay, rows[sel], block[sel])
            todo = np.delete(todo, match)
    kept = np.flatnonzero(keep)
    if len(kept) < n:  # renumber rows to the kept ones
        remap = np.full(n, -1)
        remap[kept] = np.arange(len(kept))
        pieces.num = {k: [(remap[r], i, v) for r, i, v in ps] for k, ps in pieces.num.items()}
        pieces.txt = {k: [(remap[r], v) for r, v in ps] for k, ps in pieces.txt.items()}
    nk = len(kept)
    fields = {k: _assemble_num(nk, ps) for k, ps in pieces.num.items()}
    strings = {k: _object_column(nk, ps) for k, ps in pieces.txt.items()}
    return fields, strings, None, keep


def _decode_diagnostics(store, msgtype: str, raws: list[bytes], problems: list[str]
                        ) -> tuple[dict, dict, dict, np.ndarray]:
    """Decode ``diagnostic_msgs/msg/DiagnosticArray`` messages (string key/values)."""
    n = len(raws)
    sec = np.zeros(n, dtype=np.int32)
    nsec = np.zeros(n, dtype=np.uint32)
    level = np.full(n, -1, dtype=np.int16)
    frame, name, message, hwid = ([None] * n for _ in range(4))
    values: dict[str, list] = {}
    keep = np.ones(n, dtype=bool)
    unpack = _U32.unpack_from
    hdr = struct.Struct('<iI').unpack_from

    def rstr(raw, pos):
        pos = 4 + ((pos - 1) & ~3)  # align to 4 relative to the CDR body
        (ln,) = unpack(raw, pos)
        end = pos + 4 + ln
        if end > len(raw):
            raise struct.error('string past the end')
        return raw[pos + 4:end - 1 if ln else end].decode('utf-8', 'replace'), end

    for i, raw in enumerate(raws):
        try:
            if len(raw) < 4 or raw[0] != 0 or raw[1] != 1:
                raw = bytes(store.serialize_cdr(store.deserialize_cdr(raw, msgtype), msgtype))
            sec[i], nsec[i] = hdr(raw, 4)
            frame[i], pos = rstr(raw, 12)
            pos = 4 + ((pos - 1) & ~3)
            (ns,) = unpack(raw, pos)
            pos += 4
            for s in range(ns):
                lv = raw[pos]
                pos += 1
                nm, pos = rstr(raw, pos)
                ms, pos = rstr(raw, pos)
                hw, pos = rstr(raw, pos)
                pos = 4 + ((pos - 1) & ~3)
                (nv,) = unpack(raw, pos)
                pos += 4
                pre = '' if s == 0 else nm + '/'
                if s == 0:
                    level[i], name[i], message[i], hwid[i] = lv, nm, ms, hw
                for _ in range(nv):
                    k, pos = rstr(raw, pos)
                    v, pos = rstr(raw, pos)
                    col = values.get(pre + k)
                    if col is None:
                        col = values[pre + k] = [None] * n
                    col[i] = v
        except (struct.error, IndexError, ValueError) as exc:
            problems.append(f'{type(exc).__name__}: {exc}')
            keep[i] = False
    kept = np.flatnonzero(keep)

    def obj(lst):
        a = np.empty(n, dtype=object)
        a[:] = lst
        return a[kept]

    fields = {'header.stamp.sec': sec[kept], 'header.stamp.nanosec': nsec[kept],
              'status.level': level[kept]}
    strings = {'header.frame_id': obj(frame), 'status.name': obj(name),
               'status.message': obj(message), 'status.hardware_id': obj(hwid)}
    return fields, strings, {k: obj(v) for k, v in values.items()}, keep


_DECODERS: dict[str, Callable] = {
    'diagnostic_msgs/msg/DiagnosticArray': _decode_diagnostics,
}


# --------------------------------------------------------------------------------------
# collecting messages
# --------------------------------------------------------------------------------------

class _Topic:
    """Messages of one recorded topic, decoded batch by batch."""

    def __init__(self, name: str, msgtype: str, qos: str, decodable: bool) -> None:
        self.name, self.msgtype, self.qos = name, msgtype, qos
        self.decodable = decodable
        self.raws: list[bytes] = []
        self.times: list[int] = []
        self.parts: list[tuple[np.ndarray, dict, dict, dict | None]] = []
        self.count = 0
        self.problems: list[str] = []

    def flush(self, store) -> None:
        if not self.raws:
            return
        times = np.asarray(self.times, dtype=np.int64)
        if self.decodable:
            dec = _DECODERS.get(self.msgtype, _decode_generic)
            f, s, v, keep = dec(store, self.msgtype, self.raws, self.problems)
            self.parts.append((times[keep], f, s, v))
        self.raws, self.times = [], []

    def series(self) -> TopicSeries:
        parts = self.parts
        log_time = (np.concatenate([p[0] for p in parts]) if parts
                    else np.zeros(0, dtype=np.int64))
        fields = _concat_parts([(len(p[0]), p[1]) for p in parts], numeric=True)
        strings = _concat_parts([(len(p[0]), p[2]) for p in parts], numeric=False)
        values = None
        if any(p[3] is not None for p in parts):
            values = _concat_parts([(len(p[0]), p[3] or {}) for p in parts], numeric=False)
        order = np.argsort(log_time, kind='stable')
        if len(order) and np.any(order != np.arange(len(order))):
            log_time = log_time[order]
            fields = {k: v[order] for k, v in fields.items()}
            strings = {k: v[order] for k, v in strings.items()}
            if values is not None:
                values = {k: v[order] for k, v in values.items()}
        return TopicSeries(self.name, self.msgtype, log_time, fields, strings, values,
                           self.qos)


def _concat_parts(parts: list[tuple[int, dict]], numeric: bool) -> dict[str, np.ndarray]:
    keys: list[str] = []
    for _, d in parts:
        for k in d:
            if k not in keys:
                keys.append(k)
    out = {}
    for k in keys:
        arrs = []
        shapes = [d[k].shape[1:] for _, d in parts if k in d]
        inner = max(shapes, key=lambda s: (len(s), s))
        uniform = all(s == inner for s in shapes) and all(k in d for _, d in parts)
        for n, d in parts:
            a = d.get(k)
            if not numeric:
                arrs.append(a if a is not None else np.full(n, None, dtype=object))
                continue
            if uniform:
                arrs.append(a)
                continue
            pad = np.full((n,) + tuple(inner), np.nan)
            if a is not None:
                sl = tuple(slice(0, s) for s in a.shape[1:])
                pad[(slice(None),) + sl] = a
            arrs.append(pad)
        out[k] = np.concatenate(arrs) if len(arrs) > 1 else arrs[0]
    return out


class _Collector:
    """Receives (topic, msgtype, msgdef, qos, log_time, raw) and decodes in batches."""

    def __init__(self, store, wanted: Callable[[str], bool], decode: bool = True,
                 batch: int = BATCH) -> None:
        self.store = store
        self.wanted = wanted
        self.decode = decode
        self.batch = batch
        self.topics: dict[str, _Topic] = {}
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self.first: int | None = None
        self.last: int | None = None
        self.notes: list[str] = []

    def reset(self) -> None:
        self.__init__(self.store, self.wanted, self.decode, self.batch)  # type: ignore[misc]

    def topic(self, name: str, msgtype: str, msgdef: str, fmt: str, qos: str
              ) -> tuple[_Topic | None, str]:
        """(accumulator or None if the topic is not wanted, key it is counted under)."""
        key = name if self.types.get(name, msgtype) == msgtype else f'{name}#{msgtype}'
        acc = self.topics.get(key)
        if acc is not None:
            return acc, key
        self.types[key] = msgtype
        self.counts.setdefault(key, 0)
        if not self.wanted(name):
            return None, key
        ok = self.decode and _ensure_type(self.store, msgtype, msgdef, fmt, self.notes)
        acc = self.topics[key] = _Topic(key, msgtype, qos, ok)
        return acc, key

    def add(self, acc: _Topic | None, key: str, log_time: int, raw) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1
        if self.first is None or log_time < self.first:
            self.first = log_time
        if self.last is None or log_time > self.last:
            self.last = log_time
        if acc is None or not acc.decodable:
            return
        acc.raws.append(raw if isinstance(raw, bytes) else bytes(raw))
        acc.times.append(log_time)
        if len(acc.raws) >= self.batch:
            acc.flush(self.store)

    def finish(self) -> tuple[dict[str, TopicSeries], list[str]]:
        notes = list(self.notes)
        out = {}
        for key, acc in self.topics.items():
            acc.flush(self.store)
            if acc.problems:
                notes.append(f'{key}: {len(acc.problems)} message(s) could not be decoded '
                             f'and were skipped (first: {acc.problems[0]})')
            if acc.decodable:
                out[key] = acc.series()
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
                     f'parsed ({exc}); its topic is counted but not decoded')
        return False


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


# --------------------------------------------------------------------------------------
# sources: locating files, rosbags reader, mcap stream fallback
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
            notes.append(f'{meta_path.name} is unreadable ({exc}); reading the .mcap files')
            metadata = None
        if metadata is not None:
            storage = metadata.get('storage_identifier', 'mcap')
            if storage not in ('mcap', ''):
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
        if metadata is None and not meta_path.exists():
            notes.append('no metadata.yaml (the recording did not finish?); '
                         'reading the .mcap files directly')
    bad = [f for f in files if not _is_mcap(f)]
    if bad and len(bad) == len(files):
        raise BagError(f'{p}: not a bag ({bad[0].name} is not an MCAP file)')
    for f in bad:
        notes.append(f'{f.name} is not an MCAP file; skipped')
    return _Source(p, [f for f in files if f not in bad], metadata, notes)


def _read_rosbags(src: _Source, col: _Collector) -> None:
    """All messages through rosbags (intact bags); raises if rosbags refuses."""
    from rosbags.rosbag2 import Reader

    targets = [src.path] if (src.metadata is not None and src.path.is_dir()) else src.files
    for target in targets:
        with Reader(target) as reader:
            accs = {}
            conns = []
            for c in reader.connections:
                qos = ''
                ext = getattr(c, 'ext', None)
                if ext is not None and getattr(ext, 'offered_qos_profiles', None):
                    qos = repr(ext.offered_qos_profiles)
                fmt = getattr(getattr(c.msgdef, 'format', None), 'name', 'MSG').lower()
                accs[c.id] = col.topic(c.topic, c.msgtype, c.msgdef.data or '', fmt, qos)
                conns.append(c)
            add = col.add
            for conn, t, raw in reader.messages(connections=conns):
                acc, key = accs[conn.id]
                add(acc, key, t, raw)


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


def _inner_records(data: bytes) -> Iterator[tuple[int, memoryview]]:
    """Complete (opcode, body) records of a chunk's content; stops at an incomplete one."""
    mv = memoryview(data)
    pos, n = 0, len(mv)
    while pos + 9 <= n:
        op = mv[pos]
        (ln,) = struct.unpack_from('<Q', mv, pos + 1)
        end = pos + 9 + ln
        if end > n:
            return
        yield op, mv[pos + 9:end]
        pos = end


class _StreamState:
    def __init__(self, col: _Collector) -> None:
        self.col = col
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.channels: dict[int, tuple[_Topic | None, str]] = {}
        self.pending: dict[int, tuple[str, int, str, str]] = {}
        self.skipped_encodings: set[str] = set()

    def schema(self, sid: int, name: str, encoding: str, data: bytes | str) -> None:
        if isinstance(data, (bytes, bytearray, memoryview)):
            data = bytes(data).decode('utf-8', 'replace')
        fmt = 'idl' if encoding == 'ros2idl' else 'msg'
        self.schemas[sid] = (name, fmt, data)
        for cid, (topic, s, enc, qos) in list(self.pending.items()):
            if s == sid:
                del self.pending[cid]
                self.channel(cid, topic, s, enc, qos)

    def channel(self, cid: int, topic: str, sid: int, encoding: str, qos: str) -> None:
        if cid in self.channels:
            return
        if sid not in self.schemas:
            self.pending[cid] = (topic, sid, encoding, qos)
            return
        name, fmt, data = self.schemas[sid]
        if encoding != 'cdr':
            self.skipped_encodings.add(f'{topic} ({encoding})')
            self.channels[cid] = (None, topic)
            self.col.types.setdefault(topic, name)
            return
        self.channels[cid] = self.col.topic(topic, name, data, fmt, qos)

    def message(self, cid: int, log_time: int, data) -> None:
        ch = self.channels.get(cid)
        if ch is None:
            return
        self.col.add(ch[0], ch[1], log_time, data)

    def chunk(self, compression: str, data: bytes, partial: bool) -> bool:
        """Feed a chunk's complete records; False if the chunk was cut (``partial``: it
        ends at the end of the file)."""
        content = _decompress(compression, data, partial)
        for op, body in _inner_records(content):
            if op == 0x05:
                cid, _seq, log_time, _pub = struct.unpack_from('<HIQQ', body, 0)
                self.message(cid, log_time, bytes(body[22:]))
            elif op == 0x03:
                sid = struct.unpack_from('<H', body, 0)[0]
                rec = io.BytesIO(bytes(body[2:]))
                name = _rd_str(rec)
                enc = _rd_str(rec)
                (ln,) = struct.unpack('<I', rec.read(4))
                self.schema(sid, name, enc, rec.read(ln))
            elif op == 0x04:
                cid, sid = struct.unpack_from('<HH', body, 0)
                rec = io.BytesIO(bytes(body[4:]))
                topic = _rd_str(rec)
                enc = _rd_str(rec)
                meta = _rd_map(rec)
                self.channel(cid, topic, sid, enc, meta.get('offered_qos_profiles', ''))
        return not partial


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


def _read_stream(src: _Source, col: _Collector) -> tuple[bool, list[str]]:
    """All messages the files hold up to any cut, record by record (mcap StreamReader)."""
    from mcap import records as R
    from mcap.stream_reader import StreamReader

    truncated = False
    notes: list[str] = []
    for fpath in src.files:
        st = _StreamState(col)
        size = fpath.stat().st_size
        footer = False
        cut_at = None
        with open(fpath, 'rb') as f:
            reader = StreamReader(f, emit_chunks=True, record_size_limit=None)
            try:
                for rec in reader.records:
                    at_eof = f.tell() >= size  # an intact file ends with its footer
                    if isinstance(rec, R.Chunk):
                        if not st.chunk(rec.compression, rec.data, partial=at_eof):
                            cut_at = f.tell()
                    elif isinstance(rec, R.Message):
                        if at_eof:  # possibly cut short: drop it
                            cut_at = f.tell()
                            break
                        st.message(rec.channel_id, rec.log_time, rec.data)
                    elif isinstance(rec, R.Schema):
                        st.schema(rec.id, rec.name, rec.encoding, rec.data)
                    elif isinstance(rec, R.Channel):
                        st.channel(rec.id, rec.topic, rec.schema_id, rec.message_encoding,
                                   (rec.metadata or {}).get('offered_qos_profiles', ''))
                    elif isinstance(rec, R.Footer):
                        footer = True
            except Exception as exc:  # noqa: BLE001 - any failure = the file ends here
                cut_at = f.tell() if cut_at is None else cut_at
                if not isinstance(exc, (EOFError, struct.error)) and \
                        type(exc).__name__ not in ('EndOfFile',):
                    notes.append(f'{fpath.name}: stopped at byte {cut_at}: '
                                 f'{type(exc).__name__}: {exc}')
        if st.skipped_encodings:
            notes.append('not CDR, not decoded: ' + ', '.join(sorted(st.skipped_encodings)))
        if not footer:
            truncated = True
            at = cut_at if cut_at is not None else size
            notes.append(f'{fpath.name} is truncated (no footer; cut near byte {at} of '
                         f'{size}): loaded the messages before the cut')
    return truncated, notes


# --------------------------------------------------------------------------------------
# public entry points
# --------------------------------------------------------------------------------------

def _wanted(topics: Iterable[str] | None) -> Callable[[str], bool]:
    if topics is None:
        return lambda name: True
    names = list(topics)
    absolute = {n for n in names if n.startswith('/')}
    relative = [n for n in names if not n.startswith('/')]

    def want(rec: str) -> bool:
        return rec in absolute or any(rec == '/' + r or rec.endswith('/' + r)
                                      for r in relative)
    return want


def _read(path: str | Path, topics: Iterable[str] | None, decode: bool, batch: int
          ) -> tuple[_Source, _Collector, str, bool, list[str]]:
    src = _locate(path)
    store = _typestore()
    col = _Collector(store, _wanted(topics), decode=decode, batch=batch)
    notes = list(src.notes)
    try:
        _read_rosbags(src, col)
        reader, truncated = 'rosbags', False
    except Exception as exc:  # noqa: BLE001 - rosbags refused: stream the files
        if src.metadata is not None:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            notes.append(f'rosbags could not read the bag ({first}); '
                         'reading the MCAP stream instead')
        col.reset()
        truncated, more = _read_stream(src, col)
        notes.extend(more)
        reader = 'mcap-stream'
    return src, col, reader, truncated, notes


def load(path: str | Path, topics: Iterable[str] | None = None, *, batch: int = BATCH,
         warn: bool = True) -> Bag:
    """Load a bag into numpy columns (see the module docstring).

    path: a rosbag2 directory, a directory of .mcap files, or one .mcap file.
    topics: topic-table names (``'tip'``) or absolute names to decode (default: all);
    the others are still counted. warn: also issue each note as a :class:`BagWarning`.
    Raises :class:`BagError` (one line) for a path that is not a bag.
    """
    src, col, reader, truncated, notes = _read(path, topics, True, batch)
    series, more = col.finish()
    notes.extend(more)
    bag = Bag(path=src.path, files=src.files, reader=reader, topics=series,
              types=dict(col.types), counts=dict(col.counts), metadata=src.metadata,
              truncated=truncated, warnings=notes)
    if not series and not col.counts:
        notes.append('the bag holds no messages')
    if warn:
        for msg in notes:
            warnings.warn(f'{src.path.name}: {msg}', BagWarning, stacklevel=2)
    return bag


def inspect(path: str | Path, *, warn: bool = False) -> BagInfo:
    """Topics, types and message counts of a bag, and the table topics it lacks.

    An intact bag is summarised from its index (fast); a truncated one is scanned up to
    the cut. Raises :class:`BagError` for a path that is not a bag.
    """
    src = _locate(path)
    notes = list(src.notes)
    types: dict[str, str] = {}
    counts: dict[str, int] = {}
    start = end = None
    reader_name = 'rosbags'
    truncated = False
    try:
        from rosbags.rosbag2 import Reader

        targets = [src.path] if (src.metadata is not None and src.path.is_dir()) else src.files
        for target in targets:
            with Reader(target) as r:
                for c in r.connections:
                    types[c.topic] = c.msgtype
                    counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
                if r.message_count:
                    start = r.start_time if start is None else min(start, r.start_time)
                    end = r.end_time - 1 if end is None else max(end, r.end_time - 1)
    except Exception:  # noqa: BLE001 - scan the stream instead
        src2, col, reader_name, truncated, more = _read(path, None, False, BATCH)
        notes = more
        types, counts, start, end = dict(col.types), dict(col.counts), col.first, col.last
    ns = _namespace(types)
    missing = [t.name for t in topic_table.TOPICS
               if (rec := _resolve(t.name, types, ns)) is None or counts.get(rec, 0) == 0]
    if warn:
        for msg in notes:
            warnings.warn(f'{src.path.name}: {msg}', BagWarning, stacklevel=2)
    return BagInfo(src.path, src.files, reader_name, types, counts, start, end,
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


def _parse_floats(col: np.ndarray) -> np.ndarray:
    out = np.full(len(col), np.nan)
    for i, v in enumerate(col):
        if v is None:
            continue
        try:
            out[i] = float(v)
        except (TypeError, ValueError):
            pass
    return out


def _parse_vectors(col: np.ndarray, width: int | None) -> np.ndarray:
    present = np.array([v is not None and v != '' for v in col], dtype=bool)
    widths = np.zeros(len(col), dtype=np.int64)
    widths[present] = [v.count(',') + 1 for v in col[present]]
    if width is None:
        if not present.any():
            return np.full((len(col), 0), np.nan)
        vals, cnt = np.unique(widths[present], return_counts=True)
        width = int(vals[np.argmax(cnt)])
    out = np.full((len(col), width), np.nan)
    rows = np.flatnonzero(present & (widths == width))
    if len(rows) == 0:
        return out
    try:  # fast path: every row parses
        flat = np.array(','.join(col[rows]).split(','), dtype=float)
        out[rows] = flat.reshape(len(rows), width)
    except ValueError:
        for r in rows:
            try:
                out[r] = np.array(col[r].split(','), dtype=float)
            except ValueError:
                pass
    return out


def serialize(store, msg, msgtype: str | None = None) -> bytes:
    """CDR bytes of a typestore message (helper for writers and tests)."""
    return bytes(store.serialize_cdr(msg, msgtype or msg.__msgtype__))


def typestore():
    """The rosbags typestore the loader decodes with (``Stores.ROS2_JAZZY``)."""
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
        if idx is not None and vals.ndim == 2 and count == 1:
            vals = vals[:, idx]
        elif idx is not None and vals.ndim == 3:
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
