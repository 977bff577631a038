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
The bag writer :class:`BagSink`: a rosbag2 bag (MCAP storage, version 9) that survives a kill.

Pure Python (no rclpy).

It writes serialized CDR messages with their message definitions into
``<bag>/<bag name>_0.mcap`` plus ``<bag>/metadata.yaml``, the layout ``ros2 bag record -s
mcap`` produces, so ``ros2 bag info`` / ``ros2 bag play`` and rosbags' ``AnyReader`` open it.

Durability. The MCAP writer of rosbags buffers up to 1 MiB and writes the index and
``metadata.yaml`` only on close, so a killed recorder would leave nothing readable. The sink
therefore drives the ``mcap`` library itself: every ``flush_period`` (default 0.5 s, at most
1 s) it closes the chunk in progress and writes it with a provisional end of file (a
DataEnd record and a Footer without summary), so the file on disk is a complete MCAP
after every flush; the next flush overwrites the provisional end with the next chunk.
It also rewrites ``metadata.yaml`` (atomically, by rename) with the counts on disk and, with
``fsync`` on, syncs both. A SIGKILL loses only the messages received since the last flush;
the bag opens as it is (readers scan it, as it has no index yet). ``close()`` writes the
full summary (chunk indexes, statistics) and the final ``metadata.yaml``. If a kill hits
the few microseconds of a flush write itself, :func:`.repair.repair_bag` rebuilds the file
from every complete record.

Continuing a bag (``append=True``, a restarted recorder): the sink opens the next file of
the same bag directory, ``<bag name>_<i>.mcap`` (as rosbag2 splits a bag), and
``metadata.yaml`` lists every file (``relative_file_paths``, ``files`` with each file's
start, duration and count), the topics of all of them and the message counts summed; the
earlier files are counted from their own records (what a kill left on disk).

Write errors. A failed write (``ENOSPC``, ``EIO``, a read-only file system, ...) raises
:class:`BagWriteError` and leaves the bag as it was at the last good commit (the file is
cut back to it and its provisional end written again); the sink is then ``failed``: every
further write raises the same error and :meth:`close` only closes the file.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass
import errno
import os
from pathlib import Path
import re
import threading
import time
from typing import Any, Callable, Mapping, Sequence

import yaml

from .errors import BagError
from .msgtypes import message_definition

_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)  # libyaml: ~10x faster


def _dump(data: Any) -> str:
    return yaml.dump(data, Dumper=_DUMPER, default_flow_style=False, sort_keys=False)


ROSBAG2_VERSION = 9
ROS_DISTRO = os.environ.get('ROS_DISTRO') or 'jazzy'


class BagWriteError(BagError):
    """
    Writing the bag's files failed (a full disk, an I/O error, a read-only file system).

    The recording cannot go on; what was committed before stays readable.
    """


def _holds_a_bag(path: Path) -> bool:
    """
    Return whether a directory has a bag's files in it.

    Other files, e.g. the run's ``params.yaml`` and ``logs/`` that the bringup puts there first,
    are allowed.
    """
    return (path / 'metadata.yaml').exists() or any(path.glob('*.mcap'))


class _CommitStream:
    """
    The output stream the mcap ``Writer`` sees.

    It keeps what the writer produces in memory until :meth:`commit` writes it (plus a provisional
    end of file) at the right file offset in one ``pwrite``. ``tell()`` is the logical file offset.
    """

    def __init__(self, fd: int):
        self.fd = fd
        self.pending = bytearray()
        self.pos = 0          # bytes produced so far (file offset after pending)
        self.committed = 0    # file offset where pending starts
        self.good_tail = b''  # what ends the file after the last good commit

    def write(self, data: bytes) -> int:
        self.pending += data
        self.pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        """Nothing: the sink decides when bytes reach the file (:meth:`commit`)."""

    def commit(self, tail: bytes, sync: bool) -> None:
        buf = bytes(self.pending) + tail
        try:
            self._pwrite_all(buf, self.committed)
            os.ftruncate(self.fd, self.committed + len(buf))
            if sync:
                os.fsync(self.fd)
        except OSError:
            self.restore()
            raise
        self.committed += len(self.pending)
        self.good_tail = tail
        self.pending.clear()

    def _pwrite_all(self, buf: bytes, off: int) -> None:
        view = memoryview(buf)
        while view:
            n = os.pwrite(self.fd, view, off)
            if n <= 0:
                raise OSError(errno.EIO, 'pwrite wrote nothing')
            view = view[n:]
            off += n

    def restore(self) -> None:
        """
        Restore the file, after a failed commit, as the last good commit left it.

        It is cut back and its provisional end written again (it fits where it was). Best effort.
        """
        with contextlib.suppress(OSError):
            os.ftruncate(self.fd, self.committed)
            self._pwrite_all(self.good_tail, self.committed)


