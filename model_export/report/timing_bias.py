"""(c) Sensitivity to a timing bias on the switch edges: a force-threshold switch that closes b
late and opens b early (hil_sim.slip.sensor bias_td = +b, bias_lo = -b: stance 2b short, flight 2b
long), and a switch whose touchdown edge alone is b late."""

from __future__ import annotations

import numpy as np

from slipsense.model_export.report.common import (
    TEST_POINT,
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

BIASES = {False: np.linspace(0.0, 0.06, 13), True: np.array([0.0, 0.03, 0.06])}
KINDS = {"threshold (td +b, lo -b)": (1.0, -1.0), "touchdown late (td +b)": (1.0, 0.0)}


def evaluate(ctx: Context, progress=None) -> Section:
    from slipsense.hil_sim.slip.sensor import SensorModel

    biases = BIASES[ctx.quick]
    ro, ok = steady_rollout(ctx.params, *TEST_POINT, 3)
    if not ok.all():
        raise RuntimeError("no dead-beat gait at the test point")
    truth = np.array(TEST_POINT)
    err: dict[tuple[str, str], np.ndarray] = {}
    for kind, (s_td, s_lo) in KINDS.items():
        for key, model in ctx.models.items():
            e = []
            for b in biases:
                cols = measured_features(ro, 2, SensorModel(bias_td=s_td * b, bias_lo=s_lo * b))
                e.append(np.abs(predict(model, cols)[0, :2] - truth))
            err[(kind, key)] = np.array(e)
    if progress:
        progress()
    fig, axes = new_figure(1, 2, figsize=(10, 3.8), squeeze=False)
    styles = {"history": "-", "four_input": "--"}
    for c, name in enumerate(("x'", "y")):
        ax = axes[0][c]
        for (kind, key), e in err.items():
            ax.plot(biases, e[:, c], styles[key], marker="o", ms=3,
                    label=f"{ctx.model_names[key]}, {kind}")
        ax.axhline(0.1, color="gray", lw=0.8)
        ax.set_xlabel("timing bias b (non-dimensional time)")
        ax.set_ylabel(f"|error| of {name} at the test point")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    sec = Section("timing_bias", "(c) Sensitivity to a timing bias")
    sec.figures.append(save_figure(fig, ctx.figure_path("timing_bias")))
    for (kind, key), e in err.items():
        ours = f"at b = {biases[-1]:g}: x' {fmt(e[-1, 0], 3)}, y {fmt(e[-1, 1], 3)}"
        sec.rows.append(Row("(c) timing bias", f"{ctx.model_names[key]}, {kind}", ours,
                            "(figure only)", "timing_bias.png"))
    sec.text = (
        f"Test point x' = {TEST_POINT[0]}, y = {TEST_POINT[1]} in its dead-beat gait; stride 2's "
        f"edges measured with a constant bias b from 0 to {biases[-1]:g} (non-dimensional; "
        f"0.06 is 19 ms for a 1 m leg). The typical bias of the docs is 0.00094."
    )
    sec.data = {"err": err, "biases": biases}
    return sec
