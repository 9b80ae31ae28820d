"""Batch stride map: N strides at once, vectorized numpy.

Flight is closed form. Stance uses a fixed-step 8th-order Runge-Kutta (the Dormand-Prince 8(5,3)
tableau that scipy's DOP853 uses, without step control) on all strides still in stance, on the
stance equations in their Cartesian form about the foot (hil_sim.dynamics: the same physics with
no sin/cos in the inner loop). At the step in which an event function changes sign, a bracketed
Newton iteration on the length of a fresh RK step from the step's start, begun at a cubic Hermite
guess, locates the event to ~1e-13 in time. The integration error at STEP is about 3e-11 over the
documented ranges (tests/test_model_batch.py compares with the polar reference). Events are solved
after the stepping loop, in one vectorized call per event kind.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields

import numpy as np

# scipy's own DOP853 tableau (a private module, pinned scipy): not a hand-copied coefficient table.
from scipy.integrate._ivp import dop853_coefficients as _dop

from hil_sim import dynamics as dyn
from hil_sim.model import T_STANCE_MAX, Failure, SlipParams, command_in_limits

STEP = 1.0 / 32  # divides T_STANCE_MAX exactly; error ~3e-11, the reference's own level
_NS = _dop.N_STAGES
# The tableau's nonzero entries: (stage j, coefficient) lists, one per stage, and for the update.
_A_NZ = [[(int(j), float(_dop.A[i, j])) for j in np.flatnonzero(_dop.A[i, :i])] for i in range(_NS)]
_B_NZ = [(int(j), float(_dop.B[j])) for j in np.flatnonzero(_dop.B)]
_NEWTON_MAX_IT = 40
# Threads for large batches: the project's machines have 2 cores. Below 2*_MIN_CHUNK strides
# one thread is faster.
WORKERS = min(2, os.cpu_count() or 1)
_MIN_CHUNK = 2048
_NEWTON_TOL = 1e-13


@dataclass(frozen=True)
class BatchStrides:
    """Per-stride float64 arrays of shape (N,) and int8 failure codes.

    x positions are measured from each stride's starting apex; y is absolute. Quantities past the
    event at which a stride failed are NaN (e.g. a stride whose body touches the ground keeps t_fall
    and its touchdown state; the next apex is NaN for every failed stride), and `failure` says why.
    """

    t_fall: np.ndarray
    t_stance: np.ndarray
    t_rise: np.ndarray
    xdot_next: np.ndarray
    y_next: np.ndarray
    x_next: np.ndarray  # horizontal distance apex to next apex
    x_td: np.ndarray
    y_td: np.ndarray
    xdot_td: np.ndarray
    ydot_td: np.ndarray
    x_foot: np.ndarray
    x_lo: np.ndarray
    y_lo: np.ndarray
    xdot_lo: np.ndarray
    ydot_lo: np.ndarray
    zeta_lo: np.ndarray
    phi_lo: np.ndarray
    failure: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return self.failure == Failure.NONE

    def __len__(self) -> int:
        return len(self.failure)

    def take(self, index) -> BatchStrides:
        """The strides selected by an index or mask, as a new BatchStrides."""
        return BatchStrides(**{f.name: getattr(self, f.name)[index] for f in fields(self)})


def _rk_step(params: SlipParams, s: np.ndarray, dt) -> np.ndarray:
    """One 8th-order RK step of length dt (scalar or per-stride array) for states s (4, n)."""
    k = np.empty((_NS,) + s.shape)
    dyn.stance_rhs_cartesian(params, s, out=k[0])
    for i, terms in enumerate(_A_NZ[1:], start=1):
        dyn.stance_rhs_cartesian(params, _combine(terms, k, dt, s), out=k[i])
    return _combine(_B_NZ, k, dt, s)


def _combine(terms, k, dt, s) -> np.ndarray:
    """s + dt * sum_j a_j k_j over the tableau's nonzero entries, accumulated in place.

    Plain numpy on purpose: BLAS axpy threads on large vectors and loses badly on a busy machine.
    With a scalar dt it is folded into the coefficients.
    """
    scalar = np.ndim(dt) == 0
    c = dt if scalar else 1.0
    (j0, a0), rest = terms[0], terms[1:]
    acc = k[j0] * (a0 * c)
    tmp = np.empty_like(acc)
    for j, a in rest:
        np.multiply(k[j], a * c, out=tmp)
        acc += tmp
    if not scalar:
        acc *= dt
    acc += s
    return acc


def _hermite_guess(dt: float, g0, g1, r0, r1):
    """Root in [0, dt] of the cubic Hermite interpolant of g (values g0, g1; slopes r0, r1).

    A guess good to about (dt*omega)^4 of the step, so the RK Newton below needs one or two
    iterations instead of five.
    """
    tau = dt * g0 / (g0 - g1)
    for _ in range(4):
        x = tau / dt
        h00, h10 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x
        h01, h11 = -2 * x**3 + 3 * x**2, x**3 - x**2
        val = h00 * g0 + h10 * dt * r0 + h01 * g1 + h11 * dt * r1
        d = ((6 * x**2 - 6 * x) * (g0 - g1) + (3 * x**2 - 4 * x + 1) * dt * r0
             + (3 * x**2 - 2 * x) * dt * r1) / dt
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.clip(tau - val / d, 0.0, dt)
        tau = np.where(np.isfinite(tau), tau, dt * g0 / (g0 - g1))
    return tau


def _locate(params: SlipParams, s0: np.ndarray, s1: np.ndarray, dt: float, g, g_rate, g0, g1):
    """Time tau in (0, dt] and state where g crosses from g0 > 0 (at s0) to g1 <= 0 (at s1).

    Bracketed Newton on the length of one RK step from s0, from a Hermite-interpolated guess.
    """
    a = np.zeros_like(g0)
    b = np.full_like(g0, dt)
    rate0 = g_rate(s0, dyn.stance_rhs_cartesian(params, s0))
    rate1 = g_rate(s1, dyn.stance_rhs_cartesian(params, s1))
    tau = _hermite_guess(dt, g0, g1, rate0, rate1)
    state = np.empty_like(s0)
    todo = np.arange(g0.size)
    for _ in range(_NEWTON_MAX_IT):
        st = _rk_step(params, s0[:, todo], tau[todo])
        gv = g(st)
        pos = gv > 0
        a[todo] = np.where(pos, tau[todo], a[todo])
        b[todo] = np.where(pos, b[todo], tau[todo])
        with np.errstate(divide="ignore", invalid="ignore"):
            cand = tau[todo] - gv / g_rate(st, dyn.stance_rhs_cartesian(params, st))
        inside = (cand >= a[todo]) & (cand <= b[todo])
        new = np.where(inside, cand, 0.5 * (a[todo] + b[todo]))
        # A converged stride keeps its state (within _NEWTON_TOL of the event) and leaves the
        # iteration, so its result does not depend on the other strides in the batch.
        conv = np.abs(new - tau[todo]) < _NEWTON_TOL
        state[:, todo[conv]] = st[:, conv]
        tau[todo[~conv]] = new[~conv]
        todo = todo[~conv]
        if todo.size == 0:
            break
    if todo.size:
        state[:, todo] = _rk_step(params, s0[:, todo], tau[todo])
    return tau, state


def _stance_batch(params: SlipParams, s0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate stances from Cartesian states s0 (4, n) about the foot to their first event.

    Returns (t, Cartesian state (4, n), failure); NaN where the stance did not lift off.

    Steps all strides still in stance together; the brackets found are solved at the end, in one
    vectorized call per event kind, so the cost per event is not paid step by step.
    """
    n = s0.shape[1]
    fail = np.full(n, Failure.NO_LIFTOFF, dtype=np.int8)
    idx = np.arange(n)
    s = s0.copy()
    f_prev = dyn.leg_force_cartesian(params, s)
    h_prev = dyn.body_height_cartesian(s)
    # Per bracketed stride: step start time, state at step start, event values at both ends.
    t_br = np.full(n, np.nan)
    s_br = np.full((4, n), np.nan)
    s_br1 = np.full((4, n), np.nan)
    g_br = np.full((4, n), np.nan)  # f0, f1, h0, h1
    n_steps = int(round(T_STANCE_MAX / STEP))
    for k in range(n_steps):
        if idx.size == 0:
            break
        s_new = _rk_step(params, s, STEP)
        f_new = dyn.leg_force_cartesian(params, s_new)
        h_new = dyn.body_height_cartesian(s_new)
        # A non-finite state only if zeta collapsed to 0 within one step: the body hit the ground.
        h_new[~np.isfinite(s_new).all(axis=0)] = -np.inf
        hit = (f_new <= 0) | (h_new <= 0)
        if hit.any():
            where = idx[hit]
            t_br[where] = k * STEP
            s_br[:, where] = s[:, hit]
            s_br1[:, where] = s_new[:, hit]
            g_br[:, where] = np.stack((f_prev[hit], f_new[hit], h_prev[hit], h_new[hit]))
            keep = ~hit
            idx, s, f_prev, h_prev = idx[keep], s_new[:, keep], f_new[keep], h_new[keep]
        else:
            s, f_prev, h_prev = s_new, f_new, h_new

    t_ev = np.full(n, np.nan)
    s_ev = np.full((4, n), np.nan)
    tau_lo = np.full(n, np.inf)
    tau_body = np.full(n, np.inf)
    lo = np.flatnonzero(g_br[1] <= 0)
    if lo.size:
        tau_lo[lo], s_ev[:, lo] = _locate(
            params, s_br[:, lo], s_br1[:, lo], STEP,
            lambda st: dyn.leg_force_cartesian(params, st),
            lambda st, ds: dyn.leg_force_rate_cartesian(params, st, ds),
            g_br[0, lo], g_br[1, lo],
        )
    body = np.flatnonzero(np.isfinite(g_br[3]) & (g_br[3] <= 0))
    if body.size:
        tau_body[body], _ = _locate(
            params, s_br[:, body], s_br1[:, body], STEP,
            dyn.body_height_cartesian, dyn.body_height_rate_cartesian,
            g_br[2, body], g_br[3, body],
        )
    tau_body[g_br[3] == -np.inf] = 0.0
    hit = np.isfinite(t_br)
    body_first = hit & (tau_body <= tau_lo)
    lifted = hit & ~body_first
    fail[body_first] = Failure.BODY_TOUCHES_GROUND
    fail[lifted] = Failure.NONE
    t_ev[lifted] = t_br[lifted] + tau_lo[lifted]
    s_ev[:, ~lifted] = np.nan
    return t_ev, s_ev, fail


