"""Training the estimator MLP: normalization, split, Adam with early stopping, metrics, the card.

Deterministic: fixed seeds, torch deterministic algorithms, a fixed thread count, and the split
done by runner so that strides of one rollout never sit on both sides of the test boundary.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from slipsense.model_export.estimator import card as card_mod
from slipsense.model_export.estimator.features import (
    CHECK_OUTPUTS,
    CHECK_TARGETS,
    FEATURE_DEFINITIONS,
    FEATURES,
    OUTPUT_DEFINITIONS,
    OUTPUTS,
    check_inputs,
    feature_matrix,
)
from slipsense.model_export.estimator.selfcal import SELFCAL_MAX_WINDOW

if TYPE_CHECKING:
    import torch

    from slipsense.model_export.estimator.dataset import Dataset, SensorSpec

# MCU budget agreed with the exporter and firmware.
MAX_HIDDEN_WIDTH = 128  # firmware SS_MLP_MAX_WIDTH (firmware/core/include/ss_mlp.h)
MAX_HIDDEN_LAYERS = 3


@dataclass
class TrainConfig:
    hidden: list[int] = field(default_factory=lambda: [32, 32])
    lr: float = 3e-3
    batch_size: int = 512
    max_epochs: int = 400
    patience: int = 30  # epochs without validation improvement before stopping
    lr_patience: int = 8  # epochs without improvement before halving the learning rate
    min_lr: float = 1e-5
    seed: int = 0
    threads: int = 1  # 2 threads were 13x slower per step on the shared 2-core VM (docs)
    max_seconds: float | None = None  # wall-clock cap on the epoch loop
    # "plateau": halve the rate after lr_patience epochs without improvement, stop after patience;
    # "cosine": the rate falls from lr to min_lr along a half cosine over max_epochs (no early stop)
    schedule: str = "plateau"

    def __post_init__(self) -> None:
        if not self.hidden or len(self.hidden) > MAX_HIDDEN_LAYERS:
            raise ValueError(f"hidden: 1 to {MAX_HIDDEN_LAYERS} layers, got {self.hidden}")
        if any(h < 1 or h > MAX_HIDDEN_WIDTH for h in self.hidden):
            raise ValueError(f"hidden: widths 1 to {MAX_HIDDEN_WIDTH}, got {self.hidden}")
        if self.schedule not in ("plateau", "cosine"):
            raise ValueError(f"schedule: 'plateau' or 'cosine', got {self.schedule!r}")
        for name in ("lr", "batch_size", "max_epochs", "patience", "threads"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


@dataclass
class FitResult:
    net: torch.nn.Sequential
    input_mean: np.ndarray
    input_std: np.ndarray
    output_mean: np.ndarray
    output_std: np.ndarray
    epochs: int
    best_val_loss: float
    seconds: float
    history: list[float]

    def predict(self, X: np.ndarray) -> np.ndarray:
        import torch

        xn = (np.asarray(X, dtype=np.float64) - self.input_mean) / self.input_std
        with torch.no_grad():
            yn = self.net(torch.from_numpy(xn.astype(np.float32))).numpy().astype(np.float64)
        return yn * self.output_std + self.output_mean


def _std(a: np.ndarray) -> np.ndarray:
    s = a.std(axis=0)
    return np.where(s > 1e-12, s, 1.0)  # a constant column would divide by zero


def cosine_rate(config: TrainConfig, step_fraction: float, seconds: float) -> float:
    """The learning rate along the half cosine from config.lr to config.min_lr. Under a
    wall-clock cap (config.max_seconds) the rate follows the clock when that is further along,
    so a capped run still ends at min_lr (a cut-off cosine would stop at a high rate)."""
    frac = step_fraction
    if config.max_seconds is not None:
        frac = max(frac, seconds / config.max_seconds)
    c = 0.5 * (1.0 + math.cos(math.pi * min(frac, 1.0)))
    return config.min_lr + (config.lr - config.min_lr) * c


def fit(
    X_train: np.ndarray,
    Y_train: np.ndarray,
    X_val: np.ndarray,
    Y_val: np.ndarray,
    config: TrainConfig,
    progress: bool = True,
) -> FitResult:
    """Train an MLP on (X_train, Y_train), early-stopped on (X_val, Y_val); best epoch kept."""
    import torch

    from slipsense.progress import bar as progress_bar

    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    torch.use_deterministic_algorithms(True)
    start = time.perf_counter()

    in_mean, in_std = X_train.mean(axis=0), _std(X_train)
    out_mean, out_std = Y_train.mean(axis=0), _std(Y_train)

    def tensor(a: np.ndarray, m: np.ndarray, s: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(((a - m) / s).astype(np.float32))

    xt, yt = tensor(X_train, in_mean, in_std), tensor(Y_train, out_mean, out_std)
    xv, yv = tensor(X_val, in_mean, in_std), tensor(Y_val, out_mean, out_std)
    net = card_mod.build_mlp(X_train.shape[1], list(config.hidden), Y_train.shape[1])
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, factor=0.5, patience=config.lr_patience, min_lr=config.min_lr
    )
    gen = torch.Generator().manual_seed(config.seed)
    loss_fn = torch.nn.MSELoss()
    best, best_state, since_best, history = float("inf"), None, 0, []
    bar = progress_bar(range(config.max_epochs), desc="train", unit="epoch", show=progress)
    epoch, step = 0, 0
    total_steps = config.max_epochs * -(-len(xt) // config.batch_size)
    for epoch in bar:  # noqa: B007 (epoch is reported after the loop)
        net.train()
        perm = torch.randperm(len(xt), generator=gen)
        for i in range(0, len(xt), config.batch_size):
            if config.schedule == "cosine":
                for group in opt.param_groups:
                    group["lr"] = cosine_rate(config, step / total_steps,
                                              time.perf_counter() - start)
            step += 1
            idx = perm[i : i + config.batch_size]
            opt.zero_grad()
            loss = loss_fn(net(xt[idx]), yt[idx])
            loss.backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            val = float(loss_fn(net(xv), yv))
        history.append(val)
        if config.schedule == "plateau":
            sched.step(val)
        if val < best * (1 - 1e-4):
            best, since_best = val, 0
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        else:
            since_best += 1
        bar.set_postfix(val=f"{val:.2e}", best=f"{best:.2e}", lr=f"{opt.param_groups[0]['lr']:.1e}")
        if config.schedule == "plateau" and since_best >= config.patience:
            break
        if config.max_seconds is not None and time.perf_counter() - start > config.max_seconds:
            break
    bar.close()
    if best_state is not None:
        net.load_state_dict(best_state)
    net.eval()
    return FitResult(
        net,
        in_mean,
        in_std,
        out_mean,
        out_std,
        epoch + 1,
        best,
        time.perf_counter() - start,
        history,
    )


def error_metrics(pred: np.ndarray, truth: np.ndarray) -> dict[str, dict[str, float]]:
    """Mean absolute error and 95th percentile of the absolute error, per output."""
    err = np.abs(np.asarray(pred) - np.asarray(truth))
    return {
        name: {
            "mae": float(np.mean(err[:, k])),
            "p95": float(np.percentile(err[:, k], 95)),
            "max": float(np.max(err[:, k])),
        }
        for k, name in enumerate(OUTPUTS)
    }


def split_runners(
    runner: np.ndarray, seed: int, fractions: Sequence[float] = (0.8, 0.1, 0.1)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boolean masks (train, val, test) assigning whole runners to one part each."""
    ids = np.unique(runner)
    rng = np.random.default_rng(seed)
    rng.shuffle(ids)
    n_train = int(round(fractions[0] * len(ids)))
    n_val = int(round(fractions[1] * len(ids)))
    part = np.empty(ids.max() + 1, dtype=np.int8)
    part[ids[:n_train]], part[ids[n_train : n_train + n_val]], part[ids[n_train + n_val :]] = (
        0,
        1,
        2,
    )
    p = part[runner]
    return p == 0, p == 1, p == 2


