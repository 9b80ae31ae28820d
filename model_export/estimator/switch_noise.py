"""The switch-noise network: what a switch's timing noise leaves in two consecutive windows,
whatever the ground under them does.

Two consecutive windows (i-1, i) hold five durations (T_s,i-2, T_f,i-1, T_s,i-1, T_f,i, T_s,i).
Over ground that may step at every touchdown they have four unknowns: apex i-1 and the steps at
touchdowns i-1 and i. One residual is left that no ground step moves and a switch's jitter does:
the measured T_s,i less the T_s,i the other ten inputs imply. The network returns it. It is
trained like the consistency check, on window pairs over stepped ground through an ideal switch
with T_s,i moved by a known amount, which it learns to return.

The two-window check (estimator.innovation) learns its limit from it instead of from its own
innovation, which a step moves: `scale` x |residual| teaches the learned mean, so steps at every
touchdown do not hold the limit at the card's and a clean switch still tightens it.
`python -m slipsense.model_export.estimator.switch_noise --help`.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from slipsense.model_export.estimator.features import FEATURES

# The pair's inputs: window i's seven (FEATURES, the firmware's raw order), then what window
# i-1 adds: its flight and the stance before it with that stance's command.
PAIR_INPUTS: tuple[str, ...] = (*FEATURES, "t_flight_prev", "t_stance_prev2", "phi_td_prev2",
                                "zeta_td_prev2")
PAIR_DEFINITIONS: dict[str, str] = {
    "t_flight_prev": "T_f,i-1: measured flight that holds apex i-1, non-dimensional time",
    "t_stance_prev2": "T_s,i-2: measured stance i-2, non-dimensional time",
    "phi_td_prev2": "phi_i-2: commanded leg angle at touchdown i-2, rad",
    "zeta_td_prev2": "zeta_i-2: commanded leg length at touchdown i-2, leg length / L",
}
# window i-1's column (its own FEATURES name) for each input window i does not hold
FROM_PREVIOUS = {"t_flight_prev": "t_flight", "t_stance_prev2": "t_stance_prev",
                 "phi_td_prev2": "phi_td_prev", "zeta_td_prev2": "zeta_td_prev"}
# in the firmware's raw order: window i-1's slots (FEATURES) of those inputs
PREVIOUS_SLOTS = tuple(FEATURES.index(FROM_PREVIOUS[n]) for n in PAIR_INPUTS[len(FEATURES):])
TARGET = "t_stance"
OUTPUT_DEFINITION = ("residual: measured T_s,i less the T_s,i the other ten inputs imply on a "
                     "damped SLIP over ground that may step at any touchdown, non-dimensional "
                     "time")
STEPS = (0.0, 0.01, 0.02, 0.035, 0.05, 0.075, 0.1, 0.15)  # ground steps of the training pairs, L
RUNNERS = 12_000  # per family and step size
SEED = 930_001
HIDDEN = (96, 96)
PERTURBATION = 0.01
NEAR_ZERO = 0.5
EPOCHS = 1000
MAX_SECONDS = 1200.0
SCALE_RUNNERS = 2000  # flat-ground runners per family the scale is measured on


def pair_inputs(X_prev: np.ndarray, X: np.ndarray, inputs: tuple[str, ...] | list[str]
                ) -> np.ndarray:
    """(N, 11) PAIR_INPUTS of consecutive windows: X_prev window i-1, X window i (N, 7 each,
    columns in `inputs` order, a history model's)."""
    names = list(inputs)
    cols = [np.asarray(X)[:, names.index(n)] if n in names else
            np.asarray(X_prev)[:, names.index(FROM_PREVIOUS[n])] for n in PAIR_INPUTS]
    return np.column_stack(cols) if cols else np.zeros((0, len(PAIR_INPUTS)))


def pairs_over_steps(params, ranges: dict[str, Any], inputs: tuple[str, ...], runners: int,
                     seed: int, steps: tuple[float, ...] = STEPS, switch=None) -> np.ndarray:
    """PAIR_INPUTS of window pairs of every training family (innovation.window_pairs), for each
    step size its own runners, every touchdown stepping by it up or down; finite rows only."""
    from slipsense.model_export.estimator.innovation import window_pairs

    out = []
    for k, step in enumerate(steps):
        pairs = window_pairs(params, ranges, inputs, runners, seed + 17 * k, step, switch)
        P = pair_inputs(pairs.prev, pairs.cur, inputs)
        out.append(P[np.isfinite(P).all(axis=1)])
    return np.concatenate(out)


def fit_switch_noise(card: dict[str, Any], runners: int = RUNNERS, seed: int = SEED,
                     hidden: tuple[int, ...] = HIDDEN, epochs: int = EPOCHS,
                     max_seconds: float | None = MAX_SECONDS, progress: bool = True,
                     log=print) -> tuple[Any, dict[str, Any]]:
    """Train the switch-noise network for a history model's card: (network, card entry without
    its scale)."""
    from dataclasses import asdict

    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.model_export.estimator.train import (
        TrainConfig,
        _perturbed,
        fit,
        normalization,
    )

    params = SlipParams(**card["params"])
    P = pairs_over_steps(params, card["ranges"], tuple(card["inputs"]), runners, seed)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(P))
    n_val = len(P) // 10
    va, tr = order[:n_val], order[n_val:]
    direction = np.array([1.0 if n == TARGET else 0.0 for n in PAIR_INPUTS])
    Xtr, Ytr = _perturbed(P[tr], direction, PERTURBATION, seed + 1, NEAR_ZERO)
    Xva, Yva = _perturbed(P[va], direction, PERTURBATION, seed + 2, NEAR_ZERO)
    log(f"switch-noise: {len(tr)} train / {len(va)} val window pairs, hidden {list(hidden)}")
    cfg = TrainConfig(hidden=list(hidden), max_epochs=epochs, schedule="cosine",
                      max_seconds=max_seconds, seed=seed % 2**31)
    res = fit(Xtr, Ytr, Xva, Yva, cfg, progress=progress)
    clean = np.abs(res.predict(P[va])[:, 0])
    entry = {
        "target": TARGET,
        "inputs": list(PAIR_INPUTS),
        "outputs": ["residual"],
        "output_definition": OUTPUT_DEFINITION,
        "hidden": list(hidden),
        **normalization(res, np.concatenate([Xtr, P[tr]])),
        "perturbation": PERTURBATION,
        "near_zero": NEAR_ZERO,
        "steps": list(STEPS),
        "training": dict(asdict(cfg), epochs=res.epochs, seconds=round(res.seconds, 1),
                         runners=runners, pairs=int(len(P))),
        "metrics": {"clean_mean": float(clean.mean()),
                    "clean_p99": float(np.quantile(clean, 0.99))},
    }
    return res.net, entry


