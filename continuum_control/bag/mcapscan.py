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
The records of one MCAP file, checked: nothing from a damaged record is handed out.

:class:`FileScan` reads a file (memory-mapped) and yields its top-level events in file
order (:meth:`FileScan.events`): ``('schema', Schema)``, ``('channel', Channel)``,
``('message', Message)``, ``('chunk', content, partial)``. What it checks:

- every record's structure against its length (a record whose fields do not add up to
  its length is damaged);
- each chunk: its compression, its uncompressed size and CRC (when the writer set one),
  and that it decompresses; a damaged chunk costs that chunk only: its messages are
  counted from its message indexes (or the summary's) and reported as lost;
- the summary (footer, summary CRC): with an intact one, the chunks are read where its
  chunk index puts them and its schemas and channels are used; without one, the scan
  resynchronises on the next record that parses as a chunk after a damaged record;
- the data-section CRC (``DataEnd``, when set): damage outside the chunks is reported;
- the end: a file without footer is cut (``truncated``; the decompressible part of a cut
  chunk is read); a footer without summary is a file its writer did not close (a killed
  recorder: ``partial``).

After the events, :attr:`FileScan.notes` says what was damaged, lost or missing (one
line each) and :attr:`FileScan.lost` counts the messages lost.
"""
from __future__ import annotations

import io
import mmap
from pathlib import Path
import struct
from typing import Iterator
import zlib

MAGIC = b'\x89MCAP0\r\n'
_HDR = struct.Struct('<BQ')
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_CHUNK_HEAD = struct.Struct('<QQQII')  # start, end, uncompressed size, crc, compression len
COMPRESSIONS = ('', 'none', 'zstd', 'lz4')
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_DATA_END = 7, 8, 0x0B, 0x0F
_KNOWN = set(range(1, 0x10))
MMAP_ABOVE = 256 << 20
"""Files larger than this [bytes] are memory-mapped, smaller ones read whole."""


class _Bad(Exception):
    """A record whose fields do not fit its length."""


def _str_end(b, pos: int, end: int) -> int:
    if pos + 4 > end:
        raise _Bad
    n = _U32.unpack_from(b, pos)[0]
    if pos + 4 + n > end:
        raise _Bad
    return pos + 4 + n


def _check(op: int, b, s: int, e: int) -> None:
    """Raise :class:`_Bad` if the body ``b[s:e]`` of a record ``op`` is not well formed."""
    n = e - s
    if op == OP_SCHEMA:
        p = _str_end(b, _str_end(b, s + 2, e), e)
        if _str_end(b, p, e) != e:
            raise _Bad
    elif op == OP_CHANNEL:
        p = _str_end(b, _str_end(b, s + 4, e), e)
        if _str_end(b, p, e) != e:   # metadata map: a byte-length prefixed block
            raise _Bad
    elif op == OP_HEADER:
        if _str_end(b, _str_end(b, s, e), e) != e:
            raise _Bad
    elif op == OP_MESSAGE:
        if n < 22:
            raise _Bad
    elif op == OP_MESSAGE_INDEX:
        if n < 6 or _U32.unpack_from(b, s + 2)[0] != n - 6 or (n - 6) % 16:
            raise _Bad
    elif op == OP_DATA_END:
        if n != 4:
            raise _Bad
    elif op == OP_FOOTER:
        if n != 20:
            raise _Bad
    elif op == OP_CHUNK:
        _chunk_fields(b, s, e)
    elif op == OP_CHUNK_INDEX:
        if n < 32 + 4:
            raise _Bad
        p = s + 32 + 4 + _U32.unpack_from(b, s + 32)[0] + 8
        p = _str_end(b, p, e)
        if p + 16 != e:
            raise _Bad


def _chunk_fields(b, s: int, e: int) -> tuple[int, int, str, int, int]:
    """(uncompressed size, crc, compression, records start, records end) of a chunk body."""
    if e - s < 40:
        raise _Bad
    _t0, _t1, usize, crc, clen = _CHUNK_HEAD.unpack_from(b, s)
    p = s + 32 + clen
    if p + 8 > e:
        raise _Bad
    comp = bytes(b[s + 32:p]).decode('ascii', 'replace')
    rlen = _U64.unpack_from(b, p)[0]
    if p + 8 + rlen != e or comp not in COMPRESSIONS:
        raise _Bad
    return usize, crc, comp, p + 8, e


#: the largest chunk [bytes, uncompressed] a bag may hold: a chunk that claims more, or
#: whose compressed data decompress to more, is not read (a decompression bomb: a few MB
#: of zstd claiming gigabytes); the recorder writes chunks of 1 MiB, rosbag2 of 4 MiB
CHUNK_LIMIT = 256 * 1024 * 1024


class ChunkTooLarge(ValueError):
    """A chunk beyond :data:`CHUNK_LIMIT` (claimed or decompressed)."""


def decompress(compression: str, data: bytes, partial: bool,
               limit: int | None = None) -> bytes:
    """
    Return a chunk's records; ``partial``: the data is cut short, return what decompresses.

    Never more than ``limit`` bytes (default :data:`CHUNK_LIMIT`) are produced: more is
    :class:`ChunkTooLarge`, raised before the memory is taken.
    """
    limit = CHUNK_LIMIT if limit is None else int(limit)
    if compression in ('', 'none'):
        if len(data) > limit:
            raise ChunkTooLarge(f'{len(data)} bytes, above the limit of {limit}')
        return bytes(data)
    if compression == 'zstd':
        try:
            # optional: zstd of Python 3.14, else its backport
            from compression import zstd  # type: ignore[import-not-found]
        except ImportError:
            # optional: the zstd backport
            from backports import zstd  # type: ignore[import-not-found,no-redef]
        d = zstd.ZstdDecompressor()
        out = d.decompress(data, max_length=limit + 1)
        if len(out) > limit:
            raise ChunkTooLarge(f'decompresses to more than the limit of {limit} bytes')
        if not partial and not d.eof:
            raise ValueError('zstd data end early (a cut or damaged chunk)')
        return out
    if compression == 'lz4':
        import lz4.frame  # optional: lz4, only for lz4 chunks

        d = lz4.frame.LZ4FrameDecompressor()
        out = d.decompress(data, max_length=limit + 1)
        if len(out) > limit:
            raise ChunkTooLarge(f'decompresses to more than the limit of {limit} bytes')
        if not partial and not d.eof:
            raise ValueError('lz4 data end early (a cut or damaged chunk)')
        return out
    raise ValueError(f'unsupported chunk compression {compression!r}')


def _read_rec(cls, b, s: int, e: int):
    # start-up cost: mcap only when a bag is read or written
    from mcap.data_stream import ReadDataStream

    return cls.read(ReadDataStream(io.BytesIO(bytes(b[s:e]))))


def _index_entries(b, pos: int, size: int) -> tuple[int, int] | None:
    """(channel id, entries) of a valid MessageIndex record at ``pos``; None if not one."""
    if pos < 8 or pos + 9 > size:
        return None
    op, ln = _HDR.unpack_from(b, pos)
    if op != OP_MESSAGE_INDEX or pos + 9 + ln > size:
        return None
    try:
        _check(op, b, pos + 9, pos + 9 + ln)
    except (_Bad, struct.error):
        return None
    return _U16.unpack_from(b, pos + 9)[0], (ln - 6) // 16


class FileScan:
    """One MCAP file, checked record by record (see the module docstring)."""

    def __init__(self, fpath: Path) -> None:
        self.path = Path(fpath)
        self.notes: list[str] = []
        self.lost = 0                    # messages lost in damaged chunks (counted)
        self.lost_unknown = 0            # damaged chunks whose message count is unknown
        self.lost_by_channel: dict[int, int] = {}
        self.damaged: list[str] = []     # where, one entry per damaged region
        self.footer = False              # the file ends with a footer
        self.summary = False             # ... and an intact summary
        self.truncated = False
        self.partial = False             # no summary (writer not closed), damage, a cut
        self.cut: str | None = None
        self.chunks = 0                  # chunks read
        self.message_count: int | None = None   # the summary's statistics
        self.summary_channels: dict[int, object] = {}
        self.summary_schemas: dict[int, object] = {}

    # -- the end of the file -------------------------------------------------------------
    def _footer(self, b, size: int) -> tuple[int, list]:
        """Where the data section ends, and the summary's chunk indexes (sorted)."""
        from mcap import records as R  # start-up cost: mcap only when a bag is read or written

        fpos = size - 37
        if size < 8 + 37 or bytes(b[size - 8:]) != MAGIC or b[fpos] != OP_FOOTER \
                or _U64.unpack_from(b, fpos + 1)[0] != 20:
            return size, []
        self.footer = True
        sstart, _soff, crc = struct.unpack_from('<QQI', b, fpos + 9)
        if sstart == 0:
            self.partial = True
            self.notes.append(f'{self.path.name} has no summary (its writer did not close it: '
                              'a killed recorder?): partial')
            return fpos, []
        if not 8 <= sstart <= fpos:
            self._damage(f'the footer (summary offset {sstart} outside the file)')
            return fpos, []
        if crc and zlib.crc32(b[sstart:size - 12]) != crc:
            self._damage('the summary (CRC mismatch): read without it')
            return fpos, []
        idx, pos = [], sstart
        try:
            while pos < fpos:
                op, ln = _HDR.unpack_from(b, pos)
                s, e = pos + 9, pos + 9 + ln
                if e > fpos:
                    raise _Bad
                _check(op, b, s, e)
                if op == OP_CHUNK_INDEX:
                    idx.append(_read_rec(R.ChunkIndex, b, s, e))
                elif op == OP_SCHEMA:
                    rec = _read_rec(R.Schema, b, s, e)
                    self.summary_schemas[rec.id] = rec
                elif op == OP_CHANNEL:
                    rec = _read_rec(R.Channel, b, s, e)
                    self.summary_channels[rec.id] = rec
                elif op == OP_STATISTICS:
                    self.message_count = _U64.unpack_from(b, s)[0]
                pos = e
        except (_Bad, struct.error, ValueError, UnicodeDecodeError):
            self._damage(f'the summary (a record at byte {pos}): read without it')
            self.summary_schemas, self.summary_channels = {}, {}
            self.message_count = None
            return fpos, []
        self.summary = True
        good = [c for c in idx if 8 <= c.chunk_start_offset < sstart
                and c.chunk_start_offset + c.chunk_length <= sstart]
        return sstart, sorted(good, key=lambda c: c.chunk_start_offset)

    def _damage(self, where: str) -> None:
        self.partial = True
        self.damaged.append(where)

    # -- the events ----------------------------------------------------------------------
    def events(self) -> Iterator[tuple]:
        from mcap import records as R  # start-up cost: mcap only when a bag is read or written

        size = self.path.stat().st_size
        if size < 8:
            self.truncated = self.partial = True
            self.cut = 'the file header'
            self._end_notes()
            return
        with open(self.path, 'rb') as f:
            if size <= MMAP_ABOVE:   # read whole: a writer cutting the file back cannot
                b = memoryview(f.read(size))   # pull pages from under the reader
                size = len(b)
                mm = None
            else:
                mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
                b = memoryview(mm)
            try:
                yield from self._scan(b, size, R)
            finally:
                b.release()
                if mm is not None:
                    mm.close()
        self._end_notes()

    def _scan(self, b, size: int, R) -> Iterator[tuple]:
        end, index = self._footer(b, size)
        for rec in self.summary_schemas.values():
            yield ('schema', rec)
        for rec in self.summary_channels.values():
            yield ('channel', rec)
        starts = [c.chunk_start_offset for c in index]
        by_start = {c.chunk_start_offset: c for c in index}
        nxt = 0          # the next chunk index entry not passed yet
        pos = 8
        lost_chunk = False   # the last chunk was lost: count its message indexes
        last_ok = 0          # the last record read whole
        data_end = None
        while pos < end:
            while nxt < len(starts) and starts[nxt] < pos:
                self._lost_indexed(b, size, by_start[starts[nxt]], 'skipped')
                nxt += 1
            at_chunk = nxt < len(starts) and starts[nxt] == pos
            if pos + 9 > end:
                if not self.footer:
                    self._cut_at(pos, 'a record header')
                    return
                self._damage(f'bytes {pos}-{end}')
                break
            op, ln = _HDR.unpack_from(b, pos)
            s, e = pos + 9, pos + 9 + ln
            if e > end and not self.footer and op == OP_CHUNK and not at_chunk:
                yield from self._salvage(b, pos, size)
                return
            ok = op in _KNOWN and e <= end
            if ok:
                try:
                    _check(op, b, s, e)
                except (_Bad, struct.error):
                    ok = False
            ci = None
            if at_chunk:
                nxt += 1
                ci = by_start[pos]
                if not ok or op != OP_CHUNK or e - pos != ci.chunk_length:
                    self._lost_indexed(b, size, ci, f'damaged (byte {pos})')
                    pos = ci.chunk_start_offset + ci.chunk_length
                    lost_chunk = False
                    continue
            if not ok:
                new = self._resync(b, pos + 1, end, starts[nxt:])
                if new is None and not self.footer:
                    self._cut_at(pos, 'a record')
                    return
                self._damage(f'bytes {pos}-{new if new is not None else end} (not a record)')
                if new is None:
                    break
                if not index and last_ok != OP_CHUNK:   # the damaged record: a chunk?
                    lost_chunk = True   # (its message indexes, if found, count it)
                    self.lost_unknown += 1
                pos = new
                continue
            last_ok = op
            if op == OP_CHUNK:
                content = self._chunk(b, pos, s, e)
                lost_chunk = content is None and ci is None
                if content is not None:
                    self.chunks += 1
                    yield ('chunk', content, False)
                elif ci is not None:
                    self._lost_indexed(b, size, ci, 'damaged')
                else:
                    self.lost_unknown += 1
            elif op == OP_MESSAGE_INDEX and lost_chunk:
                cid, n = _index_entries(b, pos, size) or (0, 0)
                self._count_lost(cid, n)
                if n and lost_chunk != 'counted':   # its indexes count it: no longer unknown
                    self.lost_unknown = max(0, self.lost_unknown - 1)
                    lost_chunk = 'counted'
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                try:
                    rec = _read_rec({OP_SCHEMA: R.Schema, OP_CHANNEL: R.Channel,
                                     OP_MESSAGE: R.Message}[op], b, s, e)
                except Exception:  # noqa: BLE001 - its fields do not decode
                    self._damage(f'a record at byte {pos}')
                else:
                    kind = {OP_SCHEMA: 'schema', OP_CHANNEL: 'channel',
                            OP_MESSAGE: 'message'}[op]
                    yield (kind, rec)
            elif op == OP_DATA_END:
                data_end = pos
                crc = _U32.unpack_from(b, s)[0]
                if crc and zlib.crc32(b[:pos]) != crc:
                    self._damage('the data section (CRC mismatch: damage outside the '
                                 'chunks: schemas, channels or indexes)')
                break
            elif op == OP_FOOTER:
                break
            pos = e
        for c in index[nxt:]:
            self._lost_indexed(b, size, c, 'skipped')
        if data_end is None and self.footer and not self.damaged:
            self._damage('the data section (no DataEnd record)')

    def _chunk(self, b, pos: int, s: int, e: int) -> bytes | None:
        """Return the content of the chunk record at ``pos``, None if damaged (noted)."""
        usize, crc, comp, rs, re_ = _chunk_fields(b, s, e)
        if usize > CHUNK_LIMIT:
            self._damage(f'a chunk at byte {pos} (claims {usize} bytes uncompressed, above '
                         f'the limit of {CHUNK_LIMIT}: not read)')
            return None
        try:
            content = decompress(comp, bytes(b[rs:re_]), False, limit=usize)
        except ChunkTooLarge:
            self._damage(f'a chunk at byte {pos} (decompresses to more than the {usize} '
                         'bytes it claims: not read)')
            return None
        except Exception as exc:  # noqa: BLE001 - damaged compressed data
            self._damage(f'a chunk at byte {pos} ({type(exc).__name__})')
            return None
        if len(content) != usize:
            self._damage(f'a chunk at byte {pos} (size {len(content)}, expected {usize})')
            return None
        if crc and zlib.crc32(content) != crc:
            self._damage(f'a chunk at byte {pos} (CRC mismatch)')
            return None
        return content

    def _lost_indexed(self, b, size: int, ci, why: str) -> None:
        """Count the messages of a chunk of the summary's index that was not read."""
        if why == 'skipped':
            self._damage(f'a chunk at byte {ci.chunk_start_offset} (behind damaged bytes)')
        elif not any(d.startswith(f'a chunk at byte {ci.chunk_start_offset}')
                     for d in self.damaged):
            self._damage(f'a chunk at byte {ci.chunk_start_offset} ({why})')
        counted = False
        for cid, off in ci.message_index_offsets.items():
            got = _index_entries(b, off, size)
            if got is not None and got[0] == cid:
                self._count_lost(cid, got[1])
                counted = True
        if not counted:
            self.lost_unknown += 1

    def _count_lost(self, cid: int, n: int) -> None:
        if n:
            self.lost += n
            self.lost_by_channel[cid] = self.lost_by_channel.get(cid, 0) + n

    def _resync(self, b, start: int, end: int, known: list[int]) -> int | None:
        """
        Return the next position from ``start`` where a chunk record parses.

        The summary's next chunk when there is an index.
        """
        for k in known:
            if k >= start:
                return k
        if known:
            return None
        raw = b.obj
        chunk = self._find(raw, b, start, end, OP_CHUNK)
        index = self._find(raw, b, start, end if chunk is None else chunk, OP_MESSAGE_INDEX)
        return chunk if index is None else index

    @staticmethod
    def _find(raw, b, start: int, end: int, op: int) -> int | None:
        """
        Return the first position from ``start`` holding a well-formed record ``op``.

        A message index must also be followed by a record header or the end.
        """
        pos = start
        tag = bytes([op])
        while True:
            pos = raw.find(tag, pos, end)
            if pos < 0 or pos + 9 > end:
                return None
            ln = _U64.unpack_from(b, pos + 1)[0]
            e = pos + 9 + ln
            if e <= end:
                try:
                    _check(op, b, pos + 9, e)
                    if op != OP_MESSAGE_INDEX or e == end or (
                            e + 9 <= end and b[e] in _KNOWN
                            and e + 9 + _U64.unpack_from(b, e + 1)[0] <= end):
                        return pos
                except (_Bad, struct.error):
                    pass
            pos += 1

    def _salvage(self, b, pos: int, size: int) -> Iterator[tuple]:
        """Yield a chunk cut by the end of the file: its decompressible part."""
        body = b[pos + 9:size]
        try:
            _t0, _t1, _us, _crc, clen = _CHUNK_HEAD.unpack_from(body, 0)
            comp = bytes(body[32:32 + clen]).decode('ascii', 'replace')
            (rlen,) = _U64.unpack_from(body, 32 + clen)
            content = decompress(comp, bytes(body[40 + clen:40 + clen + rlen]), True)
        except Exception as exc:  # noqa: BLE001 - nothing to salvage
            self._cut_at(pos, f'a chunk ({type(exc).__name__}: {exc})')
            return
        yield ('chunk', content, True)
        self._cut_at(pos, 'a chunk (its complete records were read)')

    def _cut_at(self, pos: int, what: str) -> None:
        self.truncated = self.partial = True
        self.cut = f'{what} at byte {pos}'

    def _end_notes(self) -> None:
        if self.damaged:
            lost = f'{self.lost} message(s) lost'
            if self.lost_unknown:
                lost += f' (and those of {self.lost_unknown} chunk(s) without an index)'
            shown = '; '.join(self.damaged[:3])
            more = f' and {len(self.damaged) - 3} more' if len(self.damaged) > 3 else ''
            self.notes.append(f'{self.path.name} is damaged: {shown}{more}; {lost}, '
                              f'{self.chunks} intact chunk(s) read: partial')
