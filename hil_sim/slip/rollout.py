"""Multi-stride rollouts of M runners at once under a command policy, with a ground height per
touchdown. Each stride of all runners is one call of the batch stride map."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.model import Failure, SlipParams

# policy(stride_index, xdot, y) -> (phi_td, zeta_td), arrays of shape (M,): the runner's apex
# before that touchdown (NaN for runners that already failed; their commands are ignored).
Policy = Callable[[int, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Rollout:
    """Arrays of shape (M, n_strides); stride i runs from apex i to apex i + 1.

    Times are absolute with t = 0 at the first apex; x is absolute with x = 0 at the first apex;
    y is absolute (ground datum 0). A runner that fails at stride j keeps what stride j reached
    (e.g. its touchdown), is NaN after, and has failure[m, j:] = its failure code; failed_at[m] = j
    (-1 for a runner that never failed).
    """

    xdot: np.ndarray  # apex i, before touchdown i
    y: np.ndarray
    phi_td: np.ndarray
    zeta_td: np.ndarray
    h: np.ndarray  # ground height at touchdown i
    t_fall: np.ndarray
    t_stance: np.ndarray
    t_rise: np.ndarray
    t_apex: np.ndarray
    t_td: np.ndarray
    t_lo: np.ndarray
    x_apex: np.ndarray
    x_foot: np.ndarray
    xdot_next: np.ndarray  # apex i + 1
    y_next: np.ndarray
    failure: np.ndarray  # int8 Failure codes
    failed_at: np.ndarray  # (M,) int

    @property
    def ok(self) -> np.ndarray:
        """(M,) True for runners that completed every stride."""
        return self.failed_at < 0

    @property
    def runner_failure(self) -> np.ndarray:
        """(M,) the Failure code that ended each runner (0 for runners that never failed)."""
        return self.failure[:, -1]

    @property
    def shape(self) -> tuple[int, int]:
        return self.xdot.shape


def rollout(
    params: SlipParams,
    xdot0,
    y0,
    policy: Policy,
    n_strides: int,
    ground=None,
    progress: bool = False,
) -> Rollout:
    """Run M runners (xdot0, y0 of shape (M,), or scalars for M = 1) for n_strides strides.

    ground: None (flat, h = 0) or an array (M, n_strides) of ground heights per touchdown.
    progress: show a tqdm bar over the strides.
    """
    xdot = np.atleast_1d(np.asarray(xdot0, dtype=float)).copy()
    y = np.atleast_1d(np.asarray(y0, dtype=float)).copy()
    if xdot.ndim != 1 or xdot.shape != y.shape:
        raise ValueError(f"xdot0, y0: need equal shapes (M,), got {xdot.shape} and {y.shape}")
    n_strides = int(n_strides)
    if n_strides < 1:
        raise ValueError(f"n_strides: must be >= 1, got {n_strides}")
    m = xdot.size
    if ground is None:
        ground = np.zeros((m, n_strides))
    ground = np.asarray(ground, dtype=float)
    if ground.shape != (m, n_strides):
        raise ValueError(
            f"ground: need shape (M, n_strides) = {(m, n_strides)}, got {ground.shape}"
        )
    if not np.isfinite(ground).all():
        raise ValueError("ground: heights must be finite")

    names = ("xdot", "y", "phi_td", "zeta_td", "t_fall", "t_stance", "t_rise", "t_apex", "t_td",
             "t_lo", "x_apex", "x_foot", "xdot_next", "y_next")
    out = {k: np.full((m, n_strides), np.nan) for k in names}
    failure = np.zeros((m, n_strides), dtype=np.int8)
    failed_at = np.full(m, -1)
    t = np.zeros(m)
    x = np.zeros(m)
    alive = np.isfinite(xdot) & np.isfinite(y)
    failure[~alive, :] = Failure.INVALID_INPUT
    failed_at[~alive] = 0

    steps = range(n_strides)
    if progress:
        from slipsense.progress import bar

        steps = bar(steps, desc="rollout", unit="stride")
    for i in steps:
        xdot = np.where(alive, xdot, np.nan)
        y = np.where(alive, y, np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            phi, zeta = policy(i, xdot, y)
        phi = np.broadcast_to(np.asarray(phi, dtype=float), (m,))
        zeta = np.broadcast_to(np.asarray(zeta, dtype=float), (m,))
        out["xdot"][:, i], out["y"][:, i] = xdot, y
        out["phi_td"][:, i] = np.where(alive, phi, np.nan)
        out["zeta_td"][:, i] = np.where(alive, zeta, np.nan)
        a = np.flatnonzero(alive)
        b = stride_batch(params, xdot[a], y[a], phi[a], zeta[a], ground[a, i])
        out["t_apex"][a, i] = t[a]
        out["x_apex"][a, i] = x[a]
        for k in ("t_fall", "t_stance", "t_rise", "xdot_next", "y_next"):
            out[k][a, i] = getattr(b, k)
        out["x_foot"][a, i] = x[a] + b.x_foot
        out["t_td"][a, i] = t[a] + b.t_fall
        out["t_lo"][a, i] = out["t_td"][a, i] + b.t_stance
        died = a[~b.ok]
        failure[died, i:] = b.failure[~b.ok, None]
        failed_at[died] = i
        alive[died] = False
        t[a] = out["t_lo"][a, i] + b.t_rise
        x[a] = x[a] + b.x_next
        xdot[a], y[a] = b.xdot_next, b.y_next
    return Rollout(**out, h=ground.copy(), failure=failure, failed_at=failed_at)
