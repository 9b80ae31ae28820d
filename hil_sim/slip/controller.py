"""The paper's Raibert-like test controller: regulate apex energy E = x'^2/2 + y and the ratio
R = y/x' towards a set-point (x'_d, y_d).

Command = the dead-beat command at the set-point + K (s - s_d), s = (E, R), clipped to the command
limits. By default K places the linearized closed loop's eigenvalues at `rate` (0 would be
linearized dead-beat, 1 no correction): K = -B^-1 (A - rate*I), with A = d s_next / d s and
B = d s_next / d command at the set-point, found by central differences on the batch stride map.
The input may be the true or an estimated apex state.
"""

from __future__ import annotations

import numpy as np

from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.deadbeat import deadbeat
from slipsense.hil_sim.slip.model import (
    PHI_TD_MAX,
    PHI_TD_MIN,
    ZETA_TD_MAX,
    ZETA_TD_MIN,
    Failure,
    SlipParams,
    check_finite,
)

_FD = 1e-5

# The paper's test point (the start of its closed-loop runs, the basin's set-point) and the
# set-point the SIL and `slipsense simulate` steer to by default: (x', y), non-dimensional.
TEST_POINT = (1.6, 1.3)
SETPOINT = (1.8, 1.4)


def energy_ratio(xdot, y) -> tuple[np.ndarray, np.ndarray]:
    """(E, R) = (x'^2/2 + y, y/x') of apex states."""
    xdot = np.asarray(xdot, dtype=float)
    y = np.asarray(y, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return 0.5 * xdot * xdot + y, y / xdot


def _apex_from(e, r):
    """Inverse of energy_ratio for x' > 0: y = R x', so x'^2/2 + R x' - E = 0."""
    xdot = -r + np.sqrt(r * r + 2.0 * e)
    return xdot, r * xdot


class ApexController:
    """Policy `controller(stride_index, xdot, y) -> (phi_td, zeta_td)` on arrays of shape (M,).

    params: the robot; (xdot_d, y_d): the set-point apex; rate: closed-loop eigenvalue of the
    linearized (E, R) error per stride, in [0, 1); gain: an explicit 2x2 matrix K (rows phi, zeta;
    columns E, R) instead of the computed one. Raises ValueError if no dead-beat gait exists at
    the set-point.
    """

    def __init__(
        self,
        params: SlipParams,
        xdot_d: float,
        y_d: float,
        rate: float = 0.3,
        gain: np.ndarray | None = None,
    ) -> None:
        self.params = params
        self.xdot_d = check_finite("xdot_d", xdot_d)
        self.y_d = check_finite("y_d", y_d)
        if self.xdot_d <= 0:
            raise ValueError(f"xdot_d: the set-point speed must be > 0, got {self.xdot_d}")
        self.rate = check_finite("rate", rate)
        if not 0.0 <= self.rate < 1.0:
            raise ValueError(f"rate: must lie in [0, 1), got {self.rate}")
        db = deadbeat(params, self.xdot_d, self.y_d)
        if db.failure[0] != Failure.NONE:
            raise ValueError(
                f"setpoint: no dead-beat gait at x' = {self.xdot_d}, y = {self.y_d} "
                f"({Failure(int(db.failure[0])).word})"
            )
        self.phi_d = float(db.phi_td[0])
        self.zeta_d = float(db.zeta_td[0])
        self.e_d, self.r_d = (float(v) for v in energy_ratio(self.xdot_d, self.y_d))
        if gain is None:
            gain = self._placement_gain()
        self.gain = np.asarray(gain, dtype=float)
        if self.gain.shape != (2, 2) or not np.isfinite(self.gain).all():
            raise ValueError(f"gain: need a finite 2x2 matrix, got {self.gain!r}")

    def _placement_gain(self) -> np.ndarray:
        """K = -B^-1 (A - rate I) from central differences of the stride map in (E, R)."""
        e0, r0 = self.e_d, self.r_d
        d = _FD
        # Columns: +E, -E, +R, -R, +phi, -phi, +zeta, -zeta around the set-point.
        es = np.array([e0 + d, e0 - d, e0, e0, e0, e0, e0, e0])
        rs = np.array([r0, r0, r0 + d, r0 - d, r0, r0, r0, r0])
        ph = np.array([0, 0, 0, 0, d, -d, 0, 0]) + self.phi_d
        ze = np.array([0, 0, 0, 0, 0, 0, d, -d]) + self.zeta_d
        xd, y = _apex_from(es, rs)
        b = stride_batch(self.params, xd, y, ph, ze)
        if not b.ok.all():
            raise ValueError("setpoint: the stride map fails next to the set-point gait")
        en, rn = energy_ratio(b.xdot_next, b.y_next)
        s = np.stack((en, rn))
        a_mat = np.stack(((s[:, 0] - s[:, 1]), (s[:, 2] - s[:, 3])), axis=1) / (2 * d)
        b_mat = np.stack(((s[:, 4] - s[:, 5]), (s[:, 6] - s[:, 7])), axis=1) / (2 * d)
        return -np.linalg.solve(b_mat, a_mat - self.rate * np.eye(2))

    def __call__(self, stride_index: int, xdot, y) -> tuple[np.ndarray, np.ndarray]:
        e, r = energy_ratio(xdot, y)
        de, dr = e - self.e_d, r - self.r_d
        phi = self.phi_d + self.gain[0, 0] * de + self.gain[0, 1] * dr
        zeta = self.zeta_d + self.gain[1, 0] * de + self.gain[1, 1] * dr
        return np.clip(phi, PHI_TD_MIN, PHI_TD_MAX), np.clip(zeta, ZETA_TD_MIN, ZETA_TD_MAX)


class FixedCommand:
    """Policy that always gives the same command (for open-loop runs)."""

    def __init__(self, phi_td: float, zeta_td: float) -> None:
        self.phi_td = check_finite("phi_td", phi_td)
        self.zeta_td = check_finite("zeta_td", zeta_td)

    def __call__(self, stride_index: int, xdot, y) -> tuple[np.ndarray, np.ndarray]:
        shape = np.shape(xdot)
        return np.full(shape, self.phi_td), np.full(shape, self.zeta_td)
