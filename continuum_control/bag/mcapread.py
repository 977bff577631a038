"""The MCAP record layer: the messages of a bag's files, handed to a collector.

The records of a file come from the ``mcap`` library's ``StreamReader`` (top level; chunks
whole). Two pieces are our own, and ``benchmarks/bench_analysis.py`` prints what they buy:

- the split of a chunk's content into its messages with numpy, grouped by channel and
  handed to the collector as one block per channel (:func:`_scan_chunk`), instead of one
  Python record object per message;
- reading up to a cut (:func:`_salvage`): a file cut mid-write (no footer, a half-written
  chunk) is read up to the cut, and the complete records of the cut chunk are kept (the
  library reads a record whole or not at all).

Readers (``load(..., reader=...)``; ``'auto'`` tries them in this order):

- ``'fast'``: the above; reads up to a cut, salvaging the cut chunk;
- ``'rosbags'``: ``rosbags.rosbag2.Reader`` (uses the MCAP index); refuses cut files;
- ``'mcap'``: the ``mcap`` library's ``StreamReader`` record by record (message by
  message), up to the last complete chunk.

Each returns ``(truncated, notes)``. :func:`iter_raw` yields the messages one by one.
"""
from __future__ import annotations

import io
import struct
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from .collect import Collector, TopicAccumulator
from .locate import Source, locate
from .names import wanted
from .series import RawMessage

_HDR = struct.Struct('<BQ')   # record opcode, length
_MSG = struct.Struct('<HIQ')  # message: channel id, sequence, log time (publish time next)


def _decompress(compression: str, data: bytes, partial: bool) -> bytes:
    """A chunk's records; ``partial``: the data is cut short, return what decompresses."""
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


# --------------------------------------------------------------------------------------
# the records of one file (mcap StreamReader), up to a cut
# --------------------------------------------------------------------------------------

def _events(fpath: Path) -> Iterator[tuple]:
    """Top-level events of one MCAP file, in file order: ('chunk', content, partial),
    ('schema', Schema), ('channel', Channel), ('message', Message), then exactly one of
    ('footer',) or ('cut', where)."""
    from mcap import records as R
    from mcap.stream_reader import StreamReader

    size = fpath.stat().st_size
    with open(fpath, 'rb') as f:
        pos = 8  # where the record being read starts
        try:
            for rec in StreamReader(f, emit_chunks=True, record_size_limit=None).records:
                if isinstance(rec, R.Footer):
                    yield ('footer',)
                    return
                if f.tell() >= size:  # an intact file ends with its footer: this is cut
                    break
                if isinstance(rec, R.Chunk):
                    yield ('chunk', _decompress(rec.compression, rec.data, False), False)
                elif isinstance(rec, R.Schema):
                    yield ('schema', rec)
                elif isinstance(rec, R.Channel):
                    yield ('channel', rec)
                elif isinstance(rec, R.Message):
                    yield ('message', rec)
                pos = f.tell()
        except Exception:  # noqa: BLE001 - a record the library cannot read: the cut
            pass
        yield from _salvage(f, pos)


def _salvage(f, pos: int) -> Iterator[tuple]:
    """The end of a cut file from byte ``pos``: the decompressible part of a cut chunk."""
    f.seek(pos)
    head = f.read(9)
    if len(head) < 9:
        yield ('cut', f'a record header at byte {pos}' if head else 'the end of the file')
        return
    op, ln = _HDR.unpack(head)
    if op != 0x06:
        yield ('cut', f'a record at byte {pos}')
        return
    body = f.read(min(ln, 1 << 34))
    try:  # chunk: start, end, uncompressed size, crc (u64 u64 u64 u32), compression, records
        (clen,) = struct.unpack_from('<I', body, 28)
        comp = body[32:32 + clen].decode('ascii', 'replace')
        (rlen,) = struct.unpack_from('<Q', body, 32 + clen)
        content = _decompress(comp, body[40 + clen:40 + clen + rlen], True)
    except Exception as exc:  # noqa: BLE001 - nothing to salvage
        yield ('cut', f'a chunk at byte {pos} ({type(exc).__name__}: {exc})')
        return
    yield ('chunk', content, True)
    yield ('cut', f'a chunk at byte {pos} (its complete records were read)')


def _chunk_records(content: bytes) -> Iterator:
    """The records of a chunk's content (mcap library), up to an incomplete one."""
    from mcap.stream_reader import StreamReader

    try:
        yield from StreamReader(io.BytesIO(content), skip_magic=True,
                                record_size_limit=None).records
    except Exception:  # noqa: BLE001 - the end of the content (or a cut record)
        return


# --------------------------------------------------------------------------------------
# channels -> collector topics
# --------------------------------------------------------------------------------------

class _Channels:
    """Schemas and channels of one MCAP file, mapped to the collector's topics."""

    def __init__(self, col: Collector) -> None:
        self.col = col
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.map: dict[int, tuple[TopicAccumulator | None, str]] = {}
        self.pending: dict[int, tuple[str, int, str, str]] = {}
        self.other_encodings: set[str] = set()

    def schema(self, rec) -> None:
        data = bytes(rec.data).decode('utf-8', 'replace')
        self.schemas[rec.id] = (rec.name, 'idl' if rec.encoding == 'ros2idl' else 'msg', data)
        for cid, (topic, s, enc, qos) in list(self.pending.items()):
            if s == rec.id:
                del self.pending[cid]
                self._channel(cid, topic, s, enc, qos)

    def channel(self, rec) -> None:
        self._channel(rec.id, rec.topic, rec.schema_id, rec.message_encoding,
                      (rec.metadata or {}).get('offered_qos_profiles', ''))

    def _channel(self, cid: int, topic: str, sid: int, encoding: str, qos: str) -> None:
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

    def record(self, body: memoryview, op: int) -> None:
        """A schema or channel record inside a chunk (parsed by the mcap library)."""
        from mcap.data_stream import ReadDataStream
        from mcap.records import Channel, Schema

        stream = ReadDataStream(io.BytesIO(bytes(body)))
        if op == 0x03:
            self.schema(Schema.read(stream))
        else:
            self.channel(Channel.read(stream))


