"""The SLIP equations of DESIGN.md section 2, written once and shared by both integrators.

Stance state s = (zeta, phi, zeta', phi') about the foot; every function works on scalars or on
arrays (a leading axis of 4 for the state), so the reference (one stride) and the batch path (N
strides) evaluate the very same expressions.
"""

from __future__ import annotations

import numpy as np

from hil_sim.model import SlipParams


def stance_rhs(params: SlipParams, s: np.ndarray) -> np.ndarray:
    """d/dt (zeta, phi, zeta', phi') in stance (polar about the foot, with the 1/zeta factors)."""
    zeta, phi, zd, pd = s[0], s[1], s[2], s[3]
    zdd = -params.beta * (zeta - 1.0) - np.sin(phi) + zeta * pd * pd - params.c_zeta * zd
    pdd = (-2.0 * zd * pd - np.cos(phi)) / zeta - params.c_phi * pd
    return np.stack((zd, pd, zdd, pdd))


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


def fall(y_apex: np.ndarray, h: np.ndarray, phi_td: np.ndarray, zeta_td: np.ndarray):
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


def polar_to_cartesian(s: np.ndarray):
    """(x, y, x', y') of the body relative to the foot from the stance state."""
    zeta, phi, zd, pd = s[0], s[1], s[2], s[3]
    c, sn = np.cos(phi), np.sin(phi)
    return zeta * c, zeta * sn, zd * c - zeta * pd * sn, zd * sn + zeta * pd * c
