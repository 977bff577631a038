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
A plant's state on disk, so a restarted plant process continues the run (ROS-free).

:class:`StateFile` saves ``(step k, plant, measurement k)`` after every step, atomically
and cheaply: the file has two slots, each written whole with one ``pwrite`` (a header with
a save counter, the length and a CRC-32, then the pickled state) and the saves alternate
between them, so a kill in the middle of a save leaves the other slot, the previous state,
intact; ``load`` takes the newest slot whose CRC holds. No rename and no fsync per step (a
process kill does not need one). The plant's configuration is not pickled: ``load``
builds the plant from the configuration of the new process and puts the saved state in
it; a state saved with another configuration (its fingerprint) is not resumed.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
import pickle
import struct
from typing import Any, Callable, Mapping
import zlib

#: format of the saved state (a different one is not resumed)
VERSION = 1
MAGIC = b'CCPS'
_HEAD = struct.Struct('<4sIQII')   # magic, version, save counter, length, crc32


def fingerprint(cfg: Mapping[str, Any]) -> str:
    """Return a short hash of a configuration (every value, by name)."""
    text = repr(sorted((str(k), repr(v)) for k, v in dict(cfg).items()))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class StateFile:
    """
    The plant's state file ``path`` for the configuration ``cfg``.

    ``slot`` [bytes] is the room of one state (a larger state grows the slots on the next save).
    """

    def __init__(self, path: str | os.PathLike, cfg: Mapping[str, Any], slot: int = 1 << 16):
        self.path = Path(path)
        self.cfg = cfg
        self.key = fingerprint(cfg)
        self.slot = int(slot)
        self.count = 0
        self.saves = 0
        self._fd: int | None = None

    def _open(self) -> int:
        if self._fd is None:
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        return self._fd

    def save(self, k: int, plant: Any, meas: Any) -> None:
        """
        Save the state after step ``k`` (``meas`` is measurement k).

        Raises OSError.
        """
        state = plant.save_state()
        data = pickle.dumps((self.key, int(k), state, meas), protocol=pickle.HIGHEST_PROTOCOL)
        need = _HEAD.size + len(data)
        if need > self.slot:  # grow both slots: start the file again with the bigger size
            self.slot = 1 << (need - 1).bit_length()
            os.ftruncate(self._open(), 0)
        self.count += 1
        rec = _HEAD.pack(MAGIC, VERSION, self.count, len(data), zlib.crc32(data)) + data
        fd = self._open()
        off = (self.count % 2) * self.slot
        view = memoryview(rec)
        while view:
            n = os.pwrite(fd, view, off)
            view, off = view[n:], off + n
        self.saves += 1

    def _slots(self, raw: bytes) -> list[tuple[int, bytes]]:
        out = []
        size = self.slot
        # the slot size is unknown to a new process: try the second slot where it could be
        offsets = {0} | {1 << b for b in range(12, 31) if (1 << b) < len(raw)}
        for off in sorted(offsets):
            head = raw[off:off + _HEAD.size]
            if len(head) < _HEAD.size:
                continue
            magic, version, count, length, crc = _HEAD.unpack(head)
            data = raw[off + _HEAD.size:off + _HEAD.size + length]
            if magic != MAGIC or version != VERSION or len(data) != length:
                continue
            if zlib.crc32(data) != crc:
                continue
            out.append((count, data))
            if off:
                size = off
        self.slot = max(self.slot, size)
        return out

    def load(self, make: Callable[[], Any]) -> tuple[tuple[int, Any, Any] | None, str]:
        """
        Return the state from the file as ``((k, plant, meas), '')``, or ``(None, why not)``.

        ``make()`` builds the plant the state goes into. Why not: no file, no intact state, another
        format or another configuration.
        """
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return None, f'no state in {self.path}'
        except OSError as e:
            return None, f'{self.path}: {e}'
        slots = self._slots(raw)
        if not slots:
            return None, f'{self.path} holds no intact plant state'
        count, data = max(slots)
        try:
            key, k, state, meas = pickle.loads(data)
        except Exception as e:  # noqa: BLE001 - a damaged state is simply not resumed
            return None, f'{self.path} is not a plant state ({type(e).__name__})'
        if key != self.key:
            return None, f'{self.path} was saved with another configuration'
        plant = make()
        plant.load_state(state)
        self.count = count
        return (int(k), plant, meas), ''

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
