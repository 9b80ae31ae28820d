"""`slipsense dataset`, `slipsense train`, `slipsense estimate` (heavy imports inside handlers)."""

from __future__ import annotations

import argparse
import re
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from slipsense.host.cli import CliError

if TYPE_CHECKING:  # numpy is imported where a command needs it: --help stays quick
    import numpy as np

DEFAULT_DATASET = Path("build/dataset/dataset.npz")


def _hidden(text: str) -> list[int]:
    try:
        widths = [int(w) for w in text.split(",") if w.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--hidden: expected widths like 32,32,32, got {text!r}"
        ) from None
    if not widths:
        raise argparse.ArgumentTypeError("--hidden: at least one width")
    return widths


def _inputs(text: str) -> tuple[str, ...]:
    from slipsense.model_export.estimator.features import FOUR_INPUTS, HISTORY_INPUTS, check_inputs

    presets = {"four": FOUR_INPUTS, "history": HISTORY_INPUTS}
    if text in presets:
        return presets[text]
    try:
        return check_inputs([s.strip() for s in text.split(",") if s.strip()])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--inputs: {exc}") from None


def _params_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--beta",
        type=float,
        default=None,
        help="leg stiffness k*L/(m*g) (default: slipsense.hil_sim.slip.model.SlipParams default)",
    )
    p.add_argument(
        "--c-zeta", type=float, default=None, help="radial leg damping (default: SlipParams)"
    )
    p.add_argument(
        "--c-phi", type=float, default=None, help="angular damping (default: SlipParams)"
    )
    p.add_argument(
        "--robot", type=Path, default=None, metavar="FILE",
        help="robot file (TOML, docs/robot.md) or a shipped robot's name: its beta, c_zeta and "
        "c_phi, and its leg length, gravity and switch, which the dataset records for the "
        "models trained on it (default: the default robot)",
    )


def _robot_file(args: argparse.Namespace):
    """The robot a dataset is simulated for: --robot FILE, else the default robot with any of
    --beta/--c-zeta/--c-phi changed."""
    from dataclasses import replace

    from slipsense.hil_sim.slip.robotfile import Robot, RobotFile, RobotFileError, load_robot

    kw = {
        k: v
        for k, v in (("beta", args.beta), ("c_zeta", args.c_zeta), ("c_phi", args.c_phi))
        if v is not None
    }
    if args.robot is not None:
        if kw:
            raise CliError("--robot and --beta/--c-zeta/--c-phi: the robot file states them")
        try:
            return load_robot(args.robot)
        except RobotFileError as exc:
            raise CliError(str(exc)) from None
    try:
        robot = replace(Robot(), **kw)
        robot.params()
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return RobotFile(name="default" if not kw else "custom", robot=robot, sensor=None)


def created_with_line() -> str:
    return "slipsense " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def robot_dataset(rf, samples: int, seed: int, progress: bool):
    """The training set of a robot file's robot, recording the robot and the command line; a leg
    that cannot run the sampled gaits is a CliError."""
    from slipsense.model_export.estimator.dataset import generate
    from slipsense.model_export.estimator.robot import robot_entry

    try:
        ds = generate(samples, params=rf.robot.params(), seed=seed, progress=progress)
    except RuntimeError as exc:  # no gait for this leg over the sampling range
        raise CliError(f"robot {rf.name} ({rf.robot.describe()}): {exc}") from None
    ds.meta["robot"] = robot_entry(rf)
    ds.meta["created_with"] = created_with_line()
    return ds


def cmd_dataset(args: argparse.Namespace) -> int:
    import time

    if args.samples < 1:
        raise CliError(f"--samples must be >= 1, got {args.samples}")
    rf = _robot_file(args)
    t0 = time.perf_counter()
    ds = robot_dataset(rf, args.samples, args.seed, progress=not args.quiet)
    ds.save(args.out)
    print(
        f"dataset: {len(ds)} samples from {ds.meta['runners']} runners "
        f"({ds.meta['strides_simulated']} strides) in {time.perf_counter() - t0:.1f} s "
        f"-> {args.out}", file=sys.stderr
    )
    return 0


# Fewest samples / runners a training split can make sense of (80/10/10 by runner).
MIN_TRAIN_SAMPLES = 100
MIN_TRAIN_RUNNERS = 20
# Most golden vectors an export writes (1,000,000 rows are about 60 MB of CSV).
MAX_GOLDEN = 1_000_000


