"""The damped SLIP's parameters, states, commands, stride results and named failures.

Everything is non-dimensional (docs/architecture.md): lengths / L, time * sqrt(g/L), speeds /
sqrt(g*L). Heights are absolute: y = 0 is the ground datum, and h is the height of the ground under
a touchdown (so a runner on flat ground has h = 0 everywhere).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

# Touchdown command limits. The leg reaches forward (phi_td > pi/2); at phi_td = pi/2 the leg is
# vertical. Inside these limits the leg force at touchdown is positive, so every stance starts.
PHI_TD_MIN = math.pi / 2
PHI_TD_MAX = 2.7
# Preload: the leg is held at zeta_td <= 1 in flight and the spring (rest length 1) released at
# touchdown. Below ZETA_TD_MIN the preload is unrealistic for a real leg.
ZETA_TD_MIN = 0.6
ZETA_TD_MAX = 1.0

# The documented operating range of apex states: the random agreement test, the estimator's
# training set and the controller's basin are stated over it.
XDOT_RANGE = (0.5, 3.0)
Y_RANGE = (1.0, 2.0)

# A stance longer than this (about 8 natural spring periods at the default beta) is "no liftoff".
T_STANCE_MAX = 5.0


class Failure(enum.IntEnum):
    """Why a stride failed. Codes are stable: they go into CSV files, datasets and CAN frames."""

    NONE = 0
    BODY_TOUCHES_GROUND = 1  # zeta*sin(phi) reached 0 in stance
    BOUNCES_BACK = 2  # x' <= 0 at liftoff
    NO_LIFTOFF = 3  # the leg force stayed positive for T_STANCE_MAX
    APEX_BELOW_TOUCHDOWN = 4  # apex height - h <= zeta_td*sin(phi_td): the leg cannot be placed
    COMMAND_OUT_OF_LIMITS = 5  # phi_td or zeta_td outside [PHI_TD_MIN, MAX] x [ZETA_TD_MIN, MAX]
    NO_FLIGHT = 6  # y' <= 0 at liftoff: no apex follows
    INVALID_INPUT = 7  # a non-finite state, command or ground height (batch and rollout paths)
    NO_GAIT = 8  # dead-beat solver: no command inside the limits returns the runner to its apex

    @property
    def word(self) -> str:
        """The lowercase word used in CSV files ("" for NONE)."""
        return "" if self is Failure.NONE else self.name.lower()

    @classmethod
    def from_word(cls, word: str) -> Failure:
        """Inverse of `word`; raises ValueError naming the unknown word."""
        w = word.strip().lower()
        if w in ("", "none"):
            return cls.NONE
        try:
            return cls[w.upper()]
        except KeyError:
            known = ", ".join(f.word for f in cls if f is not cls.NONE)
            raise ValueError(f"unknown failure word {word!r} (known: {known})") from None


def check_finite(name: str, value: float) -> float:
    """Return value as float, or raise ValueError naming the field if it is NaN or infinite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not a number: {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v}")
    return v


@dataclass(frozen=True)
class SlipParams:
    """Non-dimensional SLIP parameters.

    beta = k*L/(m*g) (leg stiffness), c_zeta the radial (leg) damping, c_phi the angular damping.
    The defaults admit a dead-beat gait at the paper's test point x' = 1.6, y = 1.3 with a preload
    zeta_td < 1 (docs/model.md).
    """

    beta: float = 25.0
    c_zeta: float = 0.2
    c_phi: float = 0.02

    def __post_init__(self) -> None:
        for name in ("beta", "c_zeta", "c_phi"):
            object.__setattr__(self, name, check_finite(name, getattr(self, name)))
        if self.beta <= 0:
            raise ValueError(f"beta: must be > 0, got {self.beta}")
        for name in ("c_zeta", "c_phi"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: damping must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class ApexState:
    """The state at the top of a flight: horizontal speed x' and absolute height y."""

    xdot: float
    y: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "xdot", check_finite("xdot", self.xdot))
        object.__setattr__(self, "y", check_finite("y", self.y))


@dataclass(frozen=True)
class TouchdownCommand:
    """Leg angle phi_td (rad, from +x counter-clockwise, in (0, pi)) and preload length zeta_td > 0.

    Physically meaningless values raise; values outside the command limits are accepted here and
    reported as Failure.COMMAND_OUT_OF_LIMITS by the stride.
    """

    phi_td: float
    zeta_td: float

    def __post_init__(self) -> None:
        phi = check_finite("phi_td", self.phi_td)
        zeta = check_finite("zeta_td", self.zeta_td)
        if not 0.0 < phi < math.pi:
            raise ValueError(f"phi_td: must lie in (0, pi), got {phi}")
        if zeta <= 0.0:
            raise ValueError(f"zeta_td: must be > 0, got {zeta}")
        object.__setattr__(self, "phi_td", phi)
        object.__setattr__(self, "zeta_td", zeta)


@dataclass(frozen=True)
class BodyState:
    """Body position and velocity at an event. x is measured from the stride's starting apex."""

    x: float
    y: float
    xdot: float
    ydot: float


@dataclass(frozen=True)
class StrideResult:
    """One stride: apex -> touchdown -> stance -> liftoff -> next apex.

    t_fall is apex to touchdown, t_stance touchdown to liftoff, t_rise liftoff to the next apex.
    On failure the fields the stride never reached are NaN (or None) and `failure` says why.
    """

    t_fall: float
    t_stance: float
    t_rise: float
    touchdown: BodyState | None
    liftoff: BodyState | None
    next_apex: ApexState | None
    failure: Failure
    x_foot: float = math.nan  # foot position, from the starting apex

    @property
    def ok(self) -> bool:
        return self.failure is Failure.NONE


def command_in_limits(phi_td: np.ndarray, zeta_td: np.ndarray) -> np.ndarray:
    """Boolean array: the command lies inside the documented limits (the one rule everyone uses)."""
    return (
        (phi_td >= PHI_TD_MIN)
        & (phi_td <= PHI_TD_MAX)
        & (zeta_td >= ZETA_TD_MIN)
        & (zeta_td <= ZETA_TD_MAX)
    )


def stance_energy(
    params: SlipParams, zeta: np.ndarray, phi: np.ndarray, zeta_d: np.ndarray, phi_d: np.ndarray
) -> np.ndarray:
    """Mechanical energy in stance relative to the foot's height (kinetic + gravity + spring)."""
    kin = 0.5 * (zeta_d**2 + (zeta * phi_d) ** 2)
    return kin + zeta * np.sin(phi) + 0.5 * params.beta * (zeta - 1.0) ** 2
