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

"""The one error and the one warning of the bag package."""
from __future__ import annotations


class BagError(RuntimeError):
    """
    A bag that cannot be created, written or read as asked.

    For example a path that is not a readable bag, a closed sink, or a type without a definition.
    ``str()`` is one line.
    """


class BagWarning(UserWarning):
    """A bag that loads only in part: truncated, missing metadata, undecodable topics."""


class BagFileError(BagError):
    """
    A path that is not a file a bag can be read from, refused before opening it (exit status 2).

    Such a path is a FIFO, a device, a directory named ``.mcap``, or an empty or huge file.
    """

    exit_status = 2
