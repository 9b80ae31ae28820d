"""A leg that is not the model's: the committed model on strides of a leg whose stiffness or
damping differs from its card's, as on a robot whose parameters were identified imperfectly.

    python -m slipsense.model_export.report.plant_error [--model default] [--samples 1000]
        [--changes beta=24,c_zeta=0.25,...]

For each change (one parameter of the card's `params` replaced), windows of every training family
(estimator.families; `--samples` each, noise-free) are rolled out on the changed leg and scored
as the model sees them: apex i MAE / p95 in x' and y, the share of rows with a status bit, and
the unflagged rows' p99. The first row is the card's own leg. A change the status flags is one
the robot hears about; a change it passes is an error the robot does not see.

With --self-calibrate the same changes on long runs of the E/R controller through switches of
unknown bias (report.selfcal: each edge 0 to 1 ms, 0.15 ms jitter, L = 1 m), the timing bias
learned along each run: x' MAE with and without the self-calibration, how far the learned bias
sum lies from the switch's, the share flagged, after the first 30 strides of each run, and the
share of the runs the dynamics check (estimator.dynamics) calls not the model's leg.

With --dynamics the dynamics check's own numbers: runs of DYNAMICS_STRIDES strides of the
training families whose runners last that long (report.selfcal.FAMILIES), through an ideal
switch and through 0.15 ms of jitter per edge without bias, no self-calibration: the run
median's size (median, 99th percentile, largest over the runs with a verdict) and the share of
those runs called not the model's leg. The card's row is where estimator.dynamics.TOLERANCE
comes from.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses

import numpy as np

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.model_export.report.selfcal import JITTER_S

PLANT_SEED = 960_001  # no training or test set uses seeds this large
# Stiffness off by 1%, 2%, 4% and 12%; radial damping off by 10%, 25% and 50%; angular damping
# off or 2.5 times: factors on the card's own parameters.
CHANGES = {"beta": (0.99, 1.01, 0.98, 1.02, 0.96, 1.04, 0.88, 1.12),
           "c_zeta": (0.9, 1.1, 0.75, 1.25, 1.5), "c_phi": (0.0, 2.5)}


def default_changes(params: SlipParams) -> str:
    """CHANGES on `params`, as --changes text (the default robot: beta=24.75,... c_phi=0.05)."""
    return ",".join(f"{k}={getattr(params, k) * f:.6g}" for k, fs in CHANGES.items() for f in fs)


def parse_changes(text: str, params: SlipParams) -> list[tuple[str, float]]:
    """'beta=24,c_zeta=0.25' -> [('beta', 24.0), ('c_zeta', 0.25)]; a clear error for a field
    SlipParams does not have or a value that is not a number."""
    fields = {f.name for f in dataclasses.fields(params)}
    out = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or name not in fields:
            raise ValueError(f"change {item!r}: expected FIELD=VALUE with FIELD one of "
                             f"{sorted(fields)}")
        try:
            out.append((name, float(value)))
        except ValueError:
            raise ValueError(f"change {item!r}: {value!r} is not a number") from None
    return out


def score(model, params: SlipParams, n: int, seed: int) -> dict[str, float]:
    """The model on n windows of each training family rolled out on `params`: MAE / p95 of apex
    i, the flagged share, and the unflagged rows' p99 (NaN when every row is flagged)."""
    from slipsense.model_export.estimator.dataset import generate
    from slipsense.model_export.estimator.families import FAMILIES
    from slipsense.model_export.estimator.features import feature_matrix
    from slipsense.model_export.report.unseen import apex_errors

    ranges = copy.deepcopy(model.card["ranges"])
    ranges["families"] = {name: 1.0 for name in FAMILIES}
    ds = generate(n * len(FAMILIES), params, seed=seed, ranges=ranges, progress=False)
    X = feature_matrix(ds.features(), model.inputs)
    err, ok, out = apex_errors(model, X, ds.targets)
    out["n"] = float(len(ds))
    for k, o in enumerate(("xdot", "y")):
        out[f"{o}_p99_unflagged"] = (float(np.percentile(err[ok, k], 99)) if ok.sum() > 1
                                     else float("nan"))
    return out


