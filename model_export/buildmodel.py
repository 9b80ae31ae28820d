"""`slipsense build-model`: a robot file in, a model folder out (dataset, training, model card,
firmware export), by the committed default's recipe.

The recipe is read from the committed default's card (its network widths, learning rate, batch,
schedule and epochs, its consistency check's and self-calibration network's), so the two never
drift apart. Under a time budget each network's cosine schedule ends at its share of the budget;
the consistency check and the self-calibration network, which need nothing of the estimator's
network, train in a second process beside it.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slipsense.host.cli import CliError

DEFAULT_MINUTES = 10.0
# Of the training window (the budget less dataset and export), the small networks' process
# spends this share on the consistency check and the rest on the self-calibration network.
CHECK_SHARE = 0.3
EXPORT_RESERVE_S = 20.0  # quantize, golden vectors, the card's robot copy
MIN_SAMPLES = 2_000


@dataclass(frozen=True)
class Recipe:
    samples: int
    hidden: list[int]
    lr: float
    batch_size: int
    epochs: int
    schedule: str
    min_lr: float
    check: dict[str, Any]  # hidden, epochs, perturbation, near_zero, target
    selfcal: dict[str, Any]  # hidden, epochs, perturbation, near_zero, window


def default_recipe() -> Recipe:
    """The committed default's recipe, from its card."""
    from slipsense.model_export.estimator.card import DEFAULT_MODEL, load_model

    card = load_model(DEFAULT_MODEL).card
    t = card["training"]

    def small(key: str) -> dict[str, Any]:
        e = card[key]
        out = {"hidden": list(e["hidden"]), "epochs": int(e["training"]["max_epochs"]),
               "perturbation": float(e["perturbation"]), "near_zero": float(e["near_zero"]),
               "target": e["target"]}
        if "window" in e:
            out["window"] = int(e["window"])
        return out

    return Recipe(samples=int(card["dataset"]["size"]), hidden=list(t["hidden"]), lr=float(t["lr"]),
                  batch_size=int(t["batch_size"]), epochs=int(t["max_epochs"]),
                  schedule=str(t["schedule"]), min_lr=float(t["min_lr"]),
                  check=small("consistency"), selfcal=small("self_calibration"))


def _protected_dirs() -> list[Path]:
    """Folders build-model never writes into: the committed models."""
    from slipsense.binaries import checkout_root
    from slipsense.model_export.estimator.card import MODELS_DIR

    dirs = [MODELS_DIR, MODELS_DIR.parent / "report" / "models"]
    root = checkout_root()
    if root is not None:
        dirs.append(root / "firmware" / "models")
    return [d.resolve() for d in dirs]


def _check_out_dir(out: Path) -> Path:
    out = out.resolve()
    for d in _protected_dirs():
        if out == d or d in out.parents or out in d.parents:
            raise CliError(f"--out {out}: holds or is inside the committed models ({d}); "
                           "give a folder of your own")
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: is a file, not a folder")
    return out


def _model_name(args: argparse.Namespace, robot_name: str) -> str:
    name = args.name or re.sub(r"[^a-z0-9_]", "_", robot_name.lower()).strip("_") or "robot"
    if not re.fullmatch(r"[a-z][a-z0-9_]{0,40}", name):
        raise CliError(f"--name {name!r}: a C identifier in lower case (a-z, 0-9, _), "
                       "starting with a letter")
    if name == "default":
        raise CliError("--name default is the committed model's name (the firmware links both "
                       "side by side in its tests); choose another, e.g. --name my_robot")
    return name


