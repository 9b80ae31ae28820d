"""The SLIP equations of docs/architecture.md, written once for both integrators.

Stance state s = (zeta, phi, zeta', phi') about the foot: the contract's polar equations, used by
the reference. The batch integrator steps the same equations written in Cartesian coordinates
about the foot, u = (X, Y, X', Y') = body - foot: per unit mass the leg force
F = beta*(1 - zeta) - c_zeta*zeta' along the leg, the angular damping -c_phi*zeta*phi' across it,
and gravity. That form needs no sin/cos, which are most of the cost of a numpy step;
tests/slip/test_model_energy.py checks that both are Newton's law with these forces. Every function
works on scalars or on arrays with a leading state axis of 4; the Cartesian ones also on a tuple
of 4 Python floats, through the same arithmetic (the batch integrator's one-stride path).
"""

from __future__ import annotations

import math

import numpy as np

from slipsense.hil_sim.slip.model import SlipParams


def stance_rhs(params: SlipParams, s: np.ndarray) -> np.ndarray:
    """d/dt (zeta, phi, zeta', phi') in stance (polar about the foot, with the 1/zeta factors)."""
    zeta, phi, zd, pd = s[0], s[1], s[2], s[3]
    zdd = -params.beta * (zeta - 1.0) - np.sin(phi) + zeta * pd * pd - params.c_zeta * zd
    pdd = (-2.0 * zd * pd - np.cos(phi)) / zeta - params.c_phi * pd
    return np.array((zd, pd, zdd, pdd))  # np.stack costs more than the physics for one stride


def leg_force(params: SlipParams, s: np.ndarray) -> np.ndarray:
    """Axial leg force beta*(1 - zeta) - c_zeta*zeta'; liftoff when it falls to 0."""
    return params.beta * (1.0 - s[0]) - params.c_zeta * s[2]


def leg_force_rate(params: SlipParams, s: np.ndarray, ds: np.ndarray) -> np.ndarray:
    """d/dt of leg_force, given the state derivative ds = stance_rhs(s)."""
    return -params.beta * ds[0] - params.c_zeta * ds[2]


def body_height(s: np.ndarray) -> np.ndarray:
    """Body height above the foot, zeta*sin(phi); the body touches the ground when it reaches 0."""
    return s[0] * np.sin(s[1])


def body_height_rate(s: np.ndarray, ds: np.ndarray) -> np.ndarray:
    return ds[0] * np.sin(s[1]) + s[0] * np.cos(s[1]) * ds[1]


def fall(
    y_apex: np.ndarray, h: np.ndarray, phi_td: np.ndarray, zeta_td: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form flight from apex to touchdown (x'' = 0, y'' = -1).

    Returns (drop, t_fall, ydot_td) where drop = apex height above the touchdown height; t_fall
    and ydot_td are NaN where drop <= 0 (apex below touchdown).
    """
    drop = y_apex - h - zeta_td * np.sin(phi_td)
    with np.errstate(invalid="ignore"):
        t_fall = np.where(drop > 0, np.sqrt(np.where(drop > 0, drop, np.nan) * 2.0), np.nan)
    return drop, t_fall, -t_fall


def touchdown_polar(
    xdot: np.ndarray, ydot: np.ndarray, phi_td: np.ndarray, zeta_td: np.ndarray
) -> np.ndarray:
    """Stance state at touchdown from the flight velocity: project it on the leg's polar frame."""
    c, s = np.cos(phi_td), np.sin(phi_td)
    zd = xdot * c + ydot * s
    pd = (-xdot * s + ydot * c) / zeta_td
    return np.stack(np.broadcast_arrays(zeta_td, phi_td, zd, pd)).astype(float)


def polar_to_cartesian(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, x', y') of the body relative to the foot from the stance state."""
    zeta, phi, zd, pd = s[0], s[1], s[2], s[3]
    c, sn = np.cos(phi), np.sin(phi)
    return zeta * c, zeta * sn, zd * c - zeta * pd * sn, zd * sn + zeta * pd * c


# --- Cartesian form about the foot, u = (X, Y, X', Y'), for the batch integrator ---------------


def polar_state_to_cartesian(s: np.ndarray) -> np.ndarray:
    """u = (X, Y, X', Y') from the polar stance state s."""
    return np.stack(polar_to_cartesian(s))


def cartesian_to_polar(u: np.ndarray) -> np.ndarray:
    """The polar stance state s from u (phi in (-pi, pi])."""
    x, y, xd, yd = u[0], u[1], u[2], u[3]
    zeta = np.hypot(x, y)
    return np.stack((zeta, np.arctan2(y, x), (x * xd + y * yd) / zeta, (x * yd - y * xd) / zeta**2))


def _radial(params: SlipParams, u) -> tuple:
    """(1/zeta, zeta', leg force F, tangential speed zeta*phi').

    Plain arithmetic: u's components may be floats (one stride, no numpy call overhead) or
    arrays (a batch); the operations and their order, hence the rounding, are the same.
    """
    x, y, xd, yd = u[0], u[1], u[2], u[3]
    r2 = x * x + y * y
    # Both square roots are correctly rounded: the float and the array path give the same bits.
    zeta = math.sqrt(r2) if isinstance(r2, float) else np.sqrt(r2)
    inv = 1.0 / zeta
    zd = (x * xd + y * yd) * inv
    force = params.beta * (1.0 - zeta) - params.c_zeta * zd
    return inv, zd, force, (x * yd - y * xd) * inv


def stance_rhs_cartesian(params: SlipParams, u) -> tuple:
    """du/dt: a = F e_r - c_phi*(zeta*phi') e_t - (0, 1), e_r = (X, Y)/zeta, e_t = (-Y, X)/zeta.

    u: 4 components, floats or arrays of shape (N,) (a (4, N) array works too); returns the
    4 derivative components as a tuple of the same kind. A float u with zeta = 0 raises
    ZeroDivisionError where arrays give inf.
    """
    x, y = u[0], u[1]
    inv, _, force, vt = _radial(params, u)
    # In place where the left side is a fresh array (on floats these just rebind).
    force *= inv  # F/zeta
    vt *= params.c_phi * inv  # c_phi*phi'
    ax = force * x
    ax += vt * y
    ay = force * y
    ay -= vt * x
    ay -= 1.0
    return u[2], u[3], ax, ay


def leg_force_cartesian(params: SlipParams, u):
    return _radial(params, u)[2]


def leg_force_rate_cartesian(params: SlipParams, u, du):
    """dF/dt = -beta*zeta' - c_zeta*zeta'', zeta'' = a.e_r + (zeta*phi')^2/zeta."""
    inv, zd, _, vt = _radial(params, u)
    zdd = (u[0] * du[2] + u[1] * du[3]) * inv + vt * vt * inv
    return -params.beta * zd - params.c_zeta * zdd


def body_height_cartesian(u):
    return u[1]


def body_height_rate_cartesian(u, du):
    return du[1]
