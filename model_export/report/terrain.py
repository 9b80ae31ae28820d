"""(f) Uneven terrain: random ground steps, how often the runner keeps going.

Runners start in the set-point's steady gait on flat ground; after the warm-up every touchdown
meets ground at a random height, uniform in [-s, s] and independent per touchdown (a step at
every stride). Kept going = no hil_sim failure in N_STRIDES strides.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slipsense.model_export.report.common import (
    TEST_POINT,
    Context,
    Row,
    Section,
    new_figure,
    save_figure,
)
from slipsense.model_export.report.loop import WARMUP, run_loop

STEPS = {False: (0.0, 0.1, 0.2, 0.25, 0.3, 0.35, 0.4, 0.5), True: (0.0, 0.3)}
RUNNERS = {False: 300, True: 40}
N_STRIDES = 30


def evaluate(ctx: Context, progress=None) -> Section:
    from slipsense.hil_sim.slip.controller import ApexController
    from slipsense.hil_sim.slip.deadbeat import deadbeat

    ctrl = ApexController(ctx.params, *TEST_POINT)
    steps, m = STEPS[ctx.quick], RUNNERS[ctx.quick]
    rng = np.random.default_rng(ctx.seed)
    n = N_STRIDES + WARMUP
    x0, y0 = np.full(m, TEST_POINT[0]), np.full(m, TEST_POINT[1])
    start = deadbeat(ctx.params, x0, y0)
    history = ctx.model_names["history"]
    variants = {"full state": (None, None), history: (ctx.models["history"], None),
                ctx.model_names["four_input"]: (ctx.models["four_input"], None)}
    if ctx.terrain is not None:
        variants[f"{history} + ground steps"] = (ctx.models["history"], ctx.terrain)
    kept: dict[str, list[float]] = {k: [] for k in variants}
    for s in steps:
        ground = rng.uniform(-s, s, (m, n))
        ground[:, :WARMUP] = 0.0
        for label, (est, terrain) in variants.items():
            run = run_loop(ctx.params, ctrl, x0, y0, N_STRIDES, est, ground=ground, start=start,
                           terrain=terrain)
            kept[label].append(float(run.rollout.ok.mean()))
        if progress:
            progress()
    fig, axes = new_figure(figsize=(5.5, 3.8))
    for label, v in kept.items():
        axes.plot(steps, 100 * np.array(v), "o-", label=label)
    axes.set_xlabel("ground step s: heights uniform in [-s, s] per touchdown")
    axes.set_ylabel(f"% of runners going after {N_STRIDES} strides")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8)
    sec = Section("terrain", "(f) Uneven terrain")
    sec.figures.append(save_figure(fig, ctx.figure_path("terrain")))
    for label, v in kept.items():
        ours = ", ".join(f"s={s:g}: {100 * k:.0f}%" for s, k in zip(steps, v, strict=True))
        sec.rows.append(Row("(f) terrain", f"kept going, {label}", ours, "(figure only)",
                            "terrain.png"))
    sec.text = (f"{m} runners per step size, {N_STRIDES} controlled strides after a flat "
                f"warm-up of {WARMUP}; set-point x' = {TEST_POINT[0]}, y = {TEST_POINT[1]} (y "
                f"absolute, ground datum 0). The estimators were trained on flat ground"
                + ("." if ctx.terrain is None else
                   f"; \"{history} + ground steps\" acts on the terrain network "
                   f"({ctx.terrain.card['name']}, trained on stepped ground), its steps summed "
                   "from the flat warm-up (docs/estimator.md, \"Ground steps\")."))
    sec.data = {"kept": kept, "steps": steps}
    return sec


def main(argv: list[str] | None = None) -> int:
    """`python -m slipsense.model_export.report.terrain`: section (f)'s loop with another
    controller: the share of runners kept going with the true state, the estimator, and the
    estimator with its ground steps."""
    import argparse

    from slipsense.hil_sim.slip.controller import ApexController
    from slipsense.hil_sim.slip.deadbeat import deadbeat
    from slipsense.model_export.report.run import make_context

    ap = argparse.ArgumentParser(prog="python -m slipsense.model_export.report.terrain",
                                 description=main.__doc__.split("\n\n")[0] if main.__doc__
                                 else None)
    ap.add_argument("--setpoint", default=f"{TEST_POINT[0]},{TEST_POINT[1]}", metavar="XDOT,Y",
                    help="the controller's set-point and the runners' start (default the "
                    "paper's test point)")
    ap.add_argument("--rate", type=float, default=0.3,
                    help="the E/R controller's closed-loop eigenvalue (default 0.3, the report's)")
    ap.add_argument("--deadbeat-hold", action="store_true",
                    help="instead: the dead-beat command that holds the (estimated) apex")
    ap.add_argument("--steps", default="0.2,0.3", help="step sizes s, comma separated")
    ap.add_argument("--runners", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    try:
        xd, yd = (float(v) for v in args.setpoint.split(","))
        steps = [float(v) for v in args.steps.split(",")]
    except ValueError:
        ap.error(f"--setpoint takes XDOT,Y and --steps numbers, comma separated; got "
                 f"{args.setpoint!r}, {args.steps!r}")
    if args.runners < 1:
        ap.error(f"--runners must be >= 1, got {args.runners}")
    ctx = make_context("default", "four_input", Path("build/report_terrain"), quick=True)
    if ctx.terrain is None:
        ap.error("the default model has no terrain network (model_export/models/"
                 "default_terrain.json): `python -m slipsense.model_export.estimator.terrain`")
    if args.deadbeat_hold:
        def ctrl(i, x, y):
            d = deadbeat(ctx.params, x, y)
            return d.phi_td, d.zeta_td
    else:
        try:
            ctrl = ApexController(ctx.params, xd, yd, rate=args.rate)
        except ValueError as exc:
            ap.error(str(exc))
    m = args.runners
    x0, y0 = np.full(m, xd), np.full(m, yd)
    start = deadbeat(ctx.params, x0, y0)
    rng = np.random.default_rng(args.seed)
    for s in steps:
        ground = rng.uniform(-s, s, (m, N_STRIDES + WARMUP))
        ground[:, :WARMUP] = 0.0
        kept = {label: float(run_loop(ctx.params, ctrl, x0, y0, N_STRIDES, est, ground=ground,
                                      start=start, terrain=terr).rollout.ok.mean())
                for label, est, terr in (("full state", None, None),
                                         ("default", ctx.models["history"], None),
                                         ("default + ground steps", ctx.models["history"],
                                          ctx.terrain))}
        print(f"s={s:g}: " + ", ".join(f"{k} {100 * v:.0f}%" for k, v in kept.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
