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

"""Reading a bag's counts back, and repairing a bag whose MCAP file was cut short."""
from __future__ import annotations

import os
from pathlib import Path
import struct
from typing import Any
import zlib

import yaml

from .errors import BagError
from .writer import BagSink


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
    """
    Make a bag whose MCAP file was cut short readable again; returns the messages kept.

    A bag written by :class:`BagSink` is valid after every flush, so this is only needed
    when a kill hit a flush write (or for a file truncated elsewhere). Every complete record
    is kept; the MCAP file is rewritten with a summary and ``metadata.yaml`` regenerated.
    A bag that is already readable is left alone.
    """
    from mcap.exceptions import McapError  # start-up cost: mcap only when a bag is read or written

    # start-up cost: mcap only when a bag is read or written
    from mcap.records import Channel, Message, Schema

    # start-up cost: mcap only when a bag is read or written
    from mcap.stream_reader import StreamReader

    path = Path(path)
    files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        raise BagError(f'{path}: expected one .mcap file, found {len(files)}')
    src = files[0]
    try:
        from rosbags.highlevel import AnyReader  # start-up cost: rosbags only when a bag is read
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
        doc = yaml.safe_load((path / 'metadata.yaml').read_text())
        meta_old = doc['rosbag2_bagfile_information']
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