def cmd_train(args: argparse.Namespace) -> int:
    from slipsense.model_export.estimator.dataset import load_dataset
    from slipsense.model_export.estimator.robot import robot_of, typical_of
    from slipsense.model_export.estimator.train import TrainConfig, train_on_dataset

    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", args.name):
        raise CliError(f"--name {args.name!r}: use letters, digits, '_', '.', '-' (a file stem)")
    if args.limit is not None and args.limit < MIN_TRAIN_SAMPLES:
        raise CliError(f"--limit {args.limit}: at least {MIN_TRAIN_SAMPLES} samples")
    try:
        ds = load_dataset(args.dataset)
        if len(ds) < MIN_TRAIN_SAMPLES or len(set(ds.runner.tolist())) < MIN_TRAIN_RUNNERS:
            raise ValueError(f"{args.dataset}: {len(ds)} samples from "
                             f"{len(set(ds.runner.tolist()))} runners; training needs at least "
                             f"{MIN_TRAIN_SAMPLES} samples from {MIN_TRAIN_RUNNERS} runners "
                             "(split by runner into train, validation and test)")
        config = TrainConfig(
            hidden=args.hidden,
            lr=args.lr,
            batch_size=args.batch_size,
            max_epochs=args.epochs,
            patience=args.patience,
            min_lr=args.min_lr,
            schedule=args.schedule,
            seed=args.seed,
            threads=args.threads,
            max_seconds=None if args.max_minutes is None else args.max_minutes * 60,
        )
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.limit is not None:
        ds = ds.spread(args.limit)
    typical = typical_of(robot_of(ds.meta))  # the dataset's robot's switch, in its units
    train_on_dataset(
        ds,
        args.name,
        args.inputs,
        config,
        args.out_dir,
        typical=typical,
        train_sensor=typical if args.train_noise else None,
        created_with=created_with_line(),
        progress=not args.quiet,
    )
    return 0


def cmd_train_check(args: argparse.Namespace) -> int:
    from slipsense.model_export.estimator.card import ModelError, load_model, resolve_card_path
    from slipsense.model_export.estimator.dataset import load_dataset
    from slipsense.model_export.estimator.robot import robot_of, typical_of
    from slipsense.model_export.estimator.train import CheckConfig, TrainConfig, train_check

    selfcal = args.role == "self_calibration"
    try:
        card = resolve_card_path(args.model)
        typical = typical_of(robot_of(load_model(card).card))
        ds = load_dataset(args.dataset)
        check = CheckConfig(target="timing_bias" if selfcal else args.target,
                            hidden=tuple(args.hidden), perturbation=args.perturbation,
                            limit=None if selfcal else args.limit_value,
                            limit_quantile=0.99 if selfcal else args.limit_quantile,
                            selfcal_window=args.window if selfcal else 64,
                            near_zero=args.near_zero)
        config = TrainConfig(hidden=args.hidden, max_epochs=args.epochs, batch_size=2048,
                             schedule="cosine", seed=args.seed)
        train_check(card, ds, check, config, typical, progress=not args.quiet,
                    role=args.role)
    except (ValueError, ModelError) as exc:
        raise CliError(str(exc)) from None
    return 0


