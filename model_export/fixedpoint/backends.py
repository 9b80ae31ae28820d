"""One model, three ways to run it: the float network (torch), the Python integer reference
(qref) and the host-built firmware core (build/host/ss_infer), behind one interface.

Every backend takes physical non-dimensional features in the model card's input order and returns
non-dimensional (xdot, y, xdot_next, y_next) plus the APEX_ESTIMATE.Status bits it can set. The
integer backends also take raw firmware inputs directly (``estimate_raw``), which is how they are
compared bit for bit. ``innovation_status`` adds the two-window check (estimator.innovation) on
consecutive strides, its limit learned along the rows as the node learns it, in the backend's
own arithmetic: float in the model's units, the integer backends in raw units as the node
compares.
"""

from __future__ import annotations

import math
import re
import subprocess
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from slipsense.binaries import model_build, ss_infer_binary
from slipsense.model_export.estimator.innovation import (
    correction_in_force,
    innovation_status,
    previous_rows,
    row_switch_noise,
    run_segments,
    teaching_pairs,
)
from slipsense.model_export.estimator.selfcal import Runs
from slipsense.model_export.estimator.si_units import SiColumns
from slipsense.model_export.fixedpoint.qref import (
    MAX_RAW_INPUTS,
    STATUS_OUT_OF_REGION,
    QModel,
    infer,
    innovation_track,
    noise_residual,
    pair_raw,
)
from slipsense.model_export.fixedpoint.qselfcal import correct, selfcal_infer
from slipsense.model_export.fixedpoint.quantize import (
    QuantizeError,
    Robot,
    features_to_raw,
    input_units,
    output_units,
    quantize_loaded,
    raw_to_outputs,
)

SS_INFER = ss_infer_binary()
BACKENDS = ("float", "reference", "firmware")
SS_INFER_INPUTS = 7  # ss_infer reads 7 fields per line whatever the model uses


class BackendError(RuntimeError):
    """A backend that cannot run (missing binary, wrong model); one line for the user."""