SETTLE = 30  # strides of each run not scored
SELFCAL_FAMILY = "er"  # its runs last: most runners of the other families fall before 80 strides


def selfcal_score(model, params: SlipParams, runs: int, seed: int) -> dict[str, float]:
    """report.selfcal.score of `runs` long biased runs of SELFCAL_FAMILY on `params` (float),
    plus `bias_error_ms`: the median of learned minus true bias sum over the scored strides."""
    from slipsense.hil_sim.slip.units import Units
    from slipsense.model_export.estimator.selfcal import selfcal_predict
    from slipsense.model_export.report import selfcal

    data = selfcal.biased_runs(params, SELFCAL_FAMILY, runs, 80, seed)
    out = selfcal.score(model, data, "float", SETTLE)
    est, status, learned = selfcal_predict(model, data.X, data.runs)
    out["told"] = told(model, data, est, status)
    out["told_plain"] = told(model, data, model.predict(data.X), model.status(data.X))
    keep = data.runs.position >= SETTLE
    ms = 1e-3 / Units(selfcal.LEG_LENGTH_M).time_scale
    out["bias_error_ms"] = (float(np.median(learned[keep] - data.bias[keep]) / ms) if keep.any()
                            else float("nan"))
    return out


def told(model, data, estimates: np.ndarray, status: np.ndarray) -> float:
    """The share of the runs whose dynamics check (estimator.dynamics, over all of the run's
    strides, the two-window check's flags included, as `slipsense estimate` judges a file)
    says the strides do not run like the model's leg."""
    from slipsense.model_export.estimator.dynamics import run_checks

    status, prev = _with_two_window_check(model, data, estimates, status)
    checks = run_checks(estimates, status, prev, data.runs.run)
    return float(np.mean([c.mismatch for c in checks])) if checks else float("nan")


DYNAMICS_STRIDES = 60
DYNAMICS_RUNS = 100  # runners per family


def dynamics_score(model, params: SlipParams, jitter_s: float, seed: int) -> dict[str, float]:
    """The dynamics check on unbiased runs of report.selfcal.FAMILIES on `params` through
    `jitter_s` of jitter per edge (float model, its status and two-window check as `slipsense
    estimate` has them): how many runs got a verdict, the |median| median / p99 / max over them,
    and the share called not the model's leg."""
    from slipsense.model_export.estimator.dynamics import run_checks
    from slipsense.model_export.report import selfcal

    checks = []
    for k, family in enumerate(selfcal.FAMILIES):
        data = selfcal.biased_runs(params, family, DYNAMICS_RUNS, DYNAMICS_STRIDES, seed + k,
                                   edge_bias_max_s=0.0, jitter_s=jitter_s)
        est = model.predict(data.X)
        status, prev = _with_two_window_check(model, data, est, model.status(data.X))
        checks += [c for c in run_checks(est, status, prev, data.runs.run) if c.decided]
    size = np.abs([c.median for c in checks])
    if not len(size):
        return {"runs": 0, **{k: float("nan") for k in ("q50", "q99", "max", "told")}}
    return {"runs": len(checks), "q50": float(np.median(size)),
            "q99": float(np.quantile(size, 0.99)), "max": float(size.max()),
            "told": float(np.mean([c.mismatch for c in checks]))}


def _with_two_window_check(model, data, estimates: np.ndarray, status: np.ndarray):
    """(status with the two-window check's bit, each row's previous stride) along data's runs,
    as `slipsense estimate` computes them on the float backend."""
    from slipsense.model_export.fixedpoint.backends import FloatBackend, with_two_window_check

    return with_two_window_check(FloatBackend(model), model.inputs, data.X, estimates, status,
                                 data.runs.run)