def _small_network_args(p: argparse.ArgumentParser, hidden: list[int], epochs: int) -> None:
    """The options train-check and train-selfcal share."""
    p.add_argument("--model", required=True,
                   help="card path (NAME.json), model folder or committed name")
    p.add_argument("--dataset", type=Path, default=DEFAULT_DATASET,
                   help=f"dataset .npz, the model's own (default {DEFAULT_DATASET})")
    p.add_argument("--hidden", type=_hidden, default=hidden,
                   help=f"hidden widths of the network (default {','.join(map(str, hidden))})")
    p.add_argument("--perturbation", type=float, default=0.01,
                   help="training moves the durations by up to this much, non-dimensional time "
                   "(default 0.01, 3.2 ms at L = 1 m)")
    p.add_argument("--near-zero", type=float, default=0.5,
                   help="fraction of training strides moved by at most a tenth of "
                   "--perturbation: more accuracy where a converged calibration works "
                   "(default 0.5)")
    p.add_argument("--epochs", type=int, default=epochs,
                   help=f"epochs, cosine schedule (default {epochs})")
    p.add_argument("--seed", type=int, default=0, help="seed of the split and init (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _register_train_check(subparsers: argparse._SubParsersAction) -> None:
    from slipsense.model_export.estimator.features import CHECK_TARGETS

    p = subparsers.add_parser(
        "train-check",
        help="train a model's consistency check and add it to the model card",
        description="The history inputs over-determine apex i (three durations for two "
        "unknowns), so they hold one residual. This trains a small network that measures it "
        "along --target and adds it to the card (NAME_check.npz, the card's 'consistency' "
        "entry): estimates whose |residual| exceeds the limit get status bit 128.",
    )
    _small_network_args(p, [32, 32], 400)
    p.add_argument("--target", choices=CHECK_TARGETS, default="timing_bias",
                   help="timing_bias: the bias sum of the three durations (flights longer, "
                   "stances shorter); or the one input the check reconstructs "
                   "(default timing_bias)")
    p.add_argument("--limit", dest="limit_value", type=float, default=None,
                   help="flag above this |residual| (non-dimensional time; default: the "
                   "--limit-quantile of |residual| with the typical sensor)")
    p.add_argument("--limit-quantile", type=float, default=0.99,
                   help="quantile that sets the limit (default 0.99)")
    p.set_defaults(func=cmd_train_check, role="consistency")

    p = subparsers.add_parser(
        "train-selfcal",
        help="train a model's self-calibration network and add it to the model card",
        description="The self-calibration learns the switch's timing bias (touchdown seen late "
        "plus liftoff seen early) along a run: after each stride's estimate a network reads the "
        "bias still left in the corrected durations, and a running average of it corrects the "
        "next strides (`slipsense estimate --self-calibrate`, the firmware's ss_selfcal; "
        "docs/estimator.md). This trains that network and adds it to the card (NAME_selfcal.npz, "
        "the card's 'self_calibration' entry) with the filter's constants.",
    )
    _small_network_args(p, [128, 128], 1000)
    p.add_argument("--window", type=int, default=64,
                   help="the most strides the filter averages; after that it follows a drifting "
                   "bias with this time constant (default 64)")
    p.set_defaults(func=cmd_train_check, role="self_calibration")


def cmd_estimate(args: argparse.Namespace) -> int:
    from slipsense.model_export.estimator.card import ModelError
    from slipsense.model_export.estimator.estimate import CsvError

    runs = None
    args.scales = _robot(args)  # every backend: the raw range, the integer models, --units
    args.si = _si_columns(args.scales) if args.units == "si" else None
    try:
        if args.terrain:
            status, runs = _estimate_terrain(args)
        elif args.self_calibrate:
            status, runs = _estimate_runs(args)
        else:
            status = _estimate_rows(args)
    except (ModelError, CsvError) as exc:
        raise CliError(str(exc)) from None
    label = "estimate" if args.backend == "float" else f"estimate ({args.backend})"
    along = ("" if runs is None else
             f" along {runs} run(s), " + ("ground steps summed" if args.terrain
                                          else "self-calibrated"))
    print(f"{label}: {len(status)} rows{along} -> {args.out_path}{_status_counts(status)}",
          file=sys.stderr)
    _hint_other_robot(status, args.model, args.terrain)
    return 0


def _hint_other_robot(status: np.ndarray, model: str, terrain: bool = False) -> None:
    """Most rows inconsistent: the strides are not this model's robot's (or its switch is far
    off, or, with --terrain, the ground steps): say so in words, the status alone is easy to
    misread."""
    import numpy as np

    from slipsense.host import protocol

    inconsistent = int(np.count_nonzero(np.asarray(status) & protocol.status_bit("inconsistent")))
    if len(status) >= 10 and inconsistent >= 0.5 * len(status):
        why = ("ground steps (what --terrain reads), or strides of another robot (leg, "
               "stiffness, damping)?" if terrain else
               "strides of another robot (leg, stiffness, damping) or a switch far off?")
        _warn(f"{inconsistent} of {len(status)} rows do not fit one flat-ground stride of the "
              f"robot model {model!r} was made for: {why} A robot of your own needs a model of "
              "its own (docs/robot.md: slipsense build-model)")


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def _status_counts(status: np.ndarray) -> str:
    """' (N with a nonzero status: k out_of_region (bit 1), ...)', by the DBC's bit names."""
    import numpy as np

    from slipsense.host import protocol

    status = np.asarray(status, dtype=np.int64)
    flagged = int(np.count_nonzero(status))
    if not flagged:
        return ""
    bits = [f"{int(np.count_nonzero(status & bit))} {name} (bit {bit})"
            for name, bit in sorted(protocol.choices("APEX_ESTIMATE", "Status").items(),
                                    key=lambda item: item[1])
            if np.any(status & bit)]
    return f" ({flagged} with a nonzero status: {', '.join(bits)})"


def _estimate_terrain(args: argparse.Namespace) -> tuple[np.ndarray, int]:
    from slipsense.model_export.estimator.terrain import estimate_terrain_csv

    if args.backend != "float":
        raise CliError("--terrain: the terrain network runs on the float backend only "
                       "(not in the firmware)")
    if args.self_calibrate:
        raise CliError("--terrain and --self-calibrate cannot be combined (the terrain network "
                       "was trained on an ideal switch)")
    return estimate_terrain_csv(args.model, args.in_path, args.out_path, args.scales, args.si,
                                _warn)


def _estimate_runs(args: argparse.Namespace) -> tuple[np.ndarray, int]:
    from slipsense.model_export.fixedpoint.backends import BackendError, estimate_runs_csv

    try:
        return estimate_runs_csv(args.model, args.in_path, args.out_path, args.backend,
                                 args.scales, args.ss_infer, args.si, _warn)
    except (BackendError, ValueError) as exc:
        raise CliError(str(exc)) from None


# --- export and the integer estimate backends (fixedpoint.exporter, fixedpoint.backends)
def _robot(args: argparse.Namespace):
    """The scales (L, g) to quantize args.model for: --robot FILE (whose physics must be the
    model's), else --leg-length/--gravity, else the robot on the model's card."""
    from slipsense.hil_sim.slip.robotfile import RobotFileError, load_robot
    from slipsense.model_export.estimator.card import ModelError, load_model
    from slipsense.model_export.estimator.robot import robot_of, same_physics
    from slipsense.model_export.fixedpoint.quantize import QuantizeError, Robot

    try:
        model = load_model(args.model)
    except ModelError as exc:
        raise CliError(str(exc)) from None
    made_for = robot_of(model.card).robot
    if args.robot is not None:
        if args.leg_length is not None or args.gravity is not None:
            raise CliError("--robot and --leg-length/--gravity: the robot file states them")
        try:
            rf = load_robot(args.robot)
        except RobotFileError as exc:
            raise CliError(str(exc)) from None
        if not same_physics(rf.robot, made_for):
            raise CliError(
                f"--robot {args.robot}: its leg ({rf.robot.describe()}) is not the one model "
                f"{model.name!r} was trained for ({made_for.describe()}); make a model for it "
                f"with `slipsense build-model --robot {args.robot} --out DIR`")
        made_for = rf.robot
    try:
        return Robot(leg_length=args.leg_length if args.leg_length is not None
                     else made_for.leg_length_m,
                     gravity=args.gravity if args.gravity is not None else made_for.gravity)
    except QuantizeError as exc:
        raise CliError(f"--leg-length/--gravity: {exc}") from None


def _si_columns(scales):
    """The SI conversion of --units si, with the robot's scales the model is quantized for."""
    from slipsense.hil_sim.slip.units import Units
    from slipsense.model_export.estimator.si_units import SiColumns

    return SiColumns(Units(scales.leg_length, scales.gravity))


def _estimate_rows(args: argparse.Namespace) -> np.ndarray:
    from slipsense.model_export.fixedpoint.backends import BackendError, estimate_csv

    try:
        return estimate_csv(
            args.model, args.in_path, args.out_path, args.backend, args.scales, args.ss_infer,
            args.si, _warn)
    except (BackendError, ValueError) as exc:  # ModelError/CsvError are ValueErrors too
        raise CliError(str(exc)) from None


def _robot_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--robot", type=Path, default=None, metavar="FILE",
        help="robot file (docs/robot.md) whose leg length and gravity scale raw durations and "
        "leg lengths; its beta, c_zeta, c_phi must be the model's (default: the robot on the "
        "model's card)",
    )
    p.add_argument(
        "--leg-length",
        type=float,
        default=None,
        help="robot free leg length L in m (default: the model card's robot's)",
    )
    p.add_argument(
        "--gravity",
        type=float,
        default=None,
        help="gravity g in m/s^2 (default: the model card's robot's)",
    )


