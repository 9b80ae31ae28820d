"""Ground steps from the history inputs: a network that gives the coming apex above the ground of
the last stance and the step between the last two stances, and a tracker that sums the steps.

On flat ground the seven history inputs over-determine apex i; a step between stance i-1 and
stance i uses that redundancy up (three durations, three unknowns), so the step can be solved for,
but only just: few of its effects on the durations differ from those of another apex. Noise-free
that is enough. The estimator's own network, trained on flat ground, reads a stepped window as
another apex; this one is trained on windows with a random step at every touchdown. Its apex
height is above the ground it last stood on; `GroundTracker` adds the sum of the steps since
flat ground of known height, so a controller gets heights on the ground datum, as on flat
ground.

Float only (not in the firmware). Its card is a small JSON of its own beside the estimator's
(NAME_terrain.json, NAME_terrain.npz in model_export/models).

    python -m slipsense.model_export.estimator.terrain [--runners N] [--epochs N] [--out DIR]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from slipsense.model_export.estimator.card import LoadedModel, ModelError
from slipsense.model_export.estimator.features import HISTORY_INPUTS, feature_matrix

# apex i+1 (x', and y above the ground of stance i), the ground step h_i - h_(i-1)
TERRAIN_OUTPUTS = ("xdot_next", "y_next_above_ground", "ground_step")
STEP_MAX = 0.35  # per runner the steps are uniform in [-s, s], s uniform in [0, STEP_MAX] (L)
STRIDES = 8  # strides per training runner
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
# A step the terrain network gives below this (L) on a stride the status passes is taken as flat
# ground: its bias at steady gaits reaches about 0.012 L, and summed over every stride that
# would walk the tracked ground away.
STEP_SEEN = 0.03


class TerrainModelError(ModelError):
    """A terrain card or its weights that cannot be used; names the file."""


def stepped_windows(params, runners: int, seed: int, sensor=None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(X (N, 7) history inputs, Y (N, 3) TERRAIN_OUTPUTS) from rollouts of every controller
    family of the estimator's dataset, with ground at a random height under every touchdown;
    `sensor` (hil_sim.slip.sensor.SensorModel) measures the edges (None: ideal)."""
    from slipsense.hil_sim.slip.rollout import rollout
    from slipsense.model_export.estimator.dataset import RANGES
    from slipsense.model_export.estimator.families import FAMILIES
    from slipsense.model_export.report.common import measured_features

    rng = np.random.default_rng(seed)
    xs, ys = [], []
    state = RANGES["state"]
    for family in FAMILIES:
        s = rng.uniform(0.0, STEP_MAX, (runners, 1))
        ground = rng.uniform(-1.0, 1.0, (runners, STRIDES)) * s
        policy = FAMILIES[family](params, RANGES, rng)
        ro = rollout(params, rng.uniform(*state["xdot"], runners),
                     rng.uniform(*state["y"], runners), policy, STRIDES, ground=ground)
        for i in range(1, STRIDES):
            x = feature_matrix(measured_features(ro, i, sensor), HISTORY_INPUTS)
            y = np.stack((ro.xdot_next[:, i], ro.y_next[:, i] - ro.h[:, i],
                          ro.h[:, i] - ro.h[:, i - 1]), axis=1)
            ok = (np.isfinite(x).all(axis=1) & np.isfinite(y).all(axis=1)
                  & (ro.failure[:, i] == 0))
            xs.append(x[ok])
            ys.append(y[ok])
    return np.concatenate(xs), np.concatenate(ys)


def terrain_card_path(model_name: str, beside: Path | None = None) -> Path:
    """An estimator's terrain card: NAME_terrain.json beside its card (default: the committed
    models, model_export/models)."""
    folder = MODELS_DIR if beside is None else Path(beside).parent
    return folder / f"{model_name}_terrain.json"


def load_terrain_model(path: Path) -> LoadedModel:
    """Read a terrain card and its weights: a card.LoadedModel whose ``predict`` maps history
    inputs to TERRAIN_OUTPUTS (the weights checked as an estimator's: sha256, layer shapes)."""
    from slipsense.model_export.estimator.card import _check_hidden
    from slipsense.model_export.estimator.card import _load_net as load_net

    try:
        card = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TerrainModelError(f"{path}: not a terrain card ({exc})") from None
    need = ("name", "inputs", "outputs", "hidden", "input_mean", "input_std", "output_mean",
            "output_std", "weights_file", "weights_sha256", "params")
    missing = [k for k in need if k not in card]
    if missing:
        raise TerrainModelError(f"{path}: not a terrain card: missing key(s) {missing}")
    if card["inputs"] != list(HISTORY_INPUTS) or card["outputs"] != list(TERRAIN_OUTPUTS):
        raise TerrainModelError(f"{path}: inputs must be {list(HISTORY_INPUTS)} and outputs "
                                f"{list(TERRAIN_OUTPUTS)}")
    try:
        _check_hidden(card["hidden"], f"{path}: field 'hidden'")
        state = load_net(Path(path), card, len(TERRAIN_OUTPUTS))
    except ModelError as exc:
        raise TerrainModelError(str(exc)) from None
    return LoadedModel(card=card, state=state, card_path=Path(path))


