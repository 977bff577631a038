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
Writer-side CDR encoders (tests, the benchmark, the RunLog exporter).

:func:`encode_fixed` writes many messages of one layout by field offset (the layout
walker of :mod:`.layout`); :func:`encode_diagnostics` writes a ``DiagnosticArray``.
"""
from __future__ import annotations

import struct
from typing import Mapping, Sequence

import numpy as np

from .layout import U32, walk
from .msgtypes import serialize

_NS = 1_000_000_000


def encode_fixed(store, msgtype: str, template, columns: Mapping[str, np.ndarray], n: int
                 ) -> list[bytes]:
    """
    Return ``n`` CDR messages that differ from ``template`` only in numeric fields.

    ``template``: a typestore message fixing every string and sequence length; ``columns``: field
    path (as in :attr:`TopicSeries.fields`) -> (n,) or (n, count) values; a field inside a sequence
    of messages (``'poses[].pose.position.x'``) takes (n, M) or (n,) (the same value for every
    element). Fields not given keep the template's value. Raises ValueError for a key that is not a
    numeric field of the type.
    """
    raw = serialize(store, template, msgtype)
    lay = walk(store, msgtype, raw)
    block = np.tile(np.frombuffer(raw, dtype=np.uint8), (n, 1))
    known = {leaf[0] for leaf in lay.leaves}
    extra = set(columns) - known
    if extra:
        raise ValueError(f'{msgtype}: no numeric field {", ".join(sorted(extra))} in the '
                         f'template (has {", ".join(sorted(known))})')
    for key, idx, off, dt, count, _scalar in lay.leaves:
        if key not in columns:
            continue
        vals = np.asarray(columns[key])
        if idx is not None and vals.ndim >= 2 and (count == 1 or vals.ndim == 3):
            vals = vals[:, idx]
        vals = np.ascontiguousarray(np.broadcast_to(vals.reshape(n, -1), (n, count)), dtype=dt)
        block[:, off:off + vals.dtype.itemsize * count] = vals.view(np.uint8)
    flat = block.tobytes()
    size = block.shape[1]
    return [flat[i * size:(i + 1) * size] for i in range(n)]


def _cdr_string(out: bytearray, text: str) -> None:
    while len(out) % 4:
        out.append(0)
    data = text.encode('utf-8')
    out += U32.pack(len(data) + 1)
    out += data
    out.append(0)


StatusRow = tuple[int, str, str, str, Sequence[tuple[str, str]]]


def encode_diagnostics(stamp_ns: int, statuses: Sequence[StatusRow],
                       frame_id: str = '') -> bytes:
    """
    Return the CDR bytes of a ``diagnostic_msgs/msg/DiagnosticArray``.

    ``stamp_ns``: header stamp [ns]; ``statuses``: (level, name, message, hardware_id, [(key,
    value), ...]) each. Byte-identical to rosbags' ``serialize_cdr`` (a test checks).
    """
    out = bytearray(b'\x00\x01\x00\x00')
    out += struct.pack('<iI', int(stamp_ns // _NS), int(stamp_ns % _NS))
    _cdr_string(out, frame_id)
    while len(out) % 4:
        out.append(0)
    out += U32.pack(len(statuses))
    for level, name, message, hwid, values in statuses:
        out.append(int(level) & 0xFF)
        _cdr_string(out, name)
        _cdr_string(out, message)
        _cdr_string(out, hwid)
        while len(out) % 4:
            out.append(0)
        out += U32.pack(len(values))
        for k, v in values:
            _cdr_string(out, k)
            _cdr_string(out, v)
    return bytes(out)
