"""The self-calibration's deadband: the bias network's own error at a gait.

On a switch without bias the filter can only learn the bias network's error at the gait the
robot runs, the same every stride of a steady gait, so averaging does not shrink it. The card's
``self_calibration.deadband`` is DEADBAND_QUANTILE of |e| on noise-free flat-ground strides of
every training family (where the true bias left is 0): a learned deviation within
sqrt(s^2 + deadband^2) is not applied (estimator.selfcal.shrink, firmware
ss_selfcal_applied_q8). `slipsense train-selfcal` measures it after training; this module
measures it for an existing model and stores it with --write. --gaits shows where the network
errs: its error at every steady dead-beat gait of a grid over the trained state range, what an
ideal switch would learn there without the deadband and what a biased switch's learned sum
carries.

    python -m slipsense.model_export.estimator.selfcal_deadband --model default [--write] [--gaits]
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from slipsense.model_export.estimator.card import inside_box
from slipsense.model_export.estimator.selfcal import outside_corner

DEADBAND_QUANTILE = 0.95
RUNNERS = 1000  # flat-ground runners per training family
SEED = 9_301
GAIT_GRID = (43, 41)  # steady gaits per x' and per y over the card's state range
CORNER_FACTOR = 2.0  # a steady gait whose |e| exceeds this x the deadband is kept from learning


def deadband_of(e_noise_free: np.ndarray, quantile: float = DEADBAND_QUANTILE) -> float:
    """The deadband: the quantile of |e| over noise-free strides' bias innovations."""
    e = np.abs(np.asarray(e_noise_free, dtype=np.float64))
    e = e[np.isfinite(e)]
    if len(e) == 0:
        raise ValueError("no finite innovation to take the deadband from")
    return float(np.quantile(e, quantile))


def flat_ground_deadband(bias_fn: Callable[[np.ndarray], np.ndarray], params: dict[str, float],
                         ranges: dict[str, Any], box_min: Any, box_max: Any,
                         runners: int = RUNNERS, seed: int = SEED) -> tuple[float, int]:
    """(deadband, strides): a bias network (bias_fn: history inputs -> e) on noise-free
    flat-ground windows of every training family (innovation.window_pairs, ideal switch) inside
    its input box [box_min, box_max]."""
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.model_export.estimator.features import HISTORY_INPUTS
    from slipsense.model_export.estimator.innovation import window_pairs

    X = window_pairs(SlipParams(**params), ranges, HISTORY_INPUTS, runners, seed, 0.0, None).cur
    X = X[inside_box(X, box_min, box_max)]  # NaN rows are outside
    return deadband_of(bias_fn(X)), int(len(X))


def measure_deadband(model: Any, runners: int = RUNNERS, seed: int = SEED) -> tuple[float, int]:
    """flat_ground_deadband of a LoadedModel's self-calibration network."""
    if getattr(model, "selfcal", None) is None:
        raise ValueError(f"model {model.name!r} has no self-calibration network "
                         "(`slipsense train-selfcal`)")
    sc = model.selfcal.card
    return flat_ground_deadband(model.bias_innovation, model.card["params"],
                                model.card["ranges"], sc["input_min"], sc["input_max"],
                                runners, seed)


