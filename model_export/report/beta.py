"""(b) Sensitivity to a model error: the true plant has beta + delta_beta, the estimator was
made for beta. At the test point the plant runs its own dead-beat gait; the estimate is the
inversion of the beta model under the steady-gait assumption (estimator.baseline.invert_steady,
exact on a steady gait: the best a four-input estimator made for beta can do there), and the
trained networks, made for the project's beta."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from slipsense.model_export.estimator.features import FOUR_INPUTS, feature_matrix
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

BETAS = {False: (10.0, 20.0, 30.0, 40.0, 50.0), True: (20.0, 40.0)}
DBETAS = {False: np.arange(0.0, 6.01, 1.0), True: np.array([0.0, 3.0, 6.0])}


def _measure(params, dbetas):
    """Features of the test point's steady gait for plants beta + dbeta (NaN: no gait)."""
    cols = []
    for db in dbetas:
        ro, ok = steady_rollout(replace(params, beta=params.beta + db), *TEST_POINT, 3)
        cols.append(measured_features(ro, 2))
    return {k: np.concatenate([c[k] for c in cols]) for k in cols[0]}


def evaluate(ctx: Context, progress=None) -> Section:
    from slipsense.model_export.estimator.baseline import invert_steady

    betas, dbetas = BETAS[ctx.quick], DBETAS[ctx.quick]
    truth = np.array(TEST_POINT)
    err = {}
    for beta in betas:
        p = replace(ctx.params, beta=beta)
        cols = _measure(p, dbetas)
        X = feature_matrix(cols, FOUR_INPUTS)
        est = np.full((len(X), 4), np.nan)
        ok = np.isfinite(X).all(axis=1)
        if ok.any():
            est[ok] = invert_steady(p, X[ok]).estimate
        err[beta] = np.abs(est[:, :2] - truth)
    nn = {}
    cols = _measure(ctx.params, dbetas)
    for key, model in ctx.models.items():
        nn[key] = np.abs(predict(model, cols)[:, :2] - truth)
    if progress:
        progress()
    fig, axes = new_figure(1, 2, figsize=(10, 3.8), squeeze=False)
    for c, name in enumerate(("x'", "y")):
        ax = axes[0][c]
        for beta in betas:
            ax.plot(dbetas, err[beta][:, c], "o-", label=f"inversion, beta = {beta:g}")
        for key in nn:
            ax.plot(dbetas, nn[key][:, c], "k--" if key == "history" else "k:",
                    label=f"{ctx.model_names[key]} (beta = {ctx.params.beta:g})")
        ax.set_xlabel("delta beta (plant beta - estimator beta)")
        ax.set_ylabel(f"|error| of {name} at the test point")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    sec = Section("beta", "(b) Sensitivity to a stiffness model error")
    sec.figures.append(save_figure(fig, ctx.figure_path("beta_sensitivity")))
    last = len(dbetas) - 1
    for beta in betas:
        ours = f"x' {fmt(err[beta][last, 0], 3)}, y {fmt(err[beta][last, 1], 3)}"
        sec.rows.append(Row("(b) delta beta", f"inversion for beta = {beta:g}, |error| at "
                            f"delta beta = {dbetas[last]:g}", ours,
                            "(figure only)",
                            "beta_sensitivity.png"))
    for key in nn:
        ours = f"x' {fmt(nn[key][last, 0], 3)}, y {fmt(nn[key][last, 1], 3)}"
        sec.rows.append(Row("(b) delta beta", f"{ctx.model_names[key]} (beta = "
                            f"{ctx.params.beta:g}), |error| at delta beta = {dbetas[last]:g}",
                            ours, "(not reported)", "beta_sensitivity.png"))
    sec.text = (
        f"Test point x' = {TEST_POINT[0]}, y = {TEST_POINT[1]}; the plant (beta + delta beta, "
        f"damping as the default) runs its own dead-beat gait; stride 2 is measured by an ideal "
        f"switch. Lines: the steady-gait inversion of the beta model (exact on this gait: the "
        f"four-input estimator's ideal), and the trained networks (made for beta = "
        f"{ctx.params.beta:g}). An error near 1 or more means the least-squares inversion settled "
        f"on a far-away apex."
    )
    sec.data = {"inversion": err, "nn": nn, "dbetas": dbetas}
    return sec
