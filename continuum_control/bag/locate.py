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
Where a bag's files are: a rosbag2 directory, a directory of .mcap files, one .mcap.

The files ``metadata.yaml`` lists are read in its order, then any other ``*.mcap`` file of
the directory (a next file a killed recorder had not listed yet, with a note); without
it, the ``*.mcap`` files in split order (``_2`` before ``_10``). Whatever else lies in the
directory (the run's ``params.yaml``, its ``logs/``) is ignored. Only regular files are
opened (:func:`file_problem`: a FIFO or a device would block or never end).
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import stat

import yaml

from .errors import BagError, BagFileError

MCAP_MAGIC = b'\x89MCAP0\r\n'
RUN_PARAMS = 'params.yaml'
"""The run's params file, inside the run (bag) directory."""
RUN_LOGS = 'logs'
"""The directory of the nodes' logs, inside the run (bag) directory."""
_BESIDE = ('.params.yaml', '.logs')  # older runs: <run>.params.yaml, <run>.logs/ beside <run>/


def beside_a_bag(path: str | Path) -> bool:
    """
    Return whether ``path`` is an older run's params file or log directory beside its bag.

    Those are ``<run>.params.yaml`` and ``<run>.logs/`` lying beside the bag ``<run>/``;
    ``analyze bags/*`` skips them.
    """
    p = Path(path)
    for suffix in _BESIDE:
        if p.name.endswith(suffix) and len(p.name) > len(suffix):
            bag = p.with_name(p.name[:-len(suffix)])
            return bag.is_dir() and ((bag / 'metadata.yaml').exists()
                                     or any(bag.glob('*.mcap')))
    return False


@dataclass
class Source:
    path: Path
    files: list[Path]
    metadata: dict | None
    notes: list[str]
    partial: bool = False   # a file metadata.yaml lists is missing


MAX_FILE_BYTES = int(os.environ.get('CONTINUUM_BAG_MAX_BYTES', 16 << 30))
"""The largest .mcap file the reader opens [bytes] (default 16 GiB; more is refused)."""

_KINDS = ((stat.S_ISFIFO, 'a FIFO'), (stat.S_ISCHR, 'a character device'),
          (stat.S_ISBLK, 'a block device'), (stat.S_ISSOCK, 'a socket'),
          (stat.S_ISDIR, 'a directory'))


def file_problem(p: Path) -> str | None:
    """
    Return why ``p`` is not a file a bag can be read from, or None.

    It is checked before opening it (a FIFO or a device would block or never end). None: ``p`` is a
    regular, non-empty file within :data:`MAX_FILE_BYTES`.
    """
    try:
        st = os.stat(p)
    except OSError as exc:
        return f'cannot be read ({exc.strerror or exc})'
    if not stat.S_ISREG(st.st_mode):
        kind = next((k for test, k in _KINDS if test(st.st_mode)), 'not a regular file')
        return f'{kind}, not an MCAP file'
    if st.st_size == 0:
        return 'an empty file, not an MCAP file'
    if st.st_size > MAX_FILE_BYTES:
        return (f"{st.st_size / (1 << 30):.1f} GiB: larger than the reader's limit of "
                f'{MAX_FILE_BYTES / (1 << 30):.0f} GiB (CONTINUUM_BAG_MAX_BYTES)')
    return None


def is_mcap(p: Path) -> bool:
    if file_problem(p) is not None:
        return False
    try:
        with open(p, 'rb') as f:
            return f.read(8) == MCAP_MAGIC
    except OSError:
        return False


#: the most files a bag's metadata.yaml may list (rosbag2 splits at sizes or durations:
#: thousands at most); more is refused in one line
MAX_LISTED_FILES = 10000
#: the largest metadata.yaml read [bytes] (the recorder's: about 20 kB; rosbag2's with
#: thousands of files: a few MB); a larger one is not parsed (a 100 MB YAML takes
#: minutes): the .mcap files are read directly, noted
METADATA_MAX_BYTES = 16 * 1024 * 1024
#: the most notes about listed files that are not read; the rest are counted
NOTES_MAX = 5


def _inside(fp: Path, root: Path) -> bool:
    """``fp`` (links followed) lies inside the directory ``root`` (resolved)."""
    try:
        fp.resolve().relative_to(root)
        return True
    except (ValueError, OSError, RuntimeError):
        return False


def locate(path: str | Path) -> Source:
    """
    Return the bag at ``path``.

    The path is a rosbag2 directory (its ``metadata.yaml`` and the files it lists, or its ``.mcap``
    files), a directory of ``.mcap`` files, or one ``.mcap`` file (``metadata.yaml`` itself: its
    directory). Raises :class:`BagError` (one line) for a path that holds no bag,
    :class:`BagFileError` for one that is no file to read.
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or directory')
    if not p.is_dir() or p.suffix == '.mcap':
        if p.name == 'metadata.yaml' and p.is_file():
            return locate(p.parent)
        why = file_problem(p)
        if why is not None and not (p.is_dir() and _holds_bag_files(p)):
            raise BagFileError(f'{p}: {why}')
    if p.is_file():
        if not is_mcap(p):
            raise BagError(f'{p}: not an MCAP file (expected a rosbag2 directory or a .mcap)')
        return Source(p, [p], None, [])
    notes: list[str] = []
    metadata = _read_metadata(p, notes)
    files, partial = _listed_files(p, metadata, notes) if metadata is not None else ([], False)
    if files:   # a next file the metadata does not list yet (a recorder killed early)
        extra = sorted((f for f in p.glob('*.mcap') if f not in files
                        and file_problem(f) is None and is_mcap(f)), key=_split_order)
        if extra:
            notes.append(', '.join(f.name for f in extra) + ' not listed in metadata.yaml: '
                         'read after the listed files')
            files += extra
    if not files:
        files = _files_without_metadata(p, partial, notes)
    bad = [f for f in files if not is_mcap(f)]
    if bad and len(bad) == len(files):
        raise BagError(f'{p}: not a bag ({bad[0].name} is not an MCAP file)')
    for f in bad:
        notes.append(f'{f.name} is not an MCAP file: skipped')
    return Source(p, [f for f in files if f not in bad], metadata, notes,
                  partial or bool(bad))


def _read_metadata(p: Path, notes: list[str]) -> dict | None:
    """
    Return the bag directory ``p``'s ``metadata.yaml`` (its ``rosbag2_bagfile_information``).

    None when there is none or it is unreadable or too large (noted): the ``.mcap`` files are read
    then. A storage other than MCAP is refused (:class:`BagError`).
    """
    meta_path = p / 'metadata.yaml'
    if not meta_path.exists():
        return None
    try:
        size = meta_path.stat().st_size
        if size > METADATA_MAX_BYTES:
            raise ValueError(f'{size} bytes, above the {METADATA_MAX_BYTES} a '
                             'metadata.yaml is read up to')
        doc = yaml.safe_load(meta_path.read_text(encoding='utf-8')) or {}
        metadata = doc.get('rosbag2_bagfile_information', doc)
        if not isinstance(metadata, dict):
            raise ValueError('not a mapping')
    except Exception as exc:  # noqa: BLE001 - fall back to the files themselves
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        notes.append(f'metadata.yaml is unreadable ({first}); reading the .mcap files')
        return None
    storage = metadata.get('storage_identifier', 'mcap')
    if storage not in ('mcap', '', None):
        raise BagError(f'{p}: storage {storage!r} is not supported (MCAP only)')
    return metadata


def _listed_files(p: Path, metadata: dict, notes: list[str]) -> tuple[list[Path], bool]:
    """
    Return the files ``metadata.yaml`` lists that can be read, and whether one could not (partial).

    Only files inside the bag directory are taken (links followed), at most
    :data:`MAX_LISTED_FILES` listed (more: :class:`BagError`), with at most :data:`NOTES_MAX`
    notes.
    """
    listed = metadata.get('relative_file_paths') or []
    if not isinstance(listed, list) or len(listed) > MAX_LISTED_FILES:
        raise BagError(f'{p}: metadata.yaml lists '
                       f'{len(listed) if isinstance(listed, list) else "no list of"} '
                       f'files (at most {MAX_LISTED_FILES}): not a bag this reader opens')
    inside = p.resolve()
    files: list[Path] = []
    skipped: list[str] = []
    for rel in listed:
        fp = p / str(rel)
        if not _inside(fp, inside):
            why = 'outside the bag directory'
        else:
            why = file_problem(fp) if fp.exists() else 'missing'
        if why is None and fp not in files:
            files.append(fp)
        elif why is not None:
            skipped.append(f'{rel} is listed in metadata.yaml but {why}: not read (partial)')
    notes.extend(skipped[:NOTES_MAX])
    if len(skipped) > NOTES_MAX:
        notes.append(f'... and {len(skipped) - NOTES_MAX} more listed file(s) not read')
    return files, bool(skipped)


def _files_without_metadata(p: Path, partial: bool, notes: list[str]) -> list[Path]:
    """
    Return the ``.mcap`` files of ``p`` in split order.

    They are read when the metadata lists none that can be read (or there is none);
    :class:`BagError` when there are none either.
    """
    files = sorted((f for f in p.glob('*.mcap') if file_problem(f) is None),
                   key=_split_order)
    if not files and partial:
        raise BagFileError(f'{p}: nothing to read: {notes[-1]}')
    if not files:
        raise BagError(f'{p}: not a bag (no metadata.yaml and no .mcap file in it)')
    if not (p / 'metadata.yaml').exists():
        notes.append('no metadata.yaml (the recording did not finish?): '
                     'reading the .mcap files directly')
    return files


def _split_order(f: Path) -> tuple:
    """``<run>_2.mcap`` before ``<run>_10.mcap`` (rosbag2's split files)."""
    stem, _, idx = f.stem.rpartition('_')
    return (stem, int(idx), f.name) if idx.isdigit() else (f.stem, -1, f.name)


def _holds_bag_files(p: Path) -> bool:
    return (p / 'metadata.yaml').is_file() or any(p.glob('*.mcap'))
