"""`slipsense sil` as a user meets it: help, bad input as one-line errors, and a short run."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest

from slipsense.hil_sim.sil.node import NODE_BINARY
from slipsense.host.cli import main

GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"


SLIPSENSE = Path(sys.executable).parent / "slipsense"  # the installed entry point


def sil(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([str(SLIPSENSE), "sil", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_help_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["sil", "--help"])
    out = capsys.readouterr().out
    for opt in ("--bus", "--scenario", "--strides", "--mode", "--clock", "--node", "--no-node",
                "--boot-id", "--record", "--plot", "--json", "--quiet", "--filter"):
        assert opt in out


@pytest.mark.parametrize(("args", "message"), [
    (["--scenario", "nowhere.toml"], "nowhere.toml: cannot read"),
    (["--strides", "1"], "--strides must be >= 2"),
    (["--plot", "x.png"], "--plot needs --record"),
    (["--bus", "pcan:1"], "--bus: bad bus spec 'pcan:1'"),
    (["--boot-id", "300"], "--boot-id must be 0..255"),
    (["--filter", "-0.01"], "--filter must be 0 (off) or lie in [1e-06, 1]"),
    (["--filter", "nan"], "--filter must be 0 (off) or lie in [1e-06, 1]"),
    (["--filter", "1e-300"], "--filter must be 0 (off) or lie in [1e-06, 1]"),
    (["--filter", "0.003", "--mode", "truth"], "--filter: in truth mode the controller acts"),
    (["--node", "/nonexistent/node", "--bus", f"udp_multicast:[{GROUP}]:40001"],
     "SIL node not built"),
])
def test_bad_input_is_one_line_error(capsys, args, message):
    assert main(["sil", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("slipsense sil: error:") and "\n" not in err
    assert message in err


def test_short_run_records_plots_and_writes_json(tmp_path: Path):
    if not NODE_BINARY.is_file():
        pytest.fail(f"{NODE_BINARY} is missing: run `make firmware-host` first")
    spec = f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"
    log, png, js = tmp_path / "run.log", tmp_path / "run.png", tmp_path / "s.json"
    r = sil("--bus", spec, "--strides", "12", "--mode", "truth", "--quiet", "--record", str(log),
            "--plot", str(png), "--json", str(js), "--boot-id", "5")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "result: OK" in r.stdout
    summary = json.loads(js.read_text())
    assert summary["strides_run"] == 12 and summary["boot_ids"] == [5]
    assert png.stat().st_size > 10_000
    # the recording holds what the robot sent and what the node answered
    ids = [line.split()[2].split("#")[0] for line in log.read_text().splitlines()]
    assert ids.count("080") == 24  # SIM_CONTACT_EDGE: touchdown and liftoff of 12 strides
    assert ids.count("100") == 12  # LEG_COMMAND
    assert ids.count("180") == summary["frames_received"]["APEX_ESTIMATE"] > 0


def test_a_run_the_estimator_did_not_steer_exits_1(tmp_path: Path):
    if not NODE_BINARY.is_file():
        pytest.fail(f"{NODE_BINARY} is missing: run `make firmware-host` first")
    # the node is told its leg is 0.5 m although its model's robot (and this run's) has 1.0 m:
    # every command is refused, and the loop runs on fallbacks while the estimates still come
    node = tmp_path / "short_leg_node"
    node.write_text(f'#!/bin/sh\nexec "{NODE_BINARY}" "$@" --leg-length-m 0.5\n')
    node.chmod(0o755)
    spec = f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"
    js = tmp_path / "s.json"
    r = sil("--bus", spec, "--node", str(node), "--strides", "30", "--quiet", "--json", str(js))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "result: CHECK: " in r.stdout and "steered" in r.stdout
    summary = json.loads(js.read_text())
    assert summary["ok"] is False and summary["fallbacks"] > 0
    assert any("steered" in p for p in summary["problems"])


def test_two_runs_at_once_each_get_a_bus_of_their_own(tmp_path: Path):
    if not NODE_BINARY.is_file():
        pytest.fail(f"{NODE_BINARY} is missing: run `make firmware-host` first")
    runs = [subprocess.Popen([str(SLIPSENSE), "sil", "--strides", "60", "--record",
                              str(tmp_path / f"{k}.blf"), "--json", str(tmp_path / f"{k}.json")],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for k in range(2)]
    outs = [r.communicate(timeout=120)[0] for r in runs]
    summaries = [json.loads((tmp_path / f"{k}.json").read_text()) for k in range(2)]
    for r, out, s in zip(runs, outs, summaries, strict=True):
        assert r.returncode == 0, out
        assert "result: OK" in out and "SECOND NODE" not in out
        assert len(s["boot_ids"]) == 1 and s["lost"] == 0
        assert s["recording_frames"] == s["recording_expected"]
    assert summaries[0]["bus"] != summaries[1]["bus"]