def cmd_export(args: argparse.Namespace) -> int:
    from slipsense.model_export.estimator.card import ModelError, load_model
    from slipsense.model_export.fixedpoint.exporter import ExportError, export_model

    if not 1 <= args.golden <= MAX_GOLDEN:
        raise CliError(f"--golden {args.golden}: 1 to {MAX_GOLDEN} vectors")
    from slipsense.model_export.estimator.onnx_export import OnnxExportError, export_onnx

    robot = _robot(args)
    try:
        model = load_model(args.model)
        if args.onnx:
            paths = [export_onnx(model, args.out, args.name)]
        else:
            paths = export_model(model, args.out, args.name, robot, golden_count=args.golden)
    except (ModelError, ExportError, OnnxExportError) as exc:
        raise CliError(str(exc)) from None
    print(f"export: {model.name} -> " + ", ".join(str(p) for p in paths))
    return 0


def _register_export(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export",
        help="quantize a model and write the firmware's C source, header and golden vectors",
        description="Quantize a model (int16 weights, int32 biases, multiplier-and-shift "
        "requantization, docs/fixedpoint.md) for a robot with leg length L and gravity g, and "
        "write DIR/model_NAME.c, model_NAME.h (const arrays, ss_model_t ss_model_NAME, the card "
        "constants) and golden_NAME.csv (raw inputs and the integer reference's outputs). The "
        "same model and options give the same bytes. A model the firmware cannot run is refused "
        "and nothing is written.",
    )
    p.add_argument(
        "--model",
        required=True,
        help="model card path (NAME.json), weights path (NAME.npz), a model folder from "
        "`slipsense build-model` or a committed model name from model_export/models",
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output directory (firmware/models for the firmware build)",
    )
    p.add_argument(
        "--name",
        default=None,
        help="C name: files model_NAME.c/.h and symbol ss_model_NAME (default: the card's name)",
    )
    p.add_argument(
        "--golden",
        type=int,
        default=1000,
        help="number of golden vectors in golden_NAME.csv (default 1000)",
    )
    p.add_argument(
        "--onnx",
        action="store_true",
        help="write the float network as DIR/NAME.onnx instead (input 'inputs' (N, n_in) in "
        "the card's non-dimensional units, outputs 'outputs' (N, 4) and 'in_region' (N,); the "
        "card's normalization inside), for running the estimator in another stack; needs onnx",
    )
    _robot_args(p)
    p.set_defaults(func=cmd_export)


