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
The estimator's decisions, one step at a time: the session of a run (no ROS).

:class:`EstimatorSession` holds the ``ModelEstimator`` of a run and decides what the
estimator node only plumbs (``nodes/estimator_node.py``: subscriptions, gates on the
measurements, the join by step, lost steps and resyncs, publishing):

- the initial J (and K): the surrogate's at the start (``jacobian_init = surrogate``), the
  J0 / K0 of the controller status of the step the probe completed (its report first:
  ``set_probe(delay, sigma_tau, deadband)``), or, joining a run in progress, the J and K
  the controller used (:meth:`init_from_status`);
- which controller statuses it takes (:meth:`status_problem`: a J0 of another probe, or
  with the surrogate; a ``track_start`` that contradicts the one known) and without what
  (:meth:`gate_status`: a J0 / K0, or a joining J / K, outside the gates);
- each step's update (:meth:`step`: lockstep, the pair (dy_{k-1}, x_k - x_{k-1},
  tau_k - tau_{k-1}) when status k-1 says tracking; realtime, the increment the plant
  reports it applied and the latest status's phase) and the status it says
  (:class:`EstimatorAnswer`: code, reason, J, K, the ``track_start`` and delay echoed once
  known).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from . import gates
from .estimator import EstimatorResult, ModelEstimator
from .identity import track_start_problem
from .probe import surrogate_jacobian
from .status import EstimatorCode, Phase

TRACK = Phase.TRACK.text


@dataclass(frozen=True)
class EstimatorAnswer:
    """
    The status of step ``k``.

    Its code, reason, ``revision`` of J, J (m, n) and K (n, n) (J None: no model yet), ``norm_v`` =
    ||W dy|| of the pair used (0: none), ``track_start`` and ``delay`` (None until the tracking
    start is known).
    """

    k: int
    code: EstimatorCode
    reason: str
    revision: int
    J: np.ndarray | None
    K: np.ndarray | None
    norm_v: float
    track_start: int | None
    delay: int | None


