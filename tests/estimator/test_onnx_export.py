"""`slipsense export --onnx`: the float network as ONNX, equal to the torch network through
onnxruntime, with the trained region's flag."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import onnxruntime
import pytest

from slipsense.host.cli import main
from slipsense.model_export.estimator.card import load_model, state_box


@pytest.mark.parametrize("name", ["default", "four_input"])
def test_the_onnx_graph_gives_the_torch_networks_outputs_and_region(tmp_path, name, capsys):
    assert main(["export", "--model", name, "--out", str(tmp_path), "--onnx"]) == 0
    assert f"-> {tmp_path / name}.onnx" in capsys.readouterr().out
    model = load_model(name)
    lo, hi = np.array(model.card["input_min"]), np.array(model.card["input_max"])
    span = hi - lo
    X = lo - 0.05 * span + 1.1 * span * np.random.default_rng(1).random((3000, lo.size))
    session = onnxruntime.InferenceSession(str(tmp_path / f"{name}.onnx"))
    outputs, in_region = session.run(None, {"inputs": X.astype(np.float32)})
    inside = np.all((X >= lo) & (X <= hi), axis=1)
    assert 0.2 < inside.mean() < 0.9  # both kinds of rows are there
    assert np.abs(outputs - model.predict(X)).max() < 1e-4  # float32 inputs, same network
    box_lo, box_hi = state_box(model.card)
    apex_inside = np.all((outputs[:, :2] >= box_lo) & (outputs[:, :2] <= box_hi), axis=1)
    assert np.mean(inside & ~apex_inside) > 0.01  # inputs in the box, the estimate outside
    assert np.array_equal(in_region, inside & apex_inside)
    assert np.array_equal(~in_region, (model.status(X) & 1) == 1)


def test_without_the_onnx_package_it_says_so_and_writes_nothing(tmp_path):
    code = ("import sys; sys.modules['onnx'] = None; from slipsense.host.cli import main; "
            f"sys.exit(main(['export', '--model', 'default', '--out', {str(tmp_path)!r}, "
            "'--onnx']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "needs the onnx package" in r.stderr, r.stderr
    assert not any(tmp_path.iterdir())
