"""Ablations: the sensor-realistic T_f against the idealized apex-to-touchdown fall time; with and
without the previous stride's inputs; network size (E1's table in docs/estimator.md, not redone).

The T_f ablation trains two four-input networks with identical settings on one fresh dataset:
one on the switch's T_f,i = t_td,i - t_lo,i-1, one on the idealized fall time apex i -> touchdown
i (what a simulation can give but a switch cannot). The idealized network is then evaluated on
its own exact input and on T_f / 2, the best stand-in a firmware has (ascent = descent).
"""

from __future__ import annotations

import numpy as np

from slipsense.model_export.report.common import Context, Row, Section, fmt, new_figure, save_figure

SAMPLES = {False: 40_000, True: 3_000}
HIDDEN = {False: [32, 32], True: [8]}
MAX_SECONDS = {False: 45.0, True: 2.0}
MAX_EPOCHS = {False: 200, True: 5}


def _tf_ablation(ctx: Context) -> dict[str, np.ndarray]:
    from slipsense.model_export.estimator.dataset import generate
    from slipsense.model_export.estimator.train import TrainConfig, fit, split_runners

    ds = generate(SAMPLES[ctx.quick], params=ctx.params, seed=ctx.seed + 11, progress=False)
    tr, va, te = split_runners(ds.runner, ctx.seed)
    f = ds.features()
    rest = np.column_stack([f["t_stance"], f["phi_td"], f["zeta_td"]])
    real = np.column_stack([f["t_flight"], rest])
    ideal = np.column_stack([ds.t_fall, rest])
    half = np.column_stack([f["t_flight"] / 2, rest])
    Y = ds.targets[:, :2]
    cfg = TrainConfig(hidden=HIDDEN[ctx.quick], max_epochs=MAX_EPOCHS[ctx.quick],
                      max_seconds=MAX_SECONDS[ctx.quick], seed=ctx.seed)
    out = {}
    for name, X in (("real", real), ("ideal", ideal)):
        res = fit(X[tr], Y[tr], X[va], Y[va], cfg, progress=False)
        out[f"{name} on {name}"] = np.abs(res.predict(X[te]) - Y[te])
        if name == "ideal":
            out["ideal on T_f/2"] = np.abs(res.predict(half[te]) - Y[te])
    return out


def evaluate(ctx: Context, progress=None) -> Section:
    sec = Section("ablations", "Ablations")
    tf = _tf_ablation(ctx)
    if progress:
        progress()
    labels = {
        "real on real": "trained and run on the switch's T_f (this project)",
        "ideal on ideal": "trained and run on the idealized fall time (not measurable)",
        "ideal on T_f/2": "trained on the idealized fall time, run on T_f / 2",
    }
    fig, ax = new_figure(figsize=(6.5, 3.6))
    pos = np.arange(len(tf))
    mae = np.array([e.mean(axis=0) for e in tf.values()])
    ax.bar(pos - 0.2, mae[:, 0], 0.4, label="x'")
    ax.bar(pos + 0.2, mae[:, 1], 0.4, label="y")
    ax.set_xticks(pos, [k.replace(" on ", "\non ") for k in tf], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("test MAE (four-input network)")
    ax.legend()
    sec.figures.append(save_figure(fig, ctx.figure_path("ablation_flight_time")))
    for key, e in tf.items():
        p95 = np.percentile(e, 95, axis=0)
        sec.rows.append(Row("ablation: T_f", labels[key],
                            f"MAE x' {fmt(e[:, 0].mean())}, y {fmt(e[:, 1].mean())}; p95 x' "
                            f"{fmt(p95[0])}, y {fmt(p95[1])}",
                            "(not in the paper)", "ablation_flight_time.png"))
    for key in ("history", "four_input"):
        m = getattr(ctx.models[key], "card", {}).get("metrics", {})
        if not m:
            continue
        nf, tn = m["noise_free"], m["typical_noise"]
        sec.rows.append(Row(
            "ablation: history", f"{ctx.model_names[key]} ({len(ctx.models[key].inputs)} inputs),"
            " card test set",
            f"MAE x' {fmt(nf['xdot']['mae'])}, y {fmt(nf['y']['mae'])} noise-free; "
            f"{fmt(tn['xdot']['mae'])}, {fmt(tn['y']['mae'])} typical noise",
            "four inputs only", ""))
    sec.text = (
        f"T_f ablation: one dataset of {SAMPLES[ctx.quick]} strides (estimator.dataset."
        f"generate, seed {ctx.seed + 11}), split by runner, two {HIDDEN[ctx.quick]} networks "
        f"trained alike (at most {MAX_SECONDS[ctx.quick]:g} s each), noise-free test set. The "
        "history rows are the committed models' card metrics (basin and state-space rows above "
        "compare them in closed loop). Network size: see the table in docs/estimator.md, "
        "section \"Network size\" (the project's sweep; not redone here)."
    )
    sec.data = {"tf": {k: v.mean(axis=0) for k, v in tf.items()}}
    return sec
