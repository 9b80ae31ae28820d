"""What a logged command that is not the leg's actual touchdown costs the estimate.

The estimator reads phi_td and zeta_td as the leg's angle and length at touchdown. A robot logs
what it commanded; a servo that lags, an encoder offset or a leg that flexes makes the two
differ. This evaluation moves the logged commands of held-out windows of every training family
(both strides of each window) by a constant bias or by white error, and scores the committed
model as report.unseen does (apex i, noise-free switch).

    python -m slipsense.model_export.report.command_error [--model default] [--samples 4000]

prints one markdown row per error: x' and y MAE / p95 and the share of rows with a status bit.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

SEED = 985_001  # held-out windows no training or test set uses
COMMANDS = {"phi_td": ("phi_td", "phi_td_prev"), "zeta_td": ("zeta_td", "zeta_td_prev")}


def logged_inputs(columns: dict[str, np.ndarray], command: str, kind: str, size: float,
                  rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The feature columns with `command` ('phi_td' or 'zeta_td', both strides) as logged with a
    constant `bias` of `size` or white `noise` of std `size`."""
    if command not in COMMANDS or kind not in ("bias", "noise"):
        raise ValueError(f"command must be one of {list(COMMANDS)}, kind 'bias' or 'noise'")
    out = dict(columns)
    for name in COMMANDS[command]:
        v = columns[name]
        out[name] = v + (size if kind == "bias" else rng.normal(0.0, size, v.shape))
    return out


def scores(model: Any, columns: dict[str, np.ndarray], targets: np.ndarray) -> dict[str, float]:
    """The flagged share and apex i's x' and y MAE and p95 (report.unseen.apex_errors)."""
    from slipsense.model_export.estimator.features import feature_matrix
    from slipsense.model_export.report.unseen import apex_errors

    return apex_errors(model, feature_matrix(columns, model.inputs), targets)[2]


def main(argv: list[str] | None = None) -> int:
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.estimator.dataset import generate

    ap = argparse.ArgumentParser(prog="python -m slipsense.model_export.report.command_error",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="default", help="model (default 'default')")
    ap.add_argument("--samples", type=int, default=4000, help="held-out windows (4000)")
    ap.add_argument("--phi-rad", default="0.001,0.002,0.005",
                    help="phi_td errors, rad, comma separated (default 0.001,0.002,0.005)")
    ap.add_argument("--zeta", default="0.001,0.002,0.005",
                    help="zeta_td errors, comma separated (default 0.001,0.002,0.005)")
    args = ap.parse_args(argv)
    sizes = {}
    for command, option, text in (("phi_td", "--phi-rad", args.phi_rad),
                                  ("zeta_td", "--zeta", args.zeta)):
        try:
            sizes[command] = [float(v) for v in text.split(",")]
        except ValueError:
            ap.error(f"{option}: not a comma-separated list of numbers: {text!r}")
        if not all(v > 0 for v in sizes[command]):
            ap.error(f"{option}: every error must be > 0, got {text!r}")
    model = load_model(args.model)
    ds = generate(args.samples, SlipParams(**model.card["params"]), seed=SEED, progress=False)
    columns, rng = ds.features(), np.random.default_rng(SEED)
    print("| logged command | error | x' MAE / p95 | y MAE / p95 | status != 0 |")
    print("|---|---|---|---|---|")
    rows = [("as applied", "bias", 0.0, "phi_td")]
    for command, values in sizes.items():
        for size in values:
            rows += [(command, "bias", size, command), (command, "noise", size, command)]
    for label, kind, size, command in rows:
        s = scores(model, logged_inputs(columns, command, kind, size, rng), ds.targets)
        what = "-" if size == 0 else (f"+{size:g}" if kind == "bias" else f"std {size:g}")
        print(f"| {label} | {what} | {s['xdot_mae']:.4f} / {s['xdot_p95']:.4f} | "
              f"{s['y_mae']:.4f} / {s['y_p95']:.4f} | {100 * s['flagged']:.1f}% |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
