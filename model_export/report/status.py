"""(h) Honest status: how often the history model flags its estimate, what the unflagged
estimates are worth, and whether it flags the strides it cannot know (a terrain step, a missed
pair of switch edges).

Flagged = any APEX_ESTIMATE.Status bit of the model: 1 (an input or the estimate outside the
trained region) or 128 (the consistency check: the history inputs do not fit one flat-ground SLIP
stride).
- Held-out rollouts of every controller family (report.families), ideal switch and typical sensor.
- Terrain: each touchdown meets ground STEP above or below the one before (a random walk), so
  stride i lands at h_i = h_i-1 +- STEP; apex i is measured from the ground under touchdown i-1.
  A rarer step: runs of SPARSE_STRIDES strides whose every SPARSE_EVERY-th touchdown steps, the
  others on flat ground; the node's learned two-window limit has seen the flat strides.
- Missed edges: (a) the liftoff of stride i-1 and the touchdown of stride i are never seen, so
  the node reports one stance from touchdown i-1 to liftoff i; (b) a whole stance is never seen,
  so the node reports one flight from liftoff i-2 to touchdown i. The commands are those the node
  latched at the touchdowns it saw.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from slipsense.model_export.report.common import Context, Row, Section

STEP = 0.05
SAMPLES = {False: 4000, True: 500}
SEED = 910_001
N_STRIDES = 8
SPARSE_STRIDES, SPARSE_EVERY = 40, 8


def _status(model, X: np.ndarray) -> np.ndarray:
    """uint8 per window: the model's status bits (a non-finite window: all of them)."""
    ok = np.isfinite(X).all(axis=1)
    st = np.full(len(X), 0xFF, dtype=np.uint8)
    if ok.any():
        st[ok] = model.status(X[ok])
    return st


def _flags(model, X: np.ndarray) -> np.ndarray:
    return _status(model, X) != 0


def _rollouts(ctx: Context, m: int, seed: int):
    from slipsense.hil_sim.slip.rollout import rollout
    from slipsense.model_export.estimator.dataset import RANGES
    from slipsense.model_export.estimator.families import FAMILIES

    rng = np.random.default_rng(seed)
    s = ctx.state_range
    for family in FAMILIES:
        policy = FAMILIES[family](ctx.params, {**RANGES, "state": s}, rng)
        yield family, rollout(ctx.params, rng.uniform(*s["xdot"], m), rng.uniform(*s["y"], m),
                              policy, N_STRIDES)


def terrain_windows(ctx: Context, model, m: int, seed: int, step: float = STEP, sensor=None,
                    n_strides: int = N_STRIDES, every: int = 1):
    """estimator.innovation.WindowPairs (history inputs of window i-1 and i) for strides i >= 2
    of the same runners, every `every`-th touchdown landing `step` above or below the one before
    (0: flat ground), every rollout's edges measured once through `sensor`
    (hil_sim.slip.sensor.SensorModel; None: ideal), so the two windows share their edges as on
    the node."""
    from slipsense.model_export.estimator.dataset import RANGES
    from slipsense.model_export.estimator.innovation import window_pairs

    return window_pairs(ctx.params, {**RANGES, "state": ctx.state_range}, model.inputs, m, seed,
                        step, sensor, n_strides, every)


def terrain_inputs(ctx: Context, model, m: int, seed: int, step: float = STEP,
                   sensor=None) -> np.ndarray:
    """History inputs of strides i >= 2 landing `step` above or below the touchdown before
    (terrain_windows' window i)."""
    return terrain_windows(ctx, model, m, seed, step, sensor)[1]