def _scan_chunk(content: bytes, ch: _Channels) -> bool:
    """Feed the records of a chunk's content, the messages grouped by channel with numpy;
    False if it ends inside a record."""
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
        elif op in (0x03, 0x04):
            ch.record(memoryview(content)[pos + 9:end], op)
        pos = end
    if cids:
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


def _file_notes(fpath: Path, ch: _Channels, footer: bool, cut: str | None) -> list[str]:
    notes = []
    if ch.other_encodings:
        notes.append('not CDR, not decoded: ' + ', '.join(sorted(ch.other_encodings)))
    if not footer:
        notes.append(f'{fpath.name} is truncated (no footer; {fpath.stat().st_size} bytes, '
                     f'cut in {cut or "the end of the file"}): loaded the messages before '
                     'the cut')
    return notes


# --------------------------------------------------------------------------------------
# the readers
# --------------------------------------------------------------------------------------

def _read_fast(src: Source, col: Collector) -> tuple[bool, list[str]]:
    """Every message of every file, in one pass per file; reads up to a cut."""
    truncated = False
    notes: list[str] = []
    for fpath in src.files:
        ch = _Channels(col)
        footer = False
        cut = None
        for ev in _events(fpath):
            kind = ev[0]
            if kind == 'chunk':
                if not _scan_chunk(ev[1], ch) and not ev[2]:
                    cut = 'a chunk with an incomplete record'
            elif kind == 'message':
                target = ch.map.get(ev[1].channel_id)
                if target is not None:
                    col.add_one(target[0], target[1], ev[1].log_time, ev[1].data)
            elif kind == 'schema':
                ch.schema(ev[1])
            elif kind == 'channel':
                ch.channel(ev[1])
            elif kind == 'footer':
                footer = True
            else:
                cut = ev[1]
        truncated |= not footer
        notes.extend(_file_notes(fpath, ch, footer, cut))
    return truncated, notes


def _read_rosbags(src: Source, col: Collector) -> tuple[bool, list[str]]:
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


def _read_mcap_stream(src: Source, col: Collector) -> tuple[bool, list[str]]:
    """Every message record by record with the ``mcap`` library's ``StreamReader``, up to
    the last record it reads whole."""
    from mcap import records as R
    from mcap.stream_reader import StreamReader

    truncated = False
    notes: list[str] = []
    for fpath in src.files:
        ch = _Channels(col)
        footer = False
        where = None
        with open(fpath, 'rb') as f:
            try:
                for rec in StreamReader(f, record_size_limit=None).records:
                    if isinstance(rec, R.Message):
                        target = ch.map.get(rec.channel_id)
                        if target is not None:
                            col.add_one(target[0], target[1], rec.log_time, rec.data)
                    elif isinstance(rec, R.Schema):
                        ch.schema(rec)
                    elif isinstance(rec, R.Channel):
                        ch.channel(rec)
                    elif isinstance(rec, R.Footer):
                        footer = True
            except Exception as exc:  # noqa: BLE001 - any failure: the file ends here
                where = f'a record near byte {f.tell()} ({type(exc).__name__})'
        truncated |= not footer
        notes.extend(_file_notes(fpath, ch, footer, where))
    return truncated, notes


READ = {'fast': _read_fast, 'rosbags': _read_rosbags, 'mcap': _read_mcap_stream}


def iter_raw(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
    """The recorded messages one by one, serialized, in file (recording) order, up to any
    cut (the replay node's source). ``topics``: table or absolute names (default: all).
    Raises :class:`.errors.BagError` for a path that is not a bag."""
    from mcap import records as R

    src = locate(path)
    want = wanted(topics)
    for fpath in src.files:
        schemas: dict[int, str] = {}
        chans: dict[int, tuple[str, str, str] | None] = {}
        pend: dict[int, object] = {}

        def channel(rec) -> None:
            if rec.schema_id not in schemas:
                pend[rec.id] = rec
                return
            qos = (rec.metadata or {}).get('offered_qos_profiles', '')
            chans[rec.id] = ((rec.topic, schemas[rec.schema_id], qos)
                             if rec.message_encoding == 'cdr' and want(rec.topic) else None)

        def records():
            for ev in _events(fpath):
                if ev[0] == 'chunk':
                    yield from _chunk_records(ev[1])
                elif ev[0] in ('schema', 'channel', 'message'):
                    yield ev[1]

        for rec in records():
            if isinstance(rec, R.Message):
                ch = chans.get(rec.channel_id)
                if ch is not None:
                    yield RawMessage(ch[0], ch[1], rec.log_time, bytes(rec.data), ch[2])
            elif isinstance(rec, R.Schema):
                schemas[rec.id] = rec.name
                for cid, c in list(pend.items()):
                    if c.schema_id == rec.id:
                        del pend[cid]
                        channel(c)
            elif isinstance(rec, R.Channel):
                channel(rec)