def measure_scale(model, runners: int = SCALE_RUNNERS, seed: int = SEED + 100) -> float:
    """The scale from the switch-noise residual to the innovation it stands for: mean |y_i -
    y_next_i-1| over mean |residual| on flat-ground window pairs of every training family
    through the card's switch with its bias removed (what the self-calibration leaves), where
    both measure the same jitter."""
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.model_export.estimator.innovation import (
        pair_innovation,
        switch_of,
        window_pairs,
    )

    card = model.card
    pairs = window_pairs(SlipParams(**card["params"]), card["ranges"], model.inputs, runners,
                         seed, 0.0, switch_of(card, "jitter", seed))
    d = np.abs(pair_innovation(model, pairs.prev, pairs.cur))
    r = np.abs(model.pair_noise(pairs.prev, pairs.cur))
    ok = np.isfinite(d) & np.isfinite(r)
    return float(d[ok].mean() / r[ok].mean())


def check_teachable(card: dict[str, Any], card_path) -> None:
    """ValueError unless the card has a learned two-window limit (an "innovation" entry with a
    floor) for the network to teach."""
    if (card.get("innovation") or {}).get("floor") is None:
        raise ValueError(f"{card_path}: the card has no learned two-window limit to teach "
                         "(measure one with `python -m slipsense.model_export.estimator."
                         "innovation --write`)")


