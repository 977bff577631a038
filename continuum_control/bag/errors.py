"""The one error and the one warning of the bag package."""
from __future__ import annotations


class BagError(RuntimeError):
    """A bag that cannot be created, written or read as asked (a path that is not a
    readable bag, a closed sink, a type without a definition). ``str()`` is one line."""


class BagWarning(UserWarning):
    """A bag that loads only in part: truncated, missing metadata, undecodable topics."""


class BagFileError(BagError):
    """A path that is not a file a bag can be read from (a FIFO, a device, a directory
    named ``.mcap``, an empty or huge file): refused before opening it (exit status 2)."""

    exit_status = 2
