"""Node ``recorder``: every topic of the graph into a rosbag2 bag (MCAP storage, version 9).

Two parts:

- :class:`BagSink`, pure Python (no rclpy): writes serialized CDR messages with their
  message definitions into ``<bag>/<bag name>_0.mcap`` plus ``<bag>/metadata.yaml``, the
  layout ``ros2 bag record -s mcap`` produces, so ``ros2 bag info`` / ``ros2 bag play`` and
  rosbags' ``AnyReader`` open it.
- :class:`RecorderNode`: subscribes (``raw=True``) to every topic of the topic table (or the
  ``topics`` parameter), with the table's QoS (transient local for the latched ones, so a
  late recorder still gets the path and the run configuration), and hands each message to
  the sink with log time = receive time [ns since the epoch].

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
the few microseconds of a flush write itself, :func:`repair_bag` rebuilds the file from
every complete record.

The run configuration: at start the recorder validates the full parameter table (declared
read-only), publishes it latched on ``run_config`` (``std_msgs/String``, YAML, see
:func:`make_run_config`) and writes that message first into the bag; the same YAML is in
``metadata.yaml`` ``custom_data['run_config']``.
"""
from __future__ import annotations

import os
import re
import socket
import struct
import sys
import threading
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import yaml

from continuum_control import topics as topic_table
from continuum_control.core import params
from continuum_control.core.params import Config

try:  # the node needs ROS; the bag writer and the helpers below do not
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from std_msgs.msg import String

    from continuum_control.nodes.common import (
        NodeConfigError, UnknownTopicError, declare_table_params, deferred_signals,
        message_class, qos_for, run_node, table_topic,
    )
    HAVE_RCLPY = True
except ImportError:  # pragma: no cover - exercised only where rclpy is missing
    Node = object  # type: ignore[assignment,misc]
    HAVE_RCLPY = False

_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)  # libyaml: ~10x faster


def _dump(data: Any) -> str:
    return yaml.dump(data, Dumper=_DUMPER, default_flow_style=False, sort_keys=False)


ROSBAG2_VERSION = 9
ROS_DISTRO = os.environ.get('ROS_DISTRO') or 'jazzy'
RUN_CONFIG_TOPIC = 'run_config'
INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE, as rosbag2 Jazzy writes it

__all__ = [
    'BagError', 'BagSink', 'RecorderNode', 'main', 'make_run_config', 'parse_run_config',
    'qos_dict', 'read_bag_stats', 'repair_bag',
]


class BagError(RuntimeError):
    """The bag cannot be created, written or read back as asked."""


# --------------------------------------------------------------------------------------
# QoS in rosbag2's metadata form (version 9)
# --------------------------------------------------------------------------------------

