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
The MCAP record layer: the messages of a bag's files, handed to a collector.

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
from pathlib import Path
import struct
from typing import Iterable, Iterator

import numpy as np

from .collect import Collector, TopicAccumulator
from .errors import BagError
from .locate import locate, Source
from .mcapscan import FileScan
from .names import wanted
from .series import RawMessage

_HDR = struct.Struct('<BQ')   # record opcode, length
_MSG = struct.Struct('<HIQ')  # message: channel id, sequence, log time (publish time next)


def _events(fpath: Path, scan: FileScan | None = None) -> Iterator[tuple]:
    """
    Yield the top-level events of one MCAP file, in file order.

    They are checked (:class:`.mcapscan.FileScan`): ('chunk', content, partial), ('schema',
    Schema), ('channel', Channel), ('message', Message), then exactly one of ('footer',) or ('cut',
    where).
    """
    scan = FileScan(fpath) if scan is None else scan
    yield from scan.events()
    yield ('cut', scan.cut) if scan.truncated else ('footer',)


def _chunk_records(content: bytes) -> Iterator:
    """Yield the records of a chunk's content (mcap library), up to an incomplete one."""
    # start-up cost: mcap only when a bag is read or written
    from mcap.stream_reader import StreamReader

    try:
        yield from StreamReader(io.BytesIO(content), skip_magic=True,
                                record_size_limit=None).records
    except Exception:  # noqa: BLE001 - the end of the content (or a cut record)
        return


# --------------------------------------------------------------------------------------
# channels -> collector topics
# --------------------------------------------------------------------------------------

class DefinitionCheck:
    """
    The check that refuses a schema or channel id defined twice with other contents.

    Such a file (crafted or merged) would have the messages of one topic read as another's,
    measured as true data; it is refused with :class:`.errors.BagError`. The same record repeated
    (in the chunks and the summary, as every writer does) is fine.
    """

    def __init__(self) -> None:
        self._schemas: dict[int, tuple] = {}
        self._channels: dict[int, tuple] = {}

    def schema(self, rec) -> None:
        key = (rec.name, rec.encoding, bytes(rec.data))
        old = self._schemas.setdefault(rec.id, key)
        if old != key:
            raise BagError(f'schema id {rec.id} is defined twice ({old[0]} and {key[0]}, '
                           'or two definitions of one type): refused, its messages '
                           'could not be told apart')

    def channel(self, rec) -> None:
        key = (rec.topic, rec.schema_id, rec.message_encoding)
        old = self._channels.setdefault(rec.id, key)
        if old != key:
            raise BagError(f'channel id {rec.id} is defined twice ({old[0]} and {key[0]}): '
                           'refused, its messages could not be told apart')


class _Channels:
    """Schemas and channels of one MCAP file, mapped to the collector's topics."""

    def __init__(self, col: Collector) -> None:
        self.col = col
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.map: dict[int, tuple[TopicAccumulator | None, str]] = {}
        self.pending: dict[int, tuple[str, int, str, str]] = {}
        self.other_encodings: set[str] = set()
        self.unknown: dict[int, int] = {}   # channel id without a channel -> messages
        self.seen = DefinitionCheck()

    def schema(self, rec) -> None:
        self.seen.schema(rec)
        if rec.id in self.schemas:   # the first (the summary's, when intact) holds
            return
        data = bytes(rec.data).decode('utf-8', 'replace')
        self.schemas[rec.id] = (rec.name, 'idl' if rec.encoding == 'ros2idl' else 'msg', data)
        for cid, (topic, s, enc, qos) in list(self.pending.items()):
            if s == rec.id:
                del self.pending[cid]
                self._channel(cid, topic, s, enc, qos)

    def channel(self, rec) -> None:
        self.seen.channel(rec)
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
        """Read a schema or channel record inside a chunk (parsed by the mcap library)."""
        # start-up cost: mcap only when a bag is read or written
        from mcap.data_stream import ReadDataStream

        # start-up cost: mcap only when a bag is read or written
        from mcap.records import Channel, Schema

        stream = ReadDataStream(io.BytesIO(bytes(body)))
        if op == 0x03:
            self.schema(Schema.read(stream))
        else:
            self.channel(Channel.read(stream))


