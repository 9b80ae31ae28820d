"""Shared helpers of the quantization / export / bit-exact tests (no tests here): random models in
the card format, and a host build of the firmware's ss_infer around any exported model."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np

from slipsense.binaries import source_root
from slipsense.model_export.estimator.card import build_mlp, save_model
from slipsense.model_export.estimator.features import FEATURES, OUTPUTS

REPO = source_root()
CORE = REPO / "firmware" / "core"
# The project's warning set for firmware code (firmware/CMakeLists.txt SS_WARNINGS).
C_FLAGS = ["-std=c11", "-O1", "-Wall", "-Wextra", "-Werror", "-Wconversion", "-Wsign-conversion",
           "-Wshadow", "-Wpedantic", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]

# A plausible trained region and normalization (non-dimensional, firmware order).
MEAN = [0.9, 0.5, 1.9, 0.95, 0.5, 1.9, 0.95]
STD = [0.15, 0.05, 0.08, 0.02, 0.05, 0.08, 0.02]
LO = [0.5, 0.35, 1.6, 0.9, 0.35, 1.6, 0.9]
HI = [1.3, 0.65, 2.2, 1.0, 0.65, 2.2, 1.0]


def random_card(n_inputs: int, hidden: list[int], name: str = "rand") -> dict:
    n = n_inputs
    return {
        "name": name, "version": 1, "code_version": "test", "created_with": "pytest",
        "inputs": list(FEATURES[:n]), "outputs": list(OUTPUTS), "hidden": list(hidden),
        "activation": "relu", "input_mean": MEAN[:n], "input_std": STD[:n],
        "input_min": LO[:n], "input_max": HI[:n],
        "output_mean": [1.6, 1.3, 1.6, 1.3], "output_std": [0.4, 0.15, 0.4, 0.15],
        "params": {"beta": 25.0, "c_zeta": 0.1, "c_phi": 0.05},
        "ranges": {"state": {"xdot": [1.0, 2.5], "y": [1.0, 1.6]}},
        "weights_file": "", "weights_sha256": "",
    }


def random_model(directory: Path, n_inputs: int = 7, hidden: tuple[int, ...] = (32, 32),
                 seed: int = 0, name: str = "rand", edit=None) -> Path:
    """Save a randomly initialized estimator network with its card; return the card path.
    ``edit(net)`` may change the weights before saving."""
    import torch

    torch.manual_seed(seed)
    net = build_mlp(n_inputs, list(hidden), len(OUTPUTS))
    if edit is not None:
        with torch.no_grad():
            edit(net)
    return save_model(net, random_card(n_inputs, list(hidden), name), Path(directory))


def region_samples(card: dict, n: int, seed: int = 0) -> np.ndarray:
    lo, hi = np.array(card["input_min"]), np.array(card["input_max"])
    return lo + (hi - lo) * np.random.default_rng(seed).random((n, lo.size))


def build_ss_infer(model_c: Path, out_dir: Path, symbol: str | None = None) -> Path:
    """Compile firmware/core's ss_infer + ss_mlp.c + ss_selfcal.c around model_c (an export's
    model_NAME.c, its model_NAME.h beside it), sanitizers on. ss_infer runs the model that
    ss_linked_model.h names: written here from the template CMake fills in. `symbol` is the
    model's C symbol when it is not ss_model_NAME."""
    cc = shutil.which("gcc") or shutil.which("cc")
    assert cc, "no C compiler (gcc) found: `make setup` installs build tools"
    out_dir = Path(out_dir)
    exe = out_dir / "ss_infer"
    name = model_c.stem.removeprefix("model_")
    linked = out_dir / "linked"
    linked.mkdir(parents=True, exist_ok=True)
    template = (REPO / "firmware" / "cmake" / "ss_linked_model.h.in").read_text()
    (linked / "ss_linked_model.h").write_text(
        template.replace("@SS_LINKED_NAME@", name).replace("@SS_LINKED_UP@", name.upper()))
    rename = [f"-D{symbol}=ss_model_{name}"] if symbol not in (None, f"ss_model_{name}") else []
    cmd = [cc, *C_FLAGS, *rename, f"-I{linked}", f"-I{model_c.parent}",
           f"-I{CORE / 'include'}", f"-I{REPO / 'firmware' / 'gen'}",
           str(REPO / "firmware" / "tools" / "ss_infer.c"), str(CORE / "src" / "ss_mlp.c"),
           str(CORE / "src" / "ss_selfcal.c"), str(model_c),
           "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, f"compiling ss_infer failed:\n{' '.join(cmd)}\n{res.stderr}"
    return exe


def attach_random_check(card_path: Path, seed: int = 0, limit: float = 0.01) -> Path:
    """Attach a randomly initialized consistency check (7-16-16-1) to a 7-input card."""
    import torch

    from slipsense.model_export.estimator.card import attach_check
    from slipsense.model_export.estimator.features import CHECK_OUTPUTS, HISTORY_INPUTS

    torch.manual_seed(seed)
    net = build_mlp(7, [16, 16], 1)
    entry = {"target": "t_stance_prev", "limit": limit, "inputs": list(HISTORY_INPUTS),
             "outputs": list(CHECK_OUTPUTS), "hidden": [16, 16], "input_mean": MEAN,
             "input_std": STD, "input_min": LO, "input_max": HI, "output_mean": [0.0],
             "output_std": [0.02]}
    return attach_check(card_path, net, entry)
