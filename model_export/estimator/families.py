"""Controller families: the command policies the estimator's dataset is rolled out under.

A user's controller is not ours, so the dataset covers what controllers do: dead-beat commands with
noise, the paper's E/R test controller, Raibert foot placement with an energy-based preload,
open-loop fixed commands, commands uniform in a command box, commands that often sit on the box's
limits (where a saturating controller lives) and correlated random walks. Each
factory takes (params, ranges, rng) and returns a policy for hil_sim.slip.rollout.rollout:
policy(stride_index, xdot, y) -> (phi_td, zeta_td) on arrays of one value per runner. Per-runner
choices (set-points, gains, held commands) are drawn on the first call, so one policy object
serves one rollout chunk. Commands stay inside ranges["command_box"] (docs/estimator.md).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.rollout import Policy

PolicyFactory = Callable[[SlipParams, dict[str, Any], np.random.Generator], Policy]
ApexMap = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@lru_cache(maxsize=8)
def deadbeat_grid(params: SlipParams, state_json: str, grid_json: str):
    """Dead-beat commands on a grid over the state range (cached: the solve takes seconds).

    Grid points without a gait are filled from their nearest neighbours so the grid is complete.
    Returns (xs, ys, phi (nx, ny), zeta (nx, ny), fraction of points with a gait)."""
    from scipy.interpolate import NearestNDInterpolator

    from slipsense.hil_sim.slip.deadbeat import deadbeat

    state, g = json.loads(state_json), json.loads(grid_json)
    (x0, x1), (y0, y1), m = state["xdot"], state["y"], g["margin"]
    xs = np.linspace(x0 - m, x1 + m, g["n_xdot"])
    ys = np.linspace(y0 - m, y1 + m, g["n_y"])
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    db = deadbeat(params, X.ravel(), Y.ravel())
    ok = np.asarray(db.ok)
    if ok.sum() < 3:
        raise RuntimeError("no dead-beat gait over the sampling range: check the parameters")
    pts = np.column_stack([X.ravel(), Y.ravel()])
    tables = [
        np.where(ok, v, NearestNDInterpolator(pts[ok], v[ok])(pts)).reshape(X.shape)
        for v in (np.asarray(db.phi_td), np.asarray(db.zeta_td))
    ]
    return xs, ys, tables[0], tables[1], float(ok.mean())


def deadbeat_map(params: SlipParams, ranges: dict[str, Any]) -> tuple[ApexMap, float]:
    """(apex -> dead-beat command by linear interpolation on the grid, grid coverage)."""
    from scipy.interpolate import RegularGridInterpolator

    xs, ys, phi_g, zeta_g, coverage = deadbeat_grid(
        params,
        json.dumps(ranges["state"], sort_keys=True),
        json.dumps(ranges["deadbeat_grid"], sort_keys=True),
    )
    tables = [
        RegularGridInterpolator((xs, ys), t, bounds_error=False, fill_value=None)
        for t in (phi_g, zeta_g)
    ]
    x0, y0 = ranges["state"]["xdot"][0], ranges["state"]["y"][0]

    def command(xdot: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.column_stack([np.nan_to_num(xdot, nan=x0), np.nan_to_num(y, nan=y0)])
        return tables[0](q), tables[1](q)

    return command, coverage


def _clip(ranges: dict[str, Any], phi: np.ndarray, zeta: np.ndarray):
    box = ranges["command_box"]
    return np.clip(phi, *box["phi_td"]), np.clip(zeta, *box["zeta_td"])


def _setpoints(ranges: dict[str, Any], rng: np.random.Generator, n: int):
    s = ranges["state"]
    return rng.uniform(*s["xdot"], n), rng.uniform(*s["y"], n)


def deadbeat_noise(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator) -> Policy:
    """The dead-beat command of the current apex plus Gaussian noise (ranges["command_noise"])."""
    command, _ = deadbeat_map(params, ranges)
    cn = ranges["command_noise"]

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        phi, zeta = command(xdot, y)
        return _clip(ranges, phi + rng.normal(0.0, cn["phi_td_std"], len(phi)),
                     zeta + rng.normal(0.0, cn["zeta_td_std"], len(zeta)))

    return policy


def er(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator,
       n_controllers: int = 12, rate: tuple[float, float] = (0.0, 0.8)) -> Policy:
    """The E/R test controller (hil_sim.slip.controller.ApexController): n_controllers of them per
    chunk, set-points uniform over the state range (those with a gait), pole rates uniform in
    `rate`; each runner follows one."""
    from slipsense.hil_sim.slip.controller import ApexController

    ctrls: list[ApexController] = []
    for _ in range(50 * n_controllers):
        if len(ctrls) == n_controllers:
            break
        xd, yd = _setpoints(ranges, rng, 1)
        try:
            ctrls.append(ApexController(params, float(xd[0]), float(yd[0]),
                                        rate=float(rng.uniform(*rate))))
        except ValueError:  # no gait at that set-point
            continue
    if not ctrls:
        raise RuntimeError("no E/R set-point with a gait in the state range")
    who: list[np.ndarray] = []

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        if not who:
            who.append(rng.integers(0, len(ctrls), len(xdot)))
        phi, zeta = np.empty(len(xdot)), np.empty(len(xdot))
        for k, c in enumerate(ctrls):
            s = who[0] == k
            if s.any():
                phi[s], zeta[s] = c(i, xdot[s], y[s])
        return _clip(ranges, phi, zeta)

    return policy


def raibert(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator,
            gain: tuple[float, float] = (0.0, 0.25), t_stance: tuple[float, float] = (0.4, 0.6),
            loss_scale: tuple[float, float] = (0.6, 1.4)) -> Policy:
    """Raibert foot placement with an energy-based preload, per runner a random set-point, gain,
    nominal stance time and loss estimate:

    x_f = x' T_s/2 + k (x' - x'_d), zeta_td = 1 - sqrt(2 max(0, E_d - E + loss) / beta),
    phi_td = pi/2 + asin(x_f / zeta_td). The loss is the spring energy of the dead-beat preload at
    the set-point times loss_scale; zeta_td = 1 (no preload) whenever the runner has energy to
    spare."""
    command, _ = deadbeat_map(params, ranges)
    st: dict[str, np.ndarray] = {}

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        if not st:
            xd, yd = _setpoints(ranges, rng, m)
            _, zd = command(xd, yd)
            st.update(xd=xd, ed=0.5 * xd**2 + yd, k=rng.uniform(*gain, m),
                      ts=rng.uniform(*t_stance, m),
                      loss=rng.uniform(*loss_scale, m) * 0.5 * params.beta * (1 - zd) ** 2)
        x, yy = np.nan_to_num(xdot, nan=1.0), np.nan_to_num(y, nan=1.5)
        zeta = 1.0 - np.sqrt(2.0 * np.maximum(0.0, st["ed"] - (0.5 * x**2 + yy) + st["loss"])
                             / params.beta)
        zeta = np.clip(zeta, *ranges["command_box"]["zeta_td"])
        xf = x * st["ts"] / 2 + st["k"] * (x - st["xd"])
        return _clip(ranges, math.pi / 2 + np.arcsin(np.clip(xf / zeta, -1, 1)), zeta)

    return policy


def fixed(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator,
          phi_std: float = 0.02, zeta_std: float = 0.01) -> Policy:
    """Open loop: per runner the dead-beat command of a random target apex plus noise, held."""
    command, _ = deadbeat_map(params, ranges)
    held: list[tuple[np.ndarray, np.ndarray]] = []

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        if not held:
            m = len(xdot)
            p, z = command(*_setpoints(ranges, rng, m))
            held.append(_clip(ranges, p + rng.normal(0, phi_std, m),
                              z + rng.normal(0, zeta_std, m)))
        return held[0]

    return policy


def uniform(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator) -> Policy:
    """Commands uniform in the command box, drawn afresh every stride."""
    box = ranges["command_box"]

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        return rng.uniform(*box["phi_td"], len(xdot)), rng.uniform(*box["zeta_td"], len(xdot))

    return policy


def at_limits(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator,
              widen: tuple[float, float] = (0.12, 0.05)) -> Policy:
    """Commands uniform in the command box widened by `widen` (phi_td, zeta_td) on each side and
    clipped back into it, drawn afresh every stride: a quarter of the angles and of the lengths sit
    on a limit, as a high-gain controller's saturated commands do."""
    box = ranges["command_box"]
    (p0, p1), (z0, z1) = box["phi_td"], box["zeta_td"]

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        return _clip(ranges, rng.uniform(p0 - widen[0], p1 + widen[0], m),
                     rng.uniform(z0 - widen[1], z1 + widen[1], m))

    return policy


