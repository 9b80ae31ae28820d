"""(d) Basin of attraction of the test controller, full state vs the estimator in the loop.

Rule (written into docs/results.md): start states on a regular grid over START_STATE, the
controller's test region around TEST_POINT (fixed, not the estimator's training range: loops
started at the training range's edge leave it in their first strides); each starts as
a steady dead-beat gait (loop.WARMUP strides), then N_STRIDES strides under
slip.controller.ApexController towards the set-point TEST_POINT. A start state is in the basin
(converged) when no stride failed (any hil_sim Failure) and the apex after the N_STRIDES-th
controlled stride lies within TOL of the set-point in both x' and y. States without a dead-beat gait
are not start states and count as outside for both. Basin area = converged fraction x range area.
"""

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
from slipsense.model_export.report.loop import run_loop
from slipsense.model_export.report.wide import WIDE_STATE

N_STRIDES = 20
TOL = 0.1
WIDE_LABEL = "history, wide training range"
# The paper's test region (the range the committed models were trained over before the default
# moved to model_export.estimator.dataset.RANGES, which also holds the states these loops visit).
START_STATE = {"xdot": [1.0, 2.5], "y": [1.0, 1.6]}
GRIDS = {False: ((25, 13), (49, 25)), True: ((7, 5), (11, 7))}  # (n_xdot, n_y) per resolution


def _smaller(d: float) -> str:
    return f"{d:.1f}% smaller" if d >= 0 else f"{-d:.1f}% larger"


def grid(state_range: dict, n_xdot: int, n_y: int) -> tuple[np.ndarray, np.ndarray]:
    xs = np.linspace(*state_range["xdot"], n_xdot)
    ys = np.linspace(*state_range["y"], n_y)
    return np.meshgrid(xs, ys, indexing="ij")


def converged(run, xdot_d: float, y_d: float, tol: float = TOL) -> np.ndarray:
    """(M,) the runner completed every stride and ended within tol of the set-point."""
    ro = run.rollout
    end_x, end_y = ro.xdot_next[:, -1], ro.y_next[:, -1]
    with np.errstate(invalid="ignore"):
        near = (np.abs(end_x - xdot_d) <= tol) & (np.abs(end_y - y_d) <= tol)
    return ro.ok & run.start_ok & near


def basin_map(
    params, controller, X, Y, estimator=None, sensor=None, n_strides=N_STRIDES, start=None
):
    """Converged mask of shape X.shape for start states (X, Y); start: their dead-beat gaits."""
    run = run_loop(params, controller, X.ravel(), Y.ravel(), n_strides, estimator, sensor,
                   start=start)
    return converged(run, controller.xdot_d, controller.y_d).reshape(X.shape)


