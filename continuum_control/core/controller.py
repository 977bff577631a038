"""One controller step (eq. 8-10 and the tension bookkeeping of eq. 6-7).

``ControllerCore.step`` turns a measurement, a reference and the current J and K into
an increment: clip the tip error to ``s_max`` (eq. 9), solve the QP, predict the
tensions. On any bad input or an unsolved QP it holds (``dy = 0``) and says why.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .params import Config, validate
from .qp import ActuationQP, QPBounds, QPResult, QPWeights
from .status import StepCode


@dataclass(frozen=True)
class StepResult:
    """What one step decided: code, reason, increment dy (n,) [m], the clipped tip motion
    dx_cmd (m,) [m] it asked for, and the QP result (None when the QP did not run)."""

    code: StepCode
    reason: str
    dy: np.ndarray
    dx_cmd: np.ndarray
    qp: QPResult | None = None

    @property
    def t_bb_pred(self) -> float:
        """Predicted backbone load (tau_l+ + tau_r+) / 2 [N] (eq. 7)."""
        if self.qp is None or len(self.qp.tau_pred) < 3:
            return float('nan')
        return float(0.5 * (self.qp.tau_pred[1] + self.qp.tau_pred[2]))


def clip_step(dx_d: np.ndarray, s_max: float) -> np.ndarray:
    """eq. 9: dx = min(1, s_max / ||dx_d||) dx_d."""
    nrm = float(np.linalg.norm(dx_d))
    return dx_d if nrm <= s_max else dx_d * (s_max / nrm)


class ControllerCore:
    """The controller without ROS: holds the QP and the previous increment."""

    def __init__(self, cfg: Config | Mapping, m: int = 2):
        self.cfg = cfg if isinstance(cfg, Config) else validate(cfg)
        self.n = self.cfg.n_act
        self.m = m
        self.qp = ActuationQP(self.n, m, eps=float(self.cfg['qp_eps']),
                              max_iter=int(self.cfg['qp_max_iter']))
        self.dy_prev = np.zeros(self.n)
        self.configure(self.cfg)

    def configure(self, cfg: Config) -> None:
        """Take new (validated) live parameters: bounds and weights."""
        self.cfg = cfg
        y0 = cfg.y0
        self.bounds = QPBounds(float(cfg['tau_min']), float(cfg['tau_max']),
                               cfg.arr('dy_min'), cfg.arr('dy_max'),
                               y0 + cfg.arr('travel_min'), y0 + cfg.arr('travel_max'))
        self.weights = QPWeights(float(cfg['lambda_x']), float(cfg['lambda_t']),
                                 float(cfg['lambda_y']), float(cfg['s_max']))

    def hold(self, code: StepCode, reason: str) -> StepResult:
        self.dy_prev = np.zeros(self.n)
        return StepResult(code, reason, np.zeros(self.n), np.zeros(self.m))

    def check_inputs(self, **arrays: tuple[np.ndarray, tuple[int, ...]]) -> str | None:
        """None when every array has its shape and is finite, else the reason."""
        for name, (a, shape) in arrays.items():
            a = np.asarray(a, dtype=float)
            if a.shape != shape:
                return f'{name} has shape {a.shape}, needs {shape}'
            if not np.all(np.isfinite(a)):
                return f'{name} is not finite'
        return None

    def step(self, x: np.ndarray, x_d: np.ndarray, tau: np.ndarray, y: np.ndarray,
             J: np.ndarray, K: np.ndarray) -> StepResult:
        """One control step.

        x, x_d (m,) measured and reference tip [m]; tau (n,) measured tensions [N];
        y (n,) actuator positions [m]; J (m, n) [m/m]; K (n, n) [N/m].
        """
        n, m = self.n, self.m
        why = self.check_inputs(x=(x, (m,)), x_d=(x_d, (m,)), tau=(tau, (n,)), y=(y, (n,)),
                                J=(J, (m, n)), K=(K, (n, n)))
        if why is not None:
            return self.hold(StepCode.HELD_BAD_INPUT, 'bad input: ' + why)
        x, x_d = np.asarray(x, float), np.asarray(x_d, float)
        dx = clip_step(x_d - x, self.weights.s_max)
        res = self.qp.solve(np.asarray(J, float), np.asarray(K, float), dx,
                            np.asarray(tau, float), np.asarray(y, float), self.dy_prev,
                            self.bounds, self.weights)
        self.dy_prev = res.dy.copy()
        return StepResult(res.code, res.reason, res.dy, dx, res)