def gated(terrain: LoadedModel, X: np.ndarray, estimate: np.ndarray, status: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """(step (N,), coming apex (N, 2) with y above the ground of the row's stance) for finite
    history inputs X, given the flat-ground estimator's outputs (N, 4) and status on them. A
    stride the estimator's status passes (consistent with one flat-ground
    stride, inside its trained region) and whose step the terrain network puts below STEP_SEEN is
    taken as flat: step 0 and the estimator's own apex, 10 times more accurate there. Any other
    stride takes the terrain network's step and apex. So on flat ground a summed height does not
    drift with the terrain network's bias; a step below STEP_SEEN that the status passes is
    missed."""
    t = terrain.predict(X)
    stepped = (np.asarray(status) != 0) | (np.abs(t[:, 2]) > STEP_SEEN)
    step = np.where(stepped, t[:, 2], 0.0)
    return step, np.where(stepped[:, None], t[:, :2], estimate[:, 2:4])


class GroundTracker:
    """The height of the ground under the last stance, per runner (the gated steps summed from
    ground of known height), and the coming apex on the ground datum."""

    def __init__(self, start_height: np.ndarray) -> None:
        self.height = np.asarray(start_height, dtype=float).copy()

    def step(self, terrain: LoadedModel, estimator, X: np.ndarray) -> np.ndarray:
        """Take stride i's history inputs (M, 7) (non-finite rows: no step taken) and return the
        coming apex (M, 2): x' and y on the ground datum. `estimator`: the flat-ground model
        (card.LoadedModel) whose status gates the steps."""
        out = np.full((len(X), 2), np.nan)
        ok = np.isfinite(X).all(axis=1)
        if ok.any():
            x = X[ok]
            est = estimator.predict(x)
            step, apex = gated(terrain, x, est, estimator.status(x, est))
            self.height[ok] += step
            out[ok] = apex + np.column_stack((np.zeros(len(apex)), self.height[ok]))
        return out


TERRAIN_COLUMNS = ("ground_step", "ground_height", "terrain_xdot_next", "terrain_y_next")


def estimate_terrain_csv(model_arg: str | Path, in_path: Path, out_path: Path, robot=None,
                         si=None, warn=None) -> tuple[np.ndarray, int]:
    """`slipsense estimate --terrain`: the estimator's table along each run of the file's `run`
    column, plus the terrain columns (TERRAIN_COLUMNS, `gated`): the step of the row's stance
    from the one before (0 on a stride the status passes), the ground under the row's stance (the
    run's steps summed, 0 under the stance before its first row), and the coming apex on that
    ground's datum. Returns (each row's status, the number of runs)."""
    from slipsense.model_export.estimator.estimate import (
        flag_impossible,
        model_for,
        read_runs,
        warn_outside_states,
        write_estimates,
    )
    from slipsense.model_export.fixedpoint.quantize import Robot

    model = model_for(model_arg, in_path, out_path)
    if model.inputs != HISTORY_INPUTS:
        raise ModelError(f"--terrain needs a history model (inputs {list(HISTORY_INPUTS)}), "
                         f"{model.name!r} takes {list(model.inputs)}")
    path = terrain_card_path(model.name, model.card_path)
    if not path.is_file():
        raise ModelError(f"{path}: model {model.name!r} has no terrain network (make one with "
                         f"`python -m slipsense.model_export.estimator.terrain --model "
                         f"{model_arg} --out {path.parent}`)")
    terrain = load_terrain_model(path)
    if terrain.card["params"] != model.card["params"]:
        raise ModelError(f"{path}: made for other SLIP parameters ({terrain.card['params']}) "
                         f"than {model.name!r} ({model.card['params']})")
    robot = robot or Robot()
    X, runs, impossible = read_runs(in_path, model.inputs, robot, si, warn)
    est = model.predict(X)
    status = model.status(X, est)
    warn_outside_states(model, est, warn)
    step, apex = np.full(len(X), np.nan), np.full((len(X), 2), np.nan)
    ok = np.isfinite(X).all(axis=1)
    if ok.any():  # the model's inputs are HISTORY_INPUTS, in order
        step[ok], apex[ok] = gated(terrain, X[ok], est[ok], status[ok])
    summed = np.cumsum(np.nan_to_num(step))
    before = np.r_[0.0, summed[:-1]]  # the sum up to the row before
    first = np.flatnonzero(runs.position == 0)
    height = summed - before[first][runs.run]
    extra = np.column_stack((step, height, apex[:, 0], apex[:, 1] + height))
    if si is not None:
        est = si.estimates_to_si(est)
        u = si.units
        extra = extra * np.array([u.leg_length, u.leg_length, u.speed_scale, u.leg_length])
    status = flag_impossible(status, impossible)
    write_estimates(out_path, est, status, (Path(in_path),),
                    dict(zip(TERRAIN_COLUMNS, extra.T, strict=True)))
    return status, runs.n_runs


def jitter_sensor(jitter_ms: float, seed: int):
    """A switch with `jitter_ms` of white jitter per edge (ms on a 1 m leg), no bias; None for 0."""
    from slipsense.hil_sim.slip.sensor import SensorModel
    from slipsense.hil_sim.slip.units import Units

    if jitter_ms == 0:
        return None
    return SensorModel(noise_std=float(Units(leg_length=1.0).time_from_si(jitter_ms * 1e-3)),
                       seed=seed)


def train_terrain(params, runners: int, epochs: int, seed: int, name: str,
                  progress: bool = True, jitter_ms: float = 0.0) -> tuple[bytes, dict[str, Any]]:
    """Train the terrain network on fresh stepped windows measured with `jitter_ms` of edge
    jitter (0: an ideal switch; the held-out metrics are noise-free either way): (weights as
    .npz bytes, card)."""
    from slipsense.model_export.estimator.card import code_version, weights_bytes
    from slipsense.model_export.estimator.train import TrainConfig, fit

    X, Y = stepped_windows(params, runners, seed, jitter_sensor(jitter_ms, seed))
    Xv, Yv = stepped_windows(params, max(runners // 8, 50), seed + 1,
                             jitter_sensor(jitter_ms, seed + 1))
    Xt, Yt = stepped_windows(params, max(runners // 8, 50), seed + 2)
    config = TrainConfig(hidden=[128, 128], batch_size=2048, max_epochs=epochs,
                         schedule="cosine", seed=seed)
    res = fit(X, Y, Xv, Yv, config, progress=progress)
    err = np.abs(res.predict(Xt) - Yt)
    data = weights_bytes(res.net)
    card = {
        "name": name, "inputs": list(HISTORY_INPUTS), "outputs": list(TERRAIN_OUTPUTS),
        "hidden": list(config.hidden), "activation": "relu",
        "input_mean": res.input_mean.tolist(), "input_std": res.input_std.tolist(),
        "output_mean": res.output_mean.tolist(), "output_std": res.output_std.tolist(),
        "params": {"beta": params.beta, "c_zeta": params.c_zeta, "c_phi": params.c_phi},
        "code_version": code_version(),
        "training": {"runners_per_family": runners, "strides": STRIDES, "step_max": STEP_MAX,
                     "jitter_ms": jitter_ms, "samples": len(X), "epochs": res.epochs,
                     "seconds": round(res.seconds, 1), "seed": seed},
        "metrics": {"test_samples": len(Xt), "noise_free": {
            k: {"mae": float(err[:, j].mean()), "p95": float(np.percentile(err[:, j], 95))}
            for j, k in enumerate(TERRAIN_OUTPUTS)}},
        "weights_file": f"{name}.npz", "weights_sha256": hashlib.sha256(data).hexdigest(),
    }
    return data, card


# Steady gaits for the flat-ground drift: apex states uniform in this box (around the report's
# test point), each held at its dead-beat command.
DRIFT_STATES = {"xdot": (1.4, 2.0), "y": (1.2, 1.6)}


def flat_ground_drift(params, estimator, terrain: LoadedModel, runners: int, strides: int,
                      sensor=None, seed: int = 0) -> tuple[np.ndarray, float]:
    """What `GroundTracker` makes of flat ground: steady gaits (DRIFT_STATES, each runner at its
    dead-beat command) run `strides` strides with their edges measured through `sensor` (None:
    ideal). Returns (the tracked height after the last stride of every runner that ran them
    all, the share of strides the gate took as a step)."""
    from dataclasses import replace

    from slipsense.model_export.report.common import measured_features, steady_rollout

    rng = np.random.default_rng(seed)
    xdot = rng.uniform(*DRIFT_STATES["xdot"], runners)
    y = rng.uniform(*DRIFT_STATES["y"], runners)
    ro, _ = steady_rollout(params, xdot, y, strides + 1)
    if sensor is not None:  # one measurement of the run's edges, shared by its windows
        t_td, t_lo = sensor.edge_times(ro)
        ro = replace(ro, t_td=t_td, t_lo=t_lo)
    ran = ro.ok
    tracker, taken, seen = GroundTracker(np.zeros(int(ran.sum()))), 0, 0
    for i in range(1, strides + 1):
        X = feature_matrix(measured_features(ro, i), HISTORY_INPUTS)[ran]
        before = tracker.height.copy()
        tracker.step(terrain, estimator, X)
        taken += int(np.count_nonzero(tracker.height != before))
        seen += int(np.isfinite(X).all(axis=1).sum())
    return tracker.height, taken / max(seen, 1)


def _evaluate(params, model: LoadedModel, estimator: LoadedModel, runners: int,
              jitter_ms: float) -> None:
    for label, sensor in (("ideal switch", None),
                          (f"{jitter_ms:g} ms jitter", jitter_sensor(jitter_ms, 1))):
        X, Y = stepped_windows(params, runners, 1000, sensor)
        err = np.abs(model.predict(X) - Y)
        print(f"{model.card['name']}, {label}, {len(X)} windows: MAE / p95 " + ", ".join(
            f"{k} {err[:, j].mean():.4f} / {np.percentile(err[:, j], 95):.4f}"
            for j, k in enumerate(TERRAIN_OUTPUTS)))
        h, taken = flat_ground_drift(params, estimator, model, 200, 100, sensor)
        h = np.abs(h)
        print(f"  flat ground, {len(h)} steady gaits x 100 strides: {100 * taken:.1f}% of strides "
              f"taken as a step; tracked height after them median {np.median(h):.3f}, 90th "
              f"percentile {np.percentile(h, 90):.3f}, max {h.max():.3f} L")


def main(argv: list[str] | None = None) -> int:
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.model_export.estimator.card import load_model
    from slipsense.outputs import output_set

    ap = argparse.ArgumentParser(
        prog="python -m slipsense.model_export.estimator.terrain",
        description="Train the terrain network of a committed model's robot on stepped ground "
        "and write MODEL_terrain.json/.npz (float only; docs/estimator.md, 'Ground steps').")
    ap.add_argument("--model", default="default", help="the estimator whose robot it is for")
    ap.add_argument("--runners", type=int, default=20000, help="runners per family (8 strides)")
    ap.add_argument("--epochs", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=MODELS_DIR, help="folder for the two files")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--evaluate", action="store_true",
                    help="train nothing: measure the model's terrain network on fresh stepped "
                    "windows (--runners per family, seed 1000) and the tracked height on flat "
                    "ground (200 steady gaits, 100 strides), ideal switch and with --jitter-ms")
    ap.add_argument("--jitter-ms", type=float, default=0.15,
                    help="edge jitter for --evaluate, ms on a 1 m leg (default 0.15)")
    ap.add_argument("--train-jitter-ms", type=float, default=0.0,
                    help="edge jitter of the training windows, ms on a 1 m leg (default 0: an "
                    "ideal switch)")
    ap.add_argument("--terrain-card", type=Path, default=None,
                    help="with --evaluate: this terrain card instead of the model's")
    args = ap.parse_args(argv)
    if min(args.jitter_ms, args.train_jitter_ms) < 0:
        ap.error("--jitter-ms and --train-jitter-ms must be >= 0")
    estimator = load_model(args.model)
    p = estimator.card["params"]
    params = SlipParams(beta=p["beta"], c_zeta=p["c_zeta"], c_phi=p["c_phi"])
    name = f"{args.model}_terrain"
    if args.evaluate:
        card_path = args.terrain_card or terrain_card_path(args.model)
        _evaluate(params, load_terrain_model(card_path), estimator, args.runners, args.jitter_ms)
        return 0
    data, card = train_terrain(params, args.runners, args.epochs, args.seed, name,
                               progress=not args.quiet, jitter_ms=args.train_jitter_ms)
    card["created_with"] = ("python -m slipsense.model_export.estimator.terrain "
                            + " ".join(sys.argv[1:] if argv is None else argv)).strip()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    output_set({out / f"{name}.npz": data,
                out / f"{name}.json": (json.dumps(card, indent=2) + "\n").encode()})
    m = card["metrics"]["noise_free"]
    print(f"{name}: {card['training']['samples']} windows, {card['training']['seconds']} s; "
          "held-out MAE / p95 " + ", ".join(f"{k} {v['mae']:.4f} / {v['p95']:.4f}"
                                            for k, v in m.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
