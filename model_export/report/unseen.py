"""Controllers no model was trained on: the committed models on families outside
estimator.families, made only for this evaluation.

The training set's seven families (estimator.families) are what the models learned from; a
user's controller is none of them. These eleven policies are not used by any dataset:

- ``sinusoid``: the dead-beat command of a random set-point, swept by a sine of random amplitude
  (up to 0.12 rad and 0.05 in zeta) and period (3 to 12 strides);
- ``bang_bang``: two random set-points' dead-beat commands, switched every 1 to 4 strides;
- ``pd_velocity``: a set-point's dead-beat command plus proportional and derivative feedback on
  the apex speed (gains up to 0.3 and 0.2 rad per unit of x'), the leg length held;
- ``delayed_deadbeat``: the dead-beat command of the previous apex (a controller one stride late);
- ``saturating``: a set-point's dead-beat command plus high-gain proportional feedback on both
  apex errors (0.5 to 2 rad per unit of x', 0.2 to 1 per unit of y), clipped at the command
  limits, so that the commands often sit on the edges of the command box;
- ``no_preload``: foot placement from a neutral angle plus a gain on the speed error (0.05 to
  0.3 rad per unit of x'), the leg held at its full length (zeta_td = 1);
- ``raibert_high_gain``: Raibert foot placement with gains beyond the training family's (0.3 to
  0.8), a stance-time guess of 0.3 to 0.8, and the leg length from a proportional law on the
  height error instead of an energy preload;
- ``hold_and_jump``: a command uniform in the command box, held, jumping to a new one with
  probability 0.3 each stride;
- ``wide_noise``: the dead-beat command of the current apex plus noise 2.5 times the training
  family's (0.1 rad, 0.0375);
- ``chirp``: a set-point's dead-beat command swept by sines of 0.1 to 0.3 rad and 0.05 to 0.15
  in zeta whose frequency rises every stride;
- ``edge_setpoints``: half-way between the dead-beat command of the current apex and that of a
  set-point 0.05 inside an edge of the state range (each edge for a quarter of the runners).

    python -m slipsense.model_export.report.unseen [--model default] [--samples 4000]

prints one markdown row per family: apex i, noise-free, MAE / p95 in x' and y, the share of rows
with a status bit, the unflagged rows' p99, and x' apart for the windows whose command i sits on
a command limit and the others.
"""

from __future__ import annotations

import argparse
import copy
import math
from typing import Any

import numpy as np

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.rollout import Policy
from slipsense.model_export.estimator import families as fam

UNSEEN_SEED = 950_001  # no training or test set uses seeds this large


def sinusoid(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator) -> Policy:
    command, _ = fam.deadbeat_map(params, ranges)
    st: dict[str, np.ndarray] = {}

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        if not st:
            p, z = command(*fam._setpoints(ranges, rng, m))
            st.update(p=p, z=z, a=rng.uniform(0, 0.12, m), b=rng.uniform(0, 0.05, m),
                      period=rng.uniform(3, 12, m), phase=rng.uniform(0, 2 * math.pi, m))
        w = 2 * math.pi * i / st["period"] + st["phase"]
        return fam._clip(ranges, st["p"] + st["a"] * np.sin(w), st["z"] + st["b"] * np.cos(w))

    return policy


