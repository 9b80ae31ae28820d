"""The dynamics check on a decoded log: does the robot on the bus run like its node's model's leg?

Each APEX_ESTIMATE of stride s is paired with the stride before's APEX_PREDICTION (stride s-1,
the node's prediction of apex s): Xdot_s - XdotNext_(s-1), in m/s, kept where both strides'
estimates have status 0. The verdict (model_export.estimator.dynamics) is non-dimensional, so
it needs the leg's scale sqrt(g L): from a robot file, or from the shipped robot whose hash the
node's NODE_IDENTITY names.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from slipsense.model_export.estimator.dynamics import dynamics_check

STRIDE_MODULO = 256  # APEX_ESTIMATE.Stride and APEX_PREDICTION.Stride are 8 bits


def xdot_innovations(rows: Iterable[Mapping[str, object]]) -> tuple[np.ndarray, np.ndarray]:
    """From decoded rows in bus order (host.logger.decoder): per APEX_ESTIMATE whose previous
    stride has an estimate and a prediction, Xdot_s - XdotNext_(s-1) in m/s, and whether both
    strides' Status is 0. Only the last two strides on the bus are kept, so a stride number met
    again after the 8-bit wrap never pairs with its namesake of 256 strides before."""
    est: dict[int, tuple[float, int]] = {}
    pred: dict[int, float] = {}
    recent: list[int] = []  # the last two distinct strides seen, newest last
    d: list[float] = []
    clean: list[bool] = []
    for row in rows:
        frame = row.get("frame")
        if frame not in ("APEX_ESTIMATE", "APEX_PREDICTION"):
            continue
        s = int(str(row[f"{frame}.Stride"]))
        if not recent or recent[-1] != s:
            recent = [*recent[-1:], s]
            est = {k: v for k, v in est.items() if k in recent}
            pred = {k: v for k, v in pred.items() if k in recent}
        if frame == "APEX_PREDICTION":
            pred[s] = float(str(row["APEX_PREDICTION.XdotNext"]))
            continue
        x = float(str(row["APEX_ESTIMATE.Xdot"]))
        status = int(str(row["APEX_ESTIMATE.Status"]))
        p = (s - 1) % STRIDE_MODULO
        if p in pred and p in est:
            d.append(x - pred[p])
            clean.append(status == 0 and est[p][1] == 0)
        est[s] = (x, status)
    return np.array(d, dtype=np.float64), np.array(clean, dtype=bool)


def node_robot_hash(rows: Iterable[Mapping[str, object]]) -> int | None:
    """The last NODE_IDENTITY.RobotHash on the bus (None: none heard)."""
    found = None
    for row in rows:
        if row.get("frame") == "NODE_IDENTITY":
            found = int(str(row["NODE_IDENTITY.RobotHash"]))
    return found


@functools.lru_cache(maxsize=8)  # the live view asks at every redraw
def speed_scale(robot_file: Path | None, robot_hash: int | None) -> tuple[float | None, str]:
    """sqrt(g L) in m/s and where it came from: the robot file, else the shipped robot with the
    node's hash; (None, why) when neither says."""
    from slipsense.hil_sim.slip.robotfile import load_robot, shipped_robots

    if robot_file is not None:
        r = load_robot(robot_file).robot
        return r.units().speed_scale, f"robot file {robot_file}"
    if robot_hash is None:
        return None, "no NODE_IDENTITY heard"
    for name, r in shipped_robots():
        if r.robot_hash() == robot_hash:
            return r.units().speed_scale, f"shipped robot {name}"
    return None, f"the node's robot 0x{robot_hash:04X} is no shipped robot"


def log_dynamics(rows: list[Mapping[str, object]], robot_file: Path | None = None) -> str:
    """One line on the log's dynamics check, or "" when the log holds no pair of strides."""
    d, clean = xdot_innovations(rows)
    if not len(d):
        return ""
    scale, source = speed_scale(robot_file, node_robot_hash(rows))
    if scale is None:  # the median in m/s; the tolerance needs the scale
        c = dynamics_check(d, clean)
        median = f"median {c.median:+.4f} m/s over {c.pairs} pairs" if c.pairs else "no pair"
        return (f"dynamics check: {median} with status 0; no verdict: {source} (name the "
                "robot with --robot FILE)")
    return f"dynamics check ({source}): " + dynamics_check(d / scale, clean).describe(scale, "m/s")