class Backend(Protocol):
    name: str

    def estimate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, n_inputs) features, card order -> ((N, 4) float64 outputs, (N,) uint8 status)."""
        ...

    def innovation_status(self, estimates: np.ndarray, prev: np.ndarray,
                          run: np.ndarray | None = None,
                          outside: np.ndarray | None = None,
                          X: np.ndarray | None = None,
                          correction: np.ndarray | None = None) -> np.ndarray:
        """(N,) uint8: STATUS_INCONSISTENT where a row's y differs from its previous stride's
        y_next (row prev[k], -1: none) by more than the limit learned along the rows before it
        (of the same `run`; rows `outside` the trained region teach nothing; `X` the rows'
        features, which a model with a switch-noise network learns from, their durations
        corrected by each row's timing-bias `correction` in force, non-dimensional)."""
        ...


class FloatBackend:
    """The trained network in float (torch), status bit 1 from the card's region and state
    range."""

    name = "float"

    def __init__(self, model: Any) -> None:
        self.model = model

    def estimate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        est = self.model.predict(X)
        return est, self.model.status(X, est)

    def innovation_status(self, estimates: np.ndarray, prev: np.ndarray,
                          run: np.ndarray | None = None,
                          outside: np.ndarray | None = None,
                          X: np.ndarray | None = None,
                          correction: np.ndarray | None = None) -> np.ndarray:
        rule = self.model.innovation_rule
        noise = None
        if rule is not None and rule.noise_scale is not None:
            if X is None:
                raise ValueError("the model learns its two-window limit from the switch-noise "
                                 "network: pass the rows' features")
            noise = row_switch_noise(self.model, X, prev, correction)
        return innovation_status(rule, estimates, prev, run, outside, noise)


class ReferenceBackend:
    """The quantized model in the bit-exact integer reference."""

    name = "reference"

    def __init__(self, model: Any, robot: Robot, qmodel: QModel | None = None) -> None:
        self.model, self.robot = model, robot
        try:
            self.q = qmodel if qmodel is not None else quantize_loaded(model, robot)
        except QuantizeError as exc:
            raise BackendError(str(exc)) from None

    def to_raw(self, X: np.ndarray) -> np.ndarray:
        try:
            return features_to_raw(X, self.model.inputs, self.robot)
        except ValueError as exc:
            raise BackendError(str(exc)) from None

    def estimate_raw(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return infer(self.q, raw)

    def estimate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out, status = self.estimate_raw(self.to_raw(X))
        return raw_to_outputs(out, self.robot), status

    def innovation_status(self, estimates: np.ndarray, prev: np.ndarray,
                          run: np.ndarray | None = None,
                          outside: np.ndarray | None = None,
                          X: np.ndarray | None = None,
                          correction: np.ndarray | None = None) -> np.ndarray:
        raw = np.rint(np.asarray(estimates) * output_units(self.robot)).astype(np.int64)
        teach = teaching_pairs(prev, outside)
        noise = None
        if self.q.noise is not None:
            if X is None:
                raise ValueError("the model learns its two-window limit from the switch-noise "
                                 "network: pass the rows' features")
            noise = self.pair_noise_us(np.asarray(X, dtype=np.float64), prev, correction)
        status = np.zeros(len(raw), dtype=np.uint8)
        for seg in run_segments(len(raw), run):
            k = np.flatnonzero(prev[seg] >= 0) + seg.start
            status[k] = innovation_track(self.q, raw[prev[k], 3], raw[k, 1], learn=teach[k],
                                         noise_us=None if noise is None else noise[k])[0]
        return status

    def pair_noise_us(self, X: np.ndarray, prev: np.ndarray,
                      correction: np.ndarray | None = None) -> np.ndarray:
        """(N,) int64: each row's switch-noise residual with its previous stride (prev, -1:
        none, then 0), microseconds, as the node computes it from the bus's raw values: both
        windows corrected by the row's timing-bias correction in force (non-dimensional, a
        whole number of microseconds as the node holds it; None: none), as
        ss_selfcal_correct does."""
        out = np.zeros(len(X), dtype=np.int64)
        k = np.flatnonzero(prev >= 0)
        if len(k):
            raw = self.to_raw(X)
            b = np.zeros(len(X), dtype=np.int64)
            if correction is not None:
                per_us = input_units(self.robot, 2)[0][1]
                b = np.rint(np.asarray(correction, dtype=np.float64) / per_us).astype(np.int64)
            pair = pair_raw(correct(raw[prev[k]], b[k]), correct(raw[k], b[k]))
            out[k] = noise_residual(self.q, pair)
        return out

    def estimate_runs_raw(self, raw: np.ndarray,
                          runs: Runs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self.q.selfcal_window:
            raise BackendError(f"model {self.model.name!r} cannot self-calibrate: it has no "
                               "self-calibration network (`slipsense train-selfcal`)")
        return selfcal_infer(self.q, raw, runs)

    def estimate_runs(self, X: np.ndarray,
                      runs: Runs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The self-calibrating estimate along runs: ((N, 4) outputs, (N,) status, (N,) bias-sum
        estimate after each row, non-dimensional time)."""
        out, status, bias_us = self.estimate_runs_raw(self.to_raw(X), runs)
        per_us = input_units(self.robot, 2)[0][1]
        return raw_to_outputs(out, self.robot), status, bias_us * per_us


def ss_infer_model_id(binary: Path) -> int:
    """The model id compiled into an ss_infer binary (its --info line)."""
    try:
        res = subprocess.run([str(binary), "--info"], capture_output=True, text=True, timeout=30)
    except OSError as exc:
        raise BackendError(f"{binary}: cannot run ({exc.strerror}); build it with "
                           "`make firmware-host`") from None
    m = re.search(r"model_id=0x([0-9a-fA-F]+)", res.stdout)
    if res.returncode != 0 or not m:
        raise BackendError(f"{binary} --info: no model id (exit {res.returncode}: "
                           f"{res.stderr.strip() or res.stdout.strip()})")
    return int(m.group(1), 16)


def run_ss_infer(binary: Path, raw: np.ndarray,
                 run: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Feed raw vectors (N, <= 7) to ss_infer on stdin; parse out0..out3,status per line.
    With `run` (one integer per row), ss_infer --self-calibrate: the status array gains the
    bias estimate (us) as a second column."""
    raw = np.asarray(raw, dtype=np.int64)
    if raw.ndim != 2 or raw.shape[1] > SS_INFER_INPUTS:
        raise ValueError(f"raw inputs must be (N, <= {SS_INFER_INPUTS}), got {raw.shape}")
    padded = np.zeros((raw.shape[0], SS_INFER_INPUTS), dtype=np.int64)
    padded[:, : raw.shape[1]] = raw
    args = [str(binary)]
    if run is not None:
        padded = np.column_stack([np.asarray(run, dtype=np.int64), padded])
        args.append("--self-calibrate")
    text = "\n".join(",".join(map(str, row)) for row in padded.tolist()) + "\n"
    try:
        res = subprocess.run(args, input=text, capture_output=True, text=True, timeout=600)
    except OSError as exc:
        raise BackendError(f"{binary}: cannot run ({exc.strerror}); build it with "
                           "`make firmware-host`") from None
    if res.returncode != 0:
        raise BackendError(f"{binary} failed (exit {res.returncode}): {res.stderr.strip()}")
    lines = res.stdout.split()
    if len(lines) != raw.shape[0]:
        raise BackendError(f"{binary}: {len(lines)} output lines for {raw.shape[0]} inputs")
    arr = np.array([line.split(",") for line in lines], dtype=np.int64)
    if run is not None:
        return arr[:, :4], arr[:, 4:6]
    return arr[:, :4], arr[:, 4].astype(np.uint8)


class FirmwareBackend(ReferenceBackend):
    """The host-built firmware core: build/host/ss_infer, which links ss_model_default.

    The binary holds one compiled-in model; it must be the export of this model (same model id),
    else the comparison would be meaningless.
    """

    name = "firmware"

    def __init__(self, model: Any, robot: Robot, binary: Path | None = None,
                 qmodel: QModel | None = None, check_id: bool = True) -> None:
        super().__init__(model, robot, qmodel)
        card_path = getattr(model, "card_path", None)
        build, hint = model_build(card_path) if card_path is not None else (None,
                                                                             "make firmware-host")
        if binary is None and build is not None:  # a model folder's own build
            binary = build / "ss_infer"
        self.binary = Path(binary) if binary is not None else SS_INFER
        if not self.binary.is_file():
            raise BackendError(f"{self.binary}: not built; run `{hint}`")
        if check_id:
            built = ss_infer_model_id(self.binary)
            if built != self.q.model_id:
                raise BackendError(
                    f"{self.binary} runs model id 0x{built:04X}, but this model quantizes to "
                    f"0x{self.q.model_id:04X} (L = {robot.leg_length}, g = {robot.gravity}); "
                    f"rebuild it with this model's export (`{hint}`)"
                )

    def estimate_raw(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if np.shape(raw)[-1] > MAX_RAW_INPUTS:
            raise ValueError("too many raw inputs")
        return run_ss_infer(self.binary, raw)

    def estimate_runs_raw(self, raw: np.ndarray,
                          runs: Runs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self.q.selfcal_window:
            raise BackendError(f"model {self.model.name!r} cannot self-calibrate: it has no "
                               "self-calibration network (`slipsense train-selfcal`)")
        out, extra = run_ss_infer(self.binary, raw, run=runs.run)
        return out, extra[:, 0].astype(np.uint8), extra[:, 1]


def make_backend(kind: str, model: Any, robot: Robot | None = None,
                 binary: Path | None = None) -> Backend:
    """The backend named ``kind`` (one of BACKENDS) for a LoadedModel."""
    robot = robot or Robot()
    if kind == "float":
        return FloatBackend(model)
    if kind == "reference":
        return ReferenceBackend(model, robot)
    if kind == "firmware":
        return FirmwareBackend(model, robot, binary)
    raise BackendError(f"unknown backend {kind!r}; choose one of {', '.join(BACKENDS)}")


def with_two_window_check(backend: Backend, inputs: Sequence[str], X: np.ndarray,
                          estimates: np.ndarray, status: np.ndarray,
                          run: np.ndarray | None = None,
                          correction: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(status with the two-window check's bit, each row's previous stride: previous_rows) along
    the rows of X (of the same `run`), the rows outside the trained region teaching nothing;
    `correction`: each row's timing-bias correction in force (self-calibration), which the
    switch-noise network's inputs are corrected by."""
    prev = previous_rows(X, inputs, run)
    outside = (status & STATUS_OUT_OF_REGION) != 0
    return status | backend.innovation_status(estimates, prev, run, outside, X,
                                              correction), prev


def estimate_csv(model_arg: str | Path, in_path: Path, out_path: Path, kind: str,
                 robot: Robot | None = None, binary: Path | None = None,
                 si: SiColumns | None = None,
                 warn: Callable[[str], None] | None = None) -> np.ndarray:
    """`slipsense estimate --backend KIND`: each row's status (`si`: the file and the estimates
    in SI units, estimator.si_units; `warn`: gets a line about rows no stride can have)."""
    from slipsense.model_export.estimator.estimate import (
        flag_impossible,
        model_for,
        read_measurements,
        warn_dynamics,
        warn_outside_states,
        write_estimates,
    )

    model = model_for(model_arg, in_path, out_path)
    backend = make_backend(kind, model, robot, binary)
    X, _, _, impossible = read_measurements(in_path, model.inputs, robot or Robot(), si,
                                            warn=warn)
    est, status = backend.estimate(X)
    status, prev = with_two_window_check(backend, model.inputs, X, est,
                                         flag_impossible(status, impossible))
    warn_outside_states(model, est, warn)
    warn_dynamics(est, status, prev, robot or Robot(), warn)
    write_estimates(out_path, est if si is None else si.estimates_to_si(est), status,
                    (Path(in_path),))
    return status


def estimate_runs_csv(model_arg: str | Path, in_path: Path, out_path: Path, kind: str,
                      robot: Robot | None = None, binary: Path | None = None,
                      si: SiColumns | None = None,
                      warn: Callable[[str], None] | None = None) -> tuple[np.ndarray, int]:
    """`slipsense estimate --self-calibrate`: the estimate along each run of the file's `run`
    column, with the timing-bias estimate in an extra column. Returns (each row's status, the
    number of runs)."""
    from slipsense.model_export.estimator.estimate import (
        flag_impossible,
        model_for,
        read_runs,
        warn_dynamics,
        warn_negative_bias,
        warn_outside_states,
        write_estimates,
    )
    from slipsense.model_export.estimator.selfcal import SelfCalibration, selfcal_predict

    model = model_for(model_arg, in_path, out_path)
    try:
        SelfCalibration.from_model(model)
    except ValueError as exc:
        raise BackendError(str(exc)) from None
    robot = robot or Robot()
    X, runs, impossible = read_runs(in_path, model.inputs, robot, si, warn)
    backend = make_backend(kind, model, robot, binary)
    if kind == "float":
        est, status, bias = selfcal_predict(model, X, runs)
    else:
        est, status, bias = backend.estimate_runs(X, runs)  # type: ignore[attr-defined]
    status, prev = with_two_window_check(backend, model.inputs, X, est,
                                         flag_impossible(status, impossible), runs.run,
                                         correction_in_force(bias, runs.run))
    warn_outside_states(model, est, warn)
    warn_dynamics(est, status, prev, robot, warn, self_calibrated=True)
    warn_negative_bias(bias, runs, math.sqrt(robot.leg_length / robot.gravity), warn)
    if si is not None:
        est, bias = si.estimates_to_si(est), si.time_to_si(bias)
    write_estimates(out_path, est, status, (Path(in_path),), {"timing_bias": bias})
    return status, runs.n_runs


def accuracy_allowance(float_mae: np.ndarray) -> np.ndarray:
    """How much the quantized model's MAE may exceed the float model's, per output:
    10% of the float MAE or 0.0002, whichever is larger."""
    return np.maximum(0.1 * np.asarray(float_mae), 2e-4)


def compare_on_test_set(model: Any, ds: Any, robot: Robot | None = None, sensor: Any = None,
                        test_only: bool = True, per_channel: bool = False,
                        weight_bits: int = 16) -> dict[str, Any]:
    """MAE per output of the float and the quantized (reference) model against the dataset's
    true apexes, on the held-out test runners of the model's own split (E1's split_runners with
    the card's seed), or on every sample when ``test_only`` is False (a fresh dataset)."""
    from slipsense.model_export.estimator.features import OUTPUTS, feature_matrix
    from slipsense.model_export.estimator.train import split_runners

    robot = robot or Robot()
    mask = (split_runners(ds.runner, int(model.card.get("seed", 0)))[2] if test_only
            else np.ones(len(ds), dtype=bool))
    X = feature_matrix(ds.features(sensor, seed=1), model.inputs)[mask]
    Y = ds.targets[mask]
    q = quantize_loaded(model, robot, per_channel=per_channel, weight_bits=weight_bits)
    ref = ReferenceBackend(model, robot, q)
    q_est, status = ref.estimate(X)
    f_est = model.predict(X)
    f_mae = np.abs(f_est - Y).mean(axis=0)
    q_mae = np.abs(q_est - Y).mean(axis=0)
    return {
        "samples": int(mask.sum()),
        "outputs": list(OUTPUTS),
        "float_mae": f_mae,
        "quantized_mae": q_mae,
        "allowance": accuracy_allowance(f_mae),
        "q_vs_float_mae": np.abs(q_est - f_est).mean(axis=0),
        "q_vs_float_max": np.abs(q_est - f_est).max(axis=0),
        "status_nonzero": int(np.count_nonzero(status)),
        "model_id": ref.q.model_id,
    }


def main(argv: list[str] | None = None) -> int:
    """Print float vs quantized MAE on a dataset's test split as a markdown table."""
    import argparse

    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.estimator.dataset import TYPICAL_SENSOR, load_dataset

    p = argparse.ArgumentParser(
        prog="python -m slipsense.model_export.fixedpoint.backends",
        description="Float vs quantized (integer reference) MAE per output on the test runners "
        "of a dataset from `slipsense dataset`, noise-free and with the typical sensor errors.")
    p.add_argument("--model", default="default", help="model name or card path (default default)")
    p.add_argument("--dataset", type=Path, default=Path("build/dataset/dataset.npz"),
                   help="dataset .npz the model was trained on (default build/dataset/dataset.npz)")
    p.add_argument("--per-channel", action="store_true",
                   help="quantize weights per output row (reference only; the C has one scale)")
    p.add_argument("--weight-bits", type=int, default=16,
                   help="bits kept per weight, 8..16 (8: what int8 weights would cost; default 16)")
    p.add_argument("--leg-length", type=float, default=1.0, help="L in m (default 1.0)")
    args = p.parse_args(argv)
    model = load_model(args.model)
    ds = load_dataset(args.dataset)
    robot = Robot(leg_length=args.leg_length)
    variant = (f"int{args.weight_bits}" + (" per-channel" if args.per_channel else " per-layer"))
    print("| model | weights | sensor | test samples | output | float MAE | quantized MAE | excess "
          "| allowed | mean / max abs(quantized - float) | status != 0 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for label, sensor in (("noise-free", None), ("typical", TYPICAL_SENSOR)):
        r = compare_on_test_set(model, ds, robot, sensor, per_channel=args.per_channel,
                                weight_bits=args.weight_bits)
        for k, name in enumerate(r["outputs"]):
            f, q, a = r["float_mae"][k], r["quantized_mae"][k], r["allowance"][k]
            print(f"| {model.name} | {variant} | {label} | {r['samples']} | {name} | {f:.6f} | "
                  f"{q:.6f} | {q - f:+.6f} | {a:.6f} | {r['q_vs_float_mae'][k]:.6f} / "
                  f"{r['q_vs_float_max'][k]:.6f} | {r['status_nonzero']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
