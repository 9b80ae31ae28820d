"""The estimator's dataset: multi-stride SLIP rollouts seen through the contact switch.

Each sample is one stride i >= 1 of a rollout: the switch edges and commands of strides i-1 and i
(so T_f,i holds the real ascent after stance i-1, docs/architecture.md) and the true apex i and
apex i+1. The dataset keeps the true edge times, not features: any sensor model (noise, bias,
quantization) is applied afterwards with hil_sim.slip.sensor, so one file serves noise-free
training, noisy evaluation and the ablations.

Sampling: runners start at apex states uniform over RANGES["state"] and run RANGES["n_strides"]
strides under one controller family each (estimator.families: dead-beat plus noise, E/R, Raibert,
fixed, uniform, random walk), in the proportions of RANGES["families"], with commands inside
RANGES["command_box"]. Samples whose apex i lies outside RANGES["state"] are dropped, as are
failed strides. `family` holds each sample's family (an index into meta["family_names"]).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slipsense.hil_sim.slip.robotfile import TYPICAL_SWITCH, Robot
from slipsense.model_export.estimator.families import FAMILIES, PolicyFactory
from slipsense.model_export.estimator.features import window_features

# Documented sampling ranges (non-dimensional; docs/estimator.md).
RANGES: dict[str, Any] = {
    "state": {"xdot": [0.5, 2.6], "y": [1.0, 3.0]},
    "command_box": {"phi_td": [math.pi / 2, 2.3], "zeta_td": [0.7, 1.0]},
    "command_noise": {"phi_td_std": 0.04, "zeta_td_std": 0.015},
    "deadbeat_grid": {"n_xdot": 16, "n_y": 13, "margin": 0.0},
    # uniform commands span the most of the input space: twice the share of the others
    "families": {name: 2.0 if name == "uniform" else 1.0 for name in FAMILIES},
    "n_strides": 8,
}

DATASET_VERSION = 2
_ARRAYS = ("t_td", "t_lo", "phi_td", "zeta_td", "t_fall", "targets", "runner", "family")
CHUNK_RUNNERS = 4000


@dataclass(frozen=True)
class SensorSpec:
    """Contact-switch error model (non-dimensional time), applied with slip.sensor.SensorModel.

    noise_std: white jitter per edge; bias_td / bias_lo: constant delay of the touchdown / liftoff
    edge (positive = detected late); quantum: timer tick (0 = none).
    """

    noise_std: float = 0.0
    bias_td: float = 0.0
    bias_lo: float = 0.0
    quantum: float = 0.0

    def __post_init__(self) -> None:
        for name, v in asdict(self).items():
            if not np.isfinite(v):
                raise ValueError(f"{name}: must be finite, got {v}")
        if self.noise_std < 0 or self.quantum < 0:
            raise ValueError("noise_std and quantum must be >= 0")

    @property
    def is_ideal(self) -> bool:
        return self == SensorSpec()

    def measure(
        self, t_td: np.ndarray, t_lo: np.ndarray, seed: int | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Measured (t_td, t_lo) edge times for true ones, any shape."""
        from slipsense.hil_sim.slip.sensor import SensorModel

        if self.is_ideal:
            return np.asarray(t_td, dtype=np.float64), np.asarray(t_lo, dtype=np.float64)
        model = SensorModel(
            noise_std=self.noise_std,
            bias_td=self.bias_td,
            bias_lo=self.bias_lo,
            quantum=self.quantum,
            seed=seed,
        )
        return model.edge_times(t_td, t_lo)


# The typical switch (hil_sim.slip.robotfile.TYPICAL_SWITCH: 0.15 ms jitter, 0.3 ms threshold bias
# per edge, 1 us timer) on the default robot (L = 1 m): noise 0.00047, bias +-0.00094. A model for
# another robot is reported against its own switch in its own units (estimator.robot.typical_of).
TYPICAL_SENSOR = SensorSpec(**TYPICAL_SWITCH.non_dimensional(Robot().units()))


