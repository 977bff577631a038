"""Status codes shared by the core, the nodes, the recorder and the analysis.

Every controller step and every estimator step ends with one of these codes plus a
human-readable reason (moveit_servo style). The integer values are recorded in bags:
never renumber them.
"""
from __future__ import annotations

from enum import IntEnum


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
    """Where a step lies in the run: the integer in ``RunLog.phase`` and, as ``text``, the
    ``phase`` key of ``controller/status`` (recorded: never renumber, never rename)."""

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
        """The phase of a wire name; ValueError for any other text."""
        try:
            return cls[str(text).upper()]
        except KeyError:
            raise ValueError(f'unknown phase {text!r}') from None
