"""`slipsense sil` refuses a node that was not built for the run: another robot, another model."""

from __future__ import annotations

import random
import subprocess
import sys
from pathlib import Path

import pytest

from slipsense.hil_sim.sil.identity import NodeMismatch, Wanted, check, from_ready_line
from slipsense.hil_sim.slip.robotfile import Robot
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.fixedpoint.quantize import Robot as ExportRobot
from slipsense.model_export.fixedpoint.quantize import quantize_loaded

SLIPSENSE = Path(sys.executable).parent / "slipsense"
GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"
LONG_LEG = 'based_on = "default"\nname = "long_leg"\n[robot]\nleg_length_m = 1.2\n'


def default_id() -> int:
    """The id of the committed default the node is built with, from its card."""
    return quantize_loaded(load_model("default"), ExportRobot(1.0, 9.81)).model_id


def sil(*args: str) -> subprocess.CompletedProcess:
    spec = f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"
    return subprocess.run([str(SLIPSENSE), "sil", "--bus", spec, "--quiet", *args],
                          capture_output=True, text=True, timeout=120)


def test_the_ready_line_names_model_and_robot():
    line = ("slipsense_node: ready on udp_multicast, lockstep clock, boot id 3, model id 0x4d74, "
            "robot hash 0xd956, firmware 0.1.0")
    assert from_ready_line(line) == (0x4D74, 0xD956)
    assert from_ready_line("slipsense_node: ready on vcan0") is None


def test_check_names_both_robots_and_both_models():
    mine = Robot(leg_length_m=0.8, beta=18.0)
    other = Robot()
    wanted = Wanted(robot=mine, robot_label="robot file r.toml", model_id=0x1234,
                    model_label="--model DIR", build_hint="make firmware-host MODEL=DIR",
                    known_robots=((other.robot_hash(), "the shipped robot default"),))
    check(wanted, 0x1234, mine.robot_hash())  # the right node passes
    check(wanted, 0x1234, 0)  # a model of unknown robot (a test network) passes
    with pytest.raises(NodeMismatch) as exc:
        check(wanted, 0x1234, other.robot_hash())
    text = str(exc.value)
    assert f"0x{other.robot_hash():04X}" in text and f"0x{mine.robot_hash():04X}" in text
    assert "the shipped robot default" in text and "L = 0.8 m" in text
    with pytest.raises(NodeMismatch, match="runs model 0x4D74, not --model DIR .0x1234.*"
                       "make firmware-host MODEL=DIR"):
        check(wanted, 0x4D74, mine.robot_hash())


@pytest.mark.needs_host_build
def test_a_robot_the_node_was_not_built_for_exits_2(node_binary, tmp_path: Path):
    scn = tmp_path / "long_leg.toml"
    scn.write_text(LONG_LEG)
    r = sil("--scenario", str(scn), "--strides", "10")
    assert r.returncode == 2, r.stdout + r.stderr
    err = r.stderr.strip()
    assert err.startswith(f"slipsense sil: error: refused: the node's model (0x{default_id():04X})"
                          f" was made for robot 0x{Robot().robot_hash():04X}")
    assert f"0x{Robot(leg_length_m=1.2).robot_hash():04X}" in err and "L = 1.2 m" in err
    assert "strides" not in r.stdout  # refused before the run


@pytest.mark.needs_host_build
def test_a_robot_file_the_node_was_not_built_for_exits_2(node_binary, tmp_path: Path):
    robot = tmp_path / "mine.toml"
    robot.write_text("[robot]\nbeta = 18.0\n")
    r = sil("--robot", str(robot), "--strides", "10")
    assert r.returncode == 2 and "refused: " in r.stderr and f"robot file {robot}" in r.stderr


@pytest.mark.needs_host_build
def test_a_node_that_runs_another_model_than_model_exits_2(node_binary, tmp_path: Path):
    # an exported model folder whose node was never rebuilt: the node still runs the default
    out = tmp_path / "mine"
    subprocess.run([str(SLIPSENSE), "export", "--model", "four_input", "--name", "mine",
                    "--out", str(out)], check=True, capture_output=True)
    (out / "mine.json").write_bytes(load_model("four_input").card_path.read_bytes())
    for f in load_model("four_input").card_path.parent.glob("four_input*.npz"):
        (out / f.name).write_bytes(f.read_bytes())
    wanted_id = quantize_loaded(load_model(out), ExportRobot(1.0, 9.81)).model_id
    r = sil("--model", str(out), "--node", str(node_binary), "--strides", "10")
    assert r.returncode == 2, r.stdout + r.stderr
    assert (f"the node runs model 0x{default_id():04X}, not --model {out} (0x{wanted_id:04X})"
            in r.stderr)
    assert f"make firmware-host MODEL={out.resolve()}" in r.stderr


def test_a_model_folder_without_its_node_names_the_build_command(tmp_path: Path):
    out = tmp_path / "mine"
    out.mkdir()
    src = load_model("default").card_path
    (out / "mine.json").write_bytes(src.read_bytes())
    for f in src.parent.glob("default*.npz"):
        (out / f.name).write_bytes(f.read_bytes())
    r = sil("--model", str(out), "--strides", "10")
    assert r.returncode == 2
    assert f"SIL node not built (run `make firmware-host MODEL={out.resolve()}`)" in r.stderr


@pytest.mark.needs_host_build
def test_the_summary_says_what_the_node_runs(node_binary, tmp_path: Path):
    import json
    import tomllib

    from slipsense.binaries import source_root

    js = tmp_path / "s.json"
    r = sil("--strides", "10", "--json", str(js))
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads(js.read_text())
    version = tomllib.loads((source_root() / "pyproject.toml").read_text())["project"]["version"]
    assert s["node_robot_hash"] == s["robot_hash"] == Robot().robot_hash()
    assert s["node_firmware"] == version
    assert (f"model made for robot 0x{Robot().robot_hash():04x} (this run's robot "
            f"0x{Robot().robot_hash():04x}), firmware {version}") in r.stdout
