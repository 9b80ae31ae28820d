"""A Kalman filter over strides, for a controller that acts on the node's apex estimates.

The node estimates apex i from one stride's three durations. With a jittery switch that estimate's
noise already sits at the bound those durations allow (``estimate_covariance``; docs/sil.md has
the measurement), so what is left to gain lies across strides: the controller knows the command it
gave, and the SLIP stride map carries the filtered apex i-1 forward to a prior for apex i. The
filter fuses that prior with the node's estimate of apex i, then carries the result forward with
command i to the coming apex i+1, which the controller acts on instead of the node's own
prediction. A stride without a usable estimate (lost, or made with a command the robot did not
apply) is carried by the prior alone.

Everything is non-dimensional (hil_sim.slip.units). ``process_std`` is what the stride map gets
wrong per stride, in each of x' and y: the filter's one tuning knob. On a robot the model matches
(the SIL's), a small value averages over many strides; model error, uneven ground and a timing
bias still being learned need a larger one, at the price of less averaging.
"""

from __future__ import annotations

import numpy as np

from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.deadbeat import deadbeat
from slipsense.hil_sim.slip.model import Failure, SlipParams, check_finite

_FD = 1e-6  # central-difference step in x' and y
# The stride map's constant error (a model that is not quite the robot's) is learned as an offset
# per stride: it starts unknown within OFFSET_START_STD and may drift by OFFSET_STD per stride.
OFFSET_START_STD = 0.05
OFFSET_STD = 1e-4

# Edge-noise covariance of (T_s,i-1, T_f,i, T_s,i) per unit of edge variance: the four edges
# (touchdown i-1, liftoff i-1, touchdown i, liftoff i) are independent, and neighbouring
# durations share one edge with opposite signs.
_DURATION_COV = np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 2.0]])


def stride_jacobian(params: SlipParams, apex: np.ndarray, command: tuple[float, float]
                    ) -> tuple[np.ndarray, np.ndarray] | None:
    """(next apex (2,), d next apex / d apex (2, 2)) of one stride from `apex` (x', y) with
    `command` (phi_td, zeta_td), or None when the stride or a neighbour fails."""
    xd = apex[0] + np.array([0.0, _FD, -_FD, 0.0, 0.0])
    y = apex[1] + np.array([0.0, 0.0, 0.0, _FD, -_FD])
    b = stride_batch(params, xd, y, command[0], command[1])
    if not b.ok.all():
        return None
    nxt = np.stack((b.xdot_next, b.y_next), axis=1)
    jac = np.stack((nxt[1] - nxt[2], nxt[3] - nxt[4]), axis=1) / (2.0 * _FD)
    return nxt[0], jac


def estimate_covariance(params: SlipParams, xdot: float, y: float, edge_std: float) -> np.ndarray:
    """Covariance (2, 2) of the best unbiased estimate of apex i from (T_s,i-1, T_f,i, T_s,i) when
    every edge carries independent noise of std `edge_std`, on the dead-beat gait through (x', y).

    The gait is periodic, so the durations are a function g of apex i-1 with Jacobian H (3 x 2),
    apex i = f(apex i-1) with Jacobian F, and the bound is F (H' S^-1 H)^-1 F' (S: the durations'
    noise covariance). Raises ValueError when no dead-beat gait passes through the apex."""
    edge_std = check_finite("edge_std", edge_std)
    if edge_std < 0:
        raise ValueError(f"edge_std: must be >= 0, got {edge_std}")
    db = deadbeat(params, xdot, y)
    if db.failure[0] != Failure.NONE:
        raise ValueError(f"no dead-beat gait at x' = {xdot}, y = {y} "
                         f"({Failure(int(db.failure[0])).word})")
    command = (float(db.phi_td[0]), float(db.zeta_td[0]))
    a = np.array([xdot, xdot + _FD, xdot - _FD, xdot, xdot])
    b = np.array([y, y, y, y + _FD, y - _FD])
    first = stride_batch(params, a, b, *command)
    second = stride_batch(params, first.xdot_next, first.y_next, *command)
    if not (first.ok.all() and second.ok.all()):
        raise ValueError(f"the stride map fails next to the gait at x' = {xdot}, y = {y}")
    durations = np.stack((first.t_stance, first.t_rise + second.t_fall, second.t_stance), axis=1)
    h = np.stack((durations[1] - durations[2], durations[3] - durations[4]), axis=1) / (2 * _FD)
    apex = np.stack((first.xdot_next, first.y_next), axis=1)
    f = np.stack((apex[1] - apex[2], apex[3] - apex[4]), axis=1) / (2 * _FD)
    info = h.T @ np.linalg.solve(_DURATION_COV, h)
    return edge_std**2 * (f @ np.linalg.solve(info, f.T))


