"""Batch stride map: N strides at once, vectorized numpy.

Flight is closed form. Stance uses a fixed-step 8th-order Runge-Kutta (the Dormand-Prince 8(5,3)
tableau that scipy's DOP853 uses, without step control) on all strides still in stance, on the
stance equations in their Cartesian form about the foot (slip.dynamics: the same physics with
no sin/cos in the inner loop). At the step in which an event function changes sign, a bracketed
Newton iteration on the length of a fresh RK step from the step's start, begun at a cubic Hermite
guess, locates the event to ~1e-13 in time. The integration error at STEP is about 3e-11 over the
documented ranges (tests/slip/test_model_batch.py compares with the polar reference). Events are
solved after the stepping loop, in one vectorized call per event kind.

Up to SMALL_N strides (the SIL's one stride per closed-loop step) go one by one on Python floats:
numpy's per-call overhead would cost ~30 ms a stride. The RK step, the right-hand side, the event
functions, the Hermite guess and the Newton update are the same code on floats and on arrays, the
same operations in the same order, so both paths give the same bits
(tests/slip/test_model_batch_small.py).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields

import numpy as np

# scipy's own DOP853 tableau (a private module, pinned scipy): not a hand-copied coefficient table.
from scipy.integrate._ivp import dop853_coefficients as _dop

from slipsense.hil_sim.slip import dynamics as dyn
from slipsense.hil_sim.slip.model import T_STANCE_MAX, Failure, SlipParams, command_in_limits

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
# Up to this many stances go one by one on Python floats (~1 ms each): numpy's per-call overhead
# makes a vectorized step cost about the same for 1 stride as for 50.
SMALL_N = 16
_N_STEPS = int(round(T_STANCE_MAX / STEP))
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


def _rk_step(params: SlipParams, s, dt):
    """One 8th-order RK step of length dt for the state s.

    s: a tuple of 4 Python floats (one stride; dt a float), or an array (4, n) (dt a float or a
    per-stride array); the result has the same kind. One code for both: the same arithmetic in
    the same order, so the same bits.
    """
    stages, update = _STEP_TABLEAU if dt is STEP else _scaled_tableau(dt)
    rhs = dyn.stance_rhs_cartesian
    if isinstance(s, np.ndarray):  # stage derivatives as (4, n) blocks for _combine
        k = np.empty((_NS,) + s.shape)
        np.stack(rhs(params, s), out=k[0])
        for i, terms in enumerate(stages, start=1):
            np.stack(rhs(params, _combine(terms, k, s)), out=k[i])
    else:
        k = [rhs(params, s)]
        for terms in stages:
            k.append(rhs(params, _combine(terms, k, s)))
    return _combine(update, k, s)


def _scaled_tableau(dt) -> tuple[list, list]:
    """The tableau's nonzero entries times dt, as (first (j, c), the other (j, c) pairs): one
    such for each stage 1.., and one for the update."""
    def split(pairs):
        return pairs[0], pairs[1:]

    return ([split([(j, a * dt) for j, a in t]) for t in _A_NZ[1:]],
            split([(j, a * dt) for j, a in _B_NZ]))


def _combine(terms, k, s):
    """s + sum_j c_j k_j over the (j, c_j = a_j dt) pairs of terms = (first, rest), in order.

    Arrays (4, n): one in-place numpy call per term on the whole block (plain numpy on purpose:
    BLAS axpy threads on large vectors and loses badly on a busy machine). Floats: the same sums
    component by component, unrolled, so one stride pays no numpy call at all.
    """
    (j0, c), rest = terms
    if isinstance(s, np.ndarray):
        acc = k[j0] * c
        tmp = np.empty_like(acc)
        for j, c in rest:
            np.multiply(k[j], c, out=tmp)
            acc += tmp
        acc += s
        return acc
    k0, k1, k2, k3 = k[j0]
    acc0, acc1, acc2, acc3 = k0 * c, k1 * c, k2 * c, k3 * c
    for j, c in rest:
        k0, k1, k2, k3 = k[j]
        acc0 += k0 * c
        acc1 += k1 * c
        acc2 += k2 * c
        acc3 += k3 * c
    return acc0 + s[0], acc1 + s[1], acc2 + s[2], acc3 + s[3]


_STEP_TABLEAU = _scaled_tableau(STEP)  # the stepping loop's, computed once


def _pick(cond, x, y):
    """np.where on arrays, a plain branch on one stride's floats."""
    return np.where(cond, x, y) if isinstance(cond, np.ndarray) else (x if cond else y)