def pair_flags(model, pairs) -> np.ndarray:
    """The status the node gives window i of consecutive windows (WindowPairs): the window's own
    bits (_flags) or the two-window check (estimator.innovation) where the model has one, its
    limit learned along each runner's strides from the pairs inside the trained region."""
    from slipsense.model_export.estimator.card import STATUS_OUT_OF_REGION
    from slipsense.model_export.estimator.innovation import pair_innovation, track_pairs

    own = _status(model, pairs.cur)
    flagged = own != 0
    rule = model.innovation_rule
    if rule is not None:
        d = pair_innovation(model, pairs.prev, pairs.cur)
        learn = ((own | _status(model, pairs.prev)) & STATUS_OUT_OF_REGION) == 0
        noise = (None if rule.noise_scale is None else
                 model.pair_noise(pairs.prev, pairs.cur))
        flagged |= track_pairs(rule, d, pairs.runner, pairs.stride, learn, noise)
    return flagged


def sparse_step_flags(ctx: Context, model, m: int, seed: int, sensor=None) -> np.ndarray:
    """Flags of the stepped strides of runs of SPARSE_STRIDES strides with a STEP at every
    SPARSE_EVERY-th touchdown (pair_flags)."""
    pairs = terrain_windows(ctx, model, m, seed, STEP, sensor, SPARSE_STRIDES, SPARSE_EVERY)
    return pair_flags(model, pairs)[pairs.stride % SPARSE_EVERY == 0]


SETTLED_FROM = 10  # strides of a run before the learned limit counts as settled


def long_step_flags(ctx: Context, model, m: int, seed: int, sensor=None,
                    settled: bool = False) -> np.ndarray:
    """pair_flags of runs of SPARSE_STRIDES strides whose every touchdown steps by STEP
    (settled: only the strides from SETTLED_FROM on, the limit learned by then)."""
    pairs = terrain_windows(ctx, model, m, seed, STEP, sensor, SPARSE_STRIDES)
    flags = pair_flags(model, pairs)
    return flags[pairs.stride >= SETTLED_FROM] if settled else flags


def long_flat_flags(ctx: Context, model, m: int, seed: int, sensor=None) -> np.ndarray:
    """pair_flags of flat-ground runs of SPARSE_STRIDES strides: what the learned limit flags
    once it has settled."""
    return pair_flags(model, terrain_windows(ctx, model, m, seed, 0.0, sensor, SPARSE_STRIDES))


def missed_edge_inputs(ctx: Context, model, m: int, seed: int) -> dict[str, np.ndarray]:
    """History inputs the node forms when a pair of edges is missed, (a) and (b) above."""
    from slipsense.model_export.estimator.features import FEATURES

    a, b = [], []
    from slipsense.model_export.estimator.innovation import inside_rows

    for _, ro in _rollouts(ctx, m, seed):
        td, lo, phi, zeta = ro.t_td, ro.t_lo, ro.phi_td, ro.zeta_td
        for i in range(2, N_STRIDES):
            k = inside_rows(ro, i, ctx.state_range)
            # (a) lo_i-1 and td_i missed: stance td_i-1 .. lo_i after the flight lo_i-2 .. td_i-1
            a.append(np.column_stack([td[k, i - 1] - lo[k, i - 2], lo[k, i] - td[k, i - 1],
                                      phi[k, i - 1], zeta[k, i - 1], lo[k, i - 2] - td[k, i - 2],
                                      phi[k, i - 2], zeta[k, i - 2]]))
            # (b) td_i-1 and lo_i-1 missed: flight lo_i-2 .. td_i, then stance i
            b.append(np.column_stack([td[k, i] - lo[k, i - 2], lo[k, i] - td[k, i], phi[k, i],
                                      zeta[k, i], lo[k, i - 2] - td[k, i - 2], phi[k, i - 2],
                                      zeta[k, i - 2]]))
    cols = [FEATURES.index(n) for n in model.inputs]
    return {"a": np.concatenate(a)[:, cols], "b": np.concatenate(b)[:, cols]}