class StrideFilter:
    """Fuses the node's estimate of each apex with the stride map's prior from the last one.

    measurement_cov: (2, 2) covariance of the node's estimate (``estimate_covariance``);
    process_std: the stride map's error per stride in x' and y (> 0). Call ``step`` once per
    stride, in order, with None for a stride whose estimate is lost or unusable; ``reset``
    forgets the state."""

    def __init__(self, params: SlipParams, measurement_cov: np.ndarray, process_std: float) -> None:
        self.params = params
        self.measurement_cov = np.asarray(measurement_cov, dtype=float)
        if self.measurement_cov.shape != (2, 2) or not np.isfinite(self.measurement_cov).all():
            raise ValueError(f"measurement_cov: need a finite 2x2 matrix, got "
                             f"{self.measurement_cov!r}")
        self.process_std = check_finite("process_std", process_std)
        if self.process_std <= 0:
            raise ValueError(f"process_std: must be > 0, got {self.process_std}")
        self.offset_std = OFFSET_STD
        self.offset_start_std = OFFSET_START_STD
        self.reset()

    def reset(self) -> None:
        self.index: int | None = None  # the apex the state belongs to
        self.state: np.ndarray | None = None  # filtered apex (x', y) and the map's offset
        self.cov = np.zeros((4, 4))
        self.command: tuple[float, float] | None = None  # the command after that apex

    @property
    def apex(self) -> np.ndarray | None:
        """The filtered apex (x', y) of the last step, None before the first."""
        return None if self.state is None else self.state[:2]

    @property
    def offset(self) -> np.ndarray | None:
        """The learned per-stride offset of the stride map (x', y), None before the first step."""
        return None if self.state is None else self.state[2:]

    def step(self, index: int, estimate: tuple[float, float] | None,
             command: tuple[float, float]) -> tuple[float, float] | None:
        """Take the node's estimate of apex `index` (None: none usable, the prior carries on
        alone) and the command given after it; return the filter's prediction of apex index + 1,
        or None when it has nothing to predict from or the stride map fails there."""
        q = np.diag([self.process_std**2] * 2 + [self.offset_std**2] * 2)
        prior = None
        if self.index == index - 1 and self.state is not None and self.command is not None:
            prior = stride_jacobian(self.params, self.state[:2], self.command)
        if prior is None and estimate is None:
            self.reset()
            return None
        if prior is None:  # no state for the apex before: start from the measurement
            state = np.concatenate((np.asarray(estimate, dtype=float), np.zeros(2)))
            cov = np.zeros((4, 4))
            cov[:2, :2] = self.measurement_cov
            cov += q + np.diag([0.0, 0.0, self.offset_start_std**2, self.offset_start_std**2])
        else:
            assert self.state is not None
            mean, jac = prior
            f = np.eye(4)
            f[:2, :2] = jac
            f[:2, 2:] = np.eye(2)
            state = np.concatenate((mean + self.state[2:], self.state[2:]))
            cov = f @ self.cov @ f.T + q
            if estimate is not None:
                z = np.asarray(estimate, dtype=float)
                gain = cov[:, :2] @ np.linalg.inv(cov[:2, :2] + self.measurement_cov)
                state, cov = state + gain @ (z - state[:2]), cov - gain @ cov[:2, :]
        self.index, self.state, self.cov, self.command = index, state, cov, command
        ahead = stride_jacobian(self.params, state[:2], command)
        if ahead is None:
            return None
        nxt = ahead[0] + state[2:]
        return float(nxt[0]), float(nxt[1])