def random_walk(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator,
                phi_step: float = 0.04, zeta_step: float = 0.02, pull: float = 0.15) -> Policy:
    """Correlated commands: the previous command plus a Gaussian step (scaled per runner by
    U(0.3, 1.5)), pulled by the fraction `pull` towards the dead-beat command of the current apex
    so that runners survive."""
    command, _ = deadbeat_map(params, ranges)
    st: dict[str, Any] = {}

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        p_db, z_db = command(xdot, y)
        if not st:
            st["scale"] = rng.uniform(0.3, 1.5, m)
            st["c"] = _clip(ranges, p_db + rng.normal(0, phi_step, m),
                            z_db + rng.normal(0, zeta_step, m))
        else:
            p, z = st["c"]
            st["c"] = _clip(ranges,
                            p + pull * (p_db - p) + st["scale"] * rng.normal(0, phi_step, m),
                            z + pull * (z_db - z) + st["scale"] * rng.normal(0, zeta_step, m))
        return st["c"]

    return policy


FAMILIES: dict[str, PolicyFactory] = {
    "deadbeat_noise": deadbeat_noise,
    "er": er,
    "raibert": raibert,
    "fixed": fixed,
    "uniform": uniform,
    "random_walk": random_walk,
    "at_limits": at_limits,
}