def network_card(
    res: FitResult, name: str, inputs: Sequence[str], hidden: Sequence[int], region: np.ndarray
) -> dict[str, Any]:
    """The card keys that describe the network itself; `region` rows span the trained region."""
    return {
        "name": name,
        "version": card_mod.CARD_VERSION,
        "code_version": card_mod.code_version(),
        "created_with": "",
        "inputs": list(check_inputs(inputs)),
        "outputs": list(OUTPUTS),
        "hidden": list(hidden),
        **normalization(res, region),
        "params": {},
    }


def normalization(res: FitResult, region: np.ndarray) -> dict[str, Any]:
    """A trained network's card keys for its scalings and its trained region."""
    return {
        "activation": "relu",
        "input_mean": res.input_mean.tolist(),
        "input_std": res.input_std.tolist(),
        "output_mean": res.output_mean.tolist(),
        "output_std": res.output_std.tolist(),
        "input_min": region.min(axis=0).tolist(),
        "input_max": region.max(axis=0).tolist(),
    }


def train_on_dataset(
    ds: Dataset,
    name: str,
    inputs: Sequence[str],
    config: TrainConfig,
    out_dir: Path,
    typical: SensorSpec,
    train_sensor: SensorSpec | None = None,
    created_with: str = "",
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> Path:
    """Train one model on a dataset, evaluate it noise-free and with `typical` sensor errors on
    the held-out test runners, and write NAME.json + NAME.npz into out_dir. Returns the card path.

    train_sensor, if given, is applied to the training and validation measurements (augmentation);
    the test set is always measured noise-free and with `typical`.
    """
    inputs = check_inputs(inputs)
    tr, va, te = split_runners(ds.runner, config.seed)
    clean = ds.features()
    meas = ds.features(train_sensor, seed=config.seed + 1) if train_sensor else clean
    X, Y = feature_matrix(meas, inputs), ds.targets
    log(
        f"train: {name}: inputs {list(inputs)}, hidden {config.hidden}, "
        f"{tr.sum()} train / {va.sum()} val / {te.sum()} test samples"
    )
    res = fit(X[tr], Y[tr], X[va], Y[va], config, progress=progress)
    Xc = feature_matrix(clean, inputs)
    noisy = feature_matrix(ds.features(typical, seed=config.seed + 2), inputs)
    metrics = {
        "test_samples": int(te.sum()),
        "noise_free": error_metrics(res.predict(Xc[te]), Y[te]),
        "typical_noise": error_metrics(res.predict(noisy[te]), Y[te]),
        "predict_mean": error_metrics(np.broadcast_to(Y[tr].mean(axis=0), Y[te].shape), Y[te]),
    }
    # The trained region: the span of the training inputs (noise-free and, if used, noisy).
    region = np.concatenate([Xc[tr], X[tr]])
    card = network_card(res, name, inputs, config.hidden, region)
    card.update(
        {
            "created_with": created_with,
            "params": ds.meta["params"],
            **({"robot": ds.meta["robot"]} if "robot" in ds.meta else {}),
            "ranges": ds.meta["ranges"],
            "sensor": {
                "train": asdict(train_sensor) if train_sensor else None,
                "typical": asdict(typical),
            },
            "seed": config.seed,
            "training": dict(
                asdict(config),
                epochs=res.epochs,
                seconds=round(res.seconds, 1),
                best_val_loss=res.best_val_loss,
            ),
            "dataset": {
                "size": int(len(Y)),
                "file": ds.meta.get("file"),
                "sha256": ds.meta.get("sha256"),
                "seed": ds.meta.get("seed"),
            },
            "metrics": metrics,
            "feature_definitions": {k: FEATURE_DEFINITIONS[k] for k in inputs},
            "target_definitions": dict(OUTPUT_DEFINITIONS),
            "all_features": list(FEATURES),
        }
    )
    path = card_mod.save_model(res.net, card, out_dir)
    nf, tn = metrics["noise_free"], metrics["typical_noise"]
    log(
        f"train: {name}: {res.epochs} epochs in {res.seconds:.0f} s; test MAE/p95 noise-free "
        f"xdot {nf['xdot']['mae']:.4f}/{nf['xdot']['p95']:.4f} y {nf['y']['mae']:.4f}/"
        f"{nf['y']['p95']:.4f}; typical noise xdot {tn['xdot']['mae']:.4f}/{tn['xdot']['p95']:.4f}"
        f" y {tn['y']['mae']:.4f}/{tn['y']['p95']:.4f} -> {path}"
    )
    return path


@dataclass(frozen=True)
class CheckConfig:
    """The consistency check: a small network trained on inputs whose `target` column is moved
    by a known amount (uniform in +-perturbation, non-dimensional time); it learns that amount,
    the residual. `limit` None: the `limit_quantile` of |residual| on validation strides
    measured with the typical sensor."""

    target: str = "timing_bias"
    hidden: tuple[int, ...] = (32, 32)
    perturbation: float = 0.01
    limit: float | None = None
    limit_quantile: float = 0.99
    # the self-calibration network (role self_calibration): the most strides its filter averages
    selfcal_window: int = 64
    near_zero: float = 0.0  # fraction of training rows moved by at most perturbation / 10

    def __post_init__(self) -> None:
        if self.target not in CHECK_TARGETS:
            raise ValueError(f"target must be one of {list(CHECK_TARGETS)}, got {self.target!r}")
        if not (self.perturbation > 0 and math.isfinite(self.perturbation)):
            raise ValueError(f"perturbation must be positive, got {self.perturbation}")
        if self.limit is not None and not (self.limit > 0 and math.isfinite(self.limit)):
            raise ValueError(f"limit must be positive, got {self.limit}")
        if not 0.5 <= self.limit_quantile < 1:
            raise ValueError(f"limit_quantile must be in [0.5, 1), got {self.limit_quantile}")
        if not 0 <= self.near_zero <= 1:
            raise ValueError(f"near_zero must be in [0, 1], got {self.near_zero}")
        if not 1 <= self.selfcal_window <= SELFCAL_MAX_WINDOW:
            raise ValueError(f"selfcal_window must be in 1..{SELFCAL_MAX_WINDOW}, "
                             f"got {self.selfcal_window}")


def _perturbed(X: np.ndarray, direction: np.ndarray, d: float, seed: int,
               near_zero: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """X moved along `direction` by delta per row, and delta as the (N, 1) target: delta ~
    U(-d, d), or for the fraction `near_zero` of rows ~ U(-d/10, d/10), where a converged
    self-calibration keeps its innovations."""
    rng = np.random.default_rng(seed)
    delta = rng.uniform(-d, d, len(X)) * np.where(rng.random(len(X)) < near_zero, 0.1, 1.0)
    return X + np.multiply.outer(delta, direction), delta[:, None]


def train_check(
    card_path: Path,
    ds: Dataset,
    check: CheckConfig,
    config: TrainConfig,
    typical: SensorSpec,
    progress: bool = True,
    log: Callable[[str], None] = print,
    role: str = "consistency",
) -> Path:
    """Train one of a model's small networks on ds (its runner split) and attach it to the card
    (fit_check, then card.attach_check). Returns the card path."""
    net, entry, summary = fit_check(ds, check, config, typical, progress, log, role)
    path = card_mod.attach_check(card_path, net, entry, key=role)
    log(f"{'train-selfcal' if role == 'self_calibration' else 'train-check'}: {summary} -> {path}")
    return path


def _selfcal_constants(resid: Callable[[np.ndarray], np.ndarray], ds: Dataset, X: np.ndarray,
                       parts: tuple[np.ndarray, np.ndarray], check: CheckConfig, seed: int,
                       typical: SensorSpec, metrics: dict[str, Any],
                       entry: dict[str, Any]) -> str:
    """The self-calibration filter's constants into entry, its metrics; the summary line."""
    from slipsense.model_export.estimator.dataset import SensorSpec
    from slipsense.model_export.estimator.features import HISTORY_INPUTS

    va, te = parts
    # the innovation's spread once the bias is removed: the typical switch's jitter alone
    jitter = SensorSpec(noise_std=typical.noise_std, quantum=typical.quantum)
    jit = feature_matrix(ds.features(jitter, seed=seed + 14), HISTORY_INPUTS)
    noise = float(np.std(resid(jit[va])))
    metrics["noise_free_test_mean_abs"] = float(np.mean(np.abs(resid(X[te]))))
    metrics["jitter_test_std"] = float(np.std(resid(jit[te])))
    entry.update(window=check.selfcal_window, clip=check.perturbation, noise=noise)
    return (f"noise-free |error| mean {metrics['noise_free_test_mean_abs']:.6f}, jitter "
            f"std {noise:.6f} (non-dimensional time)")


def _check_limit(resid: Callable[[np.ndarray], np.ndarray], ds: Dataset, X: np.ndarray,
                 parts: tuple[np.ndarray, np.ndarray], check: CheckConfig, seed: int,
                 typical: SensorSpec, metrics: dict[str, Any], entry: dict[str, Any]) -> str:
    """The consistency check's limit into entry, its metrics; the summary line."""
    from slipsense.model_export.estimator.features import HISTORY_INPUTS

    va, te = parts
    typ = feature_matrix(ds.features(typical, seed=seed + 13), HISTORY_INPUTS)
    limit = check.limit
    if limit is None:
        limit = float(np.quantile(np.abs(resid(typ[va])), check.limit_quantile))
    metrics.update({
        "limit_rule": "given" if check.limit is not None
        else f"quantile {check.limit_quantile} of |residual|, typical sensor, validation "
        "strides",
        "flagged_noise_free_test": float(np.mean(np.abs(resid(X[te])) > limit)),
        "flagged_typical_test": float(np.mean(np.abs(resid(typ[te])) > limit)),
    })
    entry["limit"] = limit
    return (f"limit {limit:.5f}, fit error p99 {metrics['fit_error_p99']:.5f}; flagged on "
            f"test strides: {100 * metrics['flagged_noise_free_test']:.2f}% noise-free, "
            f"{100 * metrics['flagged_typical_test']:.2f}% typical sensor")


def fit_check(
    ds: Dataset,
    check: CheckConfig,
    config: TrainConfig,
    typical: SensorSpec,
    progress: bool = True,
    log: Callable[[str], None] = print,
    role: str = "consistency",
) -> tuple[Any, dict[str, Any], str]:
    """Train one of a model's small networks on ds (its runner split): (network, card entry,
    one-line summary). It needs nothing of the model's own network, so it can train beside it.

    role "consistency": the consistency check (NAME_check.npz, the card's "consistency" entry,
    with its limit). role "self_calibration": the bias network of the self-calibration
    (NAME_selfcal.npz, the "self_calibration" entry, with the filter's window, clip and noise);
    its target must be timing_bias."""
    from slipsense.model_export.estimator.features import (
        HISTORY_INPUTS,
        check_direction,
        check_output_definition,
    )

    if role not in card_mod.SUB_NETWORKS:
        raise ValueError(f"role must be one of {list(card_mod.SUB_NETWORKS)}, got {role!r}")
    selfcal = role == "self_calibration"
    if selfcal and check.target != "timing_bias":
        raise ValueError("the self-calibration's network needs target timing_bias")
    tr, va, te = split_runners(ds.runner, config.seed)
    X = feature_matrix(ds.features(), HISTORY_INPUTS)
    direction = check_direction(check.target, HISTORY_INPUTS)
    Xtr, Ytr = _perturbed(X[tr], direction, check.perturbation, config.seed + 11,
                          check.near_zero)
    Xva, Yva = _perturbed(X[va], direction, check.perturbation, config.seed + 12,
                          check.near_zero)
    tag = "train-selfcal" if selfcal else "train-check"
    log(f"{tag}: target {check.target}, hidden {list(check.hidden)}, "
        f"{tr.sum()} train / {va.sum()} val strides")
    cfg = TrainConfig(**{**asdict(config), "hidden": list(check.hidden)})
    res = fit(Xtr, Ytr, Xva, Yva, cfg, progress=progress)

    def resid(A: np.ndarray) -> np.ndarray:
        return res.predict(A)[:, 0]

    fit_err = np.abs(resid(Xva) - Yva[:, 0])
    metrics: dict[str, Any] = {"fit_error_p99": float(np.quantile(fit_err, 0.99))}
    entry: dict[str, Any] = {"target": check.target}
    judge = _selfcal_constants if selfcal else _check_limit
    summary = judge(resid, ds, X, (va, te), check, config.seed, typical, metrics, entry)
    region = np.concatenate([Xtr, X[tr]])
    entry.update({
        "inputs": list(HISTORY_INPUTS),
        "outputs": list(CHECK_OUTPUTS),
        "output_definition": check_output_definition(check.target),
        "hidden": list(check.hidden),
        **normalization(res, region),
        "perturbation": check.perturbation,
        "near_zero": check.near_zero,
        "training": dict(asdict(cfg), epochs=res.epochs, seconds=round(res.seconds, 1)),
        "metrics": metrics,
    })
    if selfcal:  # the network's own error at a gait, which the filter must not apply or learn
        from slipsense.model_export.estimator import selfcal_deadband as sd

        # the draw of `selfcal_deadband --model NAME`, so the card holds what that command gives
        params, ranges = ds.meta["params"], ds.meta["ranges"]
        box = entry["input_min"], entry["input_max"]
        entry["deadband"], _ = sd.flat_ground_deadband(resid, params, ranges, *box)
        apexes, X = sd.steady_gait_windows(params, ranges["state"], *box)
        corner = sd.learn_corner(apexes, resid(X), entry["deadband"], ranges["state"])
        if corner is not None:
            entry["learn_corner"] = corner
        summary += f", deadband {entry['deadband']:.6f}, learn corner {corner}"
    return res.net, entry, summary
