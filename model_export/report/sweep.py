"""The network-size sweep behind the default's shape: train each candidate on one dataset with the
same budget, score it on held-out rollouts of every controller family (report.families).

    python -m slipsense.model_export.report.sweep --dataset build/dataset/families.npz \
        --epochs 100 --limit 300000

Prints a markdown table (worst family's apex-i MAE / p95, MACs per inference, training seconds);
the models go to --out-dir (default build/sweep), never into the committed models.
"""

from __future__ import annotations

import argparse
from pathlib import Path

CANDIDATES = ((64, 64), (96, 96), (64, 64, 64), (128, 128), (96, 96, 96))


def macs(n_in: int, hidden: tuple[int, ...], n_out: int = 4) -> int:
    widths = [n_in + n_in % 2, *hidden, n_out]  # the firmware pads n_in to even
    return sum(a * b for a, b in zip(widths[:-1], widths[1:], strict=False))


def main(argv: list[str] | None = None) -> int:
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.estimator.dataset import TYPICAL_SENSOR, load_dataset
    from slipsense.model_export.estimator.features import HISTORY_INPUTS
    from slipsense.model_export.estimator.train import TrainConfig, train_on_dataset
    from slipsense.model_export.report import families
    from slipsense.model_export.report.run import make_context

    ap = argparse.ArgumentParser(prog="python -m slipsense.model_export.report.sweep",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, required=True, help="dataset .npz")
    ap.add_argument("--epochs", type=int, default=100, help="epochs per candidate (cosine)")
    ap.add_argument("--limit", type=int, default=None, help="use the first N samples only")
    ap.add_argument("--out-dir", type=Path, default=Path("build/sweep"))
    ap.add_argument("--samples", type=int, default=3000, help="held-out windows per family")
    args = ap.parse_args(argv)

    ds = load_dataset(args.dataset)
    if args.limit is not None:
        ds = ds.spread(args.limit)
    rows = ["| hidden | MACs | epochs | train s | worst x' MAE / p95 (family) "
            "| worst y MAE / p95 |", "|---|---|---|---|---|---|"]
    for hidden in CANDIDATES:
        name = "sweep_" + "x".join(map(str, hidden))
        cfg = TrainConfig(hidden=list(hidden), batch_size=2048, max_epochs=args.epochs,
                          schedule="cosine")
        card = train_on_dataset(ds, name, HISTORY_INPUTS, cfg, args.out_dir, TYPICAL_SENSOR,
                                created_with=f"report.sweep --epochs {args.epochs}",
                                progress=False)
        model = load_model(card)
        ctx = make_context(model, model, args.out_dir, quick=True)
        ctx.models.pop("four_input")
        ctx.model_names.pop("four_input")
        families.SAMPLES[True] = args.samples
        sec = families.evaluate(ctx)
        per = sec.data[name]
        worst = {o: max((per[f]["float"]["ideal"][o]["mae"], per[f]["float"]["ideal"][o]["p95"], f)
                        for f in per) for o in ("xdot", "y")}
        rows.append(f"| {'-'.join(map(str, hidden))} | {macs(7, hidden)} | {args.epochs} | "
                    f"{model.card['training']['seconds']:.0f} | "
                    f"{worst['xdot'][0]:.4f} / {worst['xdot'][1]:.4f} ({worst['xdot'][2]}) | "
                    f"{worst['y'][0]:.4f} / {worst['y'][1]:.4f} |")
        print(rows[-1], flush=True)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
