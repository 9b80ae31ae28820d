"""(e) One trajectory converging to the set-point both ways: full state and the estimator."""

from __future__ import annotations

import numpy as np

from slipsense.model_export.report.common import (
    TEST_POINT,
    Context,
    Row,
    Section,
    fmt,
    new_figure,
    save_figure,
)
from slipsense.model_export.report.loop import WARMUP, run_loop

START = (2.0, 1.2)
N_STRIDES = 15


def evaluate(ctx: Context, progress=None) -> Section:
    from slipsense.hil_sim.slip.controller import ApexController

    ctrl = ApexController(ctx.params, *TEST_POINT)
    runs = {"full state": run_loop(ctx.params, ctrl, *START, N_STRIDES)}
    runs[ctx.model_names["history"]] = run_loop(ctx.params, ctrl, *START, N_STRIDES,
                                                ctx.models["history"])
    if progress:
        progress()
    fig, axes = new_figure(1, 2, figsize=(10, 3.8), squeeze=False)
    n = N_STRIDES + WARMUP
    k = np.arange(n + 1)
    final = {}
    for label, run in runs.items():
        ro = run.rollout
        xs = np.concatenate([ro.xdot[0], ro.xdot_next[0, -1:]])
        ys = np.concatenate([ro.y[0], ro.y_next[0, -1:]])
        final[label] = (xs[-1], ys[-1], bool(ro.ok[0]))
        for c, v in enumerate((xs, ys)):
            axes[0][c].plot(k, v, "o-", ms=3, label=f"true apex, {label}")
        if label != "full state":
            est = run.estimates[0, WARMUP:]
            for c in range(2):
                axes[0][c].plot(k[WARMUP:n], est[:, c], "x", label="estimate used at touchdown")
    for c, (name, d) in enumerate((("x'", TEST_POINT[0]), ("y", TEST_POINT[1]))):
        axes[0][c].axhline(d, color="gray", lw=0.8)
        axes[0][c].axvline(WARMUP, color="gray", ls=":", lw=0.8)
        axes[0][c].set_xlabel("apex index (the controller commands from the dotted line on)")
        axes[0][c].set_ylabel(f"apex {name}")
        axes[0][c].grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    sec = Section("trajectory", "(e) One trajectory, both ways")
    sec.figures.append(save_figure(fig, ctx.figure_path("trajectory")))
    for label, (x, y, ok) in final.items():
        ours = (f"after {N_STRIDES} strides: x' {fmt(x, 3)}, y {fmt(y, 3)}"
                + ("" if ok else " (failed)"))
        sec.rows.append(Row("(e) trajectory", f"from {START} with {label}", ours,
                            "converges both ways", "trajectory.png"))
    sec.text = (f"Start: a steady gait at x' = {START[0]}, y = {START[1]}; set-point x' = "
                f"{TEST_POINT[0]}, y = {TEST_POINT[1]}.")
    sec.data = {"final": final}
    return sec
