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
Compatibility module: the bag reader now lives in :mod:`continuum_control.bag`.

Re-exports the public names (``load``, ``inspect``, ``iter_raw``, the results, the
encoders, ``typestore``, ``BagError`` / ``BagWarning``) so existing imports keep working.
"""
from ..bag import (
    Bag,
    BagError,
    BagInfo,
    BagWarning,
    encode_diagnostics,
    encode_fixed,
    inspect,
    iter_raw,
    load,
    RawMessage,
    READERS,
    serialize,
    TopicSeries,
    typestore,
)
from ..bag.collect import BATCH
from ..bag.locate import MCAP_MAGIC

__all__ = [
    'BATCH', 'MCAP_MAGIC', 'READERS', 'Bag', 'BagError', 'BagInfo', 'BagWarning', 'RawMessage',
    'TopicSeries', 'encode_diagnostics', 'encode_fixed', 'inspect', 'iter_raw', 'load',
    'serialize', 'typestore',
]