def _provisional_end() -> bytes:
    """Return DataEnd + Footer (no summary) + magic: what makes the data so far a valid MCAP."""
    from mcap.data_stream import RecordBuilder  # start-up cost: mcap only when a bag is written
    from mcap.records import DataEnd, Footer  # start-up cost: mcap only when a bag is written
    from mcap.writer import MCAP0_MAGIC  # start-up cost: mcap only when a bag is written
    b = RecordBuilder()
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    return bytes(b.end()) + MCAP0_MAGIC


@dataclass
class _Topic:
    name: str
    msgtype: str
    channel_id: int
    qos: list[dict[str, Any]]
    rihs01: str
    count: int = 0          # messages accepted
    on_disk: int = 0        # messages committed to the file


@dataclass
class _Times:
    first: int | None = None   # log time of the first message [ns]
    last: int = 0              # log time of the last message [ns]


class BagSink:
    """
    Writes a rosbag2 bag (MCAP storage, metadata version 9) that survives a kill.

    ``path`` is the bag directory (created; it must not exist, or be empty). The MCAP file is
    ``<path>/<path.name>_0.mcap``. Messages are serialized CDR bytes; times are integer ns.

    - :meth:`add_topic` declares a topic (type, offered QoS); the definition and the RIHS01
      hash come from the rosbags Jazzy typestore unless given;
    - :meth:`write` appends a message; log times are kept non-decreasing (a clock step back
      is clamped to the previous log time, so the bag reads in time order even unindexed);
    - every ``flush_period`` [s] (checked on write and by :meth:`flush_if_due`) the data so
      far is committed: the chunk in progress, a provisional end of file, ``metadata.yaml``
      (and ``fsync`` if ``fsync``);
    - :meth:`close` writes the summary and the final metadata; it is idempotent.

    ``stats`` maps topic -> messages accepted, ``stats_on_disk`` topic -> messages committed.
    ``compression``: ``zstd`` (default), ``lz4`` or ``none`` (per chunk; rosbag2 reads all).
    ``append``: a directory that holds a bag already is continued with its next file
    (``<name>_<i>.mcap``, see the module docstring) instead of refused.
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = 'zstd',
                 flush_period: float = 0.5, fsync: bool = True, chunk_size: int = 1 << 20,
                 custom_data: Mapping[str, str] | None = None, ros_distro: str = ROS_DISTRO,
                 clock: Callable[[], float] = time.monotonic, append: bool = False):
        # start-up cost: mcap only when a bag is written
        from mcap.writer import CompressionType, Writer

        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE, '': CompressionType.NONE}.get(compression)
        if comp is None:
            raise BagError(f'compression = {compression!r}: must be zstd, lz4 or none')
        if not 0.0 < float(flush_period) <= 1.0:
            raise BagError(f'flush_period = {flush_period!r} s: must be in (0, 1]')
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise BagError(f'{self.path} exists and is not a directory: not a bag directory')
        #: the earlier files of a continued bag: [{path, topics: {name: (type, qos, hash,
        #: count)}, first, last, count}], and their custom_data
        self.previous: list[dict[str, Any]] = []
        prior_custom: dict[str, str] = {}
        if self.path.exists() and _holds_a_bag(self.path):
            if not append:
                raise BagError(f'{self.path} exists already and holds a bag (or is not a '
                               'directory): not overwriting a bag (choose another run name)')
            self.previous, prior_custom = _previous_files(self.path)
        self.path.mkdir(parents=True, exist_ok=True)
        index = _next_index(self.path)
        self.mcap_path = self.path / f'{self.path.name}_{index}.mcap'
        self.metadata_path = self.path / 'metadata.yaml'
        self.flush_period = float(flush_period)
        self.fsync = bool(fsync)
        self.ros_distro = ros_distro
        self.custom_data: dict[str, str] = {**prior_custom, **dict(custom_data or {})}
        self.clock = clock
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._times = _Times()
        self._times_on_disk = _Times()
        self._closed = False
        self.failed: BagWriteError | None = None
        self._metadata_written: dict[str, Any] | None = None
        self.flushes = 0

        try:
            self._fd = os.open(self.mcap_path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        except OSError as e:
            raise BagWriteError(f'creating {self.mcap_path} failed: {e}') from e
        self._stream = _CommitStream(self._fd)
        self._tail = _provisional_end()
        self._writer = Writer(self._stream, chunk_size=int(chunk_size), compression=comp,
                              enable_crcs=True)
        try:
            from importlib.metadata import version
            lib = f'continuum_control recorder; mcap-python {version("mcap")}'
        except Exception:
            lib = 'continuum_control recorder'
        self._writer.start(profile='ros2', library=lib)
        # rosbag2 reads the bag version (and so the QoS format) from this record
        self._writer.add_metadata('rosbag2', {'serialized_metadata': self._serialized_metadata()})
        self._last_flush = self.clock()
        self._commit()

    # -- topics and messages -------------------------------------------------------------

    def add_topic(self, name: str, msgtype: str, qos: Sequence[Mapping[str, Any]] | None = None,
                  *, msgdef: str | None = None, rihs01: str | None = None) -> int:
        """
        Declare topic ``name`` of type ``msgtype`` (``pkg/msg/Type``); return its MCAP channel id.

        ``qos``: the offered QoS profiles (:func:`qos_dict` form). Declaring the same topic and
        type again returns the same id; another type is refused.
        """
        with self._lock:
            self._check_open()
            known = self._topics.get(name)
            if known is not None:
                if known.msgtype != msgtype:
                    raise BagError(f'topic {name} is recorded as {known.msgtype}; '
                                   f'refusing a second type {msgtype}')
                return known.channel_id
            if msgdef is None or rihs01 is None:
                d, h = message_definition(msgtype)
                msgdef = d if msgdef is None else msgdef
                rihs01 = h if rihs01 is None else rihs01
            qos_list = [dict(q) for q in (qos or [])]
            schema_id = self._schemas.get(msgtype)
            if schema_id is None:
                schema_id = self._writer.register_schema(msgtype, 'ros2msg',
                                                         msgdef.encode('utf-8'))
                self._schemas[msgtype] = schema_id
            qos_text = _dump(qos_list).strip()
            if not qos_list:
                qos_text = ''
            cid = self._writer.register_channel(
                name, 'cdr', schema_id,
                metadata={'offered_qos_profiles': qos_text, 'topic_type_hash': rihs01})
            self._topics[name] = _Topic(name, msgtype, cid, qos_list, rihs01)
            return cid

    def has_topic(self, name: str) -> bool:
        return name in self._topics

    def write(self, topic: str, data: bytes | bytearray | memoryview, log_time: int | None = None,
              publish_time: int | None = None, sequence: int = 0) -> None:
        """
        Append one serialized message.

        ``log_time`` [ns since the epoch] defaults to now; ``publish_time`` [ns] to ``log_time``.
        """
        with self._lock:
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise BagError(f'topic {topic} was not added to the bag (add_topic first)')
            lt = time.time_ns() if log_time is None else int(log_time)
            lt = max(lt, self._times.last)
            pt = lt if publish_time is None else int(publish_time)
            payload = bytes(data)
            try:
                self._writer.add_message(t.channel_id, log_time=lt, data=payload,
                                         publish_time=pt, sequence=int(sequence) & 0xFFFFFFFF)
            except BaseException as e:
                # cut in the middle of a record (a KeyboardInterrupt, MemoryError): the
                # chunk in progress is inconsistent; the file stays as its last commit
                self.failed = BagWriteError(
                    f'writing {self.mcap_path} was interrupted in the middle of a record '
                    f'({type(e).__name__}): the bag keeps what its last commit holds')
                raise
            t.count += 1
            if self._times.first is None:
                self._times.first = lt
            self._times.last = lt
            self.flush_if_due()

    def set_custom_data(self, key: str, value: str) -> None:
        """Set a ``custom_data`` entry of ``metadata.yaml`` (strings only, as in rosbag2)."""
        if not isinstance(key, str) or not isinstance(value, str):
            raise BagError(f'custom_data {key!r}: key and value must be strings')
        with self._lock:
            self.custom_data[key] = value

    # -- durability ------------------------------------------------------------------------

    def flush_if_due(self, now: float | None = None) -> bool:
        """Commit if ``flush_period`` has passed since the last commit; True if it did."""
        with self._lock:
            if self._closed:
                return False
            now = self.clock() if now is None else now
            if now - self._last_flush < self.flush_period:
                return False
            self.flush()
            return True

    def flush(self) -> None:
        """Commit everything written so far to disk (chunk, provisional end, metadata)."""
        with self._lock:
            self._check_open()
            self._writer.flush()
            self._commit()

    def _commit(self, final: bool = False) -> None:
        if self.failed is not None:
            raise self.failed
        try:
            self._stream.commit(b'' if final else self._tail, self.fsync)
        except OSError as e:
            self.failed = BagWriteError(f'writing {self.mcap_path} failed: {e}')
            raise self.failed from e
        for t in self._topics.values():
            t.on_disk = t.count
        self._times_on_disk = _Times(self._times.first, self._times.last)
        self._last_flush = self.clock()
        self.flushes += 1
        self._write_metadata()

    def close(self) -> None:
        """Write the summary (indexes, statistics) and the final ``metadata.yaml``."""
        with self._lock:
            if self._closed:
                return
            if self.failed is not None:  # keep the file as the last good commit left it
                self._closed = True
                os.close(self._fd)
                return
            try:
                self._writer.flush()
                self._writer.add_metadata('rosbag2',
                                          {'serialized_metadata': self._serialized_metadata()})
                self._writer.finish()
                self._commit(final=True)
            finally:
                self._closed = True
                os.close(self._fd)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> 'BagSink':
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.failed is not None:
            raise self.failed
        if self._closed:
            raise BagError(f'bag {self.path} is closed')

    # -- statistics and metadata ----------------------------------------------------------

    @property
    def stats(self) -> dict[str, int]:
        """Messages accepted per topic (including those not yet on disk)."""
        return {t.name: t.count for t in self._topics.values()}

    @property
    def stats_on_disk(self) -> dict[str, int]:
        """Messages committed to the file per topic (what a kill now would leave)."""
        return {t.name: t.on_disk for t in self._topics.values()}

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self._topics.values())

    def _metadata(self) -> dict[str, Any]:
        times = self._times_on_disk
        counts = {t.name: t.on_disk for t in self._topics.values()}
        total = sum(counts.values())
        start = times.first if (times.first is not None and total) else 0
        duration = (times.last - times.first) if (times.first is not None and total) else 0
        rel = self.mcap_path.name
        files = [{'path': f['path'], 'starting_time': {'nanoseconds_since_epoch': f['first']},
                  'duration': {'nanoseconds': f['last'] - f['first']},
                  'message_count': f['count']} for f in self.previous]
        files.append({'path': rel, 'starting_time': {'nanoseconds_since_epoch': int(start)},
                      'duration': {'nanoseconds': int(duration)},
                      'message_count': int(total)})
        # every topic of every file, counts summed (this file's topics first, as before)
        topics: dict[str, dict[str, Any]] = {
            t.name: {'name': t.name, 'type': t.msgtype, 'serialization_format': 'cdr',
                     'offered_qos_profiles': t.qos, 'type_description_hash': t.rihs01}
            for t in self._topics.values()}
        summed = dict(counts)
        for f in self.previous:
            for name, (ty, qos, rihs, n) in f['topics'].items():
                topics.setdefault(name, {'name': name, 'type': ty,
                                         'serialization_format': 'cdr',
                                         'offered_qos_profiles': qos,
                                         'type_description_hash': rihs})
                summed[name] = summed.get(name, 0) + n
        spans = [(f['first'], f['last']) for f in self.previous if f['count']]
        if total:
            spans.append((int(start), int(start + duration)))
        all_start = min(a for a, _ in spans) if spans else 0
        all_duration = (max(b for _, b in spans) - all_start) if spans else 0
        return {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': int(all_duration)},
            'starting_time': {'nanoseconds_since_epoch': int(all_start)},
            'message_count': int(sum(summed.values())),
            'topics_with_message_count': [
                {'topic_metadata': meta, 'message_count': int(summed.get(name, 0))}
                for name, meta in topics.items()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f['path'] for f in files],
            'files': files,
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': self.ros_distro,
        }

    def _serialized_metadata(self) -> str:
        return _dump(self._metadata())

    def _write_metadata(self) -> None:
        meta = self._metadata()
        if meta == self._metadata_written:
            return
        text = _dump({'rosbag2_bagfile_information': meta})
        tmp = self.metadata_path.with_suffix('.yaml.tmp')
        try:
            with open(tmp, 'w', encoding='utf-8') as f:
                f.write(text)
                f.flush()
                if self.fsync:
                    os.fsync(f.fileno())
            os.replace(tmp, self.metadata_path)
            self._metadata_written = meta
        except OSError as e:
            with contextlib.suppress(OSError):
                tmp.unlink()
            self.failed = BagWriteError(f'writing {self.metadata_path} failed: {e}')
            raise self.failed from e


_FILE_INDEX = re.compile(r'_(\d+)\.mcap$')


def _next_index(path: Path) -> int:
    """Return the index of the next file of the bag in ``path`` (0 for a new bag)."""
    used = [int(m.group(1)) for f in path.glob(f'{path.name}_*.mcap')
            if (m := _FILE_INDEX.search(f.name)) and f.name == f'{path.name}_{m.group(1)}.mcap']
    return max(used) + 1 if used else 0


def _previous_files(path: Path) -> tuple[list[dict[str, Any]], dict[str, str]]:
    """
    Return the files of the bag in ``path`` and the bag's ``custom_data``.

    The files are those listed in its ``metadata.yaml``, then any other ``<name>_<i>.mcap``, each
    counted from its own records up to any cut.
    """
    custom: dict[str, str] = {}
    listed: list[str] = []
    try:
        doc = yaml.safe_load((path / 'metadata.yaml').read_text(encoding='utf-8')) or {}
        info = doc.get('rosbag2_bagfile_information') or {}
        custom = {str(k): str(v) for k, v in (info.get('custom_data') or {}).items()}
        listed = [str(r) for r in info.get('relative_file_paths') or []]
    except (OSError, yaml.YAMLError, AttributeError, TypeError):
        pass
    others = sorted((f.name for f in path.glob('*.mcap') if f.name not in listed),
                    key=lambda n: (int(m.group(1)) if (m := _FILE_INDEX.search(n)) else -1, n))
    out = []
    for rel in [*listed, *others]:
        if (path / rel).is_file():
            out.append(_count_file(path / rel))
    return out, custom


def _count_file(fpath: Path) -> dict[str, Any]:
    """
    Return the topics, log times and message count of one MCAP file.

    Topics (type, offered QoS, hash, count), first and last log time and count, from its records up
    to any cut.
    """
    import struct
    import zlib

    from mcap.exceptions import McapError  # start-up cost: mcap only when a bag is written

    # start-up cost: mcap only when a bag is written
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader  # start-up cost: mcap only when a bag is written

    schemas: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    first, last = None, 0
    with open(fpath, 'rb') as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                    first = rec.log_time if first is None else min(first, rec.log_time)
                    last = max(last, rec.log_time)
        except (McapError, EOFError, ValueError, struct.error, zlib.error, RuntimeError):
            pass  # a cut: what came before it
    topics: dict[str, tuple[str, list, str, int]] = {}
    for cid, ch in channels.items():
        text = (ch.metadata or {}).get('offered_qos_profiles', '')
        try:
            qos = list(yaml.safe_load(text) or []) if text else []
        except yaml.YAMLError:
            qos = []
        ty, q, h, n = topics.get(ch.topic, (schemas.get(ch.schema_id, ''), qos,
                                            (ch.metadata or {}).get('topic_type_hash', ''), 0))
        topics[ch.topic] = (ty, q, h, n + counts.get(cid, 0))
    total = sum(counts.values())
    return {'path': fpath.name, 'topics': topics, 'first': int(first or 0),
            'last': int(last if first is not None else 0), 'count': int(total)}