def _as_batch(**arrays) -> dict[str, np.ndarray]:
    out = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float)) for v in arrays.values()))
    if out[0].ndim != 1:
        raise ValueError(f"stride_batch: arguments must broadcast to (N,), got {out[0].shape}")
    return dict(zip(arrays, out, strict=True))


def _stance_threads(
    params: SlipParams, s0: np.ndarray, workers: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_stance_batch on `workers` column chunks at once: numpy releases the GIL in its loops."""
    n = s0.shape[1]
    if workers <= 1 or n < 2 * _MIN_CHUNK:
        return _stance_batch(params, s0)
    from concurrent.futures import ThreadPoolExecutor

    chunks = np.array_split(np.arange(n), min(workers, n // _MIN_CHUNK))
    with ThreadPoolExecutor(len(chunks)) as pool:
        parts = list(pool.map(lambda c: _stance_batch(params, s0[:, c]), chunks))
    return tuple(np.concatenate([p[i] for p in parts], axis=-1) for i in range(3))


def stride_batch(
    params: SlipParams, xdot, y, phi_td, zeta_td, h=0.0, workers: int = WORKERS
) -> BatchStrides:
    """Strides from apex states (xdot, y) under commands (phi_td, zeta_td) onto ground heights h.

    All arguments broadcast to shape (N,). Non-finite inputs give Failure.INVALID_INPUT, commands
    outside the limits (angles outside (0, pi) included) Failure.COMMAND_OUT_OF_LIMITS.
    workers: threads for large batches (results do not depend on it).
    """
    a = _as_batch(xdot=xdot, y=y, phi_td=phi_td, zeta_td=zeta_td, h=h)
    xdot, y, phi, zeta, hh = a["xdot"], a["y"], a["phi_td"], a["zeta_td"], a["h"]
    n = xdot.size
    out = {f.name: np.full(n, np.nan) for f in fields(BatchStrides)}
    failure = np.zeros(n, dtype=np.int8)

    finite = np.isfinite(xdot) & np.isfinite(y) & np.isfinite(phi) & np.isfinite(zeta)
    finite &= np.isfinite(hh)
    failure[~finite] = Failure.INVALID_INPUT
    with np.errstate(invalid="ignore"):
        bad_cmd = finite & ~command_in_limits(phi, zeta)
    failure[bad_cmd] = Failure.COMMAND_OUT_OF_LIMITS
    go = failure == Failure.NONE
    with np.errstate(invalid="ignore"):
        drop, t_fall, ydot_td = dyn.fall(y, hh, phi, zeta)
        low = go & ~(drop > 0)
    failure[low] = Failure.APEX_BELOW_TOUCHDOWN
    go &= ~low

    out["t_fall"][go] = t_fall[go]
    out["x_td"][go] = xdot[go] * t_fall[go]
    out["y_td"][go] = y[go] - drop[go]
    out["xdot_td"][go] = xdot[go]
    out["ydot_td"][go] = ydot_td[go]
    out["x_foot"][go] = out["x_td"][go] - zeta[go] * np.cos(phi[go])

    gi = np.flatnonzero(go)
    s0 = dyn.polar_state_to_cartesian(dyn.touchdown_polar(xdot[gi], ydot_td[gi], phi[gi], zeta[gi]))
    t_st, u_lo, f_st = _stance_threads(params, s0, workers)
    failure[gi] = f_st
    lifted = gi[f_st == Failure.NONE]
    u_lo = u_lo[:, f_st == Failure.NONE]
    rx, ry, vx, vy = u_lo
    s_lo = dyn.cartesian_to_polar(u_lo)
    out["t_stance"][lifted] = t_st[f_st == Failure.NONE]
    out["x_lo"][lifted] = out["x_foot"][lifted] + rx
    out["y_lo"][lifted] = hh[lifted] + ry
    out["xdot_lo"][lifted] = vx
    out["ydot_lo"][lifted] = vy
    out["zeta_lo"][lifted] = s_lo[0]
    out["phi_lo"][lifted] = s_lo[1]
    back = vx <= 0
    failure[lifted[back]] = Failure.BOUNCES_BACK
    down = ~back & (vy <= 0)
    failure[lifted[down]] = Failure.NO_FLIGHT

    ok = failure == Failure.NONE
    out["t_rise"][ok] = out["ydot_lo"][ok]
    out["xdot_next"][ok] = out["xdot_lo"][ok]
    out["y_next"][ok] = out["y_lo"][ok] + 0.5 * out["ydot_lo"][ok] ** 2
    out["x_next"][ok] = out["x_lo"][ok] + out["xdot_lo"][ok] * out["t_rise"][ok]
    out["failure"] = failure
    return BatchStrides(**out)
