"""(f) Uneven terrain: random ground steps, how often the runner keeps going.

Runners start in the set-point's steady gait on flat ground; after the warm-up every touchdown
meets ground at a random height, uniform in [-s, s] and independent per touchdown (a step at
every stride). Kept going = no hil_sim failure in N_STRIDES strides.
"""

from __future__ import annotations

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