def attach_switch_noise(card_path, net, entry: dict[str, Any], log=print) -> float:
    """Attach a trained switch-noise network to a card (NAME_noise.npz beside it), then measure
    and store its scale; the card is replaced atomically each time. Returns the scale."""
    from slipsense.model_export.estimator.card import attach_check, load_model, update_card

    check_teachable(load_model(card_path).card, card_path)
    # a provisional scale of 1 so the card loads; the measurement needs the network loaded
    attach_check(card_path, net, dict(entry, scale=1.0), key="switch_noise")
    scale = measure_scale(load_model(card_path))
    update_card(card_path, lambda card: card["switch_noise"].update(scale=round(scale, 6)))
    log(f"switch-noise: scale {scale:.4f} (mean |y - previous y_next| per mean |residual| on "
        f"flat ground through the card's switch without its bias) -> {card_path}")
    return scale


def _widths(text: str) -> tuple[int, ...]:
    try:
        widths = tuple(int(w) for w in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"comma-separated layer widths, e.g. 96,96; got "
                                         f"{text!r}") from None
    if not widths or min(widths) < 1:
        raise argparse.ArgumentTypeError(f"widths must be positive, got {text!r}")
    return widths


def main(argv: list[str] | None = None) -> int:
    """Command line: train a model's switch-noise network and attach it, or re-measure its
    scale."""
    ap = argparse.ArgumentParser(
        prog="python -m slipsense.model_export.estimator.switch_noise",
        description="Train a history model's switch-noise network (what a switch's timing noise "
        "leaves in two consecutive windows, whatever the ground does) and attach it to the "
        "card, so that the two-window check learns its limit from it. Window pairs of every "
        f"training family over ground stepping at every touchdown by each of {list(STEPS)} L, "
        "through an ideal switch. Then export the model again for the firmware.")
    ap.add_argument("--model", required=True, help="model card (NAME.json) or a committed name")
    ap.add_argument("--runners", type=int, default=RUNNERS,
                    help=f"runners per family and step size (default {RUNNERS})")
    ap.add_argument("--hidden", type=_widths, default=HIDDEN,
                    help=f"hidden widths, comma separated (default {','.join(map(str, HIDDEN))})")
    ap.add_argument("--epochs", type=int, default=EPOCHS, help=f"default {EPOCHS}")
    ap.add_argument("--max-seconds", type=float, default=MAX_SECONDS,
                    help=f"wall-clock cap on training (default {MAX_SECONDS:g})")
    ap.add_argument("--scale-only", action="store_true",
                    help="only measure the attached network's scale again and store it")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.runners < 10:
        ap.error("--runners must be at least 10")
    from slipsense.model_export.estimator.card import ModelError, load_model, update_card

    try:
        model = load_model(args.model)
        if args.scale_only:
            if model.switch_noise is None:
                raise ModelError(f"{model.card_path}: no switch-noise network to measure")
            scale = measure_scale(model)
            update_card(model.card_path,
                        lambda card: card["switch_noise"].update(scale=round(scale, 6)))
            print(f"switch-noise: scale {scale:.4f} -> {model.card_path}")
            return 0
        check_teachable(model.card, model.card_path)  # before the training, not after
        net, entry = fit_switch_noise(model.card, args.runners, SEED, args.hidden, args.epochs,
                                      args.max_seconds, progress=not args.quiet)
        m = entry["metrics"]
        print(f"switch-noise: {entry['training']['epochs']} epochs, "
              f"{entry['training']['seconds']:.0f} s; |residual| on clean validation pairs "
              f"mean {m['clean_mean']:.5f}, p99 {m['clean_p99']:.5f}")
        attach_switch_noise(model.card_path, net, entry)
    except (ModelError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
