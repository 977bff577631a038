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
Status codes shared by the core, the nodes, the recorder and the analysis.

Every controller step and every estimator step ends with one of these codes plus a
human-readable reason (moveit_servo style). The integer values are recorded in bags:
never renumber them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


class StepCode(IntEnum):
    """What the controller did with one measurement."""

    SOLVED = 0            # QP solved, dy commanded
    # QP infeasible: dy = 0 (no longer produced, RECOVERING instead; kept for older bags)
    HELD_INFEASIBLE = 1
    HELD_NOT_SOLVED = 2   # OSQP stopped without a solution (iteration limit, ...): dy = 0
    HELD_BAD_INPUT = 3    # NaN / inf / wrong size in an input: dy = 0
    HELD_STALE = 4        # no fresh measurement within the timeout: nothing commanded
    HELD_NO_JACOBIAN = 5  # no Jacobian yet: dy = 0
    PROBING = 6           # initial probe: dy is a probe move
    PROBE_FAILED = 7      # a tension left [tau_min, tau_max] during the probe: dy = 0
    DONE = 8              # path finished: dy = 0
    RECOVERING = 9        # limits could not all hold: dy steps back toward the admissible set
    # every measurement refused (a plausibility gate, NaN) for measurement_timeout x rate
    # steps: the controller holds for good (nothing commanded) and the run fails
    FAULT_REFUSED = 10
    # the operator: not enabled yet (require_enable) or held (the hold service): nothing
    # moves until enable / resume; the reason says which and why
    HELD_OPERATOR = 11

    @property
    def held(self) -> bool:
        """The step commanded no motion (dy = 0) for a reason other than the probe."""
        return self not in (StepCode.SOLVED, StepCode.PROBING, StepCode.RECOVERING)


class EstimatorCode(IntEnum):
    """What the estimator did with one (increment, measured motion) pair."""

    UPDATED = 0       # minimum-norm update applied
    SKIPPED = 1       # ||W dy|| below the noise floor: no update
    REJECTED = 2      # non-finite or wrong-sized data: no update
    WAITING = 3       # no initial Jacobian yet
    INITIALISED = 4   # initial Jacobian taken (probe or surrogate)
    NO_PAIR = 5       # nothing to pair with this measurement (probe step, first sample)


class Phase(IntEnum):
    """
    Where a step lies in the run.

    The integer in ``RunLog.phase`` and, as ``text``, the ``phase`` key of ``controller/status``
    (recorded: never renumber, never rename).
    """

    PROBE = 0   # the initial probe
    TRACK = 1   # tracking the path
    DONE = 2    # path finished: the controller holds
    HOLD = 3    # held outside tracking (no reference yet, probe failed, stale)

    @property
    def text(self) -> str:
        """The wire name: ``probe``, ``track``, ``done``, ``hold``."""
        return self.name.lower()

    @classmethod
    def of_text(cls, text: str) -> 'Phase':
        """Return the phase of a wire name; ValueError for any other text."""
        try:
            return cls[str(text).upper()]
        except KeyError:
            raise ValueError(f'unknown phase {text!r}') from None


@dataclass
class StepStatus:
    """
    What the controller did with measurement ``step``.

    The decision of a step (``core/session.py``) and the keys of ``controller/status``
    (``wire.ControllerStatus``).

    Arrays: dy (n,) [m], dx_cmd (m,) [m], tau_pred (n,) [N], J (m, n) [m/m], K (n, n)
    [N/m]; J0/K0 only on the step the probe completes, with the probe report ``delay``
    [steps], ``sigma_x`` (m,) [m], ``sigma_tau`` (n,) [N], ``deadband`` (n,) [m].
    ``track_start``: the first tracking step (None: not known yet). Tracking steps also
    carry ``violation`` [N] (how far the predicted tensions end outside their bounds: > 0
    on RECOVERING steps), ``stiffness_factor`` (the tension trust factor c: the QP used
    c K) and ``tension_margin`` (n,) [N] (how far the bounds were tightened). Times in [s].
    ``jacobian_age_steps`` -1 means no Jacobian in use; ``jacobian_stale`` raises the level
    to WARN.
    """

    step: int
    code: StepCode
    reason: str
    phase: str
    dy: np.ndarray
    dx_cmd: np.ndarray | None = None
    tau_pred: np.ndarray | None = None
    J: np.ndarray | None = None
    K: np.ndarray | None = None
    J0: np.ndarray | None = None
    K0: np.ndarray | None = None
    delay: int | None = None
    sigma_x: np.ndarray | None = None
    sigma_tau: np.ndarray | None = None
    deadband: np.ndarray | None = None
    x_used: np.ndarray | None = None     # the measurement the step used (tip, tensions)
    tau_used: np.ndarray | None = None
    track_start: int | None = None
    violation: float = float('nan')
    stiffness_factor: float = float('nan')
    tension_margin: np.ndarray | None = None
    solve_time: float = float('nan')
    wall_time: float = float('nan')
    iterations: int = 0
    jacobian_age_steps: int = -1
    jacobian_age_s: float = float('nan')
    late_cycles: int = 0
    #: steps in a row whose tip was predicted (the tracker lost, ``occlusion_max``); 0: seen
    predicted: int = 0
    jacobian_stale: bool = False
    level: int = field(default=-1)
    rejected: str = ''
    rejected_last: str = ''
    qp_resets: int = 0
    run_id: str = ''
    instance: str = ''
    intruders: str = ''


class Health(IntEnum):
    """A node's health, as ``diagnostic_msgs/DiagnosticStatus`` levels (``/diagnostics``)."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


def controller_health(st: 'StepStatus | None', silent: float, timeout: float,
                      late_cycles: int = 0) -> tuple[Health, str, dict]:
    """
    Return the controller's health from its last status ``st`` and its silence ``silent``.

    ``silent`` [s]: the time since its last measurement (``timeout`` [s]: ``measurement_timeout``).
    OK while it tracks or probes, WARN while it holds or recovers, ERROR after a fault or a failed
    probe, STALE without a measurement for ``timeout``; the status's reason as the message.
    """
    if st is None:
        return Health.STALE, 'no measurement answered yet', {}
    values = {'step': st.step, 'code': st.code.name, 'phase': st.phase,
              'late cycles': late_cycles}
    if silent > timeout and st.code != StepCode.DONE:
        return Health.STALE, f'no measurement for {silent:.1f} s', values
    if st.code in (StepCode.FAULT_REFUSED, StepCode.PROBE_FAILED):
        return Health.ERROR, st.reason, values
    if st.code.held and st.code != StepCode.DONE or st.code == StepCode.RECOVERING:
        return Health.WARN, st.reason, values
    return Health.OK, st.reason, values