def _small_networks(ds: Any, recipe: Recipe, typical: Any, seconds: float, threads: int
                    ) -> list[tuple[str, Any, dict[str, Any], str]]:
    """The consistency check, then the self-calibration network (run in a child process)."""
    from slipsense.model_export.estimator.train import CheckConfig, TrainConfig, fit_check

    out = []
    for role, spec, share in (("consistency", recipe.check, CHECK_SHARE),
                              ("self_calibration", recipe.selfcal, 1.0 - CHECK_SHARE)):
        check = CheckConfig(target=spec["target"], hidden=tuple(spec["hidden"]),
                            perturbation=spec["perturbation"], near_zero=spec["near_zero"],
                            selfcal_window=spec.get("window", 64))
        config = TrainConfig(hidden=spec["hidden"], max_epochs=spec["epochs"],
                             batch_size=recipe.batch_size, schedule="cosine", lr=recipe.lr,
                             min_lr=recipe.min_lr, threads=threads,
                             max_seconds=max(5.0, seconds * share))
        net, entry, summary = fit_check(ds, check, config, typical, progress=False,
                                        log=lambda _m: None, role=role)
        out.append((role, net, entry, summary))
    return out


def build_model(args: argparse.Namespace) -> int:
    import multiprocessing

    from slipsense.hil_sim.slip.robotfile import RobotFileError, load_robot
    from slipsense.model_export.cli import created_with_line, robot_dataset
    from slipsense.model_export.estimator.card import attach_check, load_model
    from slipsense.model_export.estimator.features import HISTORY_INPUTS
    from slipsense.model_export.estimator.innovation import attach_innovation, switch_of
    from slipsense.model_export.estimator.robot import typical_of
    from slipsense.model_export.estimator.train import TrainConfig, train_on_dataset
    from slipsense.model_export.fixedpoint.exporter import ExportError, export_model
    from slipsense.model_export.fixedpoint.quantize import Robot as ExportRobot

    t_start = time.perf_counter()
    try:
        rf = load_robot(args.robot)
    except RobotFileError as exc:
        raise CliError(str(exc)) from None
    out = _check_out_dir(args.out)
    name = _model_name(args, rf.name)
    recipe = default_recipe()
    samples = args.samples if args.samples is not None else recipe.samples
    if samples < MIN_SAMPLES:
        raise CliError(f"--samples {samples}: at least {MIN_SAMPLES}")
    if not args.max_minutes > 0:
        raise CliError(f"--max-minutes {args.max_minutes}: must be > 0")
    budget_s = args.max_minutes * 60.0

    def say(msg: str) -> None:
        if not args.quiet:
            print(f"build-model: {msg}", file=sys.stderr, flush=True)

    say(f"robot {rf.name} ({rf.robot.describe()}), model {name!r} -> {out}")
    t0 = time.perf_counter()
    ds = robot_dataset(rf, samples, args.seed, progress=not args.quiet)
    ds.save(out / "build" / "dataset.npz")
    say(f"dataset: {len(ds)} strides in {time.perf_counter() - t0:.0f} s")

    typical = typical_of(rf)
    train_s = max(10.0, budget_s - (time.perf_counter() - t_start) - EXPORT_RESERVE_S)
    say(f"training: the estimator {'-'.join(map(str, recipe.hidden))} beside its consistency "
        f"check and self-calibration network, at most {train_s / 60:.1f} min")
    ctx = multiprocessing.get_context("fork")  # the child shares the dataset already in memory
    with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
        small = pool.submit(_small_networks, ds, recipe, typical, train_s, 1)
        config = TrainConfig(hidden=recipe.hidden, lr=recipe.lr, batch_size=recipe.batch_size,
                             max_epochs=recipe.epochs, schedule=recipe.schedule,
                             min_lr=recipe.min_lr, seed=args.seed, threads=1,
                             max_seconds=train_s)
        card_path = train_on_dataset(ds, name, HISTORY_INPUTS, config, out, typical=typical,
                                     created_with=created_with_line(), progress=not args.quiet,
                                     log=lambda m: say(m.removeprefix("train: ")))
        nets = small.result()
    for role, net, entry, summary in nets:
        attach_check(card_path, net, entry, key=role)
        say(f"{role.replace('_', '-')}: {summary}")

    trained = load_model(card_path)
    entry = attach_innovation(trained, switch_of(trained.card, "robot"))
    say(f"two-window check: limit {entry['limit']:.5f}, floor {entry['floor']:.5f} "
        f"(q{entry['quantile']:g} of |y - previous y_next| on {entry['pairs']} flat-ground "
        "strides, the robot's switch and an ideal one)")

    if rf.path is not None:  # the folder says which robot it is for
        shutil.copyfile(rf.path, out / "robot.toml")
    model = load_model(card_path)
    try:
        paths = export_model(model, out, name, ExportRobot(rf.robot.leg_length_m,
                                                            rf.robot.gravity))
    except ExportError as exc:
        raise CliError(f"export: {exc}") from None
    say("export: " + ", ".join(p.name for p in paths))
    print(summary_text(model.card, out, args.robot, time.perf_counter() - t_start))
    return 0


