"""(g) By controller family: each model on held-out rollouts of every controller family.

A user's controller is not ours. Each family of estimator.families is rolled out afresh from a
seed no training set uses, and every model is scored on apex i there: in float, in the firmware's
integer arithmetic (the host-built core for the model it links, the bit-exact integer reference
for the others), with the ideal switch and with the typical sensor.
"""

from __future__ import annotations

import copy

import numpy as np

from slipsense.model_export.report.common import Context, Row, Section

SAMPLES = {False: 5000, True: 600}
HELD_OUT_SEED = 900_001  # no training or test set of the project uses seeds this large
APEX = ("xdot", "y")


def held_out(ctx: Context, family: str, n: int, seed: int):
    """n fresh two-stride windows of one family over the context's state range."""
    from slipsense.model_export.estimator.dataset import RANGES, generate

    ranges = copy.deepcopy(RANGES)
    ranges["state"] = ctx.state_range
    ranges["families"] = {family: 1.0}
    return generate(n, ctx.params, seed=seed, ranges=ranges, progress=False)


def _integer_backend(model):
    """The firmware arithmetic for a committed-style model: the host-built core when it runs this
    model, else the bit-exact integer reference; None for a model without a card."""
    from slipsense.model_export.fixedpoint.backends import BackendError, make_backend

    if not hasattr(model, "card"):
        return None
    try:
        return make_backend("firmware", model)
    except BackendError:
        return make_backend("reference", model)


def _errors(pred: np.ndarray, truth: np.ndarray) -> dict[str, dict[str, float]]:
    err = np.abs(pred[:, :2] - truth[:, :2])
    return {o: {"mae": float(err[:, k].mean()), "p95": float(np.percentile(err[:, k], 95))}
            for k, o in enumerate(APEX)}


def evaluate(ctx: Context, progress=None) -> Section:
    from slipsense.model_export.estimator.dataset import TYPICAL_SENSOR
    from slipsense.model_export.estimator.families import FAMILIES
    from slipsense.model_export.estimator.features import feature_matrix

    n = SAMPLES[ctx.quick]
    integer = {key: _integer_backend(m) for key, m in ctx.models.items()}
    data: dict[str, dict[str, dict[str, dict[str, dict[str, float]]]]] = {}
    lines = ["| model | family | backend | sensor | x' MAE | x' p95 | y MAE | y p95 |",
             "|---|---|---|---|---|---|---|---|"]
    for k, family in enumerate(FAMILIES):
        ds = held_out(ctx, family, n, HELD_OUT_SEED + k)
        for sensor_name, sensor in (("ideal", None), ("typical", TYPICAL_SENSOR)):
            cols = ds.features(sensor, seed=ctx.seed)
            for key, model in ctx.models.items():
                X = feature_matrix(cols, model.inputs)
                runs = {"float": model.predict(X)}
                if integer[key] is not None:
                    runs[integer[key].name] = integer[key].estimate(X)[0]
                for backend, pred in runs.items():
                    e = _errors(pred, ds.targets)
                    name = ctx.model_names[key]
                    data.setdefault(name, {}).setdefault(family, {}).setdefault(backend, {})[
                        sensor_name] = e
                    lines.append(
                        f"| {name} | {family} | {backend} | {sensor_name} | "
                        f"{e['xdot']['mae']:.4f} | {e['xdot']['p95']:.4f} | "
                        f"{e['y']['mae']:.4f} | {e['y']['p95']:.4f} |")
        if progress:
            progress()
    sec = Section("families", "(g) By controller family (held-out rollouts)")
    for name, fams in data.items():
        worst = max((fams[f][b]["ideal"]["xdot"]["mae"], f) for f in fams for b in fams[f])
        sec.rows.append(Row("(g) families", f"worst x' MAE over families, {name}, ideal switch",
                            f"{worst[0]:.4f} ({worst[1]})", "(not in the paper)"))
    sec.text = (f"{n} windows per family, rolled out from seed {HELD_OUT_SEED} + family index "
                "(no training set uses these rollouts). Apex i only; 'firmware' is the host-built "
                "core (bit-exact with the STM32 build), 'reference' the bit-exact integer "
                "reference.\n\n" + "\n".join(lines))
    sec.data = data
    return sec