def _clip(v, lo: float, hi: float):
    """np.clip on arrays; on a float the same result, NaN kept."""
    if isinstance(v, np.ndarray):
        return np.clip(v, lo, hi)
    return lo if v < lo else hi if v > hi else v


def _isfinite(v):
    return np.isfinite(v) if isinstance(v, np.ndarray) else math.isfinite(v)


def _hermite_guess(dt: float, g0, g1, r0, r1):
    """Root in [0, dt] of the cubic Hermite interpolant of g (values g0, g1; slopes r0, r1).

    A guess good to about (dt*omega)^4 of the step, so the RK Newton below needs one or two
    iterations instead of five. Floats or arrays (arrays under np.errstate(divide, invalid)).
    """
    tau0 = dt * g0 / (g0 - g1)
    tau = tau0
    for _ in range(4):
        x = tau / dt
        x2 = x * x
        x3 = x2 * x
        h00, h10 = 2 * x3 - 3 * x2 + 1, x3 - 2 * x2 + x
        h01, h11 = -2 * x3 + 3 * x2, x3 - x2
        val = h00 * g0 + h10 * dt * r0 + h01 * g1 + h11 * dt * r1
        d = ((6 * x2 - 6 * x) * (g0 - g1) + (3 * x2 - 4 * x + 1) * dt * r0
             + (3 * x2 - 2 * x) * dt * r1) / dt
        tau = _clip(tau - val / d, 0.0, dt)
        tau = _pick(_isfinite(tau), tau, tau0)
    return tau


def _newton(params: SlipParams, s0, tau, a, b, g, g_rate):
    """One bracketed Newton iteration on the length tau of one RK step from s0, for the event
    function g (g > 0 before the event) with bracket [a, b]: (state at tau, a, b, next tau)."""
    st = _rk_step(params, s0, tau)
    gv = g(st)
    pos = gv > 0
    a, b = _pick(pos, tau, a), _pick(pos, b, tau)
    cand = tau - gv / g_rate(st, dyn.stance_rhs_cartesian(params, st))
    return st, a, b, _pick((cand >= a) & (cand <= b), cand, 0.5 * (a + b))


def _locate(params: SlipParams, s0: np.ndarray, s1: np.ndarray, dt: float, g, g_rate, g0, g1):
    """Time tau in (0, dt] and state where g crosses from g0 > 0 (at s0) to g1 <= 0 (at s1).

    Bracketed Newton on the length of one RK step from s0, from a Hermite-interpolated guess.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        rate0 = g_rate(s0, dyn.stance_rhs_cartesian(params, s0))
        rate1 = g_rate(s1, dyn.stance_rhs_cartesian(params, s1))
        tau = _hermite_guess(dt, g0, g1, rate0, rate1)
        a = np.zeros_like(g0)
        b = np.full_like(g0, dt)
        state = np.empty_like(s0)
        todo = np.arange(g0.size)
        for _ in range(_NEWTON_MAX_IT):
            st, a[todo], b[todo], new = _newton(params, s0[:, todo], tau[todo], a[todo], b[todo],
                                                g, g_rate)
            # A converged stride keeps its state (within _NEWTON_TOL of the event) and leaves
            # the iteration, so its result does not depend on the other strides in the batch.
            conv = np.abs(new - tau[todo]) < _NEWTON_TOL
            state[:, todo[conv]] = st[:, conv]
            tau[todo[~conv]] = new[~conv]
            todo = todo[~conv]
            if todo.size == 0:
                break
        if todo.size:
            state[:, todo] = _rk_step(params, s0[:, todo], tau[todo])
    return tau, state


def _locate_one(params: SlipParams, s0: tuple, s1: tuple, dt: float, g, g_rate, g0, g1):
    """_locate for one stride's floats: the same guess and iteration, stopping at convergence."""
    tau = _hermite_guess(dt, g0, g1, g_rate(s0, dyn.stance_rhs_cartesian(params, s0)),
                         g_rate(s1, dyn.stance_rhs_cartesian(params, s1)))
    a, b = 0.0, dt
    for _ in range(_NEWTON_MAX_IT):
        st, a, b, new = _newton(params, s0, tau, a, b, g, g_rate)
        if abs(new - tau) < _NEWTON_TOL:
            return tau, st
        tau = new
    return tau, _rk_step(params, s0, tau)


def _force(params: SlipParams):
    return (lambda st: dyn.leg_force_cartesian(params, st),
            lambda st, ds: dyn.leg_force_rate_cartesian(params, st, ds))


