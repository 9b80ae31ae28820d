"""Self-calibration on long runs with an unknown timing bias, by controller family.

Each family of estimator.families runs long closed-loop runs from a seed no training set uses. Each
run gets its own constant switch bias, unknown to the estimator: touchdown seen U(0, 1) ms late,
liftoff U(0, 1) ms early (so the sum b is up to 2 ms), plus 0.15 ms of jitter per edge and a 1 us
timer, for a robot with L = 1 m. The estimator runs along each run from a zero bias estimate;
scored are the strides after the first `--settle` of each run: x' and y MAE (non-dimensional)
with the self-calibration, without it, and with the true bias removed (the floor the jitter
leaves), and the mean absolute error of the bias-sum estimate in ms.

    python -m slipsense.model_export.report.selfcal --model default
"""

from __future__ import annotations

import argparse
import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from slipsense.model_export.estimator.selfcal import Runs

HELD_OUT_SEED = 910_001  # no training or test set of the project uses seeds this large
FAMILIES = ("deadbeat_noise", "er", "raibert", "random_walk")
EDGE_BIAS_MAX_S = 1e-3
JITTER_S = 150e-6
TIMER_S = 1e-6
LEG_LENGTH_M = 1.0


@dataclass
class BiasedRuns:
    """History features of every stride of every run (run order), the truth, the true bias."""

    X: np.ndarray  # (N, 7) measured features, features.HISTORY_INPUTS order
    truth: np.ndarray  # (N, 2) true apex i (x', y)
    bias: np.ndarray  # (N,) true bias sum of the row's run, non-dimensional
    runs: Runs


def biased_runs(params: Any, family: str, n_runs: int, n_strides: int, seed: int,
                ranges: dict[str, Any] | None = None, edge_bias_max_s: float = EDGE_BIAS_MAX_S,
                jitter_s: float = JITTER_S) -> BiasedRuns:
    """Long runs of one family, each measured through a switch with its own constant bias (each
    edge U(0, edge_bias_max_s)) and jitter_s of jitter per edge.

    A run is a runner's strides up to its first failure or apex outside the state range."""
    from slipsense.hil_sim.slip.rollout import rollout
    from slipsense.hil_sim.slip.units import Units
    from slipsense.model_export.estimator.dataset import RANGES
    from slipsense.model_export.estimator.families import FAMILIES as POLICIES
    from slipsense.model_export.estimator.features import (
        HISTORY_INPUTS,
        feature_matrix,
        window_features,
    )

    rng = np.random.default_rng(seed)
    ranges = copy.deepcopy(ranges or RANGES)
    (x0, x1), (y0, y1) = ranges["state"]["xdot"], ranges["state"]["y"]
    policy = POLICIES[family](params, ranges, rng)
    ro = rollout(params, rng.uniform(x0, x1, n_runs), rng.uniform(y0, y1, n_runs), policy,
                 n_strides)
    t = Units(LEG_LENGTH_M).time_scale
    b_td = rng.uniform(0, edge_bias_max_s, n_runs) / t
    b_lo = -rng.uniform(0, edge_bias_max_s, n_runs) / t
    q, sd = TIMER_S / t, jitter_s / t
    t_td = np.floor((ro.t_td + b_td[:, None] + rng.normal(0, sd, ro.t_td.shape)) / q) * q
    t_lo = np.floor((ro.t_lo + b_lo[:, None] + rng.normal(0, sd, ro.t_lo.shape)) / q) * q
    good = ((np.asarray(ro.failure) == 0) & np.isfinite(ro.xdot) & np.isfinite(ro.y)
            & (ro.xdot >= x0) & (ro.xdot <= x1) & (ro.y >= y0) & (ro.y <= y1))
    alive = np.cumprod(good, axis=1).astype(bool)  # a run ends at its first bad stride
    rows = [(r, i) for r in range(n_runs) for i in range(1, n_strides) if alive[r, i]]
    r_idx = np.array([r for r, _ in rows], dtype=np.int64)
    i_idx = np.array([i for _, i in rows], dtype=np.int64)
    w = np.stack([i_idx - 1, i_idx], axis=1)
    cols = window_features(t_td[r_idx[:, None], w], t_lo[r_idx[:, None], w],
                           ro.phi_td[r_idx[:, None], w], ro.zeta_td[r_idx[:, None], w])
    X = feature_matrix(cols, HISTORY_INPUTS)
    truth = np.column_stack([ro.xdot[r_idx, i_idx], ro.y[r_idx, i_idx]])
    return BiasedRuns(X, truth, (b_td - b_lo)[r_idx], Runs.from_ids(r_idx))