@dataclass
class Dataset:
    """Windows of two strides (column 0: stride i-1, column 1: stride i), true edge times."""

    t_td: np.ndarray  # (N, 2) true touchdown times
    t_lo: np.ndarray  # (N, 2) true liftoff times
    phi_td: np.ndarray  # (N, 2) commands
    zeta_td: np.ndarray  # (N, 2)
    t_fall: np.ndarray  # (N,) apex i to touchdown i (the idealized fall time, for ablations)
    targets: np.ndarray  # (N, 4) xdot_i, y_i, xdot_i+1, y_i+1
    runner: np.ndarray  # (N,) runner id (split by runner)
    family: np.ndarray  # (N,) controller family, index into meta["family_names"]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.targets)

    def features(
        self, sensor: SensorSpec | None = None, seed: int | None = 0
    ) -> dict[str, np.ndarray]:
        """Every feature column, measured through `sensor` (None: the ideal switch)."""
        t_td, t_lo = (sensor or SensorSpec()).measure(self.t_td, self.t_lo, seed)
        return window_features(t_td, t_lo, self.phi_td, self.zeta_td)

    def subset(self, mask: np.ndarray) -> Dataset:
        return Dataset(*(getattr(self, a)[mask] for a in _ARRAYS), meta=dict(self.meta))

    def spread(self, n: int) -> Dataset:
        """n samples spread evenly over the file (the file is ordered by family, so a plain
        head would hold the first families only)."""
        if n >= len(self):
            return self
        return self.subset(np.unique(np.linspace(0, len(self) - 1, n).astype(np.int64)))

    def save(self, path: Path) -> Path:
        from slipsense.outputs import output_file

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = json.dumps(self.meta, sort_keys=True)
        with output_file(path, "wb") as f:
            np.savez_compressed(f, meta=np.array(meta), **{a: getattr(self, a) for a in _ARRAYS})
        return path