class EstimatorSession:
    """
    The decisions of one estimator run (see the module docstring).

    ``rejections``: where the model counts its refused updates (the node's guard's).
    """

    def __init__(self, cfg, rejections: gates.Rejections | None = None):
        self.cfg = cfg
        self.realtime = cfg['timing'] == 'realtime'
        self.rate = float(cfg['rate'])
        self.model = ModelEstimator(cfg)
        if rejections is not None:
            self.model.rejections = rejections
        self.prev: tuple[int, np.ndarray, np.ndarray] | None = None   # (k, x, tau)
        self.latest_phase = ''
        self.init_note: str | None = None
        self.track_start: int | None = None
        self.j0_step: int | None = None   # the controller status step J0 came with
        self.answered = False             # a step answered (or passed by a resync)
        #: the probe's report (sigma_tau, deadband) once J0 is taken, for the node's report
        self.probe_report: tuple = (None, None)
        if cfg['jacobian_init'] == 'surrogate':
            self.model.set_probe(max(0, int(cfg['measurement_delay'])))
            self.model.initialise(*surrogate_jacobian(cfg))
            self.track_start = 0
            self.init_note = 'initial Jacobian from the surrogate map'

    def configure(self, cfg) -> None:
        self.cfg = cfg
        self.model.configure(cfg)

    # ------------------------------------------------------------------ statuses
    def j0_problem(self, st: Any) -> str | None:
        """
        Why a J0 on a controller status is not taken.

        The surrogate needs none, and a run has one probe (a second J0 is not of this run's probe).
        """
        if st.J0 is None:
            return None
        if self.cfg['jacobian_init'] == 'surrogate':
            return f'with J0 at step {st.step}: this run starts from the surrogate'
        if self.j0_step is not None and st.step != self.j0_step:
            return (f'with J0 at step {st.step}: the probe of this run completed at step '
                    f'{self.j0_step}')
        if self.track_start is not None and st.step >= self.track_start:
            return f'with J0 at step {st.step}, after tracking started ({self.track_start})'
        return None

    def status_problem(self, st: Any) -> str | None:
        """Why a controller status is not of this run (None: it is)."""
        return self.j0_problem(st) or track_start_problem(self.track_start, st.track_start)

    def gate_status(self, st: Any) -> tuple[Any, gates.Implausible | None]:
        """
        Return (the status, the refusal or None) after the gates.

        The status is without J0 / K0 / J / K when the ones it would initialise from fail the
        gates.
        """
        try:
            if st.J0 is not None:
                self.model.check_initial(st.J0, st.K0)
            if st.J is not None and not self.model.ready:
                self.model.check_initial(st.J, st.K)
            return st, None
        except gates.Implausible as e:
            return replace(st, J0=None, K0=None, J=None, K=None), e

    def take_status(self, st: Any) -> None:
        """
        Take a (gated) controller status of this run: its phase and ``track_start``.

        Realtime: initialise from it at once.
        """
        self.latest_phase = st.phase
        if st.track_start is not None:
            self.track_start = st.track_start
        if self.realtime:
            note = self.init_from_status(st)
            if note:
                self.init_note = note

    def init_from_status(self, st: Any) -> str | None:
        """
        Initialise the model from J0 (probe completed) or from the J and K the controller used.

        The controller's J and K are taken when joining a run in progress (no model yet, or nothing
        processed yet). Returns a note, or None.
        """
        if st.J0 is not None:
            delay = st.delay if st.delay is not None else max(
                0, int(self.cfg['measurement_delay']))
            self.model.set_probe(delay, st.sigma_tau, st.deadband,
                                 getattr(st, 'sigma_x', None))
            self.model.initialise(st.J0, st.K0)
            self.j0_step = st.step
            self.probe_report = (st.sigma_tau, st.deadband)
            return f'initial Jacobian from the probe (controller status step {st.step})'
        joining = not self.model.ready or not self.answered
        if joining and st.phase == TRACK and st.J is not None:
            self.model.initialise(st.J, st.K)
            return f'joined mid-run: Jacobian from the controller status of step {st.step}'
        return None

    # ------------------------------------------------------------------ saved state
    #: what a restarted estimator takes back (:meth:`save_state`): the model (J, K and
    #: their covariances, the probe's noise, delay and dead band) and the run's facts
    SAVED = ('model', 'prev', 'latest_phase', 'track_start', 'j0_step', 'answered',
             'probe_report')

    def save_state(self) -> dict:
        """
        Return the session's state for :class:`core.resume.StateFile` (picklable).

        The model without its rejection counter (the node's) and its configuration (the new
        process's).
        """
        model = dict(vars(self.model))
        model.pop('rejections', None)
        model.pop('cfg', None)
        out = {k: getattr(self, k) for k in self.SAVED if k != 'model'}
        out['model'] = model
        return out

    def load_state(self, state: dict) -> None:
        """
        Continue from :meth:`save_state`.

        The configuration is the same: the state file's fingerprint says so. The model's first
        update pairs only with the measurement saved just before (``prev``): none across the
        restart's gap.
        """
        model = dict(state['model'])
        for k, v in model.items():
            setattr(self.model, k, v)
        for k in self.SAVED:
            if k != 'model' and k in state:
                setattr(self, k, state[k])

    # ------------------------------------------------------------------ steps
    def step(self, k: int, x: np.ndarray, jm: Any, st_prev: Any = None,
             dy_prev: np.ndarray | None = None, has_inputs: bool = True) -> EstimatorAnswer:
        """
        Answer step k from its measurement (``x``, ``jm``: y, tau, velocity).

        Lockstep, the controller status and command of step k-1 come with it (``has_inputs`` False:
        missing).
        """
        if self.realtime:
            return self._step_realtime(k, x, jm)
        res: EstimatorResult | None = None
        init_note, self.init_note = self.init_note, None
        note = None
        if k > 0 and has_inputs:
            init_note = self.init_from_status(st_prev) or init_note
            prev_ok = self.prev is not None and self.prev[0] == k - 1
            if st_prev.phase == TRACK and self.model.ready:
                if prev_ok:
                    res = self.model.update(dy_prev, x - self.prev[1], jm.tau - self.prev[2])
                else:
                    note = f'no measurement {k - 1} to pair with'
        elif k > 0:
            note = f'command or controller status of step {k - 1} missing: no update'
        return self.answer(k, x, jm, res, init_note, note)

    def _step_realtime(self, k: int, x: np.ndarray, jm: Any) -> EstimatorAnswer:
        res = None
        init_note, self.init_note = self.init_note, None
        prev_ok = self.prev is not None and self.prev[0] == k - 1
        if self.model.ready and prev_ok and self.latest_phase == TRACK:
            res = self.model.update(jm.velocity / self.rate, x - self.prev[1],
                                    jm.tau - self.prev[2])
        return self.answer(k, x, jm, res, init_note, None)

    def resync(self, s: int, x: np.ndarray, jm: Any, st_prev: Any, note: str
               ) -> EstimatorAnswer:
        """
        Answer step ``s`` after lost steps, with no update across the gap.

        ``note`` says why. The controller status s-1, when there, may still initialise the model.
        """
        self.answered = True   # the steps before s are passed
        init_note, self.init_note = self.init_note, None
        if st_prev is not None:
            init_note = self.init_from_status(st_prev) or init_note
        return self.answer(s, x, jm, None, init_note, note)

    def answer(self, k: int, x: np.ndarray, jm: Any, res: EstimatorResult | None,
               init_note: str | None, note: str | None) -> EstimatorAnswer:
        """Return the status of step k (and measurement k remembered for the next pair)."""
        code, reason, norm_v = self._said(res, init_note, note)
        self.prev = (k, x, jm.tau)
        self.answered = True
        known = self.track_start is not None
        return EstimatorAnswer(k, code, reason, self.model.revision, self.model.J,
                               self.model.K, norm_v, self.track_start,
                               self.model.delay if known else None)

    def _said(self, res: EstimatorResult | None, init_note: str | None, note: str | None
              ) -> tuple[EstimatorCode, str, float]:
        """
        Return (code, reason, norm_v) of a step.

        They are the update's, else INITIALISED, NO_PAIR or WAITING, with the notes.
        """
        if res is not None:
            code, reason, norm_v = res.code, res.reason, res.norm_v
            extra = '; '.join(t for t in (init_note, note) if t)
            if extra:
                reason = f'{extra}; {reason}'
        elif init_note is not None:
            code, norm_v = EstimatorCode.INITIALISED, 0.0
            reason = f'{init_note}; {note}' if note else init_note
        elif self.model.ready:
            code, norm_v = EstimatorCode.NO_PAIR, 0.0
            reason = note or 'nothing to pair (probe step)'
        else:
            code, norm_v = EstimatorCode.WAITING, 0.0
            reason = 'no initial Jacobian yet' + (f'; {note}' if note else '')
        return code, reason, norm_v
