"""docs/robot.md's tutorial, run as printed (its robot file and its commands are read from the
page, never retyped) on a small budget: a robot file to a model folder, the SIL node and the flash
image built with it, a SIL run that the node's identity lets through, and the image booted under
QEMU saying it runs that model for that robot."""

from __future__ import annotations

import hashlib
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from slipsense import qemu
from slipsense.binaries import source_root
from slipsense.hil_sim.slip.robotfile import load_robot
from slipsense.model_export.estimator.card import MODELS_DIR, load_model
from slipsense.model_export.fixedpoint.quantize import Robot as ExportRobot
from slipsense.model_export.fixedpoint.quantize import quantize_loaded

REPO = source_root()
DOC = REPO / "docs" / "robot.md"
HEADING = "## From the robot file to a flash image"
SMALL_BUDGET = ["--samples", "40000", "--max-minutes", "1.5", "--quiet"]


def _blocks(text: str, lang: str) -> list[list[str]]:
    found = re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)
    return [b.splitlines() for b in found]


def tutorial() -> tuple[str, list[str]]:
    text = DOC.read_text()
    robot_toml = "\n".join(_blocks(text, "toml")[0]) + "\n"
    section = text[text.index(HEADING):]
    commands = [ln for ln in _blocks(section, "sh")[0] if ln.strip() and not ln.startswith("#")]
    return robot_toml, commands


def _digest(folders: list[Path]) -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest()
            for d in folders for p in sorted(d.rglob("*")) if p.is_file()}


def test_the_tutorial_reads_as_the_four_steps():
    _, commands = tutorial()
    assert [c.split()[0:2] for c in commands] == [
        [".venv/bin/slipsense", "build-model"], ["make", "firmware-host"],
        [".venv/bin/slipsense", "sil"], ["make", "firmware"]]


@pytest.mark.slow
@pytest.mark.needs_host_build
def test_the_tutorial_runs_end_to_end(tmp_path: Path):
    robot_toml, commands = tutorial()
    committed = [MODELS_DIR, REPO / "firmware" / "models"]
    before = _digest(committed)
    files = {"my_robot.toml": str(tmp_path / "my_robot.toml"),
             "build/my_robot": str(tmp_path / "my_robot")}
    Path(files["my_robot.toml"]).write_text(robot_toml)
    summary = tmp_path / "sil.json"
    for command in commands:
        argv = [files.get(a, a) for a in shlex.split(command)]
        argv = [a.replace("MODEL=build/my_robot", f"MODEL={files['build/my_robot']}")
                for a in argv]
        if argv[0] == ".venv/bin/slipsense":
            argv[0] = str(Path(sys.executable).parent / "slipsense")
        if argv[1:2] == ["build-model"]:
            argv += SMALL_BUDGET
        if argv[1:2] == ["sil"]:
            argv += ["--strides", "40", "--quiet", "--json", str(summary)]
        r = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=900)
        if argv[1:2] == ["sil"]:
            # the node's identity matched (a refusal is exit 2); with a model this small the
            # loop may not converge (exit 1), but the estimator must have steered
            assert r.returncode in (0, 1), r.stdout + r.stderr
            s = json.loads(summary.read_text())
            assert s["steered_fraction"] >= 0.95 and s["fallbacks"] == 0, r.stdout
        else:
            assert r.returncode == 0, f"{command}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    assert _digest(committed) == before  # nothing written into the committed model folders

    out = Path(files["build/my_robot"])
    rf = load_robot(out / "robot.toml")
    model = load_model(out)
    assert model.name == "my_robot" and model.card["robot"]["leg_length_m"] == 0.8
    model_id = quantize_loaded(model, ExportRobot(rf.robot.leg_length_m, rf.robot.gravity)
                               ).model_id
    boot = qemu.boot_flash_image(want="running", timeout=10.0,
                                 elf=out / "build" / "firmware" / "slipsense.elf")
    want = (f"model my_robot id 0x{model_id:08x}, robot 0x{rf.robot.robot_hash():08x}, "
            "leg 8000 x 0.1 mm")
    assert want in boot.lines, "\n".join(boot.lines)
