"""One model, three ways to run it: the float network (torch), the Python integer reference
(qref) and the host-built firmware core (build/host/ss_infer), behind one interface.

Every backend takes physical non-dimensional features in the model card's input order and returns
non-dimensional (xdot, y, xdot_next, y_next) plus the APEX_ESTIMATE.Status bits it can set. The
integer backends also take raw firmware inputs directly (``estimate_raw``), which is how they are
compared bit for bit.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from model_export.qref import MAX_RAW_INPUTS, QModel, infer
from model_export.quantize import (
    QuantizeError,
    Robot,
    features_to_raw,
    quantize_loaded,
    raw_to_outputs,
)

REPO_ROOT = Path(__file__).resolve().parent.parent
SS_INFER = REPO_ROOT / "build" / "host" / "ss_infer"
BACKENDS = ("float", "reference", "firmware")
SS_INFER_INPUTS = 7  # ss_infer reads 7 fields per line whatever the model uses


class BackendError(RuntimeError):
    """A backend that cannot run (missing binary, wrong model); one line for the user."""


class Backend(Protocol):
    name: str

    def estimate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, n_inputs) features, card order -> ((N, 4) float64 outputs, (N,) uint8 status)."""
        ...


class FloatBackend:
    """The trained network in float (torch), status bit 1 from the card's region."""

    name = "float"

    def __init__(self, model: Any) -> None:
        self.model = model

    def estimate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.model.predict(X), self.model.status(X)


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


def run_ss_infer(binary: Path, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Feed raw vectors (N, <= 7) to ss_infer on stdin; parse out0..out3,status per line."""
    raw = np.asarray(raw, dtype=np.int64)
    if raw.ndim != 2 or raw.shape[1] > SS_INFER_INPUTS:
        raise ValueError(f"raw inputs must be (N, <= {SS_INFER_INPUTS}), got {raw.shape}")
    padded = np.zeros((raw.shape[0], SS_INFER_INPUTS), dtype=np.int64)
    padded[:, : raw.shape[1]] = raw
    text = "\n".join(",".join(map(str, row)) for row in padded.tolist()) + "\n"
    try:
        res = subprocess.run([str(binary)], input=text, capture_output=True, text=True,
                             timeout=600)
    except OSError as exc:
        raise BackendError(f"{binary}: cannot run ({exc.strerror}); build it with "
                           "`make firmware-host`") from None
    if res.returncode != 0:
        raise BackendError(f"{binary} failed (exit {res.returncode}): {res.stderr.strip()}")
    lines = res.stdout.split()
    if len(lines) != raw.shape[0]:
        raise BackendError(f"{binary}: {len(lines)} output lines for {raw.shape[0]} inputs")
    arr = np.array([line.split(",") for line in lines], dtype=np.int64)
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
        self.binary = Path(binary) if binary is not None else SS_INFER
        if not self.binary.is_file():
            raise BackendError(f"{self.binary}: not built; run `make firmware-host`")
        if check_id:
            built = ss_infer_model_id(self.binary)
            if built != self.q.model_id:
                raise BackendError(
                    f"{self.binary} runs model id 0x{built:04X}, but this model quantizes to "
                    f"0x{self.q.model_id:04X} (L = {robot.leg_length}, g = {robot.gravity}); "
                    "export it into firmware/models and rebuild (`make firmware-host`)"
                )

    def estimate_raw(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if np.shape(raw)[-1] > MAX_RAW_INPUTS:
            raise ValueError("too many raw inputs")
        return run_ss_infer(self.binary, raw)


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


def estimate_csv(model_arg: str | Path, in_path: Path, out_path: Path, kind: str,
                 robot: Robot | None = None, binary: Path | None = None) -> tuple[int, int]:
    """`slipsense estimate --backend KIND`: rows and rows with a nonzero status."""
    from model_export.card import load_model
    from model_export.estimate import read_columns, write_estimates

    model = load_model(model_arg)
    backend = make_backend(kind, model, robot, binary)
    X = read_columns(in_path, model.inputs)
    est, status = backend.estimate(X)
    write_estimates(out_path, est, status)
    return len(X), int(np.count_nonzero(status))
