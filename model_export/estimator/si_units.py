"""`slipsense estimate --units si`: a robot's own measurements in, its apex in SI out.

The model works in non-dimensional units (time * sqrt(g/L), lengths / L, speeds / sqrt(g L));
a robot logs seconds, radians and metres. With the robot's L and g (the model card's robot, or
--robot / --leg-length / --gravity) the durations (t_flight, t_stance, t_stance_prev) are read in
seconds, the touchdown leg lengths (zeta_td, zeta_td_prev) in metres, the angles in radians as
always; the estimates come out in m/s (xdot, xdot_next) and m (y, y_next), the self-calibration's
timing_bias in seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from slipsense.hil_sim.slip.units import Units
from slipsense.model_export.estimator.features import OUTPUTS

TIME_COLUMNS = ("t_flight", "t_stance", "t_stance_prev")
LENGTH_COLUMNS = ("zeta_td", "zeta_td_prev")


@dataclass(frozen=True)
class SiColumns:
    units: Units

    def to_model(self, X: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """SI input columns (named `names`) in the model's units."""
        out = np.array(X, dtype=np.float64, copy=True)
        for k, name in enumerate(names):
            if name in TIME_COLUMNS:
                out[:, k] /= self.units.time_scale
            elif name in LENGTH_COLUMNS:
                out[:, k] /= self.units.leg_length
        return out

    def estimates_to_si(self, est: np.ndarray) -> np.ndarray:
        """(N, 4) estimates in OUTPUTS order, in m/s and m."""
        scale = np.array([self.units.speed_scale if o.startswith("xdot") else self.units.leg_length
                          for o in OUTPUTS])
        return np.asarray(est, dtype=np.float64) * scale

    def time_to_si(self, t: np.ndarray) -> np.ndarray:
        return np.asarray(t, dtype=np.float64) * self.units.time_scale
