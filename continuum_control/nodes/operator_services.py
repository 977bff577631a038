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
The operator's services on a node (issue #23, item 4).

``~/enable``, ``~/hold`` and ``~/resume`` (``std_srvs/srv/Trigger``). Each call is the session's to
decide (``core.session.ControllerSession.enable`` / ``hold`` / ``resume``: done, or refused with
the reason); the answer goes back in the response and in the node's log (a warning when it changed
what the robot does).
"""
from __future__ import annotations

from typing import Any, Callable

from continuum_control.nodes.guard import log_lines
from std_srvs.srv import Trigger

#: the services, by the session's method each calls
NAMES = ('enable', 'hold', 'resume')


class OperatorServices:
    """
    The services of :data:`NAMES` on ``node``.

    ``session()``: the session now (a new run makes a new one).
    """

    def __init__(self, node: Any, session: Callable[[], Any]):
        self.node, self.session = node, session
        self.services = [node.create_service(Trigger, f'~/{name}',
                                             lambda req, resp, name=name: self._call(name, resp))
                         for name in NAMES]

    def _call(self, name: str, resp):
        ok, text = getattr(self.session(), name)()
        log_lines(self.node.get_logger(), [('warning' if ok else 'info', f'~/{name}: {text}')])
        resp.success, resp.message = bool(ok), text
        return resp
