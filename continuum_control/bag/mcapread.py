"""The MCAP record layer: the messages of a bag's files, handed to a collector.

Readers (``load(..., reader=...)``; ``'auto'`` tries them in this order):

- ``'fast'``: walks the MCAP file once, record by record (chunks are decompressed: none,
  zstd, lz4), and groups the messages of each chunk by channel with numpy. A file cut
  mid-write (no footer, a half-written chunk) is read up to the cut: the complete records
  of the cut chunk are salvaged.
- ``'rosbags'``: ``rosbags.rosbag2.Reader`` (uses the MCAP index); refuses cut files.
- ``'mcap'``: the ``mcap`` library's ``StreamReader`` record by record, up to the cut.

Each returns ``(truncated, notes)``. :func:`iter_raw` yields the messages one by one.
"""
from __future__ import annotations

import io
import struct
from pathlib import Path
from typing import Iterable

import numpy as np

from .collect import Collector, TopicAccumulator
from .errors import BagError
from .locate import MCAP_MAGIC, Source, locate
from .names import wanted
from .series import RawMessage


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

    def __init__(self, col: Collector) -> None:
        self.col = col
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.map: dict[int, tuple[TopicAccumulator | None, str]] = {}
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


def _read_fast(src: Source, col: Collector) -> tuple[bool, list[str]]:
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



def iter_raw(path: str | Path, topics: Iterable[str] | None = None):
    """The recorded messages one by one, serialized, in file (recording) order, up to any
    cut (the replay node's source). ``topics``: table or absolute names (default: all).
    Raises :class:`BagError` for a path that is not a bag."""
    src = locate(path)
    want = wanted(topics)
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


READ = {'fast': _read_fast, 'rosbags': _read_rosbags, 'mcap': _read_mcap_stream}
