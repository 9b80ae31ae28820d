"""Non-dimensional <-> SI conversions for a leg of free length L [m] under gravity g [m/s^2].

docs/architecture.md: lengths / L, time * sqrt(g/L), speeds / sqrt(g*L). The one place these
factors live; the SIL and the model exporter convert through here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slipsense.hil_sim.slip.model import check_finite

G_STANDARD = 9.81


@dataclass(frozen=True)
class Units:
    """Scales for one robot: leg_length L [m] > 0, g [m/s^2] > 0."""

    leg_length: float
    g: float = G_STANDARD

    def __post_init__(self) -> None:
        for name in ("leg_length", "g"):
            v = check_finite(name, getattr(self, name))
            if v <= 0:
                raise ValueError(f"{name}: must be > 0, got {v}")
            object.__setattr__(self, name, v)

    @property
    def time_scale(self) -> float:
        """Seconds per non-dimensional time unit, sqrt(L/g)."""
        return math.sqrt(self.leg_length / self.g)

    @property
    def speed_scale(self) -> float:
        """m/s per non-dimensional speed unit, sqrt(g*L)."""
        return math.sqrt(self.g * self.leg_length)

    def time_to_si(self, t) -> np.ndarray:
        return np.asarray(t, dtype=float) * self.time_scale

    def time_from_si(self, t_s) -> np.ndarray:
        return np.asarray(t_s, dtype=float) / self.time_scale

    def speed_to_si(self, v) -> np.ndarray:
        return np.asarray(v, dtype=float) * self.speed_scale

    def speed_from_si(self, v_si) -> np.ndarray:
        return np.asarray(v_si, dtype=float) / self.speed_scale

    def length_to_si(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float) * self.leg_length

    def length_from_si(self, x_m) -> np.ndarray:
        return np.asarray(x_m, dtype=float) / self.leg_length

    def stiffness_to_si(self, beta: float, mass: float) -> float:
        """Leg stiffness k [N/m] = beta*m*g/L for a body of mass [kg]."""
        mass = check_finite("mass", mass)
        if mass <= 0:
            raise ValueError(f"mass: must be > 0, got {mass}")
        return float(beta) * mass * self.g / self.leg_length