_HEIGHT = (dyn.body_height_cartesian, dyn.body_height_rate_cartesian)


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
    h_prev = dyn.body_height_cartesian(s).copy()
    # Per bracketed stride: step start time, state at step start, event values at both ends.
    t_br = np.full(n, np.nan)
    s_br = np.full((4, n), np.nan)
    s_br1 = np.full((4, n), np.nan)
    g_br = np.full((4, n), np.nan)  # f0, f1, h0, h1
    for k in range(_N_STEPS):
        if idx.size == 0:
            break
        s_new = _rk_step(params, s, STEP)
        f_new = dyn.leg_force_cartesian(params, s_new)
        h_new = dyn.body_height_cartesian(s_new).copy()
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
        tau_lo[lo], s_ev[:, lo] = _locate(params, s_br[:, lo], s_br1[:, lo], STEP,
                                          *_force(params), g_br[0, lo], g_br[1, lo])
    body = np.flatnonzero(np.isfinite(g_br[3]) & (g_br[3] <= 0))
    if body.size:
        tau_body[body], _ = _locate(params, s_br[:, body], s_br1[:, body], STEP, *_HEIGHT,
                                    g_br[2, body], g_br[3, body])
    tau_body[g_br[3] == -np.inf] = 0.0
    hit = np.isfinite(t_br)
    body_first = hit & (tau_body <= tau_lo)
    lifted = hit & ~body_first
    fail[body_first] = Failure.BODY_TOUCHES_GROUND
    fail[lifted] = Failure.NONE
    t_ev[lifted] = t_br[lifted] + tau_lo[lifted]
    s_ev[:, ~lifted] = np.nan
    return t_ev, s_ev, fail


def _stance_one(params: SlipParams, s: tuple) -> tuple[float, tuple | None, int]:
    """_stance_batch for one stride on Python floats (no numpy call overhead): the same RK step,
    event functions, Hermite guess and Newton iteration, so the same bits. Returns (t, Cartesian
    state or None, failure). Raises ZeroDivisionError where zeta or an event rate is exactly 0
    (numpy gives inf there; the caller then runs the stride through _stance_batch)."""
    f_prev, h_prev = dyn.leg_force_cartesian(params, s), dyn.body_height_cartesian(s)
    for k in range(_N_STEPS):
        s_new = _rk_step(params, s, STEP)
        f_new, h_new = dyn.leg_force_cartesian(params, s_new), dyn.body_height_cartesian(s_new)
        if not all(map(math.isfinite, s_new)):
            h_new = -math.inf
        if f_new <= 0 or h_new <= 0:
            t_step = k * STEP
            break
        s, f_prev, h_prev = s_new, f_new, h_new
    else:
        return math.nan, None, Failure.NO_LIFTOFF
    tau_lo = tau_body = math.inf
    s_ev = None
    if f_new <= 0:
        tau_lo, s_ev = _locate_one(params, s, s_new, STEP, *_force(params), f_prev, f_new)
    if h_new == -math.inf:
        tau_body = 0.0
    elif h_new <= 0:
        tau_body = _locate_one(params, s, s_new, STEP, *_HEIGHT, h_prev, h_new)[0]
    if tau_body <= tau_lo:
        return math.nan, None, Failure.BODY_TOUCHES_GROUND
    return t_step + tau_lo, s_ev, Failure.NONE


def _as_batch(**arrays) -> dict[str, np.ndarray]:
    out = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float)) for v in arrays.values()))
    if out[0].ndim != 1:
        raise ValueError(f"stride_batch: arguments must broadcast to (N,), got {out[0].shape}")
    return dict(zip(arrays, out, strict=True))


def _stance_small(params: SlipParams, s0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_stance_batch's result, stride by stride through _stance_one."""
    n = s0.shape[1]
    t, s_ev, fail = np.full(n, np.nan), np.full((4, n), np.nan), np.empty(n, dtype=np.int8)
    for i, col in enumerate(s0.T.tolist()):
        try:
            ti, si, fi = _stance_one(params, tuple(col))
        except ZeroDivisionError:
            tb, sb, fb = _stance_batch(params, s0[:, i:i + 1])
            ti, si, fi = tb[0], sb[:, 0], fb[0]
        t[i], fail[i] = ti, fi
        if si is not None:
            s_ev[:, i] = si
    return t, s_ev, fail


def _stance(
    params: SlipParams, s0: np.ndarray, workers: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_stance_batch's result: stride by stride on floats for a few strides, where numpy's per-call
    overhead would dominate; else vectorized, on `workers` column chunks at once for large
    batches (numpy releases the GIL in its loops)."""
    n = s0.shape[1]
    if n <= SMALL_N:
        return _stance_small(params, s0)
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
    t_st, u_lo, f_st = _stance(params, s0, workers)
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
