"""Leave one controller family out: for each family F, train the default's network on the dataset
without F's strides and score it on held-out rollouts of F (a controller it never saw) and of the
others (report.families).

    python -m slipsense.model_export.report.leave_one_out --dataset build/dataset/families.npz \
        --epochs 150 --limit 350000

Prints one markdown row per left-out family; the models go to --out-dir (default build/lofo).
With --coverage it trains nothing and prints how far each family's samples lie from the
nearest sample of the others, in what a stride's map reads: (apex i, command i) for stance i
and (apex i, commands i-1 and i) for the window. A family far from the rest is one the rest
cannot stand in for.

With --alone each chosen family trains its own network on its samples only and is scored on
held-out rollouts of that family: a specialist for one controller, the best a network of those
inputs does for it. With --inputs four that bounds the four-input model family by family:

    python -m slipsense.model_export.report.leave_one_out --dataset build/dataset/families.npz \
        --alone --inputs four --families uniform,at_limits --epochs 300
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from slipsense.model_export.estimator.features import FOUR_INPUTS, HISTORY_INPUTS

INPUTS = {"history": HISTORY_INPUTS, "four": FOUR_INPUTS}
COVERAGE_QUERIES = 3000  # samples per family whose nearest other-family sample is looked up
COVERAGE_POOL = 400_000  # other-family samples searched (a random subset)


def coverage_rows(ds, names: list[str], seed: int = 0) -> list[str]:
    """Markdown rows: per family, the median and 95th percentile distance from its samples to
    the nearest sample of every other family, in standardized (apex i, command i) and
    (apex i, command i-1, command i)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    stance = np.column_stack([ds.targets[:, :2], ds.phi_td[:, 1], ds.zeta_td[:, 1]])
    window = np.column_stack([stance, ds.phi_td[:, 0], ds.zeta_td[:, 0]])
    spaces = [(z - z.mean(0)) / z.std(0) for z in (stance, window)]
    rows = ["| family | stance: median / p95 distance | window: median / p95 distance |",
            "|---|---|---|"]
    for k, name in enumerate(names):
        own, rest = np.flatnonzero(ds.family == k), np.flatnonzero(ds.family != k)
        if len(own) == 0 or len(rest) == 0:
            continue
        q = rng.choice(own, min(COVERAGE_QUERIES, len(own)), replace=False)
        pool = rng.choice(rest, min(COVERAGE_POOL, len(rest)), replace=False)
        cells = []
        for z in spaces:
            dist, _ = cKDTree(z[pool]).query(z[q])
            cells.append(f"{np.median(dist):.3f} / {np.quantile(dist, 0.95):.3f}")
        rows.append(f"| {name} | {cells[0]} | {cells[1]} |")
    return rows


def training_set(ds, names: list[str], family: str, alone: bool):
    """The samples a model of `family` trains on: that family's alone, or every other's."""
    own = ds.family == names.index(family)
    return ds.subset(own if alone else ~own)


def main(argv: list[str] | None = None) -> int:
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.estimator.dataset import TYPICAL_SENSOR, load_dataset
    from slipsense.model_export.estimator.families import FAMILIES
    from slipsense.model_export.estimator.train import TrainConfig, train_on_dataset
    from slipsense.model_export.report import families
    from slipsense.model_export.report.run import make_context

    ap = argparse.ArgumentParser(prog="python -m slipsense.model_export.report.leave_one_out",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, required=True, help="dataset .npz")
    ap.add_argument("--hidden", default="128,128", help="hidden widths (default 128,128)")
    ap.add_argument("--epochs", type=int, default=150, help="epochs per model (cosine)")
    ap.add_argument("--limit", type=int, default=None, help="use N samples, spread over the file")
    ap.add_argument("--samples", type=int, default=3000, help="held-out windows per family")
    ap.add_argument("--out-dir", type=Path, default=Path("build/lofo"))
    ap.add_argument("--families", default=None,
                    help="comma-separated families to leave out, one model each (default all)")
    ap.add_argument("--coverage", action="store_true",
                    help="train nothing: print each family's distance to the others' samples")
    ap.add_argument("--alone", action="store_true",
                    help="instead of leaving a family out, train on that family's samples alone "
                         "and score on it: the best a network of these inputs does for it")
    ap.add_argument("--inputs", choices=tuple(INPUTS), default="history",
                    help="the inputs of the networks trained (default history)")
    args = ap.parse_args(argv)

    hidden = [int(h) for h in args.hidden.split(",")]
    full = load_dataset(args.dataset)
    names = full.meta["family_names"]
    if args.coverage:
        print("\n".join(coverage_rows(full, names)))
        return 0
    role = "trained on alone" if args.alone else "left out"
    rows = [f"| {role} | epochs | on that family: x' MAE / p95 | y MAE / p95 "
            "| worst other family: x' MAE / p95 |", "|---|---|---|---|---|"]
    families.SAMPLES[True] = args.samples
    chosen = list(FAMILIES) if args.families is None else args.families.split(",")
    unknown = [f for f in chosen if f not in FAMILIES]
    if unknown:
        ap.error(f"--families: unknown {unknown}; known: {list(FAMILIES)}")
    for fam in chosen:
        ds = training_set(full, names, fam, args.alone)
        if args.limit is not None:
            ds = ds.spread(args.limit)
        cfg = TrainConfig(hidden=hidden, batch_size=2048, max_epochs=args.epochs,
                          schedule="cosine")
        prefix = "alone" if args.alone else "lofo"
        card = train_on_dataset(ds, f"{prefix}_{args.inputs}_{fam}", INPUTS[args.inputs], cfg,
                                args.out_dir, TYPICAL_SENSOR, progress=False,
                                created_with=f"report.leave_one_out --epochs {args.epochs}")
        model = load_model(card)
        ctx = make_context(model, model, args.out_dir, quick=True)
        ctx.models.pop("four_input")
        ctx.model_names.pop("four_input")
        per = families.evaluate(ctx).data[model.name]
        e = per[fam]["float"]["ideal"]
        others = [(per[f]["float"]["ideal"]["xdot"]["mae"],
                   per[f]["float"]["ideal"]["xdot"]["p95"], f) for f in per if f != fam]
        worst = max(others)
        rows.append(f"| {fam} | {args.epochs} | {e['xdot']['mae']:.4f} / {e['xdot']['p95']:.4f} | "
                    f"{e['y']['mae']:.4f} / {e['y']['p95']:.4f} | "
                    f"{worst[0]:.4f} / {worst[1]:.4f} ({worst[2]}) |")
        print(rows[-1], flush=True)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
