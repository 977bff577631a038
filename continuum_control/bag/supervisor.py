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
The supervisor's word on a run, kept in its bag.

Whoever opens the bag later reads whether the bringup ran the run to its end or ended it failed,
and why.

After the recorder has closed the bag, the bringup writes ``metadata.yaml``
``custom_data['bringup_result']`` (a YAML string, as rosbag2's custom data are:
``{ok, reason, steps, total}``) with :func:`record_result`; the analysis reads it with
:func:`read_result`, and a run the bringup ended failed is failed there too (a
controller fault, a time limit, a stall, a full disk), whatever its deviation. The rest of
``metadata.yaml`` is kept as it was; the file is replaced atomically.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import yaml

from .errors import BagError

#: the ``custom_data`` key of ``metadata.yaml``
RESULT_KEY = 'bringup_result'


def record_result(bag_dir: str | Path, ok: bool, reason: str, steps: int, total: int
                  ) -> None:
    """
    Add the supervisor's result to the closed bag ``bag_dir``'s ``metadata.yaml``.

    Raises :class:`BagError` (one line) when the file is missing or cannot be written.
    """
    meta_path = Path(bag_dir) / 'metadata.yaml'
    try:
        doc = yaml.safe_load(meta_path.read_text(encoding='utf-8')) or {}
        info = doc['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as e:
        raise BagError(f'{meta_path}: cannot add the bringup result ({type(e).__name__}: '
                       f'{e})') from None
    custom = dict(info.get('custom_data') or {})
    custom[RESULT_KEY] = yaml.safe_dump(
        {'ok': bool(ok), 'reason': str(reason), 'steps': int(steps), 'total': int(total)},
        default_flow_style=True, sort_keys=False, width=1 << 16).strip()
    info['custom_data'] = custom
    tmp = meta_path.with_suffix('.yaml.tmp')
    try:
        with open(tmp, 'w', encoding='utf-8') as f:
            yaml.safe_dump(doc, f, default_flow_style=False, sort_keys=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, meta_path)
    except OSError as e:
        _unlink(tmp)
        raise BagError(f'{meta_path}: cannot add the bringup result ({e})') from None


def _unlink(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def read_result(metadata: Mapping[str, Any] | None) -> dict | None:
    """
    Return the supervisor's result in a bag's ``metadata.yaml``, or None.

    The result is in its ``rosbag2_bagfile_information`` mapping: ``{ok, reason, steps, total}``.
    None when the bag has none (a recorder run alone, an older bag, another recorder) or it does
    not parse.
    """
    custom = (metadata or {}).get('custom_data') or {}
    text = custom.get(RESULT_KEY) if isinstance(custom, Mapping) else None
    if not isinstance(text, str):
        return None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get('ok'), bool):
        return None
    return {'ok': doc['ok'], 'reason': str(doc.get('reason') or ''),
            'steps': doc.get('steps'), 'total': doc.get('total')}
