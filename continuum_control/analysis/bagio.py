"""Compatibility module: the bag reader now lives in :mod:`continuum_control.bag`.

Re-exports the public names (``load``, ``inspect``, ``iter_raw``, the results, the
encoders, ``typestore``, ``BagError`` / ``BagWarning``) so existing imports keep working.
"""
from ..bag import (
    READERS, Bag, BagError, BagInfo, BagWarning, RawMessage, TopicSeries, encode_diagnostics,
    encode_fixed, inspect, iter_raw, load, serialize, typestore,
)
from ..bag.collect import BATCH
from ..bag.locate import MCAP_MAGIC

__all__ = [
    'BATCH', 'MCAP_MAGIC', 'READERS', 'Bag', 'BagError', 'BagInfo', 'BagWarning', 'RawMessage',
    'TopicSeries', 'encode_diagnostics', 'encode_fixed', 'inspect', 'iter_raw', 'load',
    'serialize', 'typestore',
]
