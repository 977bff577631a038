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
Damaged copies of the sample bag (a property test with a fixed seed): bit flips and truncations.

Every copy either loads with the damage reported (chunks / messages lost, partial) or is refused
with one clear line; never a traceback, never data that differ from the recording without a note,
never "nothing to analyse" while intact chunks with measurements remain.
"""
from __future__ import annotations

from pathlib import Path
import random
import struct
import warnings

from continuum_control.analysis import bagio, runs
from continuum_control.bag.mcapscan import FileScan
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
COPIES = 200
SEED = 20261216
MEASURED = ('/tip', '/joint_states', '/controller/status')


def _chunks(path: Path) -> tuple[list[tuple[bytes, bool]], FileScan]:
    scan = FileScan(path)
    out = [(ev[1], ev[2]) for ev in scan.events() if ev[0] == 'chunk']
    return out, scan


@pytest.fixture(scope='module')
def pristine():
    chunks, scan = _chunks(SAMPLE_MCAP)
    assert not scan.notes and not scan.partial and len(chunks) == SAMPLE_CHUNKS
    return [c for c, _ in chunks]


def _copies(data: bytes):
    rng = random.Random(SEED)
    for i in range(COPIES):
        d = bytearray(data)
        if i % 4 == 3:
            cut = rng.randrange(1, len(d))
            yield f'cut at {cut}', bytes(d[:cut])
            continue
        flips = []
        for _ in range(rng.choice((1, 1, 2, 3))):
            k = rng.randrange(len(d))
            d[k] ^= 1 << rng.randrange(8)
            flips.append(k)
        yield f'bits flipped at {flips}', bytes(d)


def test_damaged_copies_are_reported_or_refused(tmp_path, pristine):
    data = SAMPLE_MCAP.read_bytes()
    whole = set(pristine)
    f = tmp_path / 'copy.mcap'
    seen = {'refused': 0, 'intact': 0, 'partial': 0}
    for i, (what, blob) in enumerate(_copies(data)):
        f.write_bytes(blob)
        # the record layer: nothing handed out differs from the recording
        try:
            chunks, scan = _chunks(f)
        except Exception as exc:  # noqa: BLE001 - a refusal must be a one-line BagError
            pytest.fail(f'{what}: the scan raised {type(exc).__name__}: {exc}')
        for content, partial in chunks:
            if partial:   # the decompressible part of a chunk cut by the end of the file
                assert any(p.startswith(content) for p in pristine), what
            else:
                assert content in whole, f'{what}: a chunk that is not in the recording'
        lost = len(pristine) - sum(1 for c, p in chunks if not p)
        if lost:
            assert scan.partial and (scan.notes or scan.truncated), \
                f'{what}: {lost} chunk(s) lost, no note'
        # the bag layer: loads with the damage reported, or one clear line
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore')
                bag = bagio.load(f, topics=('tip',), warn=False)
        except bagio.BagError as exc:
            assert '\n' not in str(exc), what
            seen['refused'] += 1
            continue
        if lost:
            assert bag.partial and bag.warnings, f'{what}: loaded in part without a note'
            seen['partial'] += 1
        else:
            seen['intact' if not bag.partial else 'partial'] += 1
        # the run layer, on every 10th copy: a score, or "nothing to analyse" only when no
        # measurement was recovered
        if i % 10 == 0:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter('ignore')
                    run = runs.load_run(f, warn=False)
            except runs.RunError as exc:
                assert not any(bag.counts.get(t, 0) for t in MEASURED), \
                    f'{what}: {exc} with {bag.counts} recovered'
            else:
                if lost:
                    assert any('partial' in n for n in run.notes), what
    assert seen['partial'] > COPIES // 4, seen   # the damage really hit chunks


def _without_summary(data: bytes) -> bytes:
    """
    Return the sample as a killed recorder leaves a file.

    That is the data section, then a DataEnd and a footer without summary.
    """
    sstart = struct.unpack_from('<Q', data, len(data) - 37 + 9)[0]
    pos = 8
    while True:   # the DataEnd record before the summary
        op, ln = struct.unpack_from('<BQ', data, pos)
        if op == 0x0F or pos + 9 + ln >= sstart:
            break
        pos += 9 + ln
    return data[:pos] + bytes([0x0F]) + struct.pack('<QI', 4, 0) + bytes([0x02]) + \
        struct.pack('<QQQI', 20, 0, 0, 0) + b'\x89MCAP0\r\n'


def test_damaged_copies_without_summary_resynchronise(tmp_path, pristine):
    """
    Check that the scan of a damaged copy without a summary resynchronises.

    Without a summary (no chunk index) the scan resynchronises on the next chunk after a
    damaged record: the chunks it hands out are the recording's, a loss is noted.
    """
    data = _without_summary(SAMPLE_MCAP.read_bytes())
    whole = set(pristine)
    f = tmp_path / 'copy.mcap'
    f.write_bytes(data)
    chunks, scan = _chunks(f)
    assert [c for c, _ in chunks] == pristine and scan.partial and not scan.summary
    for i, (what, blob) in enumerate(_copies(data)):
        if i >= COPIES // 2:
            break
        f.write_bytes(blob)
        chunks, scan = _chunks(f)
        for content, partial in chunks:
            assert (any(p.startswith(content) for p in pristine) if partial
                    else content in whole), what
        lost = len(pristine) - sum(1 for c, p in chunks if not p)
        if lost:
            assert scan.notes or scan.truncated, f'{what}: {lost} chunk(s) lost, no note'
        if i % 4 == 0:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter('ignore')
                    bag = bagio.load(f, topics=('tip',), warn=False)
            except bagio.BagError as exc:
                assert '\n' not in str(exc), what
            else:
                assert bag.partial and bag.warnings, what


def test_a_damaged_chunk_header_costs_that_chunk_only(tmp_path, pristine):
    """
    A flipped bit in a chunk's length (no summary to say where the next one starts).

    The scan finds the next chunk and loses only the damaged one.
    """
    data = _without_summary(SAMPLE_MCAP.read_bytes())
    starts, pos = [], 8
    while True:
        op, ln = struct.unpack_from('<BQ', data, pos)
        if op == 0x0F:
            break
        if op == 0x06:
            starts.append(pos)
        pos += 9 + ln
    f = tmp_path / 'copy.mcap'
    for j, bit in ((2, 3), (5, 12), (9, 30)):
        d = bytearray(data)
        d[starts[j] + 1 + bit // 8] ^= 1 << (bit % 8)
        f.write_bytes(bytes(d))
        chunks, scan = _chunks(f)
        assert [c for c, _ in chunks] == pristine[:j] + pristine[j + 1:], j
        assert any('not a record' in x for x in scan.damaged) and scan.lost > 0, scan.notes


@pytest.mark.parametrize('comp', ['zstd', 'lz4'])
def test_decompression_is_bounded_by_the_chunk_it_claims(comp):
    """
    Check that decompression is bounded by the size the chunk claims.

    Compressed data that expand beyond what the chunk claims (or the limit) stop at the limit:
    ChunkTooLarge, with at most limit + 1 bytes produced.
    """
    from continuum_control.bag.mcapscan import ChunkTooLarge, decompress

    zeros = bytes(8 * 2**20)
    if comp == 'zstd':
        try:
            from compression import zstd  # optional: Python 3.14
        except ImportError:
            from backports import zstd  # optional: the backport
        packed = zstd.compress(zeros)
    else:
        lz4 = pytest.importorskip('lz4.frame')
        packed = lz4.compress(zeros)
    assert len(packed) < 2**20
    assert decompress(comp, packed, False, limit=len(zeros)) == zeros
    with pytest.raises(ChunkTooLarge):
        decompress(comp, packed, False, limit=1000)
    with pytest.raises(ValueError):   # cut short, not partial: damaged
        decompress(comp, packed[:len(packed) // 2], False)


def test_an_oversized_metadata_yaml_is_not_parsed(tmp_path, monkeypatch):
    """
    Issue 22: a metadata.yaml beyond METADATA_MAX_BYTES is not parsed (minutes of YAML).

    The .mcap files are read directly, with a note.
    """
    import shutil

    from continuum_control.bag import locate as loc

    bag = tmp_path / 'bag'
    shutil.copytree(SAMPLE_MCAP.parent, bag)
    monkeypatch.setattr(loc, 'METADATA_MAX_BYTES', 1000)
    src = loc.locate(bag)
    assert src.metadata is None and [f.name for f in src.files] == [SAMPLE_MCAP.name]
    assert any('metadata.yaml is unreadable' in n and 'above the 1000' in n
               for n in src.notes), src.notes
    assert bagio.load(bag, warn=False).counts['/tip'] > 0
