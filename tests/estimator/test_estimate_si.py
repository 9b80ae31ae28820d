"""`slipsense estimate --units si`: a robot's seconds and metres in, m/s and m out, the same
estimates as the model's own units converted with the robot's L and g."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from slipsense.host.cli import main
from slipsense.model_export.estimator.dataset import generate
from slipsense.model_export.estimator.features import HISTORY_INPUTS, feature_matrix
from slipsense.model_export.estimator.si_units import LENGTH_COLUMNS, TIME_COLUMNS

G = 9.81


def _write(path: Path, X: np.ndarray, extra: dict[str, np.ndarray] | None = None) -> Path:
    extra = extra or {}
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*HISTORY_INPUTS, *extra])
        for k, row in enumerate(X):
            w.writerow([f"{v:.12g}" for v in row] + [int(c[k]) for c in extra.values()])
    return path


def _read(path: Path) -> dict[str, np.ndarray]:
    rows = list(csv.DictReader(path.open()))
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}


def _to_si(X: np.ndarray, leg: float) -> np.ndarray:
    t = math.sqrt(leg / G)
    out = X.copy()
    for k, name in enumerate(HISTORY_INPUTS):
        out[:, k] *= t if name in TIME_COLUMNS else (leg if name in LENGTH_COLUMNS else 1.0)
    return out


@pytest.fixture(scope="module")
def strides() -> np.ndarray:
    ds = generate(300, seed=41, progress=False)
    return feature_matrix(ds.features(), HISTORY_INPUTS)


@pytest.mark.parametrize(("leg", "backend"), [(1.0, "float"), (0.8, "float"),
                                              (0.8, "reference")])
def test_si_estimates_are_the_models_converted(tmp_path, strides, leg, backend):
    robot = ["--leg-length", str(leg), "--backend", backend]
    _write(tmp_path / "nd.csv", strides)
    _write(tmp_path / "si.csv", _to_si(strides, leg))
    assert main(["estimate", "--in", str(tmp_path / "nd.csv"), "--out", str(tmp_path / "a.csv"),
                 "--quiet", *robot]) == 0
    assert main(["estimate", "--units", "si", "--in", str(tmp_path / "si.csv"), "--out",
                 str(tmp_path / "b.csv"), "--quiet", *robot]) == 0
    nd, si = _read(tmp_path / "a.csv"), _read(tmp_path / "b.csv")
    speed = math.sqrt(G * leg)
    # float: the same numbers; integer backends: the bus's steps (0.001 m/s, 0.0001 m) after
    # the same raw inputs, so within one step of the converted estimate
    tol = {"float": (1e-5, 1e-5), "reference": (0.0015, 0.00015)}[backend]
    for out, scale, t in (("xdot", speed, tol[0]), ("y", leg, tol[1]),
                          ("xdot_next", speed, tol[0]), ("y_next", leg, tol[1])):
        np.testing.assert_allclose(si[out], nd[out] * scale, atol=t, err_msg=out)
    np.testing.assert_array_equal(si["status"], nd["status"])


def test_si_self_calibration_reports_the_bias_in_seconds(tmp_path, strides):
    run = np.repeat(np.arange(3), len(strides) // 3 + 1)[: len(strides)]
    _write(tmp_path / "nd.csv", strides, {"run": run})
    _write(tmp_path / "si.csv", _to_si(strides, 1.0), {"run": run})
    for name, units in (("a.csv", "model"), ("b.csv", "si")):
        src = "nd.csv" if units == "model" else "si.csv"
        assert main(["estimate", "--self-calibrate", "--units", units, "--in",
                     str(tmp_path / src), "--out", str(tmp_path / name), "--quiet"]) == 0
    nd, si = _read(tmp_path / "a.csv"), _read(tmp_path / "b.csv")
    np.testing.assert_allclose(si["timing_bias"], nd["timing_bias"] * math.sqrt(1.0 / G),
                               atol=1e-7)
    np.testing.assert_allclose(si["xdot"], nd["xdot"] * math.sqrt(G), atol=1e-5)
