"""Compatibility module: the bag reader now lives in :mod:`continuum_control.bag`.

Re-exports the public names (``load``, ``inspect``, ``iter_raw``, the results, the
encoders, ``typestore``, ``BagError`` / ``BagWarning``) so existing imports keep working.
"""
from ..bag import (  # noqa: F401
    READERS, Bag, BagError, BagInfo, BagWarning, RawMessage, TopicSeries, encode_diagnostics,
    encode_fixed, inspect, iter_raw, load, serialize, typestore,
)
from ..bag.collect import BATCH  # noqa: F401
from ..bag.locate import MCAP_MAGIC  # noqa: F401