def load_dataset(path: Path) -> Dataset:
    """Load a dataset .npz; ValueError naming the file and field if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: dataset file not found")
    raw = path.read_bytes()
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            # "family" is optional: a version-1 dataset is all dead-beat plus noise
            missing = [a for a in (*_ARRAYS, "meta") if a not in files and a != "family"]
            arrays = {a: z[a] for a in _ARRAYS if a in files}
            meta_text = str(z["meta"]) if "meta" in files else "{}"
    except (OSError, EOFError, ValueError) as exc:  # np.load: not an npz, truncated, pickled
        raise ValueError(f"{path}: not a slipsense dataset ({exc})") from None
    if missing:
        raise ValueError(f"{path}: not a slipsense dataset: missing array(s) {missing}")
    meta = json.loads(meta_text)
    n = len(arrays["targets"])
    if "family" not in arrays:
        arrays["family"] = np.zeros(n, dtype=np.int8)
        meta.setdefault("family_names", ["deadbeat_noise"])
    for a, v in arrays.items():
        if len(v) != n:
            raise ValueError(f"{path}: array {a!r} has {len(v)} rows, targets {n}")
    for a in ("t_td", "t_lo", "phi_td", "zeta_td", "targets"):
        bad = ~np.isfinite(np.asarray(arrays[a], dtype=np.float64)).reshape(n, -1).all(axis=1)
        if bad.any():
            raise ValueError(f"{path}: array {a!r} has a non-finite value in row "
                             f"{int(np.argmax(bad))} ({int(bad.sum())} rows)")
    meta["file"] = str(path)
    meta["sha256"] = hashlib.sha256(raw).hexdigest()
    return Dataset(**arrays, meta=meta)


def _family_counts(n_samples: int, weights: dict[str, float],
                   known: Mapping[str, Any]) -> dict[str, int]:
    """Samples per family in proportion to the weights, summing to n_samples."""
    unknown = [f for f in weights if f not in known]
    if unknown or not weights or any(w < 0 for w in weights.values()) or sum(weights.values()) <= 0:
        raise ValueError(f"families: positive weights over {list(known)}, got {weights}")
    total = sum(weights.values())
    names = [f for f, w in weights.items() if w > 0]
    counts = {f: int(n_samples * weights[f] / total) for f in names}
    counts[names[0]] += n_samples - sum(counts.values())
    return counts


def _windows(ro, runner0: int, ranges: dict[str, Any]) -> dict[str, np.ndarray]:
    """The kept two-stride windows (i-1, i) of one rollout chunk, stride by stride."""
    (x0, x1), (y0, y1) = ranges["state"]["xdot"], ranges["state"]["y"]
    parts = []
    for i in range(1, ro.shape[1]):
        xd, yy = ro.xdot[:, i], ro.y[:, i]
        keep = (
            (np.asarray(ro.failure[:, i]) == 0)
            & np.isfinite(ro.xdot_next[:, i])
            & np.isfinite(ro.y_next[:, i])
            & (xd >= x0) & (xd <= x1) & (yy >= y0) & (yy <= y1)
        )
        w = slice(i - 1, i + 1)
        parts.append({
            "t_td": ro.t_td[keep, w],
            "t_lo": ro.t_lo[keep, w],
            "phi_td": ro.phi_td[keep, w],
            "zeta_td": ro.zeta_td[keep, w],
            "t_fall": ro.t_fall[keep, i],
            "targets": np.column_stack(
                [xd[keep], yy[keep], ro.xdot_next[keep, i], ro.y_next[keep, i]]),
            "runner": runner0 + np.flatnonzero(keep),
        })
    return {a: np.concatenate([p[a] for p in parts]) for a in parts[0]}


def generate(
    n_samples: int,
    params=None,
    seed: int = 0,
    ranges: dict[str, Any] | None = None,
    chunk_runners: int = CHUNK_RUNNERS,
    progress: bool = True,
    policies: Mapping[str, PolicyFactory] | None = None,
) -> Dataset:
    """Run rollouts of every family until each has its share of n_samples strides;
    deterministic for a seed. `policies`: the families by name (default
    estimator.families.FAMILIES; an evaluation can bring controllers of its own)."""
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.hil_sim.slip.rollout import rollout
    from slipsense.model_export.estimator.card import code_version
    from slipsense.model_export.estimator.families import deadbeat_map
    from slipsense.progress import bar as progress_bar

    params = params or SlipParams()
    ranges = {**RANGES, **(ranges or {})}  # keys a card predating them lacks take the defaults
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    policies = FAMILIES if policies is None else policies
    counts = _family_counts(n_samples, ranges["families"], policies)
    names = list(policies)
    rng = np.random.default_rng(seed)
    _, gait_fraction = deadbeat_map(params, ranges)
    (x0, x1), (y0, y1) = ranges["state"]["xdot"], ranges["state"]["y"]
    n = int(ranges["n_strides"])
    parts: list[dict[str, np.ndarray]] = []
    runners, strides_run = 0, 0
    bar = progress_bar(total=n_samples, desc="dataset", unit="sample", show=progress)
    for fam, want in counts.items():
        have = 0
        for _ in range(10_000):
            if have >= want:
                break
            m = chunk_runners
            policy = policies[fam](params, ranges, rng)
            ro = rollout(params, rng.uniform(x0, x1, m), rng.uniform(y0, y1, m), policy, n)
            strides_run += m * n
            w = _windows(ro, runners, ranges)
            take = min(len(w["runner"]), want - have)
            w = {a: v[:take] for a, v in w.items()}
            w["family"] = np.full(take, names.index(fam), dtype=np.int8)
            parts.append(w)
            have += take
            runners += m
            bar.update(take)
        if have < want:
            raise RuntimeError(f"family {fam}: its runners keep too few strides in the state range")
    bar.close()
    arrays = {a: np.concatenate([p[a] for p in parts]) for a in _ARRAYS}
    meta = {
        "version": DATASET_VERSION,
        "code_version": code_version(),
        "params": asdict(params),
        "ranges": ranges,
        "seed": seed,
        "runners": runners,
        "strides_simulated": strides_run,
        "deadbeat_grid_coverage": gait_fraction,
        "family_names": names,
        "family_counts": counts,
        "layout": "column 0 = stride i-1, column 1 = stride i; targets apex i, apex i+1",
    }
    return Dataset(**arrays, meta=meta)