def bang_bang(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator) -> Policy:
    command, _ = fam.deadbeat_map(params, ranges)
    st: dict[str, np.ndarray] = {}

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        if not st:
            p1, z1 = command(*fam._setpoints(ranges, rng, m))
            p2, z2 = command(*fam._setpoints(ranges, rng, m))
            st.update(p1=p1, z1=z1, p2=p2, z2=z2, every=rng.integers(1, 5, m))
        first = (i // st["every"]) % 2 == 0
        return fam._clip(ranges, np.where(first, st["p1"], st["p2"]),
                         np.where(first, st["z1"], st["z2"]))

    return policy


def pd_velocity(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator) -> Policy:
    command, _ = fam.deadbeat_map(params, ranges)
    st: dict[str, np.ndarray] = {}

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        x = np.nan_to_num(xdot, nan=1.5)
        if not st:
            xd, yd = fam._setpoints(ranges, rng, m)
            p, z = command(xd, yd)
            st.update(xd=xd, p=p, z=z, kp=rng.uniform(0, 0.3, m), kd=rng.uniform(0, 0.2, m),
                      prev=x.copy())
        phi = st["p"] + st["kp"] * (x - st["xd"]) + st["kd"] * (x - st["prev"])
        st["prev"] = x.copy()
        return fam._clip(ranges, phi, st["z"])

    return policy


def delayed_deadbeat(params: SlipParams, ranges: dict[str, Any],
                     rng: np.random.Generator) -> Policy:
    command, _ = fam.deadbeat_map(params, ranges)
    last: list[tuple[np.ndarray, np.ndarray]] = []

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        now = command(xdot, y)
        out = last[0] if last else now
        last[:] = [now]
        return fam._clip(ranges, *out)

    return policy


def saturating(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator) -> Policy:
    command, _ = fam.deadbeat_map(params, ranges)
    st: dict[str, np.ndarray] = {}

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        x, h = np.nan_to_num(xdot, nan=1.5), np.nan_to_num(y, nan=1.5)
        if not st:
            xd, yd = fam._setpoints(ranges, rng, m)
            p, z = command(xd, yd)
            st.update(xd=xd, yd=yd, p=p, z=z, kx=rng.uniform(0.5, 2.0, m),
                      ky=rng.uniform(0.2, 1.0, m))
        return fam._clip(ranges, st["p"] + st["kx"] * (x - st["xd"]),
                         st["z"] + st["ky"] * (h - st["yd"]))

    return policy


def no_preload(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator) -> Policy:
    st: dict[str, np.ndarray] = {}
    box = ranges["command_box"]

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        x = np.nan_to_num(xdot, nan=1.5)
        if not st:
            st.update(xd=rng.uniform(1.0, 2.2, m), k=rng.uniform(0.05, 0.3, m),
                      neutral=rng.uniform(1.75, 2.05, m))
        phi = st["neutral"] + st["k"] * (x - st["xd"])
        return fam._clip(ranges, phi, np.full(m, box["zeta_td"][1]))

    return policy


def raibert_high_gain(params: SlipParams, ranges: dict[str, Any],
                      rng: np.random.Generator) -> Policy:
    st: dict[str, np.ndarray] = {}
    box = ranges["command_box"]

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        x, h = np.nan_to_num(xdot, nan=1.5), np.nan_to_num(y, nan=1.5)
        if not st:
            st.update(xd=rng.uniform(0.8, 2.3, m), yd=rng.uniform(1.3, 2.6, m),
                      k=rng.uniform(0.3, 0.8, m), ts=rng.uniform(0.3, 0.8, m),
                      ky=rng.uniform(0.05, 0.3, m))
        zeta = np.clip(0.9 + st["ky"] * (st["yd"] - h), *box["zeta_td"])
        foot = x * st["ts"] / 2 + st["k"] * (x - st["xd"])
        return fam._clip(ranges, math.pi / 2 + np.arcsin(np.clip(foot / zeta, -0.99, 0.99)),
                         zeta)

    return policy


def hold_and_jump(params: SlipParams, ranges: dict[str, Any],
                  rng: np.random.Generator) -> Policy:
    st: dict[str, np.ndarray] = {}
    box = ranges["command_box"]

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        if not st:
            st.update(p=rng.uniform(*box["phi_td"], m), z=rng.uniform(*box["zeta_td"], m))
        jump = rng.random(m) < 0.3
        st["p"] = np.where(jump, rng.uniform(*box["phi_td"], m), st["p"])
        st["z"] = np.where(jump, rng.uniform(*box["zeta_td"], m), st["z"])
        return st["p"].copy(), st["z"].copy()

    return policy


WIDE_NOISE = 2.5  # wide_noise's command noise, in units of the training family's


def wide_noise(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator) -> Policy:
    """The training family deadbeat_noise with WIDE_NOISE times its command noise."""
    noise = {k: WIDE_NOISE * v for k, v in ranges["command_noise"].items()}
    return fam.deadbeat_noise(params, {**ranges, "command_noise": noise}, rng)


def chirp(params: SlipParams, ranges: dict[str, Any], rng: np.random.Generator) -> Policy:
    command, _ = fam.deadbeat_map(params, ranges)
    st: dict[str, np.ndarray] = {}

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        if not st:
            p, z = command(*fam._setpoints(ranges, rng, m))
            st.update(p=p, z=z, a=rng.uniform(0.1, 0.3, m), b=rng.uniform(0.05, 0.15, m),
                      w0=rng.uniform(0.2, 1.0, m), w1=rng.uniform(0.05, 0.3, m),
                      phase=rng.uniform(0, 2 * math.pi, m))
        w = st["w0"] * i + st["w1"] * i * i / 2 + st["phase"]
        return fam._clip(ranges, st["p"] + st["a"] * np.sin(w),
                         st["z"] + st["b"] * np.sin(1.3 * w))

    return policy


def edge_setpoints(params: SlipParams, ranges: dict[str, Any],
                   rng: np.random.Generator) -> Policy:
    command, _ = fam.deadbeat_map(params, ranges)
    st: dict[str, np.ndarray] = {}
    s = ranges["state"]

    def policy(i: int, xdot: np.ndarray, y: np.ndarray):
        m = len(xdot)
        if not st:
            edge = rng.integers(0, 4, m)
            xd = np.where(edge == 0, s["xdot"][0] + 0.05,
                          np.where(edge == 1, s["xdot"][1] - 0.05, rng.uniform(*s["xdot"], m)))
            yd = np.where(edge == 2, s["y"][0] + 0.05,
                          np.where(edge == 3, s["y"][1] - 0.05, rng.uniform(*s["y"], m)))
            st["p"], st["z"] = command(xd, yd)
        p, z = command(xdot, y)
        return fam._clip(ranges, 0.5 * (p + st["p"]) + rng.normal(0.0, 0.01, m),
                         0.5 * (z + st["z"]) + rng.normal(0.0, 0.005, m))

    return policy


# The families whose commands sit on the command box's edges most strides (a controller that
# saturates): the edges are sampled thinly by every training family.
AT_THE_LIMITS = ("saturating", "no_preload")

UNSEEN: dict[str, fam.PolicyFactory] = {
    "sinusoid": sinusoid,
    "bang_bang": bang_bang,
    "pd_velocity": pd_velocity,
    "delayed_deadbeat": delayed_deadbeat,
    "saturating": saturating,
    "no_preload": no_preload,
    "raibert_high_gain": raibert_high_gain,
    "hold_and_jump": hold_and_jump,
    "wide_noise": wide_noise,
    "chirp": chirp,
    "edge_setpoints": edge_setpoints,
}


def windows(name: str, params: SlipParams, n: int, seed: int):
    """n two-stride windows rolled out under one unseen family (estimator.dataset.generate with
    that policy as its only family)."""
    from slipsense.model_export.estimator.dataset import RANGES, generate

    ranges = copy.deepcopy(RANGES)
    ranges["families"] = {name: 1.0}
    return generate(n, params, seed=seed, ranges=ranges, progress=False,
                    policies={name: UNSEEN[name]})


def apex_errors(model: Any, X: np.ndarray, targets: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """(|error| of apex i (N, 2), status == 0 per row, {flagged share, x' and y MAE and p95})."""
    est = model.predict(X)
    err = np.abs(est[:, :2] - targets[:, :2])
    ok = model.status(X, est) == 0
    out = {"flagged": float(np.mean(~ok))}
    for k, o in enumerate(("xdot", "y")):
        out[f"{o}_mae"] = float(err[:, k].mean())
        out[f"{o}_p95"] = float(np.percentile(err[:, k], 95))
    return err, ok, out


def scores(model: Any, name: str, n: int, seed: int) -> dict[str, float]:
    """Apex i, noise-free: MAE and p95 per output, the flagged share, unflagged p99; and x' MAE
    and p95 apart for the windows whose command i (phi_td or zeta_td) sits on a command limit
    (`on_limit`, their share) and the others (NaN where there are none)."""
    from slipsense.model_export.estimator.features import feature_matrix

    ds = windows(name, SlipParams(**model.card["params"]), n, seed)
    X = feature_matrix(ds.features(), model.inputs)
    err, ok, out = apex_errors(model, X, ds.targets)
    out["n"] = float(len(ds))
    for k, o in enumerate(("xdot", "y")):
        out[f"{o}_p99_unflagged"] = float(np.percentile(err[ok, k], 99))
    box = model.card.get("ranges", {}).get("command_box", {})
    on = np.zeros(len(ds), dtype=bool)
    for values, command in ((ds.phi_td[:, 1], "phi_td"), (ds.zeta_td[:, 1], "zeta_td")):
        for v in box.get(command, ()):
            on |= np.isclose(values, v)
    out["on_limit"] = float(on.mean())
    for key, rows in (("on_limit", on), ("inside", ~on)):
        e = err[rows, 0]
        out[f"xdot_mae_{key}"] = float(e.mean()) if len(e) else float("nan")
        out[f"xdot_p95_{key}"] = float(np.percentile(e, 95)) if len(e) else float("nan")
    return out


def _pair(s: dict[str, float], key: str) -> str:
    mae, p95 = s[f"xdot_mae_{key}"], s[f"xdot_p95_{key}"]
    return "-" if np.isnan(mae) else f"{mae:.4f} / {p95:.4f}"


def main(argv: list[str] | None = None) -> int:
    from slipsense.model_export.estimator.card import load_model

    ap = argparse.ArgumentParser(prog="python -m slipsense.model_export.report.unseen",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="default", help="model (default 'default')")
    ap.add_argument("--samples", type=int, default=4000, help="windows per family (4000)")
    args = ap.parse_args(argv)
    model = load_model(args.model)
    print("| family | x' MAE / p95 | y MAE / p95 | status != 0 | unflagged p99 x' / y | command i "
          "on a limit: share, x' MAE / p95 | command i inside: x' MAE / p95 |")
    print("|---|---|---|---|---|---|---|")
    for k, name in enumerate(UNSEEN):
        s = scores(model, name, args.samples, UNSEEN_SEED + k)
        print(f"| {name} | {s['xdot_mae']:.4f} / {s['xdot_p95']:.4f} | {s['y_mae']:.4f} / "
              f"{s['y_p95']:.4f} | {100 * s['flagged']:.1f}% | {s['xdot_p99_unflagged']:.4f} / "
              f"{s['y_p99_unflagged']:.4f} | {100 * s['on_limit']:.0f}%, "
              f"{_pair(s, 'on_limit')} | {_pair(s, 'inside')} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