def score(model: Any, data: BiasedRuns, backend: str, settle: int) -> dict[str, float]:
    """MAE of x', y after `settle` strides of each run with the self-calibration, without it
    and with the true bias removed; and the bias-sum MAE in ms."""
    from slipsense.hil_sim.slip.units import Units
    from slipsense.model_export.estimator.features import with_timing_bias
    from slipsense.model_export.estimator.selfcal import selfcal_predict
    from slipsense.model_export.fixedpoint.backends import make_backend
    from slipsense.model_export.fixedpoint.quantize import Robot

    ms = 1e-3 / Units(LEG_LENGTH_M).time_scale  # non-dimensional time per ms
    keep = data.runs.position >= settle
    if not keep.any():  # no run lasted `settle` strides: nothing to score
        nan = float("nan")
        return {"rows": 0, "runs": 0, **{k: nan for k in (
            "xdot", "y", "xdot_plain", "y_plain", "xdot_known", "y_known", "bias_mae_ms",
            "flagged")}}
    if backend == "float":
        est, status, bias = selfcal_predict(model, data.X, data.runs)
        plain = model.predict(data.X)
        oracle = model.predict(with_timing_bias(data.X, model.inputs, -data.bias))
    else:
        be = make_backend(backend, model, Robot(leg_length=LEG_LENGTH_M))
        est, status, bias = be.estimate_runs(data.X, data.runs)  # type: ignore[attr-defined]
        plain = be.estimate(data.X)[0]
        oracle = be.estimate(with_timing_bias(data.X, model.inputs, -data.bias))[0]

    def mae(pred: np.ndarray, k: int) -> float:
        return float(np.mean(np.abs(pred[keep, k] - data.truth[keep, k])))

    return {
        "rows": int(keep.sum()), "runs": int(len(np.unique(data.runs.run[keep]))),
        "xdot": mae(est, 0), "y": mae(est, 1),
        "xdot_plain": mae(plain, 0), "y_plain": mae(plain, 1),
        "xdot_known": mae(oracle, 0), "y_known": mae(oracle, 1),
        "bias_mae_ms": float(np.mean(np.abs(bias[keep] - data.bias[keep])) / ms),
        "flagged": float(np.mean(status[keep] != 0)),
    }


RUNS = {False: (200, 80), True: (12, 40)}  # (runs per family, strides per run)
SETTLE = {False: 30, True: 10}


def _integer_backend(model: Any) -> Any:
    """The host-built core when it runs this model, else the bit-exact integer reference."""
    from slipsense.model_export.fixedpoint.backends import BackendError, make_backend
    from slipsense.model_export.fixedpoint.quantize import Robot

    try:
        return make_backend("firmware", model, Robot(leg_length=LEG_LENGTH_M))
    except BackendError:
        return make_backend("reference", model, Robot(leg_length=LEG_LENGTH_M))


