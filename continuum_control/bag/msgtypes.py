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
Message types: the rosbags typestore of ROS 2 Jazzy and the definitions it lacks.

:func:`typestore` builds a fresh store (a reader registers the definitions a bag carries
into its own store, so two bags with different definitions of one type do not meet);
:func:`shared_typestore` is the one store of the writers in a process. :func:`ensure_type`
is the one way a type gets into a store: from a definition (the one a bag stores) or, if
none is given, from the installed ``share/<pkg>/msg/<Type>.msg``.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import sys
import threading

from .errors import BagError

_SHARED = None
_LOCK = threading.Lock()


def typestore():
    """Return a new rosbags typestore of ROS 2 Jazzy."""
    # start-up cost: rosbags only when a bag is read
    from rosbags.typesys import get_typestore, Stores

    return get_typestore(Stores.ROS2_JAZZY)


def shared_typestore():
    """
    Return the process's typestore for writing.

    Types found in ``share/*/msg`` are added to it on demand.
    """
    global _SHARED
    with _LOCK:
        if _SHARED is None:
            _SHARED = typestore()
        return _SHARED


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


def ensure_type(store, msgtype: str, msgdef: str | None = None, fmt: str = 'msg',
                depth: int = 0) -> None:
    """
    Register ``msgtype`` in ``store`` if it lacks it.

    From ``msgdef`` (``.msg`` text with its dependencies, or IDL when ``fmt == 'idl'``), else from
    the installed ``.msg`` file (and, recursively, what it uses). Raises :class:`BagError` (one
    line) if it cannot.
    """
    if msgtype in store.fielddefs:
        return
    # start-up cost: rosbags only when a bag is read
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if msgdef:
        try:
            if fmt == 'idl' or msgdef.lstrip().startswith('=' * 10 + '\nIDL'):
                types = get_types_from_idl(msgdef)
            else:
                types = get_types_from_msg(msgdef, msgtype)
            store.register(types)
        except Exception as exc:  # noqa: BLE001 - any parse failure is one message
            raise BagError(f'type {msgtype} is not known and its definition could not be '
                           f'parsed ({exc})') from None
        if msgtype not in store.fielddefs:
            raise BagError(f'type {msgtype} is not in its own definition')
        return
    if depth > 32:
        raise BagError(f'{msgtype}: message definitions nest too deeply')
    f = _msg_file(msgtype)
    if f is None:
        raise BagError(f'no message definition for {msgtype}: not in the rosbags Jazzy '
                       'typestore and no share/<pkg>/msg/<Type>.msg installed')
    types = get_types_from_msg(f.read_text(encoding='utf-8'), msgtype)
    store.register(types)
    for _, fields in types.values():
        for _, (_kind, spec) in fields:
            for sub in re.findall(r"'([A-Za-z0-9_]+/msg/[A-Za-z0-9_]+)'", repr(spec)):
                ensure_type(store, sub, depth=depth + 1)


def message_definition(msgtype: str) -> tuple[str, str]:
    """``(ros2msg text with dependencies, RIHS01 hash)`` of a ROS 2 type ``pkg/msg/Type``."""
    ts = shared_typestore()
    ensure_type(ts, msgtype)
    try:
        msgdef, _ = ts.generate_msgdef(msgtype, ros_version=2)
        return msgdef, ts.hash_rihs01(msgtype)
    except Exception as e:  # rosbags raises several kinds for an incomplete definition
        raise BagError(f'cannot generate the definition of {msgtype}: {e}') from e


def serialize(store, msg, msgtype: str | None = None) -> bytes:
    """CDR bytes of a typestore message (helper for writers and tests)."""
    return bytes(store.serialize_cdr(msg, msgtype or msg.__msgtype__))
