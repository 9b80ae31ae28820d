"""`slipsense report`: the paper's evaluations and ablations (heavy imports in the handler)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from slipsense.host.cli import CliError


def cmd_report(args: argparse.Namespace) -> int:
    from slipsense.model_export.estimator.card import ModelError
    from slipsense.model_export.report.run import make_context, run_report

    try:
        ctx = make_context(args.model, args.four_model, args.out, args.quick, args.seed,
                           args.wide_model)
    except ModelError as exc:
        raise CliError(str(exc)) from None
    md = None if args.no_results else args.out / "results.md"
    command = "slipsense " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    sections = run_report(ctx, md, command, progress=not args.quiet)
    n = sum(len(s.figures) for s in sections)
    print(f"report: {n} figures -> {ctx.figures_dir}" + (f", tables -> {md}" if md else ""))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "report",
        help="regenerate the paper's evaluations and the ablations (figures + docs/results.md)",
        description="Run every evaluation (state-space error, delta-beta and timing-bias "
        "sensitivity, basin of attraction with full state and with the estimator, a "
        "trajectory, uneven terrain, ablations) and write OUT/figures/*.png and the report "
        "section of OUT/results.md (other sections of that file are kept).",
    )
    p.add_argument("--out", type=Path, default=Path("docs"),
                   help="output directory: figures go to OUT/figures, tables to OUT/results.md "
                   "(default docs)")
    p.add_argument("--quick", action="store_true",
                   help="coarse grids and a tiny ablation training: seconds, for the tests")
    p.add_argument("--model", default="default",
                   help="history model: card path, weights path or committed name "
                   "(default 'default')")
    p.add_argument("--four-model", default="four_input",
                   help="four-input model: card path, weights path or committed name "
                   "(default 'four_input')")
    p.add_argument("--wide-model", type=Path, default=None,
                   help="the training-range ablation's history model, trained over the closed "
                   "loop's range (default model_export/report/models/wide_history.json, made by "
                   "`python -m slipsense.model_export.report.wide`)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the sensor noise, terrain and ablation dataset (default 0)")
    p.add_argument("--no-results", action="store_true",
                   help="write the figures only, leave OUT/results.md alone")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_report)
