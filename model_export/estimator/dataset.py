"""The estimator's dataset: multi-stride SLIP rollouts seen through the contact switch.

Each sample is one stride i >= 1 of a rollout: the switch edges and commands of strides i-1 and i
(so T_f,i holds the real ascent after stance i-1, docs/design.md) and the true apex i and
apex i+1. The dataset keeps the true edge times, not features: any sensor model (noise, bias,
quantization) is applied afterwards with slip.sensor, so one file serves noise-free training,
noisy evaluation and the ablations.

Sampling: runners start at apex states uniform over RANGES["state"]; before each touchdown the
command is the dead-beat command of the runner's current apex (interpolated from a grid solved
once with hil_sim.slip.deadbeat, linearly extrapolated outside it) plus Gaussian perturbations of
RANGES["command_noise"], clipped to the command limits. The perturbations move the state between
strides, so the samples cover the state space and commands around the dead-beat manifold.
Samples whose apex i lies outside RANGES["state"] are dropped, as are failed strides.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from slipsense.model_export.estimator.features import window_features

# Documented sampling ranges (non-dimensional; docs/estimator.md).
RANGES: dict[str, Any] = {
    "state": {"xdot": [0.5, 2.6], "y": [1.0, 3.0]},
    "command_noise": {"phi_td_std": 0.04, "zeta_td_std": 0.015},
    "deadbeat_grid": {"n_xdot": 16, "n_y": 13, "margin": 0.0},
    "n_strides": 6,
}

DATASET_VERSION = 1
_ARRAYS = ("t_td", "t_lo", "phi_td", "zeta_td", "t_fall", "targets", "runner")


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


# "Typical" sensor errors, in seconds for the reference robot of the SIL scenario (L = 1 m; see
# docs/estimator.md): 0.15 ms of jitter per edge, a force-threshold switch that closes 0.3 ms after
# touchdown and opens 0.3 ms before liftoff (stance 0.6 ms short, flight 0.6 ms long), a 1 MHz
# timer. Non-dimensional: noise 0.00047, bias +-0.00094.
TYPICAL_SENSOR_SI = {
    "leg_length_m": 1.0,
    "noise_std_s": 150e-6,
    "bias_td_s": 300e-6,
    "bias_lo_s": -300e-6,
    "quantum_s": 1e-6,
}


def _typical() -> SensorSpec:
    from slipsense.hil_sim.slip.units import Units

    t = Units(TYPICAL_SENSOR_SI["leg_length_m"]).time_scale  # seconds per time unit
    si = TYPICAL_SENSOR_SI
    return SensorSpec(
        noise_std=si["noise_std_s"] / t,
        bias_td=si["bias_td_s"] / t,
        bias_lo=si["bias_lo_s"] / t,
        quantum=si["quantum_s"] / t,
    )


TYPICAL_SENSOR = _typical()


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

    def save(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = json.dumps(self.meta, sort_keys=True)
        with path.open("wb") as f:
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
            missing = [a for a in (*_ARRAYS, "meta") if a not in files]
            arrays = {a: z[a] for a in _ARRAYS if a in files}
            meta_text = str(z["meta"]) if "meta" in files else "{}"
    except (OSError, EOFError, ValueError) as exc:  # np.load: not an npz, truncated, pickled
        raise ValueError(f"{path}: not a slipsense dataset ({exc})") from None
    if missing:
        raise ValueError(f"{path}: not a slipsense dataset: missing array(s) {missing}")
    meta = json.loads(meta_text)
    n = len(arrays["targets"])
    for a, v in arrays.items():
        if len(v) != n:
            raise ValueError(f"{path}: array {a!r} has {len(v)} rows, targets {n}")
    meta["file"] = str(path)
    meta["sha256"] = hashlib.sha256(raw).hexdigest()
    return Dataset(**arrays, meta=meta)


@lru_cache(maxsize=8)
def _deadbeat_grid(params, state_json: str, grid_json: str):
    """Dead-beat commands on a grid over the state range (cached: the solve takes seconds).

    Grid points without a gait are filled from their nearest neighbours so the grid is complete.
    Returns (xs, ys, phi (nx, ny), zeta (nx, ny), fraction of points with a gait)."""
    from scipy.interpolate import NearestNDInterpolator

    from slipsense.hil_sim.slip.deadbeat import deadbeat

    state, g = json.loads(state_json), json.loads(grid_json)
    (x0, x1), (y0, y1), m = state["xdot"], state["y"], g["margin"]
    xs = np.linspace(x0 - m, x1 + m, g["n_xdot"])
    ys = np.linspace(y0 - m, y1 + m, g["n_y"])
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    db = deadbeat(params, X.ravel(), Y.ravel())
    ok = np.asarray(db.ok)
    if ok.sum() < 3:
        raise RuntimeError("no dead-beat gait over the sampling range: check the parameters")
    pts = np.column_stack([X.ravel(), Y.ravel()])
    tables = [
        np.where(ok, v, NearestNDInterpolator(pts[ok], v[ok])(pts)).reshape(X.shape)
        for v in (np.asarray(db.phi_td), np.asarray(db.zeta_td))
    ]
    return xs, ys, tables[0], tables[1], float(ok.mean())


def deadbeat_policy(params, ranges: dict[str, Any], rng: np.random.Generator):
    """A rollout policy: dead-beat command of the current apex (grid + linear interpolation)
    plus Gaussian command noise, clipped to the command limits. Returns (policy, coverage)."""
    from scipy.interpolate import RegularGridInterpolator

    from slipsense.hil_sim.slip import model

    xs, ys, phi_g, zeta_g, coverage = _deadbeat_grid(
        params,
        json.dumps(ranges["state"], sort_keys=True),
        json.dumps(ranges["deadbeat_grid"], sort_keys=True),
    )
    tables = [
        RegularGridInterpolator((xs, ys), t, bounds_error=False, fill_value=None)
        for t in (phi_g, zeta_g)
    ]
    cn = ranges["command_noise"]
    x0, y0 = ranges["state"]["xdot"][0], ranges["state"]["y"][0]

    def policy(stride_index: int, xdot: np.ndarray, y: np.ndarray):
        q = np.column_stack([np.nan_to_num(xdot, nan=x0), np.nan_to_num(y, nan=y0)])
        phi = tables[0](q) + rng.normal(0.0, cn["phi_td_std"], len(q))
        zeta = tables[1](q) + rng.normal(0.0, cn["zeta_td_std"], len(q))
        return (
            np.clip(phi, model.PHI_TD_MIN, model.PHI_TD_MAX),
            np.clip(zeta, model.ZETA_TD_MIN, model.ZETA_TD_MAX),
        )

    return policy, coverage


def generate(
    n_samples: int,
    params=None,
    seed: int = 0,
    ranges: dict[str, Any] | None = None,
    chunk_runners: int = 20_000,
    progress: bool = True,
) -> Dataset:
    """Run rollouts until n_samples strides are collected; deterministic for a seed."""
    from tqdm import tqdm

    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.hil_sim.slip.rollout import rollout
    from slipsense.model_export.estimator.card import code_version

    params = params or SlipParams()
    ranges = ranges or RANGES
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    rng = np.random.default_rng(seed)
    policy, gait_fraction = deadbeat_policy(params, ranges, rng)
    (x0, x1), (y0, y1) = ranges["state"]["xdot"], ranges["state"]["y"]
    n = int(ranges["n_strides"])
    parts: list[dict[str, np.ndarray]] = []
    have, runners, strides_run = 0, 0, 0
    bar = tqdm(total=n_samples, desc="dataset", unit="sample", disable=not progress)
    while have < n_samples:
        m = chunk_runners
        ro = rollout(params, rng.uniform(x0, x1, m), rng.uniform(y0, y1, m), policy, n)
        strides_run += m * n
        for i in range(1, n):
            xd, yy = ro.xdot[:, i], ro.y[:, i]
            keep = (
                (np.asarray(ro.failure[:, i]) == 0)
                & np.isfinite(ro.xdot_next[:, i])
                & np.isfinite(ro.y_next[:, i])
                & (xd >= x0)
                & (xd <= x1)
                & (yy >= y0)
                & (yy <= y1)
            )
            w = slice(i - 1, i + 1)
            parts.append(
                {
                    "t_td": ro.t_td[keep, w],
                    "t_lo": ro.t_lo[keep, w],
                    "phi_td": ro.phi_td[keep, w],
                    "zeta_td": ro.zeta_td[keep, w],
                    "t_fall": ro.t_fall[keep, i],
                    "targets": np.column_stack(
                        [xd[keep], yy[keep], ro.xdot_next[keep, i], ro.y_next[keep, i]]
                    ),
                    "runner": runners + np.flatnonzero(keep),
                }
            )
            kept = int(keep.sum())
            bar.update(min(kept, max(n_samples - have, 0)))
            have += kept
        runners += m
    bar.close()
    arrays = {a: np.concatenate([p[a] for p in parts])[:n_samples] for a in _ARRAYS}
    meta = {
        "version": DATASET_VERSION,
        "code_version": code_version(),
        "params": asdict(params),
        "ranges": ranges,
        "seed": seed,
        "runners": runners,
        "strides_simulated": strides_run,
        "deadbeat_grid_coverage": gait_fraction,
        "layout": "column 0 = stride i-1, column 1 = stride i; targets apex i, apex i+1",
    }
    return Dataset(**arrays, meta=meta)