def main(argv: list[str] | None = None) -> int:
    from slipsense.model_export.estimator.card import load_model

    ap = argparse.ArgumentParser(prog="python -m slipsense.model_export.report.plant_error",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="default", help="model (default 'default')")
    ap.add_argument("--samples", type=int, default=1000,
                    help="windows per training family and change (default 1000)")
    ap.add_argument("--changes", default=None,
                    help="comma-separated FIELD=VALUE changes of the card's params, one row each "
                         "(default: beta times 0.99, 1.01, 0.98, 1.02, 0.96, 1.04, 0.88, 1.12; "
                         "c_zeta times 0.9, 1.1, 0.75, 1.25, 1.5; c_phi times 0 and 2.5)")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--self-calibrate", action="store_true",
                      help="instead: long runs through biased switches, the timing bias learned "
                           "along each run (150 runs of 80 strides per change)")
    mode.add_argument("--dynamics", action="store_true",
                      help=f"instead: the dynamics check on unbiased runs of "
                           f"{DYNAMICS_STRIDES} strides ({DYNAMICS_RUNS} runners per family), "
                           "ideal switch and 0.15 ms of jitter")
    args = ap.parse_args(argv)
    model = load_model(args.model)
    card_params = SlipParams(**model.card["params"])
    try:
        changes = parse_changes(args.changes or default_changes(card_params), card_params)
    except ValueError as e:
        ap.error(str(e))
    if args.dynamics:
        print("| leg | switch | runs with a verdict | run median's size: median / p99 / max | "
              "runs called not the model's leg |")
        print("|---|---|---|---|---|")
    elif args.self_calibrate:
        print("| leg | scored strides | x' MAE: self-calibrated / not | learned bias sum: "
              "median error / MAE (ms) | status != 0, self-calibrated | runs the dynamics check "
              "calls not the model's leg: self-calibrated / not |")
        print("|---|---|---|---|---|---|")
    else:
        print("| leg | windows | x' MAE / p95 | y MAE / p95 | status != 0 | unflagged p99 x' / y |")
        print("|---|---|---|---|---|---|")
    for label, change in [("the card's", None), *((f"{k} = {v:g}", (k, v)) for k, v in changes)]:
        params = card_params if change is None else dataclasses.replace(card_params,
                                                                        **{change[0]: change[1]})
        if args.dynamics:
            for switch, jitter_s in (("ideal", 0.0), ("0.15 ms jitter", JITTER_S)):
                d = dynamics_score(model, params, jitter_s, PLANT_SEED)
                cells = ("- (the status flags the strides) | -" if not d["runs"] else
                         f"{d['q50']:.4f} / {d['q99']:.4f} / {d['max']:.4f} | "
                         f"{100 * d['told']:.0f}%")
                print(f"| {label} | {switch} | {d['runs']} | {cells} |", flush=True)
            continue
        if args.self_calibrate:
            c = selfcal_score(model, params, 150, PLANT_SEED)
            print(f"| {label} | {c['rows']} | {c['xdot']:.4f} / {c['xdot_plain']:.4f} | "
                  f"{c['bias_error_ms']:+.3f} / {c['bias_mae_ms']:.3f} | "
                  f"{100 * c['flagged']:.1f}% | {100 * c['told']:.0f}% / "
                  f"{100 * c['told_plain']:.0f}% |", flush=True)
            continue
        s = score(model, params, args.samples, PLANT_SEED)
        print(f"| {label} | {s['n']:.0f} | {s['xdot_mae']:.4f} / {s['xdot_p95']:.4f} | "
              f"{s['y_mae']:.4f} / {s['y_p95']:.4f} | {100 * s['flagged']:.1f}% | "
              f"{s['xdot_p99_unflagged']:.4f} / {s['y_p99_unflagged']:.4f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
