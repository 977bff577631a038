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
The CDR layout walker: where the fields of one serialized message are.

Walks one plain little-endian CDR message (as ROS 2 writes it) with the field definitions
of a rosbags typestore and records, per numeric field, its byte offset, dtype and count
(:class:`Layout`); strings are read; ``spans`` are the bytes (string and sequence lengths,
string bytes) two messages must share to share the layout. The batch decoders
(:mod:`.decode`) gather whole batches by these offsets; the encoders (:mod:`.encode`)
write by them.
"""
from __future__ import annotations

import struct

import numpy as np

_PRIM = {
    'bool': ('u1', 1), 'byte': ('u1', 1), 'char': ('u1', 1), 'octet': ('u1', 1),
    'int8': ('i1', 1), 'uint8': ('u1', 1), 'int16': ('<i2', 2), 'uint16': ('<u2', 2),
    'int32': ('<i4', 4), 'uint32': ('<u4', 4), 'int64': ('<i8', 8), 'uint64': ('<u8', 8),
    'float32': ('<f4', 4), 'float64': ('<f8', 8),
}
_BASE, _NAME, _ARRAY, _SEQ = 1, 2, 3, 4
U32 = struct.Struct('<I')


class Unsupported(Exception):
    """A message the walker cannot lay out (big-endian, wstring, ...)."""


class Layout:
    """
    Where the fields of one serialized message are.

    ``leaves``: (key, idx, offset, dtype, count, scalar) per numeric field; ``idx`` is the element
    index inside the innermost sequence of messages (None outside one); ``offset`` is counted from
    the start of the raw bytes (the 4-byte encapsulation header included). ``strings``: (key, idx,
    value). ``spans``: byte ranges of string lengths, string bytes and sequence lengths: two
    messages with equal bytes there share the layout.
    """

    __slots__ = ('leaves', 'strings', 'spans', '_sidx')

    def __init__(self) -> None:
        self.leaves: list[tuple[str, int | None, int, str, int, bool]] = []
        self.strings: list[tuple[str, int | None, object]] = []
        self.spans: list[tuple[int, int]] = []
        self._sidx: np.ndarray | None = None

    @property
    def struct_index(self) -> np.ndarray:
        if self._sidx is None:
            parts = [np.arange(a, b) for a, b in self.spans]
            self._sidx = np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)
        return self._sidx


def walk(store, msgtype: str, raw: bytes) -> Layout:
    """Lay out one CDR message (plain little-endian CDR, as ROS 2 writes) from its type."""
    if len(raw) < 4 or raw[0] != 0 or raw[1] != 1:
        raise Unsupported('not plain little-endian CDR')
    lay = Layout()
    pos = _walk_msg(store, msgtype, raw, 4, '', None, lay)
    if pos > len(raw):
        raise struct.error(f'message shorter than its layout ({len(raw)} < {pos} bytes)')
    return lay


def _align(pos: int, size: int) -> int:
    return 4 + ((pos - 4 + size - 1) // size) * size


def _read_string(raw: bytes, pos: int, lay: Layout) -> tuple[str, int]:
    pos = _align(pos, 4)
    (n,) = U32.unpack_from(raw, pos)
    end = pos + 4 + n
    if end > len(raw):
        raise struct.error('string runs past the end of the message')
    lay.spans.append((pos, end))
    return bytes(raw[pos + 4:end - 1 if n else end]).decode('utf-8', 'replace'), end


def _walk_msg(store, msgtype: str, raw: bytes, pos: int, prefix: str, idx: int | None,
              lay: Layout) -> int:
    try:
        fields = store.fielddefs[msgtype][1]
    except KeyError:
        raise Unsupported(f'unknown type {msgtype}') from None
    for fname, (ntype, desc) in fields:
        key = prefix + fname
        if ntype == _NAME:
            pos = _walk_msg(store, desc, raw, pos, key + '.', idx, lay)
        elif ntype == _BASE:
            base = desc[0]
            if base == 'string':
                text, pos = _read_string(raw, pos, lay)
                lay.strings.append((key, idx, text))
            elif base in _PRIM:
                dt, size = _PRIM[base]
                pos = _align(pos, size)
                lay.leaves.append((key, idx, pos, dt, 1, True))
                pos += size
            else:
                raise Unsupported(f'{key}: {base}')
        elif ntype in (_ARRAY, _SEQ):
            (etype, edesc), length = desc
            if ntype == _SEQ:
                pos = _align(pos, 4)
                if pos + 4 > len(raw):
                    raise struct.error('sequence length past the end of the message')
                lay.spans.append((pos, pos + 4))
                (length,) = U32.unpack_from(raw, pos)
                pos += 4
            if etype == _BASE and edesc[0] in _PRIM:
                dt, size = _PRIM[edesc[0]]
                if length:
                    pos = _align(pos, size)
                lay.leaves.append((key, idx, pos, dt, int(length), False))
                pos += size * length
            elif etype == _BASE and edesc[0] == 'string':
                texts = []
                for _ in range(length):
                    text, pos = _read_string(raw, pos, lay)
                    texts.append(text)
                lay.strings.append((key, idx, tuple(texts)))
            elif etype == _NAME:
                if idx is None:
                    sub = key + '[].'
                else:  # nested sequences: the outer index becomes literal
                    sub = key.replace('[]', f'[{idx}]', 1) + '[].'
                for i in range(length):
                    pos = _walk_msg(store, edesc, raw, pos, sub, i, lay)
            else:
                raise Unsupported(f'{key}: {edesc}')
        else:
            raise Unsupported(f'{key}: node type {ntype}')
        if pos > len(raw):
            raise struct.error(f'{key}: past the end of the message')
    return pos
