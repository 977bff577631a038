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
The reader's checks, piece by piece.

File types refused before opening, the summary's CRC, numbers for people, rows that cannot be
scored.
"""
from __future__ import annotations

import os
from pathlib import Path
import struct

from continuum_control.analysis import bagio, rowcheck
from continuum_control.bag import locate
from continuum_control.bag.errors import BagFileError
from continuum_control.bag.mcapscan import FileScan
from continuum_control.core.scoring import _fmt
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_MCAP = next((ROOT / 'bags' / 'sample').glob('*.mcap'))


def _summary_chunks(path: Path) -> int:
    """Return the chunks the file's summary lists, as the mcap library reads it."""
    from mcap.reader import make_reader

    with open(path, 'rb') as f:
        return len(make_reader(f).get_summary().chunk_indexes)


#: the sample's chunks (bags/sample is regenerated when the method changes)
SAMPLE_CHUNKS = _summary_chunks(SAMPLE_MCAP)


def test_file_problem_names_what_a_path_is(tmp_path):
    fifo = tmp_path / 'f.mcap'
    os.mkfifo(fifo)
    (tmp_path / 'd.mcap').mkdir()
    (tmp_path / 'e.mcap').write_bytes(b'')
    assert 'FIFO' in locate.file_problem(fifo)
    assert 'directory' in locate.file_problem(tmp_path / 'd.mcap')
    assert 'empty' in locate.file_problem(tmp_path / 'e.mcap')
    assert 'character device' in locate.file_problem(Path('/dev/null'))
    assert locate.file_problem(SAMPLE_MCAP) is None
    for p in (fifo, tmp_path / 'd.mcap', tmp_path / 'e.mcap'):
        with pytest.raises(BagFileError) as e:
            bagio.load(p, warn=False)
        assert e.value.exit_status == 2 and '\n' not in str(e.value)


def test_split_files_are_ordered_by_index(tmp_path):
    names = ['run_10.mcap', 'run_2.mcap', 'run_0.mcap', 'run_1.mcap']
    assert [f.name for f in sorted(map(Path, names), key=locate._split_order)] == [
        'run_0.mcap', 'run_1.mcap', 'run_2.mcap', 'run_10.mcap']


def test_a_damaged_summary_is_read_around(tmp_path):
    data = bytearray(SAMPLE_MCAP.read_bytes())
    sstart = struct.unpack_from('<Q', data, len(data) - 37 + 9)[0]
    data[sstart + 20] ^= 0x01
    f = tmp_path / 's.mcap'
    f.write_bytes(bytes(data))
    scan = FileScan(f)
    chunks = [ev for ev in scan.events() if ev[0] == 'chunk']
    assert len(chunks) == SAMPLE_CHUNKS and scan.partial
    assert 'summary (CRC mismatch)' in scan.notes[0] and '0 message(s) lost' in scan.notes[0]
    whole = bagio.load(SAMPLE_MCAP, warn=False)
    bag = bagio.load(f, warn=False)
    assert bag.counts == whole.counts and bag.partial


def test_the_sample_reads_clean():
    scan = FileScan(SAMPLE_MCAP)
    assert sum(1 for ev in scan.events() if ev[0] == 'chunk') == SAMPLE_CHUNKS
    assert scan.summary and not scan.partial and not scan.notes and scan.lost == 0


def test_numbers_for_people():
    assert _fmt(float('nan')) == '-'
    assert _fmt(float('inf')) == 'inf' and _fmt(-float('inf')) == '-inf'
    assert _fmt(1e300) == '1e+300' and _fmt(0.5084) == '0.508'
    assert rowcheck.fmt_value(float('nan')) == 'nan' and rowcheck.fmt_value(2e-9) == '2e-09'


def test_unscorable_rows_are_counted_not_dropped():
    a = np.array([[0.01, 0.02], [1e300, 0.0], [np.inf, 0.0], [np.nan, np.nan], [0.0, 0.0]])
    present = np.array([True, True, True, False, True])
    out, note = rowcheck.unscorable(a, 10.0, 'tip', np.arange(5) * 10_000_000, 100.0,
                                    present)
    assert np.isnan(out[1:4]).all() and np.isfinite(out[[0, 4]]).all()
    assert note.startswith('2 row(s) of tip not scored: 1 not finite, 1 beyond 10')
    assert 'step(s) 1, 2' in note and '1e+300' in note
    same, none = rowcheck.unscorable(a[[0, 4]], 10.0, 'tip', np.arange(2), 100.0)
    assert none is None and np.array_equal(same, a[[0, 4]])


def test_a_large_file_is_memory_mapped_and_reads_the_same(monkeypatch):
    from continuum_control.bag import mcapscan

    read = [ev[1] for ev in FileScan(SAMPLE_MCAP).events() if ev[0] == 'chunk']
    monkeypatch.setattr(mcapscan, 'MMAP_ABOVE', 0)
    mapped = [ev[1] for ev in FileScan(SAMPLE_MCAP).events() if ev[0] == 'chunk']
    assert mapped == read and len(read) == SAMPLE_CHUNKS


def test_metadata_counting_more_than_was_read_is_noted(tmp_path):
    import shutil

    import yaml

    bag = tmp_path / 'b'
    shutil.copytree(SAMPLE_MCAP.parent, bag)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    for t in meta['rosbag2_bagfile_information']['topics_with_message_count']:
        if t['topic_metadata']['name'] == '/tip':
            t['message_count'] += 5
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    assert not bagio.load(SAMPLE_MCAP.parent, warn=False).partial
    b = bagio.load(bag, warn=False)
    assert b.partial and any('5 message(s) more than were read (/tip 5)' in w
                             for w in b.warnings)
