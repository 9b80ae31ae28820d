"""Dead-beat gaits: the touchdown command that returns a runner to the same apex in one stride.

For each apex state (x', y) solve stride(x', y; phi_td, zeta_td) = (x', y), a 2x2 root find, with
a vectorized damped Newton iteration on the batch stride map (forward-difference Jacobian). Points
where no command inside the limits solves it get Failure.NO_GAIT.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.model import (
    PHI_TD_MAX,
    PHI_TD_MIN,
    ZETA_TD_MAX,
    ZETA_TD_MIN,
    Failure,
    SlipParams,
)

# Starting guesses tried in turn for points not yet solved (typical gaits of the default robot).
GUESSES = ((1.95, 0.92), (1.85, 0.85), (2.1, 0.95), (1.75, 0.75), (2.3, 0.98))
TOL = 1e-12  # on the apex residual
FD_STEP = 1e-6
MAX_IT = 30


@dataclass(frozen=True)
class DeadbeatResult:
    """Arrays of shape (N,): the command, the Failure code (NO_GAIT where none), the residual."""

    phi_td: np.ndarray
    zeta_td: np.ndarray
    failure: np.ndarray
    residual: np.ndarray  # max |apex after one stride - apex|, NaN where no gait

    @property
    def ok(self) -> np.ndarray:
        return self.failure == Failure.NONE


def _residual(params, xdot, y, h, phi, zeta) -> np.ndarray:
    b = stride_batch(params, xdot, y, phi, zeta, h)
    return np.stack((b.xdot_next - xdot, b.y_next - y))


def _clip(phi, zeta):
    return np.clip(phi, PHI_TD_MIN, PHI_TD_MAX), np.clip(zeta, ZETA_TD_MIN, ZETA_TD_MAX)


def _newton(params, xdot, y, h, phi, zeta):
    """Damped Newton from (phi, zeta); returns the final command and residual norm per point."""
    r = _residual(params, xdot, y, h, phi, zeta)
    norm = np.abs(r).max(axis=0)
    for _ in range(MAX_IT):
        act = np.flatnonzero(np.isfinite(norm) & (norm > TOL))
        if act.size == 0:
            break
        xa, ya, ha, pa, za = xdot[act], y[act], h[act], phi[act], zeta[act]
        # Both Jacobian columns in one batch call; step back from the upper limits.
        dp = np.where(pa + FD_STEP > PHI_TD_MAX, -FD_STEP, FD_STEP)
        dz = np.where(za + FD_STEP > ZETA_TD_MAX, -FD_STEP, FD_STEP)
        rr = _residual(params, np.tile(xa, 2), np.tile(ya, 2), np.tile(ha, 2),
                       np.concatenate((pa + dp, pa)), np.concatenate((za, za + dz)))
        n = act.size
        r0 = r[:, act]
        jac = np.empty((n, 2, 2))
        jac[:, :, 0] = ((rr[:, :n] - r0) / dp).T
        jac[:, :, 1] = ((rr[:, n:] - r0) / dz).T
        ok = np.isfinite(jac).all(axis=(1, 2)) & (np.abs(np.linalg.det(jac)) > 1e-14)
        step = np.zeros((n, 2))
        if ok.any():
            step[ok] = -np.linalg.solve(jac[ok], r0.T[ok][..., None])[..., 0]
        # Backtrack per point until the residual shrinks (or give up on that point this round).
        lam = np.ones(n)
        done = ~ok
        for _ in range(8):
            todo = np.flatnonzero(~done)
            if todo.size == 0:
                break
            lt = lam[todo]
            pc, zc = _clip(pa[todo] + lt * step[todo, 0], za[todo] + lt * step[todo, 1])
            rc = _residual(params, xa[todo], ya[todo], ha[todo], pc, zc)
            nc = np.abs(rc).max(axis=0)
            better = np.isfinite(nc) & (nc < norm[act[todo]])
            sel = act[todo[better]]
            phi[sel], zeta[sel] = pc[better], zc[better]
            r[:, sel] = rc[:, better]
            norm[sel] = nc[better]
            done[todo[better]] = True
            lam[todo[~better]] *= 0.5
        stalled = act[~done]
        norm[stalled] = np.inf  # no descent: give this guess up
    return phi, zeta, norm


def deadbeat(params: SlipParams, xdot, y, h=0.0) -> DeadbeatResult:
    """Dead-beat commands for apex states (xdot, y) on ground height h, broadcast to (N,)."""
    xdot, y, h = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (xdot, y, h))
    xdot, y, h = (np.ascontiguousarray(v) for v in np.broadcast_arrays(xdot, y, h))
    if xdot.ndim != 1:
        raise ValueError(f"deadbeat: arguments must broadcast to (N,), got {xdot.shape}")
    n = xdot.size
    phi = np.full(n, np.nan)
    zeta = np.full(n, np.nan)
    norm = np.full(n, np.inf)
    finite = np.isfinite(xdot) & np.isfinite(y) & np.isfinite(h)
    for g_phi, g_zeta in GUESSES:
        todo = np.flatnonzero(finite & ~(norm <= TOL))
        if todo.size == 0:
            break
        p, z, nr = _newton(params, xdot[todo], y[todo], h[todo],
                           np.full(todo.size, g_phi), np.full(todo.size, g_zeta))
        found = nr <= TOL
        phi[todo[found]], zeta[todo[found]], norm[todo[found]] = p[found], z[found], nr[found]
    ok = norm <= TOL
    failure = np.where(ok, Failure.NONE, Failure.NO_GAIT).astype(np.int8)
    failure[~finite] = Failure.INVALID_INPUT
    nan = np.where(ok, 1.0, np.nan)
    return DeadbeatResult(phi * nan, zeta * nan, failure, np.where(ok, norm, np.nan))