def evaluate(ctx: Context, progress=None) -> Section:
    from slipsense.hil_sim.slip.controller import ApexController
    from slipsense.hil_sim.slip.deadbeat import deadbeat

    ctrl = ApexController(ctx.params, *TEST_POINT)
    sr = START_STATE
    area = (sr["xdot"][1] - sr["xdot"][0]) * (sr["y"][1] - sr["y"][0])
    variants = [("full state", None, None)] + [
        (ctx.model_names[k], ctx.models[k], None) for k in ("history", "four_input")
    ] + [(f"{ctx.model_names['history']}, typical sensor", ctx.models["history"], ctx.typical)]
    if ctx.wide is not None:  # None: no wide-range model for this robot (report.run)
        variants.append((WIDE_LABEL, ctx.wide, None))
    sec = Section("basin", "(d) Basin of attraction")
    results: dict[str, dict[str, float]] = {}
    maps = {}
    for res_i, (nx, ny) in enumerate(GRIDS[ctx.quick]):
        X, Y = grid(sr, nx, ny)
        start = deadbeat(ctx.params, X.ravel(), Y.ravel())
        for label, est, sensor in variants:
            conv = basin_map(ctx.params, ctrl, X, Y, est, sensor, start=start)
            results.setdefault(label, {})[f"{nx}x{ny}"] = float(conv.mean()) * area
            maps[(label, res_i)] = (X, Y, conv)
            if progress:
                progress()
    res_keys = [f"{nx}x{ny}" for nx, ny in GRIDS[ctx.quick]]
    full = results["full state"]
    diff = {
        label: {k: 100.0 * (full[k] - v) / full[k] if full[k] > 0 else np.nan
                for k, v in r.items()}
        for label, r in results.items()
    }
    fig, axes = new_figure(1, len(variants), figsize=(3.6 * len(variants), 3.5), squeeze=False)
    for ax, (label, _, _) in zip(axes[0], variants, strict=True):
        X, Y, conv = maps[(label, 1)]
        ax.pcolormesh(X, Y, conv.astype(float), shading="nearest", cmap="Greens", vmin=0, vmax=1.2)
        ax.plot(*TEST_POINT, "r*", ms=12, label="set-point")
        ax.set_title(f"{label}: area {results[label][res_keys[1]]:.3f}", fontsize=9)
        ax.set_xlabel("start x'")
        ax.set_ylabel("start y")
    axes[0][0].legend(loc="lower right")
    sec.figures.append(save_figure(fig, ctx.figure_path("basin")))
    for label in results:
        if label == "full state":
            ours = ", ".join(f"{k}: area {full[k]:.3f}" for k in res_keys)
            sec.rows.append(Row("(d) basin", "full-state basin area", ours, "(reference)",
                                "basin.png"))
            continue
        ours = ", ".join(
            f"{k}: area {fmt(results[label][k], 3)}, {_smaller(diff[label][k])}" for k in res_keys
        )
        what = "ablation: training range" if label == WIDE_LABEL else "(d) basin"
        sec.rows.append(Row(what, f"basin with {label} vs full state", ours,
                            "9.4% smaller", "basin.png"))
    sec.text = (
        f"Basin rule: start states on an n_x' x n_y grid over x' {sr['xdot']}, y {sr['y']} (the "
        f"controller's test region, model_export.report.basin.START_STATE), each a steady "
        f"dead-beat gait for 2 strides (so the estimator has a steady gait's switch "
        f"measurements), then {N_STRIDES} strides of "
        f"hil_sim.slip.controller.ApexController towards the set-point x' = {TEST_POINT[0]}, "
        f"y = {TEST_POINT[1]}. Converged: no hil_sim failure in any stride and the final apex "
        f"within {TOL} of the set-point in x' and in y ({TOL} is the paper's accuracy bar: "
        f"with the typical sensor errors the loop settles a few hundredths off the set-point, "
        f"which is convergence, not failure); any failure, or no dead-beat gait at the "
        f"start state, counts as outside. Area = converged fraction x {area:.2f} (range area). "
        f"Difference = (full - estimator) / full. The estimator commands touchdown i from its "
        f"prediction of apex i made at liftoff i-1, from an ideal switch or, where named, the "
        f"typical sensor errors (model_export.estimator.dataset.TYPICAL_SENSOR). Training-range "
        f"ablation: from the basin's edge the controller's first strides throw the runner up "
        f"to y ~ 3 and down to x' ~ 0.5, outside the start region; the estimator's training "
        f"range is x' {ctx.state_range['xdot']}, y {ctx.state_range['y']} (the history "
        + (f"model's card); the last panel is a 32-32 history network trained over "
           f"x' {WIDE_STATE['xdot']}, y {WIDE_STATE['y']} (model_export/report/wide.py)."
           if ctx.wide is not None else
           "model's card); no wide-range model was given for this robot (--wide-model), so "
           "that panel is left out.")
    )
    sec.data = {"area": results, "diff_percent": diff, "resolutions": res_keys,
                "maps": {f"{k[0]}@{k[1]}": v[2] for k, v in maps.items()}}
    return sec