def evaluate(ctx: Context, progress=None) -> Section:
    from slipsense.model_export.estimator.dataset import TYPICAL_SENSOR
    from slipsense.model_export.estimator.families import FAMILIES
    from slipsense.model_export.estimator.features import feature_matrix
    from slipsense.model_export.report.families import held_out

    model, name = ctx.models["history"], ctx.model_names["history"]
    n = SAMPLES[ctx.quick]
    lines = ["| strides | sensor | flagged | unflagged x' p99 | unflagged y p99 |",
             "|---|---|---|---|---|"]
    data: dict[str, dict[str, float]] = {}
    for k, family in enumerate(FAMILIES):
        ds = held_out(ctx, family, n, SEED + k)
        for sensor_name, sensor in (("ideal", None), ("typical", TYPICAL_SENSOR)):
            X = feature_matrix(ds.features(sensor, seed=ctx.seed), model.inputs)
            flagged = _flags(model, X)
            err = np.abs(model.predict(X[~flagged])[:, :2] - ds.targets[~flagged, :2])
            p99 = np.percentile(err, 99, axis=0) if len(err) else np.full(2, np.nan)
            data[f"{family}/{sensor_name}"] = {"flagged": float(flagged.mean()),
                                               "p99_xdot": float(p99[0]), "p99_y": float(p99[1])}
            lines.append(f"| {family} | {sensor_name} | {100 * flagged.mean():.1f}% | "
                         f"{p99[0]:.4f} | {p99[1]:.4f} |")
        if progress:
            progress()
    m = max(n // 20, 50)
    # consecutive windows, as the node sees them: the two-window check adds its bit
    typical = switch_of(ctx, "typical")[1]
    cases = {"flat": pair_flags(model, terrain_windows(ctx, model, m, SEED + 100, 0.0)),
             "flat_typical": pair_flags(model, terrain_windows(ctx, model, m, SEED + 100, 0.0,
                                                               typical)),
             "terrain": pair_flags(model, terrain_windows(ctx, model, m, SEED + 100)),
             "flat_long": long_flat_flags(ctx, model, m, SEED + 300),
             "flat_long_typical": long_flat_flags(ctx, model, m, SEED + 300, typical),
             "terrain_sparse": sparse_step_flags(ctx, model, m, SEED + 300),
             "terrain_sparse_typical": sparse_step_flags(ctx, model, m, SEED + 300, typical),
             "terrain_long": long_step_flags(ctx, model, m, SEED + 400),
             "terrain_long_settled": long_step_flags(ctx, model, m, SEED + 400, settled=True),
             "terrain_long_typical": long_step_flags(ctx, model, m, SEED + 400, typical),
             **{f"missed_{k}": _flags(model, v) for k, v in
                missed_edge_inputs(ctx, model, m, SEED + 200).items()}}
    sparse_label = (f"terrain step +-{STEP} L every {SPARSE_EVERY}th touchdown of "
                    f"{SPARSE_STRIDES}-stride runs")
    labels = {"flat": "flat ground, consecutive strides",
              "flat_typical": "flat ground, consecutive strides, typical sensor",
              "terrain": f"terrain step +-{STEP} L per touchdown",
              "terrain_sparse": sparse_label,
              "terrain_sparse_typical": f"{sparse_label}, typical sensor",
              "terrain_long": f"terrain step +-{STEP} L per touchdown of {SPARSE_STRIDES}-stride "
                              "runs",
              "terrain_long_settled": f"terrain step +-{STEP} L per touchdown of "
                                      f"{SPARSE_STRIDES}-stride runs, from stride "
                                      f"{SETTLED_FROM}",
              "terrain_long_typical": f"terrain step +-{STEP} L per touchdown of "
                                      f"{SPARSE_STRIDES}-stride runs, typical sensor",
              "flat_long": f"flat ground, {SPARSE_STRIDES}-stride runs",
              "flat_long_typical": f"flat ground, {SPARSE_STRIDES}-stride runs, typical sensor",
              "missed_a": "missed edges (a): liftoff i-1 + touchdown i",
              "missed_b": "missed edges (b): a whole stance"}
    for key, flagged in cases.items():
        data[key] = {"flagged": float(flagged.mean()), "rows": len(flagged)}
        sensor_name = "typical" if key.endswith("_typical") else "ideal"
        lines.append(f"| {labels[key]} | {sensor_name} | {100 * flagged.mean():.1f}% | | |")
    if progress:
        progress()
    sec = Section("status", f"(h) Status: what {name} flags")
    worst = max(v["flagged"] for key, v in data.items() if key.endswith("/ideal"))
    sec.rows.append(Row("(h) status", f"flagged on held-out families (worst), {name}",
                        f"{100 * worst:.1f}%", "(not in the paper)"))
    for key in cases:
        sec.rows.append(Row("(h) status", f"flagged: {labels[key]}",
                            f"{100 * data[key]['flagged']:.1f}%", "(not in the paper)"))
    sec.text = (f"{n} windows per family (seed {SEED} + family index), {m} runners x "
                f"{N_STRIDES} strides per family for the flat-ground, terrain and missed-edge "
                f"cases ({SPARSE_STRIDES} strides for the rarer step and for the runs stepping "
                f"at every touchdown whose limit has time to learn). Flagged = status bit 1 "
                "(an input or the estimate outside the trained region) or 128 (inconsistent: "
                "the consistency check, or on consecutive strides the two-window check, its "
                "limit learned along each run as the node learns it).\n\n"
                + "\n".join(lines))
    sec.data = data
    return sec


LIMIT_QUANTILES = (0.97, 0.99)
INNOVATION = "y innovation"  # prediction_innovation's column in main's table


def residual_networks(model, terrain=None, params=None
                      ) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    """The model's networks whose output a step moves, by name: the consistency check and,
    where the model has one, the self-calibration network (both read the timing-bias
    direction); with `terrain` (estimator.terrain) also its ground step, the network trained
    to read steps; with `params` (hil_sim.slip.model.SlipParams) also the exact inversion's
    inconsistency (estimator.baseline.history_inconsistency), the reference for what one
    window holds. A stride the inversion cannot solve gives inf: flagged at any limit."""
    nets = {"check": model.residual}
    if model.selfcal is not None:
        nets["self-calibration"] = model.bias_innovation
    if terrain is not None:
        nets["terrain step"] = lambda X: terrain.predict(X)[:, 2]
    if params is not None:
        nets["exact inversion"] = lambda X: _inversion_inconsistency(params, model, X)
    return nets


def _inversion_inconsistency(params, model, X: np.ndarray) -> np.ndarray:
    from slipsense.model_export.estimator.baseline import invert_history
    from slipsense.model_export.estimator.features import HISTORY_INPUTS

    cols = [list(model.inputs).index(n) for n in HISTORY_INPUTS]
    z = invert_history(params, X[:, cols]).inconsistency
    return np.where(np.isfinite(z), z, np.inf)


def clean_stride_limits(ctx: Context, model, n: int, terrain=None, sensor=None, params=None
                        ) -> dict[str, tuple[float, ...]]:
    """Limits a switch would allow on flat ground: the LIMIT_QUANTILES of |output| on n fresh
    held-out windows per training family, for each of residual_networks(model, terrain, params);
    measured noise-free, or through `sensor` (estimator.dataset.SensorSpec)."""
    from slipsense.model_export.estimator.families import FAMILIES
    from slipsense.model_export.estimator.features import feature_matrix
    from slipsense.model_export.report.families import HELD_OUT_SEED, held_out

    def features(ds):
        return ds.features(sensor, seed=ctx.seed)

    X = np.concatenate([feature_matrix(features(held_out(ctx, fam, n, HELD_OUT_SEED + 50 + k)),
                                       model.inputs) for k, fam in enumerate(FAMILIES)])
    X = X[np.isfinite(X).all(axis=1)]
    return {name: tuple(float(q) for q in np.quantile(np.abs(f(X)), LIMIT_QUANTILES))
            for name, f in residual_networks(model, terrain, params).items()}


# Gaits faster, slower and higher than the default ranges (x' 0.5 to 2.6, y 1 to 3) train on.
OUTSIDE_STATES = {
    "x' 2.6 to 3.0": {"xdot": [2.6, 3.0], "y": [1.2, 2.8]},
    "x' 0.3 to 0.5": {"xdot": [0.3, 0.5], "y": [1.2, 2.8]},
    "y 3.0 to 3.5": {"xdot": [0.8, 2.2], "y": [3.0, 3.5]},
}


def outside_rows(model, n: int, seed: int = 980_001) -> list[str]:
    """Markdown rows: windows of the training families with apex i drawn from each of
    OUTSIDE_STATES and from the model's own state range: how many inputs stay inside their box,
    the share flagged, and the unflagged windows' x' and y p99."""
    from slipsense.model_export.estimator.dataset import generate
    from slipsense.model_export.estimator.features import feature_matrix
    from slipsense.model_export.report.unseen import apex_errors

    ranges = model.card["ranges"]
    rows = []
    for label, state in {**OUTSIDE_STATES, "the trained range": ranges["state"]}.items():
        ds = generate(n, seed=seed, ranges={**ranges, "state": state}, progress=False)
        X = feature_matrix(ds.features(), model.inputs)
        err, ok, s = apex_errors(model, X, ds.targets)
        boxed = np.all((X >= model.card["input_min"]) & (X <= model.card["input_max"]), axis=1)
        p99 = (" / ".join(f"{v:.4f}" for v in np.percentile(err[ok], 99, axis=0))
               if ok.sum() > 1 else "-")
        rows.append(f"| {label} | {len(X)} | {100 * boxed.mean():.1f}% | "
                    f"{100 * s['flagged']:.1f}% | {p99} |")
    return rows


SENSORS = {
    "ideal": "no timing error",
    "typical": "the model's typical switch (jitter and threshold bias)",
    "jitter": "the typical switch with its bias removed, as the self-calibration leaves it",
}


def switch_of(ctx: Context, name: str):
    """(estimator.dataset.SensorSpec, hil_sim.slip.sensor.SensorModel) of SENSORS[name], both
    from the context's typical switch; (None, None) for the ideal one."""
    from slipsense.hil_sim.slip.sensor import SensorModel
    from slipsense.model_export.estimator.dataset import SensorSpec

    if name not in SENSORS:
        raise ValueError(f"sensor: one of {', '.join(SENSORS)}, got {name!r}")
    if name == "ideal":
        return None, None
    t = ctx.typical
    bias = (0.0, 0.0) if name == "jitter" else (t.bias_td, t.bias_lo)
    spec = SensorSpec(t.noise_std, *bias, t.quantum)
    return spec, SensorModel(t.noise_std, *bias, t.quantum, seed=ctx.seed)


def _limit(v: float) -> str:
    return f"{v:.5f}" if v >= 1e-4 else f"{v:.1e}"  # the exact inversion's is ~1e-15 noise-free


def main(argv: list[str] | None = None) -> int:
    """`python -m slipsense.model_export.report.status`: the share of terrain-step strides the
    model flags, by step size; with --limits also the share flagged by limits set on flat-ground
    strides of the same switch (a bound on what the networks a step moves can see), and with
    --inversion by the exact inversion's inconsistency, the reference for what one window's
    inputs hold of a step."""
    import argparse
    from pathlib import Path

    from slipsense.model_export.estimator.dataset import RANGES
    from slipsense.model_export.estimator.innovation import flat_ground_innovation, pair_innovation
    from slipsense.model_export.report.run import make_context

    ap = argparse.ArgumentParser(prog="python -m slipsense.model_export.report.status",
                                 description=main.__doc__)
    ap.add_argument("--model", default="default", help="history model (default 'default')")
    ap.add_argument("--steps", default="0.02,0.05,0.1,0.15,0.2",
                    help="ground steps in units of L, comma separated")
    ap.add_argument("--runners", type=int, default=200, help="runners per family (default 200)")
    ap.add_argument("--strides", type=int, default=N_STRIDES,
                    help=f"strides per run (default {N_STRIDES})")
    ap.add_argument("--every", type=int, default=1,
                    help="a step at every K-th touchdown, flat ground between; the table counts "
                         "the stepped strides (default 1: every touchdown)")
    ap.add_argument("--limits", action="store_true",
                    help="also flag with limits at the 97th and 99th percentile of |output| on "
                         "flat-ground held-out strides of every family (3,000 each), for the "
                         "consistency check, the self-calibration network and the model's "
                         "terrain network where it has them; and of |y innovation| (the "
                         "estimate of y_i less the window before's prediction of it) on "
                         "flat-ground runs of 3 x --runners runners per family")
    ap.add_argument("--inversion", action="store_true",
                    help="with --limits: also the exact inversion's inconsistency, what one "
                         "window holds of a step (about 15 ms a stride: ~10 minutes)")
    ap.add_argument("--sensor", choices=tuple(SENSORS), default="ideal",
                    help="the switch that measures the steps and the flat-ground strides the "
                         "limits come from: " + "; ".join(f"{k}: {v}" for k, v in SENSORS.items())
                         + " (default ideal)")
    ap.add_argument("--outside", action="store_true",
                    help="instead: gaits outside the trained state range (4,000 windows each), "
                         "the share flagged and what the unflagged are worth")
    args = ap.parse_args(argv)
    if args.strides < 3 or not 1 <= args.every < args.strides:
        ap.error("--strides must be at least 3 and --every in 1..strides-1")
    if args.outside:
        from slipsense.model_export.estimator.card import load_model

        print("| apex i drawn from | windows | inputs inside their box | flagged | unflagged "
              "p99 x' / y |")
        print("|---|---|---|---|---|")
        print("\n".join(outside_rows(load_model(args.model), 4000)))
        return 0
    ctx = make_context(args.model, args.model, Path("build/report"), quick=True)
    model = ctx.models["history"]
    spec, switch = switch_of(ctx, args.sensor)
    params = ctx.params if args.inversion else None
    limits = (clean_stride_limits(ctx, model, 3000, ctx.terrain, spec, params)
              if args.limits else {})
    if args.limits:  # from flat-ground runs of the same switch: the innovation needs two windows
        flat = flat_ground_innovation(model, ctx.params, {**RANGES, "state": ctx.state_range},
                                      switch, 3 * args.runners, SEED + 7)
        limits[INNOVATION] = tuple(float(q) for q in np.quantile(flat, LIMIT_QUANTILES))
    head = ["ground step per touchdown", "strides", "flagged"]
    for name, qs in limits.items():
        head += [f"{name} > {_limit(v)} (q{100 * q:g})"
                 for v, q in zip(qs, LIMIT_QUANTILES, strict=True)]
    print(f"{args.sensor} switch")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    nets = residual_networks(model, ctx.terrain, params)
    for step in (float(v) for v in args.steps.split(",")):
        pairs = terrain_windows(ctx, model, args.runners, SEED + 100, step, switch,
                                args.strides, args.every)
        pairs = pairs.keep(np.isfinite(pairs.cur).all(axis=1))
        stepped = pairs.stride % args.every == 0
        X_prev, X = pairs.prev[stepped], pairs.cur[stepped]
        cells = [f"+-{step:g} L", str(len(X)),
                 f"{100 * pair_flags(model, pairs)[stepped].mean():.1f}%"]
        for name, qs in limits.items():
            f = nets.get(name)
            r = np.abs(f(X) if f is not None else pair_innovation(model, X_prev, X))
            cells += [f"{100 * np.mean(~(r <= v)):.1f}%" for v in qs]
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