def _scan_chunk(content: bytes, ch: _Channels) -> bool:
    """
    Feed the records of a chunk's content, the messages grouped by channel with numpy.

    False if it ends inside a record.
    """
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
            ch.unknown[int(cid)] = ch.unknown.get(int(cid), 0) + int(np.sum(cid_a == cid))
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


def _file_notes(fpath: Path, ch: _Channels, footer: bool, cut: str | None,
                scan: FileScan | None = None) -> list[str]:
    notes = []
    if ch.other_encodings:
        notes.append('not CDR, not decoded: ' + ', '.join(sorted(ch.other_encodings)))
    if not footer:
        notes.append(f'{fpath.name} is truncated (no footer; {fpath.stat().st_size} bytes, '
                     f'cut in {cut or "the end of the file"}): loaded the messages before '
                     'the cut (partial)')
    if scan is not None:
        notes.extend(scan.notes)
        if scan.lost_by_channel:
            per = {}
            for cid, n in scan.lost_by_channel.items():
                topic = ch.map.get(cid, (None, f'channel {cid}'))[1]
                per[topic] = per.get(topic, 0) + n
            notes.append(f'{fpath.name}: messages lost per topic: ' + ', '.join(
                f'{t} {n}' for t, n in sorted(per.items(), key=lambda kv: -kv[1])[:6]))
    if ch.unknown:
        notes.append(f'{fpath.name}: {sum(ch.unknown.values())} message(s) on channel id(s) '
                     f'{", ".join(map(str, sorted(ch.unknown)[:5]))} without a channel '
                     'record: not read (partial)')
    return notes


# --------------------------------------------------------------------------------------
# the readers
# --------------------------------------------------------------------------------------

def _read_fast(src: Source, col: Collector) -> tuple[bool, list[str]]:
    """
    Read every message of every file, in one pass per file.

    It reads up to a cut and skips a damaged chunk (:class:`.mcapscan.FileScan`).
    """
    truncated = False
    notes: list[str] = []
    for fpath in src.files:
        ch = _Channels(col)
        footer = False
        cut = None
        scan = FileScan(fpath)
        col.begin_file(fpath.name)
        for ev in _events(fpath, scan):
            kind = ev[0]
            if kind == 'chunk':
                if not _scan_chunk(ev[1], ch) and not ev[2]:
                    cut = 'a chunk with an incomplete record'
            elif kind == 'message':
                target = ch.map.get(ev[1].channel_id)
                if target is not None:
                    col.add_one(target[0], target[1], ev[1].log_time, ev[1].data)
                else:
                    ch.unknown[ev[1].channel_id] = ch.unknown.get(ev[1].channel_id, 0) + 1
            elif kind == 'schema':
                ch.schema(ev[1])
            elif kind == 'channel':
                ch.channel(ev[1])
            elif kind == 'footer':
                footer = True
            else:
                cut = ev[1]
        truncated |= not footer
        col.partial |= scan.partial
        notes.extend(_file_notes(fpath, ch, footer, cut, scan))
    return truncated, notes


def _read_rosbags(src: Source, col: Collector) -> tuple[bool, list[str]]:
    """Every message through rosbags (intact bags); raises if rosbags refuses."""
    from rosbags.rosbag2 import Reader  # start-up cost: rosbags only when a bag is read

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
    """
    Read every message, record by record, with the ``mcap`` library's ``StreamReader``.

    It stops after the last record it reads whole.
    """
    from mcap import records as R  # start-up cost: mcap only when a bag is read or written

    # start-up cost: mcap only when a bag is read or written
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
    """
    Yield the recorded messages one by one, serialized, in file (recording) order.

    They come up to any cut (the replay node's source). ``topics``: table or absolute names
    (default: all). Raises :class:`.errors.BagError` for a path that is not a bag.
    """
    from mcap import records as R  # start-up cost: mcap only when a bag is read or written

    src = locate(path)
    want = wanted(topics)
    for fpath in src.files:
        schemas: dict[int, str] = {}
        chans: dict[int, tuple[str, str, str] | None] = {}
        pend: dict[int, object] = {}
        seen = DefinitionCheck()

        def channel(rec) -> None:
            seen.channel(rec)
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
                seen.schema(rec)
                schemas[rec.id] = rec.name
                for cid, c in list(pend.items()):
                    if c.schema_id == rec.id:
                        del pend[cid]
                        channel(c)
            elif isinstance(rec, R.Channel):
                channel(rec)
