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
A node's ``state_file`` (start-up only, outside the table; the bringup sets it).

The node's state is saved there after every step
(:class:`continuum_control.core.resume.StateFile`), so that a restarted process continues the run.
The plant and the estimator use it.
"""
from __future__ import annotations

from typing import Any, Callable

from continuum_control.core.resume import StateFile
from rcl_interfaces.msg import ParameterDescriptor, ParameterType


class NodeStateFile:
    """
    ``node``'s ``state_file`` parameter, declared here, and the file it names for ``cfg``.

    The parameter's description says ``what`` is saved and ``why`` (what a restart gains).
    :attr:`file` is None when the parameter is '' (off). A failed save is logged (the first and
    every 1000th) and counted in :attr:`errors`; the run goes on.
    """

    def __init__(self, node: Any, cfg: Any, what: str, why: str) -> None:
        node.declare_parameter('state_file', '', ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True,
            description=f'start-up only: save {what} after every step to this file and '
                        'resume from it when it holds a state of this configuration '
                        f"({why}); '' = off"))
        self.path = str(node.get_parameter('state_file').value or '')
        self.file: StateFile | None = StateFile(self.path, cfg) if self.path else None
        self.errors = 0
        self._log = node.get_logger()

    def load(self, make: Callable[[], Any]) -> tuple[tuple[int, Any, Any] | None, str]:
        """:meth:`StateFile.load` (``(None, why)`` when off)."""
        if self.file is None:
            return None, 'no state_file'
        return self.file.load(make)

    def save(self, k: int, obj: Any, meas: Any) -> None:
        """Save the state after step ``k``; an OSError is logged and counted."""
        if self.file is None:
            return
        try:
            self.file.save(k, obj, meas)
        except OSError as e:  # the run goes on; only a restart could not resume
            self.errors += 1
            if self.errors == 1 or self.errors % 1000 == 0:
                self._log.error(f'state_file: saving failed ({e}); {self.errors} times so far')

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None
