"""(a) Estimation error over the discretized state space, each state run under its dead-beat
command, measured through the switch over a short rollout (so T_f holds the real ascent)."""

from __future__ import annotations

import numpy as np

from slipsense.model_export.report.common import (
    Context,
    Row,
    Section,
    fmt,
    measured_features,
    new_figure,
    predict,
    save_figure,
    steady_rollout,
)

GRID = {False: (31, 25), True: (7, 5)}
STRIDE = 2  # measured stride: its window (strides 1, 2) lies wholly in the steady rollout
PAPER_BOUND = 0.1  # the paper: errors below 0.1 over most of the state space
NAMES = {"xdot": "x'", "y": "y"}


def errors(ctx: Context, X: np.ndarray, Y: np.ndarray, sensor=None) -> dict[str, np.ndarray]:
    """|estimate - truth| of apex i (x', y) per model, shape X.shape (NaN where no gait)."""
    ro, _ = steady_rollout(ctx.params, X.ravel(), Y.ravel(), STRIDE + 1)
    cols = measured_features(ro, STRIDE, sensor)
    truth = np.column_stack([ro.xdot[:, STRIDE], ro.y[:, STRIDE]])
    out = {}
    for key, model in ctx.models.items():
        err = np.abs(predict(model, cols)[:, :2] - truth)
        out[f"{key}_xdot"] = err[:, 0].reshape(X.shape)
        out[f"{key}_y"] = err[:, 1].reshape(X.shape)
    return out


def evaluate(ctx: Context, progress=None) -> Section:
    sr = ctx.state_range
    nx, ny = GRID[ctx.quick]
    X, Y = np.meshgrid(np.linspace(*sr["xdot"], nx), np.linspace(*sr["y"], ny), indexing="ij")
    clean = errors(ctx, X, Y)
    noisy = errors(ctx, X, Y, ctx.typical)
    if progress:
        progress()
    keys = ("history", "four_input")
    fig, axes = new_figure(2, 2, figsize=(10, 7.2), squeeze=False)
    vmax = max(np.nanmax(clean[f"{k}_{o}"]) for k in keys for o in ("xdot", "y"))
    for r, key in enumerate(keys):
        for c, out in enumerate(("xdot", "y")):
            ax = axes[r][c]
            im = ax.pcolormesh(X, Y, clean[f"{key}_{out}"], shading="nearest", cmap="viridis",
                               vmin=0, vmax=vmax)
            ax.set_title(f"{ctx.model_names[key]}: |error| of {NAMES[out]}")
            ax.set_xlabel("apex x'")
            ax.set_ylabel("apex y")
            fig.colorbar(im, ax=ax)
    sec = Section("state_space", "(a) Estimation error over the state space")
    sec.figures.append(save_figure(fig, ctx.figure_path("state_space_error")))
    gait = np.isfinite(clean["history_xdot"])
    for key in keys:
        for out in ("xdot", "y"):
            e, en = clean[f"{key}_{out}"][gait], noisy[f"{key}_{out}"][gait]
            ours = (
                f"noise-free mean {fmt(e.mean())}, max {fmt(e.max())}, "
                f"{100 * np.mean(e < PAPER_BOUND):.0f}% of states < {PAPER_BOUND}; typical noise "
                f"mean {fmt(en.mean())}, max {fmt(en.max())}"
            )
            sec.rows.append(Row("(a) state space",
                                f"{ctx.model_names[key]}: |error| of {NAMES[out]}",
                                ours, "< 0.1 over most of the state space",
                                "state_space_error.png"))
    sec.text = (
        f"{nx} x {ny} apex states over x' {sr['xdot']}, y {sr['y']}; {int(gait.sum())} have a "
        f"dead-beat gait (the others are blank). Each runs 3 strides under its dead-beat command "
        f"(slip.deadbeat); stride {STRIDE} is measured through the switch (noise-free, and with "
        f"the typical sensor errors of estimator.dataset.TYPICAL_SENSOR) and estimated."
    )
    sec.data = {"clean": clean, "noisy": noisy, "gait": gait}
    return sec