def evaluate(ctx: Any, progress: Any = None) -> Any:
    """(i) for the report: the history model along biased runs of each family."""
    from slipsense.hil_sim.slip.units import Units
    from slipsense.model_export.report.common import Row, Section, new_figure, save_figure

    model = ctx.models["history"]
    n_runs, n_strides = RUNS[ctx.quick]
    settle = SETTLE[ctx.quick]
    backend = _integer_backend(model).name
    ms = 1e-3 / Units(LEG_LENGTH_M).time_scale
    lines = ["| family | backend | runs | scored strides | x' MAE | y MAE | bias-sum MAE (ms) | "
             "x' / y MAE without calibration | x' / y MAE, true bias removed |",
             "|---|---|---|---|---|---|---|---|---|"]
    fig, ax = new_figure(1, 1, figsize=(7, 3.8))
    data: dict[str, dict[str, dict[str, float]]] = {}
    for k, fam in enumerate(FAMILIES):
        runs = biased_runs(ctx.params, fam, n_runs, n_strides, HELD_OUT_SEED + k)
        for name in ("float", backend):
            s = score(model, runs, name, settle)
            data.setdefault(fam, {})[name] = s
            if not s["rows"]:
                lines.append(f"| {fam} | {name} | 0 | 0 | no run lasted {settle} strides "
                             "| | | | |")
                continue
            lines.append(f"| {fam} | {name} | {s['runs']} | {s['rows']} | {s['xdot']:.4f} | "
                         f"{s['y']:.4f} | {s['bias_mae_ms']:.3f} | {s['xdot_plain']:.4f} / "
                         f"{s['y_plain']:.4f} | {s['xdot_known']:.4f} / {s['y_known']:.4f} |")
        from slipsense.model_export.estimator.selfcal import selfcal_predict

        _, _, bias = selfcal_predict(model, runs.X, runs.runs)
        err = np.abs(bias - runs.bias) / ms
        pos = runs.runs.position
        med = [np.median(err[pos == i]) for i in range(pos.max(initial=-1) + 1)
               if (pos == i).sum() >= 5]
        if med:
            ax.plot(np.arange(len(med)), med, label=fam)
        if progress:
            progress()
    ax.axvline(settle, color="gray", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("strides since the start of the run")
    ax.set_ylabel("median |bias-sum error| (ms)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    sec = Section("selfcal", "(i) Self-calibration of the switch's timing bias")
    sec.figures.append(save_figure(fig, ctx.figure_path("selfcal")))
    scored = [d for d in data.values() if d["float"]["rows"]]
    worst = max(scored, key=lambda d: d["float"]["xdot"])["float"] if scored else None
    if worst is not None:
        sec.rows.append(Row("(i) self-calibration", f"worst family after {settle} strides, "
                            f"{ctx.model_names['history']}: x' MAE / bias-sum MAE",
                            f"{worst['xdot']:.4f} / {worst['bias_mae_ms']:.3f} ms",
                            "(not in the paper: the bias is left to the robot builder)",
                            "selfcal.png"))
    sec.text = (
        f"{n_runs} runs of {n_strides} strides per family from seed {HELD_OUT_SEED} + family "
        "index, each through a switch with its own constant bias (touchdown U(0, 1) ms late, "
        "liftoff U(0, 1) ms early), 0.15 ms jitter and a 1 us timer, L = 1 m; every run starts "
        f"from a zero estimate and is scored after its first {settle} strides. A run ends at "
        "its runner's first failure (the open-loop `fixed` family and most `random_walk` runs "
        "fall before that). The figure: the median bias-sum error over the runs, stride by "
        "stride (float).\n\n" + "\n".join(lines))
    sec.data = data
    return sec


def main(argv: list[str] | None = None) -> int:
    from slipsense.model_export.estimator.card import load_model

    p = argparse.ArgumentParser(
        prog="python -m slipsense.model_export.report.selfcal",
        description="Self-calibration of the switch's timing bias on long held-out runs of each "
        "controller family, each run with its own unknown constant bias (by default each edge "
        "0 to 1 ms), 0.15 ms jitter and a 1 us timer (L = 1 m). Prints a markdown table.")
    p.add_argument("--model", default="default", help="model name or card (default default)")
    p.add_argument("--runs", type=int, default=200, help="runs per family (default 200)")
    p.add_argument("--strides", type=int, default=80, help="strides per run (default 80)")
    p.add_argument("--settle", type=int, default=30,
                   help="strides of each run not scored (default 30)")
    p.add_argument("--backends", default="float,reference",
                   help="comma-separated: float, reference, firmware (default float,reference)")
    p.add_argument("--families", default=",".join(FAMILIES),
                   help=f"comma-separated families (default {','.join(FAMILIES)})")
    p.add_argument("--edge-bias-max-ms", type=float, default=EDGE_BIAS_MAX_S * 1e3,
                   help="each edge's bias is uniform in 0 .. this, ms (default 1; 0: none)")
    p.add_argument("--jitter-ms", type=float, default=JITTER_S * 1e3,
                   help="jitter per edge, std in ms (default 0.15; 0 with --edge-bias-max-ms 0: "
                        "an ideal switch)")
    args = p.parse_args(argv)
    if args.edge_bias_max_ms < 0 or args.jitter_ms < 0:
        p.error("--edge-bias-max-ms and --jitter-ms must be >= 0")
    model = load_model(args.model)
    params = _params(model)
    print("| family | backend | runs | scored strides | x' MAE | y MAE | bias MAE (ms) | "
          "x' / y MAE, no calibration | x' / y MAE, true bias removed | status != 0 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for k, fam in enumerate(args.families.split(",")):
        data = biased_runs(params, fam, args.runs, args.strides, HELD_OUT_SEED + k,
                           edge_bias_max_s=args.edge_bias_max_ms * 1e-3,
                           jitter_s=args.jitter_ms * 1e-3)
        for backend in args.backends.split(","):
            s = score(model, data, backend, args.settle)
            if not s["rows"]:
                print(f"| {fam} | {backend} | 0 | 0 | no run lasted {args.settle} strides "
                      "| | | | | |", flush=True)
                continue
            print(f"| {fam} | {backend} | {s['runs']} | {s['rows']} | {s['xdot']:.4f} | "
                  f"{s['y']:.4f} | {s['bias_mae_ms']:.3f} | {s['xdot_plain']:.4f} / "
                  f"{s['y_plain']:.4f} | {s['xdot_known']:.4f} / {s['y_known']:.4f} | "
                  f"{100 * s['flagged']:.1f}% |", flush=True)
    return 0


def _params(model: Any) -> Any:
    from slipsense.hil_sim.slip.model import SlipParams

    return SlipParams(**model.card["params"])


if __name__ == "__main__":
    raise SystemExit(main())
