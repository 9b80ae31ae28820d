"""Single-stride reference: flight in closed form, stance with scipy's DOP853 at tight tolerance.

Slow and simple on purpose: the batch path (slipsense.hil_sim.slip.batch) is tested against it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import OptimizeResult  # base class of what solve_ivp returns

from slipsense.hil_sim.slip import dynamics as dyn
from slipsense.hil_sim.slip.model import (
    T_STANCE_MAX,
    ApexState,
    BodyState,
    Failure,
    SlipParams,
    StrideResult,
    TouchdownCommand,
    check_finite,
    command_in_limits,
)

RTOL = 1e-12
ATOL = 1e-12


def _failed(failure: Failure, t_fall: float = math.nan, td: BodyState | None = None,
            x_foot: float = math.nan) -> StrideResult:
    nan = math.nan
    return StrideResult(t_fall if td else nan, nan, nan, td, None, None, failure, x_foot)


def solve_stance(params: SlipParams, s0: np.ndarray, dense: bool = False) -> OptimizeResult:
    """Integrate stance until liftoff, body contact or T_STANCE_MAX; the solve_ivp result."""

    def liftoff(_t, s):
        return dyn.leg_force(params, s)

    def body(_t, s):
        return dyn.body_height(s)

    for ev in (liftoff, body):
        ev.terminal = True
        ev.direction = -1.0
    return solve_ivp(
        lambda _t, s: dyn.stance_rhs(params, s),
        (0.0, T_STANCE_MAX),
        s0,
        method="DOP853",
        rtol=RTOL,
        atol=ATOL,
        events=(liftoff, body),
        dense_output=dense,
    )


def stride(
    params: SlipParams, apex: ApexState, command: TouchdownCommand, h: float = 0.0
) -> StrideResult:
    """One stride from `apex` under `command`, touching down on ground of height h."""
    h = check_finite("h", h)
    if not bool(command_in_limits(command.phi_td, command.zeta_td)):
        return _failed(Failure.COMMAND_OUT_OF_LIMITS)
    drop, t_fall, ydot_td = dyn.fall(apex.y, h, command.phi_td, command.zeta_td)
    if not drop > 0:
        return _failed(Failure.APEX_BELOW_TOUCHDOWN)
    t_fall, ydot_td = float(t_fall), float(ydot_td)
    x_td = apex.xdot * t_fall
    y_td = apex.y - drop
    td = BodyState(x_td, y_td, apex.xdot, ydot_td)
    x_foot = x_td - command.zeta_td * math.cos(command.phi_td)

    s0 = dyn.touchdown_polar(apex.xdot, ydot_td, command.phi_td, command.zeta_td)
    sol = solve_stance(params, s0)
    if sol.status != 1:  # no terminal event before T_STANCE_MAX
        return _failed(Failure.NO_LIFTOFF, t_fall, td, x_foot)
    t_lo_ev, t_body_ev = sol.t_events
    if len(t_body_ev) and (not len(t_lo_ev) or t_body_ev[0] <= t_lo_ev[0]):
        return _failed(Failure.BODY_TOUCHES_GROUND, t_fall, td, x_foot)
    t_stance = float(t_lo_ev[0])
    rx, ry, vx, vy = (float(v) for v in dyn.polar_to_cartesian(sol.y_events[0][0]))
    lo = BodyState(x_foot + rx, h + ry, vx, vy)
    if vx <= 0:
        return StrideResult(t_fall, t_stance, math.nan, td, lo, None, Failure.BOUNCES_BACK, x_foot)
    if vy <= 0:
        return StrideResult(t_fall, t_stance, math.nan, td, lo, None, Failure.NO_FLIGHT, x_foot)
    nxt = ApexState(vx, lo.y + 0.5 * vy * vy)
    return StrideResult(t_fall, t_stance, vy, td, lo, nxt, Failure.NONE, x_foot)


def trajectory(
    params: SlipParams, apex: ApexState, command: TouchdownCommand, h: float = 0.0,
    n: int = 60,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sampled body path of one stride for plots: (t, x, y, in_stance), t = 0 and x = 0 at apex.

    Ends where the stride ends (the next apex, or the failure).
    """
    res = stride(params, apex, command, h)
    if res.touchdown is None:
        return np.zeros(1), np.zeros(1), np.array([apex.y]), np.zeros(1, bool)
    tf = np.linspace(0.0, res.t_fall, n)
    parts_t, parts_x, parts_y = [tf], [apex.xdot * tf], [apex.y - 0.5 * tf * tf]
    s0 = dyn.touchdown_polar(apex.xdot, res.touchdown.ydot, command.phi_td, command.zeta_td)
    sol = solve_stance(params, s0, dense=True)
    ts = np.linspace(0.0, sol.t[-1], n)
    rx, ry, _, _ = dyn.polar_to_cartesian(sol.sol(ts))
    parts_t.append(res.t_fall + ts)
    parts_x.append(res.x_foot + rx)
    parts_y.append(h + ry)
    if res.ok:
        lo = res.liftoff
        tr = np.linspace(0.0, res.t_rise, n)
        parts_t.append(res.t_fall + res.t_stance + tr)
        parts_x.append(lo.x + lo.xdot * tr)
        parts_y.append(lo.y + lo.ydot * tr - 0.5 * tr * tr)
    stance = np.concatenate([np.full(len(p), i == 1) for i, p in enumerate(parts_t)])
    return np.concatenate(parts_t), np.concatenate(parts_x), np.concatenate(parts_y), stance


def stride_arrays(
    params: SlipParams, xdot, y, phi_td, zeta_td, h=0.0
) -> dict[str, np.ndarray]:
    """The reference over arrays (broadcast to (N,)), one stride at a time: the batch path's
    columns t_fall, t_stance, t_rise, xdot_next, y_next and failure, for comparisons."""
    args = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=float))
                                 for v in (xdot, y, phi_td, zeta_td, h)))
    n = args[0].size
    out = {k: np.full(n, np.nan) for k in ("t_fall", "t_stance", "t_rise", "xdot_next", "y_next")}
    out["failure"] = np.zeros(n, dtype=np.int8)
    for i, (xd, yy, ph, ze, hh) in enumerate(zip(*args, strict=True)):
        r = stride(params, ApexState(xd, yy), TouchdownCommand(ph, ze), hh)
        out["failure"][i] = r.failure
        out["t_fall"][i], out["t_stance"][i], out["t_rise"][i] = r.t_fall, r.t_stance, r.t_rise
        if r.next_apex is not None:
            out["xdot_next"][i], out["y_next"][i] = r.next_apex.xdot, r.next_apex.y
    return out
