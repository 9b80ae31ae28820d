"""The integer backends need no torch: the weights are .npz, quantized with numpy; the float
backend says it needs torch instead of failing with a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from slipsense.model_export.estimator.card import MODELS_DIR

BLOCK_TORCH = "import sys; sys.modules['torch'] = None; "  # `import torch` now fails


def _cli_without_torch(*args: str) -> subprocess.CompletedProcess[str]:
    code = (BLOCK_TORCH + "from slipsense.host.cli import main; "
            f"sys.exit(main({list(args)!r}))")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)


def _inputs(tmp_path: Path) -> Path:
    card = json.loads((MODELS_DIR / "default.json").read_text())
    mean, std = np.array(card["input_mean"]), np.array(card["input_std"])
    rows = mean + std * np.array([[0.0] * 7, [0.3, -0.2, 0.1, 0.0, 0.2, -0.1, 0.0]])
    path = tmp_path / "in.csv"
    path.write_text(",".join(card["inputs"]) + "\n"
                    + "".join(",".join(f"{v:.9g}" for v in r) + "\n" for r in rows))
    return path


def test_the_reference_backend_runs_without_torch_and_gives_the_same_numbers(tmp_path):
    src = _inputs(tmp_path)
    without, with_torch = tmp_path / "without.csv", tmp_path / "with.csv"
    r = _cli_without_torch("estimate", "--model", "default", "--backend", "reference",
                           "--in", str(src), "--out", str(without))
    assert r.returncode == 0, r.stderr
    from slipsense.host.cli import main

    assert main(["estimate", "--model", "default", "--backend", "reference", "--in", str(src),
                 "--out", str(with_torch)]) == 0
    assert without.read_text() == with_torch.read_text()
    assert len(without.read_text().splitlines()) == 3


def test_the_float_backend_without_torch_is_a_one_line_install_hint(tmp_path):
    r = _cli_without_torch("estimate", "--model", "default", "--backend", "float",
                           "--in", str(_inputs(tmp_path)), "--out", str(tmp_path / "o.csv"))
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("slipsense estimate: error: needs torch") and \
        "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    assert not (tmp_path / "o.csv").exists()