def _register_dataset(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "dataset",
        help="simulate the estimator's training set (.npz)",
        description="Run multi-stride SLIP rollouts under seven controller families (dead-beat "
        "plus noise, E/R, Raibert, fixed, uniform, random walk, commands at the limits; "
        "docs/estimator.md) and save true "
        "switch edges, commands, apex targets and each stride's family as .npz.",
    )
    p.add_argument(
        "--samples", type=int, default=700_000, help="number of strides to keep (default 700000)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--out", type=Path, default=DEFAULT_DATASET, help=f"output .npz (default {DEFAULT_DATASET})"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _params_args(p)
    p.set_defaults(func=cmd_dataset)


def _register_train(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train an estimator MLP and write its model card",
        description="Train an MLP on a dataset from `slipsense dataset`, evaluate it on held-out "
        "runners noise-free and with the typical sensor errors, write NAME.npz and NAME.json.",
    )
    p.add_argument(
        "--dataset",
        type=Path,
        default=DEFAULT_DATASET,
        help=f"dataset .npz (default {DEFAULT_DATASET})",
    )
    p.add_argument(
        "--name", default="default", help="model name: the file stem (default 'default')"
    )
    p.add_argument(
        "--inputs",
        type=_inputs,
        default="history",
        help="'history' (7 inputs), 'four' (T_f, T_s, phi_td, zeta_td) or a comma list "
        "of feature names (default history)",
    )
    p.add_argument(
        "--hidden",
        type=_hidden,
        default=[128, 128],
        help="hidden widths, comma separated, at most 3 layers of at most 128 (default 128,128, "
        "the committed default's)",
    )
    p.add_argument(
        "--out-dir",
        type=Path,
        default=Path("build/models"),
        help="where NAME.json and NAME.npz go (default build/models; the committed models in "
        "model_export/models change only by copying a model there)",
    )
    p.add_argument("--epochs", type=int, default=1000,
                   help="maximum epochs (default 1000, the committed default's)")
    p.add_argument(
        "--schedule",
        choices=("cosine", "plateau"),
        default="cosine",
        help="learning rate: 'cosine' falls from --lr to --min-lr over --epochs (no early stop); "
        "'plateau' halves it when validation stalls and stops after --patience (default cosine)",
    )
    p.add_argument(
        "--min-lr", type=float, default=1e-5, help="smallest learning rate (default 1e-5)"
    )
    p.add_argument(
        "--patience",
        type=int,
        default=30,
        help="stop after this many epochs without validation improvement (default 30)",
    )
    p.add_argument("--lr", type=float, default=3e-3, help="Adam learning rate (default 3e-3)")
    p.add_argument("--batch-size", type=int, default=2048, help="minibatch size (default 2048)")
    p.add_argument(
        "--max-minutes", type=float, default=None, help="wall-clock cap on training (default none)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the split, init and shuffling (default 0)"
    )
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (default 1: faster on a shared 2-core machine)",
    )
    p.add_argument(
        "--limit", type=int, default=None, help="use only the first N samples (default all)"
    )
    p.add_argument(
        "--train-noise",
        action="store_true",
        help="measure the training set with the typical sensor errors (augmentation)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)


def _register_estimate(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "estimate",
        help="apex estimates for a CSV of measured durations and commands",
        description="Read IN.csv (columns t_flight,t_stance,phi_td,zeta_td, plus t_stance_prev,"
        "phi_td_prev,zeta_td_prev for a history model; non-dimensional time, rad, leg length/L) "
        "and write OUT.csv with xdot,y,xdot_next,y_next,status. status: 0 when the estimate can "
        "be trusted; bit 1 (value 1) when an input or the apex estimate lies outside the "
        "trained region, bit 8 "
        "(value 128) when the model's consistency check finds the inputs inconsistent with a "
        "flat-ground SLIP stride (the estimate is still given).",
    )
    p.add_argument(
        "--model",
        default="default",
        help="model card path (NAME.json), weights path (NAME.npz), a model folder from "
        "`slipsense build-model` or a committed model name from model_export/models "
        "(default 'default')",
    )
    p.add_argument("--in", dest="in_path", type=Path, required=True, help="input CSV")
    p.add_argument(
        "--units",
        choices=("model", "si"),
        default="model",
        help="model: the columns in the model's non-dimensional units (time * sqrt(g/L), leg "
        "length / L); si: durations in s, touchdown leg lengths (zeta_td, zeta_td_prev) in m, "
        "angles in rad, and the estimates in m/s and m (timing_bias in s), converted with the "
        "robot's L and g (the model card's, or --robot/--leg-length/--gravity) (default model)",
    )
    p.add_argument("--out", dest="out_path", type=Path, required=True, help="output CSV")
    p.add_argument(
        "--backend",
        choices=("float", "reference", "firmware"),
        default="float",
        help="float: the torch network; reference: the quantized model in the Python "
        "integer reference; firmware: the host-built firmware core (build/host/"
        "ss_infer, which must hold this model's export). The integer backends round "
        "inputs to the bus's raw units and also set status bit 32 (saturated) "
        "(default float)",
    )
    p.add_argument(
        "--ss-infer",
        type=Path,
        default=None,
        help="ss_infer binary for --backend firmware (default: a model folder's DIR/build/host/"
        "ss_infer, else build/host/ss_infer)",
    )
    p.add_argument(
        "--self-calibrate",
        action="store_true",
        help="learn the switch's timing bias along each run, as the firmware does: IN.csv needs "
        "an integer column 'run' (a run's rows are its consecutive strides, in order); each run "
        "starts from a zero bias, and OUT.csv gains a column timing_bias, the bias-sum "
        "correction (flights measured longer, stances shorter by it; non-dimensional time) "
        "once the row's stride has been learned from, as the node's TIMING_BIAS frame after "
        "that stride (the row's own estimate used the row before's; a run's first row used 0). "
        "Needs a model whose check has target timing_bias",
    )
    p.add_argument(
        "--terrain",
        action="store_true",
        help="on stepped ground: IN.csv needs the integer column 'run' (as for --self-calibrate) "
        "and the model a terrain network (NAME_terrain.json beside its card; the committed "
        "default has one). OUT.csv gains ground_step (the step from the row's stance before to "
        "its stance; 0 on a stride the status passes with a step under 0.03 L: flat ground), "
        "ground_height (the ground under the row's stance: the run's steps summed, 0 under the "
        "stance before its first row) and terrain_xdot_next, terrain_y_next (the coming apex, "
        "its height on the run's datum); the four estimate columns stay the flat-ground "
        "model's. Float backend, noise-free training (docs/estimator.md, 'Ground steps')",
    )
    _robot_args(p)
    p.set_defaults(func=cmd_estimate)


def register(subparsers: argparse._SubParsersAction) -> None:
    _register_dataset(subparsers)
    _register_train(subparsers)
    _register_train_check(subparsers)
    _register_estimate(subparsers)
    _register_export(subparsers)
    from slipsense.model_export.report.cli import register as _register_report

    _register_report(subparsers)