def _duration(ns: int) -> dict[str, int]:
    ns = int(ns)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_dict(*, reliability: str = 'reliable', durability: str = 'volatile',
             history: str = 'keep_last', depth: int = 100, liveliness: str = 'automatic',
             deadline_ns: int = INFINITE_NS, lifespan_ns: int = INFINITE_NS,
             liveliness_lease_ns: int = INFINITE_NS,
             avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One offered QoS profile as rosbag2 (metadata version 9) writes it.

    Policies are lower-case names (``reliable``, ``best_effort``, ``transient_local``,
    ``volatile``, ``keep_last``, ``unknown`` ...); durations in ns (default: infinite).
    """
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': _duration(deadline_ns),
        'lifespan': _duration(lifespan_ns),
        'liveliness': liveliness,
        'liveliness_lease_duration': _duration(liveliness_lease_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def qos_dict_from_profile(profile: Any) -> dict[str, Any]:
    """:func:`qos_dict` of an rclpy ``QoSProfile`` (e.g. a discovered publisher's)."""
    def name(policy: Any) -> str:
        return getattr(policy, 'name', str(policy)).lower()

    def ns(d: Any) -> int:
        v = int(getattr(d, 'nanoseconds', 0))
        return INFINITE_NS if v <= 0 else v

    return qos_dict(reliability=name(profile.reliability), durability=name(profile.durability),
                    history=name(profile.history), depth=int(profile.depth),
                    liveliness=name(profile.liveliness), deadline_ns=ns(profile.deadline),
                    lifespan_ns=ns(profile.lifespan),
                    liveliness_lease_ns=ns(profile.liveliness_lease_duration),
                    avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def table_qos_dict(kind: str) -> dict[str, Any]:
    """:func:`qos_dict` of a topic-table QoS kind (what our publishers offer)."""
    if kind == topic_table.LATCHED:
        return qos_dict(durability='transient_local', depth=1)
    if kind == topic_table.CLOCK:
        return qos_dict(depth=10)
    if kind == topic_table.STATE:
        return qos_dict(depth=100)
    raise ValueError(f'unknown QoS kind {kind!r}')


# --------------------------------------------------------------------------------------
# message definitions
# --------------------------------------------------------------------------------------

_TYPESTORE = None
_TYPESTORE_LOCK = threading.Lock()


def typestore():
    """The rosbags typestore of ROS 2 Jazzy (shared; types found in ``share/*/msg`` are
    added to it on demand)."""
    global _TYPESTORE
    with _TYPESTORE_LOCK:
        if _TYPESTORE is None:
            from rosbags.typesys import Stores, get_typestore
            _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
        return _TYPESTORE


def _msg_file(msgtype: str) -> Path | None:
    pkg, _, name = msgtype.partition('/msg/')
    if not name:
        return None
    roots = [Path(sys.prefix) / 'share']
    roots += [Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
              if p]
    for root in roots:
        f = root / pkg / 'msg' / f'{name}.msg'
        if f.is_file():
            return f
    return None


def _ensure_type(msgtype: str, depth: int = 0) -> None:
    """Register ``msgtype`` (and what it uses) from its ``.msg`` file if the store lacks it."""
    ts = typestore()
    if msgtype in ts.types:
        return
    if depth > 32:
        raise BagError(f'{msgtype}: message definitions nest too deeply')
    f = _msg_file(msgtype)
    if f is None:
        raise BagError(f'no message definition for {msgtype}: not in the rosbags Jazzy '
                       'typestore and no share/<pkg>/msg/<Type>.msg installed')
    from rosbags.typesys import get_types_from_msg
    types = get_types_from_msg(f.read_text(encoding='utf-8'), msgtype)
    ts.register(types)
    for _, fields in types.values():
        for _, (_kind, spec) in fields:
            for sub in re.findall(r"'([A-Za-z0-9_]+/msg/[A-Za-z0-9_]+)'", repr(spec)):
                _ensure_type(sub, depth + 1)


def message_definition(msgtype: str) -> tuple[str, str]:
    """``(ros2msg text with dependencies, RIHS01 hash)`` of a ROS 2 type ``pkg/msg/Type``."""
    _ensure_type(msgtype)
    ts = typestore()
    try:
        msgdef, _ = ts.generate_msgdef(msgtype, ros_version=2)
        return msgdef, ts.hash_rihs01(msgtype)
    except Exception as e:  # rosbags raises several kinds for an incomplete definition
        raise BagError(f'cannot generate the definition of {msgtype}: {e}') from e


# --------------------------------------------------------------------------------------
# the bag writer
# --------------------------------------------------------------------------------------

class _CommitStream:
    """The output stream the mcap ``Writer`` sees: it keeps what the writer produces in
    memory until :meth:`commit` writes it (plus a provisional end of file) at the right file
    offset in one ``pwrite``. ``tell()`` is the logical file offset."""

    def __init__(self, fd: int):
        self.fd = fd
        self.pending = bytearray()
        self.pos = 0          # bytes produced so far (file offset after pending)
        self.committed = 0    # file offset where pending starts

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
        view = memoryview(buf)
        off = self.committed
        while view:
            n = os.pwrite(self.fd, view, off)
            view = view[n:]
            off += n
        os.ftruncate(self.fd, self.committed + len(buf))
        self.committed += len(self.pending)
        self.pending.clear()
        if sync:
            os.fsync(self.fd)


def _provisional_end() -> bytes:
    """DataEnd + Footer (no summary) + magic: what makes the data so far a valid MCAP."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import DataEnd, Footer
    from mcap.writer import MCAP0_MAGIC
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
    """Writes a rosbag2 bag (MCAP storage, metadata version 9) that survives a kill.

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
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = 'zstd',
                 flush_period: float = 0.5, fsync: bool = True, chunk_size: int = 1 << 20,
                 custom_data: Mapping[str, str] | None = None, ros_distro: str = ROS_DISTRO,
                 clock: Callable[[], float] = time.monotonic):
        from mcap.writer import CompressionType, Writer

        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE, '': CompressionType.NONE}.get(compression)
        if comp is None:
            raise BagError(f'compression = {compression!r}: must be zstd, lz4 or none')
        if not 0.0 < float(flush_period) <= 1.0:
            raise BagError(f'flush_period = {flush_period!r} s: must be in (0, 1]')
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f'{self.path} exists already and is not an empty directory: '
                           'not overwriting a bag (choose another run name)')
        self.path.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.path / f'{self.path.name}_0.mcap'
        self.metadata_path = self.path / 'metadata.yaml'
        self.flush_period = float(flush_period)
        self.fsync = bool(fsync)
        self.ros_distro = ros_distro
        self.custom_data: dict[str, str] = dict(custom_data or {})
        self.clock = clock
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._times = _Times()
        self._times_on_disk = _Times()
        self._closed = False
        self._metadata_written: dict[str, Any] | None = None
        self.flushes = 0

        self._fd = os.open(self.mcap_path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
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
        """Declare topic ``name`` of type ``msgtype`` (``pkg/msg/Type``) with the offered QoS
        profiles ``qos`` (:func:`qos_dict` form). Returns the MCAP channel id. Declaring the
        same topic and type again returns the same id; another type is refused."""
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
        """Append one serialized message. ``log_time`` [ns since the epoch] defaults to now;
        ``publish_time`` [ns] to ``log_time``."""
        with self._lock:
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise BagError(f'topic {topic} was not added to the bag (add_topic first)')
            lt = time.time_ns() if log_time is None else int(log_time)
            lt = max(lt, self._times.last)
            pt = lt if publish_time is None else int(publish_time)
            self._writer.add_message(t.channel_id, log_time=lt, data=bytes(data),
                                     publish_time=pt, sequence=int(sequence) & 0xFFFFFFFF)
            t.count += 1
            if self._times.first is None:
                self._times.first = lt
            self._times.last = lt
            self.flush_if_due()

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of ``metadata.yaml`` (strings only, as in rosbag2)."""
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
        try:
            self._stream.commit(b'' if final else self._tail, self.fsync)
        except OSError as e:
            raise BagError(f'writing {self.mcap_path} failed: {e}') from e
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
        return {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': int(duration)},
            'starting_time': {'nanoseconds_since_epoch': int(start)},
            'message_count': int(total),
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.msgtype,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': t.qos,
                                    'type_description_hash': t.rihs01},
                 'message_count': counts[t.name]}
                for t in self._topics.values()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [rel],
            'files': [{'path': rel, 'starting_time': {'nanoseconds_since_epoch': int(start)},
                       'duration': {'nanoseconds': int(duration)}, 'message_count': int(total)}],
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
            raise BagError(f'writing {self.metadata_path} failed: {e}') from e


# --------------------------------------------------------------------------------------
# reading back
# --------------------------------------------------------------------------------------

def read_bag_stats(path: str | os.PathLike) -> dict[str, int]:
    """Messages per topic from a bag's ``metadata.yaml`` (what the bringup prints)."""
    meta = Path(path) / 'metadata.yaml'
    try:
        info = yaml.safe_load(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        return {t['topic_metadata']['name']: int(t['message_count'])
                for t in info['topics_with_message_count']}
    except (OSError, KeyError, TypeError, yaml.YAMLError) as e:
        raise BagError(f'{meta}: not a readable rosbag2 metadata file ({e})') from e


def repair_bag(path: str | os.PathLike) -> int:
    """Make a bag whose MCAP file was cut short readable again; returns the messages kept.

    A bag written by :class:`BagSink` is valid after every flush, so this is only needed
    when a kill hit a flush write (or for a file truncated elsewhere). Every complete record
    is kept; the MCAP file is rewritten with a summary and ``metadata.yaml`` regenerated.
    A bag that is already readable is left alone.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        raise BagError(f'{path}: expected one .mcap file, found {len(files)}')
    src = files[0]
    try:
        from rosbags.highlevel import AnyReader
        with AnyReader([path]) as reader:
            return sum(1 for _ in reader.messages())
    except Exception:
        pass

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    with open(src, 'rb') as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append(rec)
        except (McapError, EOFError, ValueError, struct.error, zlib.error, RuntimeError):
            pass  # the cut (or garbage after it): keep every complete record before it

    def qos_of(ch: Channel) -> list[dict[str, Any]]:
        text = ch.metadata.get('offered_qos_profiles', '')
        return list(yaml.safe_load(text) or []) if text else []

    broken = src.with_suffix('.mcap.broken')
    os.replace(src, broken)
    tmpdir = path.parent / f'.{path.name}.repair'
    if tmpdir.exists():
        for p in tmpdir.iterdir():
            p.unlink()
        tmpdir.rmdir()
    meta_old = {}
    try:
        meta_old = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except Exception:
        pass
    sink = BagSink(tmpdir, flush_period=1.0,
                   custom_data=(meta_old.get('custom_data') or None))
    try:
        for ch in channels.values():
            sc = schemas.get(ch.schema_id)
            if sc is None:
                continue
            sink.add_topic(ch.topic, sc.name, qos_of(ch), msgdef=sc.data.decode('utf-8'),
                           rihs01=ch.metadata.get('topic_type_hash', ''))
        kept = 0
        for m in sorted(messages, key=lambda m: m.log_time):
            ch = channels.get(m.channel_id)
            if ch is None or not sink.has_topic(ch.topic):
                continue
            sink.write(ch.topic, m.data, m.log_time, m.publish_time, m.sequence)
            kept += 1
    finally:
        sink.close()
    os.replace(sink.mcap_path, src)
    # the metadata names the file; rewrite it for the original name
    meta = yaml.safe_load(sink.metadata_path.read_text())
    info = meta['rosbag2_bagfile_information']
    info['relative_file_paths'] = [src.name]
    for f_ in info['files']:
        f_['path'] = src.name
    (path / 'metadata.yaml').write_text(yaml.safe_dump(meta, sort_keys=False))
    sink.metadata_path.unlink()
    tmpdir.rmdir()
    broken.unlink()
    return kept


# --------------------------------------------------------------------------------------
# run configuration
# --------------------------------------------------------------------------------------

def package_version() -> str:
    try:
        from importlib.metadata import version
        return version('continuum_control')
    except Exception:
        return 'unknown'


def make_run_config(cfg: Mapping[str, Any], run_name: str, start_ns: int | None = None,
                    extra: Mapping[str, Any] | None = None) -> str:
    """The ``run_config`` YAML: ``run:`` metadata (name, start wall time, package version,
    ROS distro, host, domain) and ``config:`` the full validated configuration."""
    start_ns = time.time_ns() if start_ns is None else int(start_ns)
    run = {
        'name': run_name,
        'start_time': time.strftime('%Y-%m-%dT%H:%M:%S', time.gmtime(start_ns / 1e9))
        + f'.{(start_ns // 1_000_000) % 1000:03d}Z',
        'start_time_ns': start_ns,
        'package_version': package_version(),
        'ros_distro': ROS_DISTRO,
        'host': socket.gethostname(),
        'ros_domain_id': int(os.environ.get('ROS_DOMAIN_ID', '0') or 0),
    }
    run.update(extra or {})
    config = {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()}
    return ('# continuum_control run configuration (recorder)\n'
            + yaml.safe_dump({'run': run, 'config': config}, sort_keys=False,
                             default_flow_style=False))


def parse_run_config(text: str) -> tuple[dict[str, Any], Config]:
    """``(run metadata, validated Config)`` from a ``run_config`` YAML."""
    try:
        data = yaml.safe_load(text)
        run, config = data['run'], data['config']
    except (yaml.YAMLError, KeyError, TypeError) as e:
        raise BagError(f'not a run_config YAML: {e}') from e
    return dict(run), params.validate(config)


# --------------------------------------------------------------------------------------
# the node
# --------------------------------------------------------------------------------------

def _default_run_name() -> str:
    return time.strftime('run_%Y%m%d_%H%M%S')


class RecorderNode(Node):
    """Node ``recorder``: records the graph into ``<output_dir>/<run_name>/`` (see module doc).

    Parameters (read-only): ``output_dir`` (default ``bags``), ``run_name`` (default
    ``run_<local date>_<time>``), ``topics`` (default: every topic of the table),
    ``flush_period`` [s] (0.5), ``fsync`` (true), ``compression`` (zstd), ``queue_depth``
    (1000 messages per subscription), plus the whole parameter table, validated and recorded
    as the run configuration.
    """

    def __init__(self, **kwargs: Any):
        if not HAVE_RCLPY:
            raise BagError('the recorder node needs rclpy')
        super().__init__('recorder', **kwargs)
        log = self.get_logger()
        self.cfg = declare_table_params(self, None, read_only=True)

        def ro(description: str, **kw: Any) -> ParameterDescriptor:
            return ParameterDescriptor(description=description, read_only=True, **kw)

        self.declare_parameter('output_dir', 'bags', ro('directory of the bags (one '
                               'sub-directory per run)'))
        self.declare_parameter('run_name', '', ro('bag directory name under output_dir '
                               '(empty: run_<date>_<time>)'))
        default_topics = [t.name for t in topic_table.TOPICS if t.name != RUN_CONFIG_TOPIC]
        self.declare_parameter('topics', default_topics, ro(
            'topics to record (relative names follow the namespace); names not in the topic '
            'table are recorded once a publisher shows their type'))
        self.declare_parameter('flush_period', 0.5, ro(
            'largest time between commits to disk [s]; a kill loses at most this much',
            floating_point_range=[FloatingPointRange(from_value=0.02, to_value=1.0, step=0.0)]))
        self.declare_parameter('fsync', True, ro('fsync the bag at each commit (power-loss '
                               'safety; a process kill needs only the commit)'))
        self.declare_parameter('compression', 'zstd', ro('MCAP chunk compression',
                               additional_constraints='one of: zstd, lz4, none'))
        self.declare_parameter('queue_depth', 1000, ro(
            'history depth of every recording subscription [messages]: the table depth '
            '(1 for the latched topics) would drop messages whenever the recorder falls '
            'behind a burst; depth does not affect QoS matching',
            integer_range=[IntegerRange(from_value=1, to_value=1_000_000, step=0)]))
        self.queue_depth = int(self.get_parameter('queue_depth').value)

        out_dir = Path(self.get_parameter('output_dir').value or 'bags').expanduser()
        run_name = str(self.get_parameter('run_name').value or '')
        explicit = bool(run_name)
        if not explicit:
            run_name = _default_run_name()
        if run_name in ('.', '..') or '/' in run_name or os.sep in run_name:
            raise self._config_error(f'run_name = {run_name!r}: must be a plain directory name')
        bag = out_dir / run_name
        if bag.exists() and not explicit:
            i = 1
            while (out_dir / f'{run_name}_{i}').exists():
                i += 1
            run_name = f'{run_name}_{i}'
            bag = out_dir / run_name
        self.run_name = run_name
        try:
            self.sink = BagSink(bag, compression=str(self.get_parameter('compression').value),
                                flush_period=float(self.get_parameter('flush_period').value),
                                fsync=bool(self.get_parameter('fsync').value))
        except BagError as e:
            raise self._config_error(str(e)) from None
        self.bag_path = bag
        self._error_times: dict[str, float] = {}
        self.dropped = 0
        try:
            self._start(log)
        except BaseException:
            # e.g. Ctrl-C / SIGTERM during start-up (the context is gone): keep a closed bag
            self.close_bag()
            raise

    def _start(self, log: Any) -> None:
        run_name, bag = self.run_name, self.bag_path

        # the run configuration: first message of the bag, latched on the graph
        start_ns = time.time_ns()
        self.run_config_yaml = make_run_config(self.cfg, run_name, start_ns)
        self._pub_config = self.create_publisher(String, RUN_CONFIG_TOPIC,
                                                 qos_for(topic_table.LATCHED))
        own = self._pub_config.topic_name
        msg = String(data=self.run_config_yaml)
        self.sink.set_custom_data('run_config', self.run_config_yaml)
        self.sink.set_custom_data('run_name', run_name)
        self.sink.add_topic(own, 'std_msgs/msg/String', [table_qos_dict(topic_table.LATCHED)])
        self.sink.write(own, serialize_message(msg), start_ns, start_ns)
        self.sink.flush()
        self._pub_config.publish(msg)

        # subscriptions
        self._subs: dict[str, Any] = {}
        self._pending: dict[str, str] = {}  # resolved name -> as given (type not known yet)
        for name in self.get_parameter('topics').value or []:
            resolved = self.resolve_topic_name(name)
            if resolved == own or resolved in self._subs or resolved in self._pending:
                continue
            try:
                t = table_topic(name)
                if self.resolve_topic_name(t.name) != resolved:
                    raise UnknownTopicError(name)
            except UnknownTopicError:
                self._pending[resolved] = name
                continue
            self._subscribe(resolved, t.type, qos_for(t.qos))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._flush_timer = self.create_timer(min(self.sink.flush_period, 0.25), self._on_flush,
                                              clock=steady)
        self._discover_timer = None
        if self._pending:
            self._discover_timer = self.create_timer(0.5, self._discover, clock=steady)
            self._discover()
        log.info(f'recording {len(self._subs)} topics to {bag}'
                 + (f' (waiting for {", ".join(self._pending)})' if self._pending else ''))

    # -- helpers ---------------------------------------------------------------------------

    def _config_error(self, text: str) -> 'NodeConfigError':
        text = f'node {self.get_name()!r}: {text}'
        self.get_logger().error(text)
        return NodeConfigError(text, logged=True)

    def _warn(self, key: str, text: str, period: float = 5.0) -> None:
        now = time.monotonic()
        if now - self._error_times.get(key, -1e9) >= period:
            self._error_times[key] = now
            self.get_logger().error(text)

    def _subscribe(self, resolved: str, msgtype: str, qos: 'QoSProfile') -> None:
        cls = message_class(msgtype)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST,
                         depth=max(int(qos.depth), self.queue_depth),
                         reliability=qos.reliability, durability=qos.durability)
        self._subs[resolved] = self.create_subscription(
            cls, resolved, lambda data, info, n=resolved, ty=msgtype: self._on_message(
                n, ty, data, info), qos, raw=True)

    def _offered_qos(self, resolved: str, fallback: str | None) -> list[dict[str, Any]]:
        try:
            infos = self.get_publishers_info_by_topic(resolved)
        except Exception:
            infos = []
        out = [qos_dict_from_profile(i.qos_profile) for i in infos]
        if not out and fallback is not None:
            out = [table_qos_dict(fallback)]
        return out

    # -- callbacks -------------------------------------------------------------------------

    def _on_message(self, topic: str, msgtype: str, data: bytes, info: Any) -> None:
        now = time.time_ns()
        try:
            if not self.sink.has_topic(topic):
                try:
                    kind = table_topic(topic).qos
                except UnknownTopicError:
                    kind = None
                self.sink.add_topic(topic, msgtype, self._offered_qos(topic, kind))
            pub_t = now
            seq = 0
            if isinstance(info, dict):
                pub_t = int(info.get('source_timestamp') or now)
                seq = int(info.get('publication_sequence_number') or 0)
            self.sink.write(topic, data, now, pub_t, seq)
        except BagError as e:
            self.dropped += 1
            self._warn(topic, f'not recorded on {topic}: {e} ({self.dropped} dropped)')

    def _on_flush(self) -> None:
        try:
            self.sink.flush_if_due()
        except BagError as e:
            self._warn('flush', str(e))

    def _discover(self) -> None:
        if not self._pending:
            if self._discover_timer is not None:
                self._discover_timer.cancel()
            return
        graph = dict(self.get_topic_names_and_types())
        for resolved in list(self._pending):
            types = graph.get(resolved)
            if not types:
                continue
            msgtype = types[0]
            if len(types) > 1:
                self.get_logger().warning(f'{resolved} has several types {types}; '
                                          f'recording {msgtype}')
            infos = self.get_publishers_info_by_topic(resolved)
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for i in infos) and bool(infos)
            latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                          for i in infos) and bool(infos)
            qos = QoSProfile(depth=100,
                             reliability=(ReliabilityPolicy.RELIABLE if reliable
                                          else ReliabilityPolicy.BEST_EFFORT),
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                         else DurabilityPolicy.VOLATILE))
            try:
                message_class(msgtype)
                message_definition(msgtype)
            except (ValueError, BagError) as e:
                self._warn(resolved, f'cannot record {resolved}: {e}', period=60.0)
                continue
            del self._pending[resolved]
            self._subscribe(resolved, msgtype, qos)
            self.get_logger().info(f'recording {resolved} [{msgtype}]')

    # -- results and shutdown ---------------------------------------------------------------

    @property
    def stats(self) -> dict[str, int]:
        """Messages recorded per topic so far."""
        return self.sink.stats

    def summary(self) -> str:
        """One line per topic: ``name: count``, and the bag path."""
        lines = [f'bag {self.bag_path}: {self.sink.message_count} messages']
        lines += [f'  {name}: {n}' for name, n in sorted(self.stats.items())]
        return '\n'.join(lines)

    def close_bag(self) -> None:
        """Finalise the bag (idempotent); called by :meth:`destroy_node`."""
        sink = getattr(self, 'sink', None)
        if sink is not None and not sink.closed:
            try:
                with deferred_signals():
                    sink.close()
            except BagError as e:
                self.get_logger().error(f'closing the bag failed: {e}')
                return
            if self.context.ok():
                self.get_logger().info(self.summary())
            else:  # after Ctrl-C the ROS logger can no longer reach /rosout
                print(f'[recorder] {self.summary()}', file=sys.stderr, flush=True)

    def destroy_node(self) -> None:
        self.close_bag()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Executable ``recorder``."""
    # Build the typestore (and the definitions of the table's types) before ROS starts:
    # rosbags generates classes with exec(), and a Ctrl-C landing inside an exec() of a
    # string makes CPython 3.11 exit with SIGINT (-2) even when the KeyboardInterrupt is
    # caught (the bag is fine either way; the exit code is what this avoids).
    for t in topic_table.TOPICS:
        try:
            message_definition(t.type)
        except BagError:
            pass
    run_node(RecorderNode, args)


if __name__ == '__main__':
    main()
