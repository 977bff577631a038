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
Read a recorded run (rosbag2 MCAP) into numpy arrays, with no ROS install.

``load(path)`` takes a rosbag2 directory (``metadata.yaml`` + ``*.mcap``), a directory
holding ``*.mcap`` files without ``metadata.yaml`` (a recorder that crashed) or a bare
``.mcap`` file, and returns a :class:`.series.Bag`: one :class:`.series.TopicSeries` per
recorded topic, each a set of numpy columns, one row per message in recording order.
Other files in the directory (the run's ``params.yaml``, ``logs/``) are ignored.

The pieces: :mod:`.locate` (which files), :mod:`.mcapread` (the MCAP records, the readers
``'fast'``, ``'rosbags'``, ``'mcap'``), :mod:`.collect` (batches per topic),
:mod:`.decode` and :mod:`.layout` (CDR to columns), :mod:`.series` (the results).
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Mapping, Sequence
import warnings

import yaml

from .clockgate import FOREIGN_CLOCK_KEY
from .collect import BATCH, Collector
from .errors import BagError, BagWarning
from .locate import locate, Source
from .mcapread import iter_raw, READ
from .msgtypes import typestore
from .names import namespace, resolve, wanted
from .series import Bag, BagInfo
from .. import topics as topic_table

READERS = ('auto', 'fast', 'rosbags', 'mcap')
__all__ = ['READERS', 'inspect', 'iter_raw', 'load']


def _read(path: str | Path, topics: Iterable[str] | None, decode: bool, batch: int,
          reader: str, fields: Mapping[str, Sequence[str]] | None = None
          ) -> tuple[Source, Collector, str, bool, list[str]]:
    if reader not in READERS:
        raise ValueError(f'reader = {reader!r}: choose one of {", ".join(READERS)}')
    src = locate(path)
    col = Collector(typestore(), wanted(topics), decode=decode, batch=batch, fields=fields)
    notes = list(src.notes)
    order = ['fast', 'rosbags', 'mcap'] if reader == 'auto' else [reader]
    failures: list[str] = []
    for name in order:
        try:
            truncated, more = READ[name](src, col)
        except BagError as e:
            if str(src.path) in str(e):
                raise
            raise BagError(f'{src.path}: {e}') from None
        except Exception as exc:  # noqa: BLE001 - try the next reader
            first = str(exc).splitlines()[0] if str(exc) else ''
            failures.append(f'reader {name!r} failed ({type(exc).__name__}: {first})')
            col.reset()
            continue
        notes.extend(f + '; read with the next one' for f in failures)
        notes.extend(more)
        return src, col, name, truncated, notes
    raise BagError(f'{src.path}: unreadable: ' + '; '.join(failures))


def count_deficit(metadata: dict | None, counts: Mapping[str, int]) -> str | None:
    """
    Return a note when ``metadata.yaml`` counts more messages of some topic than were read.

    None when it counts none more.
    """
    try:
        listed = {t['topic_metadata']['name']: int(t['message_count'])
                  for t in (metadata or {}).get('topics_with_message_count') or []}
    except (KeyError, TypeError, ValueError):
        return None
    short = {name: n - counts.get(name, 0) for name, n in listed.items()
             if n > counts.get(name, 0)}
    if not short:
        return None
    top = sorted(short.items(), key=lambda kv: -kv[1])
    return (f'metadata.yaml counts {sum(short.values())} message(s) more than were read '
            '(' + ', '.join(f'{t} {n}' for t, n in top[:5]) +
            (', ...' if len(top) > 5 else '') + '): partial')


#: ``custom_data`` keys of the recorder's per-topic counts (``nodes/recorder_node.py``)
LOST_KEY = 'recorder_lost'
DROPPED_KEY = 'recorder_dropped'
#: what each count means
RECORDER_COUNTS = {
    LOST_KEY: 'messages DDS reported lost before the recorder took them',
    DROPPED_KEY: 'messages received but refused by the bag (e.g. a second type)',
}


def recorder_notes(metadata: dict | None) -> list[str]:
    """
    Return the recorder's own counts in ``metadata.yaml`` ``custom_data``, one note each.

    They are the lost and refused messages per topic, and the ``/clock`` ticks of another process
    it did not record (:mod:`.clockgate`, with the publishers it saw). Unparsable entries are
    skipped.
    """
    custom = (metadata or {}).get('custom_data') or {}
    if not isinstance(custom, Mapping):
        return []
    notes = []
    for key, what in RECORDER_COUNTS.items():
        try:
            counts = yaml.safe_load(custom.get(key) or '') or {}
            counts = {str(k): int(v) for k, v in counts.items() if int(v) > 0}
        except (yaml.YAMLError, AttributeError, TypeError, ValueError):
            continue
        if counts:
            notes.append(f'the recorder counted {sum(counts.values())} {what}: '
                         + ', '.join(f'{t} {n}' for t, n in sorted(counts.items())))
    try:
        clock = yaml.safe_load(custom.get(FOREIGN_CLOCK_KEY) or '') or {}
        n = int(clock.get('count') or 0)
        pubs = [str(p) for p in clock.get('publishers') or []][:10]
    except (yaml.YAMLError, AttributeError, TypeError, ValueError):
        n, pubs = 0, []
    if n > 0 or pubs:
        notes.append(f'/clock: {n} tick(s) of another process were not recorded (not this '
                     "run's time); publishers on /clock other than the run's plant: "
                     + (', '.join(pubs) or 'none seen'))
    return notes


def file_gaps(spans) -> list[str]:
    """
    Return one note per pair of consecutive files of a bag.

    Each note gives the recording time between them (a recorder restarted into a next file).
    """
    out = []
    for a, b in zip(spans, spans[1:]):
        if a[2] is None or b[1] is None:
            continue
        gap = (int(b[1]) - int(a[2])) / 1e9
        out.append(f'{a[0]} ({a[3]} messages) continues in {b[0]} ({b[3]} messages) after '
                   f'a gap of {gap:.3f} s of recording time')
    return out


def load(path: str | Path, topics: Iterable[str] | None = None, *, batch: int = BATCH,
         reader: str = 'auto', fields: Mapping[str, Sequence[str]] | None = None,
         warn: bool = True) -> Bag:
    """
    Load a bag into numpy columns (see the module docstring).

    ``path``: a rosbag2 directory, a directory of .mcap files, or one .mcap file. ``topics``:
    topic-table names (``'tip'``) or absolute names to decode (default: all); the others are still
    counted. ``reader``: ``'auto'``, ``'fast'``, ``'rosbags'`` or ``'mcap'``. ``fields``: topic ->
    glob patterns of the numeric field paths to keep (e.g.
    ``{'backbone_shape': ['header.*', 'poses[].pose.position.*']}``); default: all. ``warn``: also
    issue each note as a :class:`BagWarning`. Raises :class:`BagError` (one line) for a path that
    is not a readable bag.
    """
    src, col, used, truncated, notes = _read(path, topics, True, batch, reader, fields)
    series, more = col.finish()
    notes.extend(more)
    if not col.counts or not any(col.counts.values()):
        notes.append('the bag holds no messages')
    notes.extend(file_gaps(col.spans))
    deficit = count_deficit(src.metadata, col.counts)
    if deficit:
        notes.append(deficit)
    notes.extend(recorder_notes(src.metadata))
    bag = Bag(path=src.path, files=src.files, reader=used, topics=series,
              types=dict(col.types), counts=dict(col.counts), metadata=src.metadata,
              truncated=truncated, warnings=notes,
              partial=truncated or col.partial or src.partial or deficit is not None,
              spans=[tuple(s) for s in col.spans])
    if warn:
        for msg in notes:
            warnings.warn(f'{src.path.name}: {msg}', BagWarning, stacklevel=2)
    return bag


def inspect(path: str | Path, *, warn: bool = False) -> BagInfo:
    """
    Return the topics, types and message counts of a bag, and the table topics it lacks.

    The messages are scanned, not decoded. Raises :class:`BagError` for a non-bag.
    """
    src, col, used, truncated, notes = _read(path, None, False, BATCH, 'auto')
    notes.extend(file_gaps(col.spans))
    types, counts = dict(col.types), dict(col.counts)
    ns = namespace(types)
    missing = [t.name for t in topic_table.TOPICS
               if (rec := resolve(t.name, types, ns)) is None or counts.get(rec, 0) == 0]
    if warn:
        for msg in notes:
            warnings.warn(f'{src.path.name}: {msg}', BagWarning, stacklevel=2)
    return BagInfo(src.path, src.files, used, types, counts, col.first, col.last,
                   src.metadata, truncated, notes, missing, ns,
                   truncated or col.partial or src.partial)