def summary_text(card: dict[str, Any], out: Path, robot_arg: Path, seconds: float) -> str:
    """The card's metrics beside the committed default's, and what to run next."""
    from slipsense.model_export.estimator.card import DEFAULT_MODEL, load_model

    ref = load_model(DEFAULT_MODEL).card["metrics"]
    m = card["metrics"]
    lines = [f"model {card['name']} in {out} ({seconds / 60:.1f} min; robot hash "
             f"{card['robot']['hash']})",
             "held-out test strides, apex i, MAE / p95 (the committed default's in brackets):"]
    for sensor, label in (("noise_free", "noise-free"), ("typical_noise", "its switch")):
        parts = []
        for out_name, sym in (("xdot", "x'"), ("y", "y")):
            a, b = m[sensor][out_name], ref[sensor][out_name]
            parts.append(f"{sym} {a['mae']:.4f} / {a['p95']:.4f} "
                         f"[{b['mae']:.4f} / {b['p95']:.4f}]")
        lines.append(f"  {label:11s} " + ", ".join(parts))
    lines += ["next:",
              f"  make firmware-host MODEL={out}   # the SIL node with this model",
              f"  slipsense sil --robot {robot_arg} --model {out}",
              f"  make firmware MODEL={out}        # the flash image, then make flash MODEL=..."]
    return "\n".join(lines)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "build-model",
        help="a robot file in, a model folder out: dataset, training, card, firmware export",
        description="Make the estimator for your robot: simulate the training set with the "
        "robot file's leg (docs/robot.md), train the estimator, its consistency check and its "
        "self-calibration network by the committed default's recipe, write the model card "
        "(metrics on held-out strides, noise-free and with the robot's switch), and export the "
        "firmware's C arrays and golden vectors, all into DIR (never into the committed model "
        "folders). Then `make firmware MODEL=DIR` builds the flash image and `slipsense sil "
        "--robot FILE --model DIR` runs it in the loop.",
    )
    p.add_argument("--robot", type=Path, required=True, metavar="FILE",
                   help="robot file (TOML: [robot] leg_length_m, gravity, beta, c_zeta, c_phi; "
                   "optional [sensor]) or a shipped robot's name")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="the model folder: NAME.json (card), NAME*.npz (weights), model_NAME.c/.h, "
                   "golden_NAME.csv, robot.toml (a copy of the robot file), build/dataset.npz")
    p.add_argument("--name", default=None,
                   help="model name, a C identifier (default: the robot file's name)")
    p.add_argument("--samples", type=int, default=None, metavar="N",
                   help="training strides (default: the committed default's, 700000)")
    p.add_argument("--max-minutes", type=float, default=DEFAULT_MINUTES, metavar="M",
                   help=f"wall-clock budget of the whole build (default {DEFAULT_MINUTES:g}); "
                   "each network's learning-rate schedule ends within it")
    p.add_argument("--seed", type=int, default=0, help="seed of the data and training (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bars or stage lines")
    p.set_defaults(func=build_model)