def steady_gait_windows(params: dict[str, float], state: dict[str, Any], box_min: Any,
                        box_max: Any, grid: tuple[int, int] = GAIT_GRID
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(apexes (M, 2), X (M, 7)): the history inputs of each steady dead-beat gait of a grid
    over the state range (state: {"xdot": [lo, hi], "y": [lo, hi]}) on an ideal switch (apex
    i-1 = apex i, the same command twice), keeping the gaits whose window lies inside the bias
    network's input box [box_min, box_max]."""
    from slipsense.hil_sim.slip.batch import stride_batch
    from slipsense.hil_sim.slip.deadbeat import deadbeat
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.model_export.estimator.features import (
        HISTORY_INPUTS,
        feature_matrix,
        window_features,
    )

    slip = SlipParams(**params)
    xdot, y = (a.ravel() for a in np.meshgrid(np.linspace(*state["xdot"], grid[0]),
                                              np.linspace(*state["y"], grid[1])))
    db = deadbeat(slip, xdot, y)
    s = stride_batch(slip, xdot, y, db.phi_td, db.zeta_td)
    ok = s.ok & db.ok
    period = s.t_fall + s.t_stance + s.t_rise
    t_td = np.column_stack([s.t_fall, period + s.t_fall])[ok]
    t_lo = t_td + s.t_stance[ok, None]
    phi, zeta = (np.repeat(c[ok, None], 2, axis=1) for c in (db.phi_td, db.zeta_td))
    X = feature_matrix(window_features(t_td, t_lo, phi, zeta), HISTORY_INPUTS)
    inside = inside_box(X, box_min, box_max)
    return np.column_stack([xdot[ok], y[ok]])[inside], X[inside]


def model_gait_windows(model: Any, grid: tuple[int, int] = GAIT_GRID
                       ) -> tuple[np.ndarray, np.ndarray]:
    """steady_gait_windows over a LoadedModel's state range and its bias network's box."""
    sc = model.selfcal.card
    return steady_gait_windows(model.card["params"], model.card["ranges"]["state"],
                               sc["input_min"], sc["input_max"], grid)


def learn_corner(apexes: np.ndarray, e: np.ndarray, deadband: float,
                 state: dict[str, Any], grid: tuple[int, int] = GAIT_GRID
                 ) -> list[float] | None:
    """The self-calibration's learn_corner (x', y): one grid step beyond every steady gait whose
    |e| exceeds CORNER_FACTOR x the deadband, so that a robot settled there does not learn the
    network's error as a bias (None: no such gait). Anchored at the state range's low corner,
    where the training data thins out; a bad gait elsewhere widens it, at the cost of learning
    less."""
    bad = np.abs(np.asarray(e)) > CORNER_FACTOR * deadband
    if not bad.any():
        return None
    step = [(state[k][1] - state[k][0]) / (n - 1) for k, n in zip(("xdot", "y"), grid,
                                                                   strict=True)]
    return [round(float(apexes[bad, 0].max() + step[0]), 6),
            round(float(apexes[bad, 1].max() + step[1]), 6)]


def gait_summary(apexes: np.ndarray, e: np.ndarray, deadband: float, ms: float,
                 corner: list[float] | None = None, worst: int = 5) -> str:
    """A few lines on the bias network's error e at steady gaits: the spread of |e| in ms, the
    share of gaits whose error the deadband does not cover, the largest outside the learn
    corner and the worst gaits."""
    a = np.abs(e) * ms
    lines = [f"{len(e)} steady gaits: |e| mean {a.mean():.3f}, p95 {np.quantile(a, 0.95):.3f}, "
             f"max {a.max():.3f} ms; {100 * np.mean(a > deadband * ms):.1f}% beyond the "
             f"deadband ({deadband * ms:.3f} ms)"]
    if corner is not None:
        outside = outside_corner(apexes, corner)
        lines.append(f"outside the learn corner ({outside.sum()} gaits): |e| max "
                     f"{a[outside].max():.3f} ms, {100 * np.mean(a[outside] > deadband * ms):.1f}%"
                     " beyond the deadband")
    lines += [f"  x' {apexes[k, 0]:.2f}, y {apexes[k, 1]:.2f}: e {e[k] * ms:+.3f} ms"
              for k in np.argsort(-a)[:worst]]
    return "\n".join(lines)


def attach_constants(model: Any, deadband: float, corner: list[float] | None) -> None:
    """Store the deadband and the learn corner in the card's self_calibration entry (the card
    replaced atomically; no corner removes one)."""
    from slipsense.model_export.estimator.card import update_card

    def change(card: dict[str, Any]) -> None:
        sc = card["self_calibration"]
        sc["deadband"] = deadband
        if corner is None:
            sc.pop("learn_corner", None)
        else:
            sc["learn_corner"] = corner

    update_card(model.card_path, change)


def main(argv: list[str] | None = None) -> int:
    """Measure a model's self-calibration deadband (the quantile of the bias network's |error|
    on noise-free flat-ground strides of every training family) and its learn corner (the low
    corner of the state range whose steady gaits the network misjudges by more than twice the
    deadband: estimates there do not teach the filter) and, with --write, store both in its
    card. Export the model again for the firmware to take them."""
    import argparse

    from slipsense.model_export.estimator.card import ModelError, load_model
    from slipsense.model_export.estimator.robot import robot_of

    ap = argparse.ArgumentParser(prog="python -m slipsense.model_export.estimator.selfcal_deadband",
                                 description=main.__doc__)
    ap.add_argument("--model", default="default", help="a model name or card (default 'default')")
    ap.add_argument("--runners", type=int, default=RUNNERS,
                    help=f"flat-ground runners per family (default {RUNNERS})")
    ap.add_argument("--write", action="store_true",
                    help="store the deadband and the learn corner in the model's card")
    ap.add_argument("--gaits", action="store_true",
                    help="also the network's error at the steady dead-beat gaits of the "
                    f"{GAIT_GRID[0]} x {GAIT_GRID[1]} grid over the trained state range that "
                    "sets the learn corner")
    args = ap.parse_args(argv)
    if args.runners < 10:
        ap.error(f"--runners must be at least 10, got {args.runners}")
    try:
        model = load_model(args.model)
        deadband, n = measure_deadband(model, args.runners)
        apexes, X = model_gait_windows(model)
    except (ModelError, ValueError) as exc:
        ap.exit(2, f"error: {exc}\n")
    e = model.bias_innovation(X)
    corner = learn_corner(apexes, e, deadband, model.card["ranges"]["state"])
    ms = 1e3 * robot_of(model.card).robot.units().time_scale
    print(f"{model.name}: self-calibration deadband {deadband:.6f} ({deadband * ms:.3f} ms at the "
          f"card's L; q{DEADBAND_QUANTILE:g} of |e| on {n} noise-free flat-ground strides)")
    if corner is None:
        print("learn corner: none (no steady gait's |e| exceeds "
              f"{CORNER_FACTOR:g} x the deadband)")
    else:
        inside = int((~outside_corner(apexes, corner)).sum())
        bad = int((np.abs(e) > CORNER_FACTOR * deadband).sum())
        print(f"learn corner: estimates below x' {corner[0]:.3f} and y {corner[1]:.3f} do not "
              f"teach the filter ({inside} of {len(e)} steady gaits; |e| beyond "
              f"{CORNER_FACTOR:g} x the deadband on {bad})")
    if args.gaits:
        print(gait_summary(apexes, e, deadband, ms, corner))
    if args.write:
        attach_constants(model, deadband, corner)
        print(f"wrote {model.card_path}: export the model again for the firmware "
              "(`slipsense export`)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
