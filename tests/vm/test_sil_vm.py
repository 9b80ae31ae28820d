"""The same SIL scenario over a real SocketCAN vcan0 (inside the micro-VM of tests/vm) and over
udp_multicast (here) gives identical estimate frames, byte for byte: lockstep makes the run
independent of the transport and of the machine's speed (the VM runs under TCG emulation)."""

from __future__ import annotations

import csv
import random
import subprocess
from pathlib import Path

import pytest

from slipsense.binaries import source_root
from slipsense.hil_sim.sil.node import NODE_BINARY
from slipsense.hil_sim.sil.scenario import DEFAULT_SCENARIO

REPO = source_root()
RUN_SH = REPO / "tests" / "vm" / "run.sh"
SLIPSENSE = REPO / ".venv" / "bin" / "slipsense"
GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"
HEX_COLUMNS = ("estimate_hex", "prediction_hex", "timing_hex")
NODE_IDS = ("180", "181", "190")  # APEX_ESTIMATE, APEX_PREDICTION, PHASE_TIMING


def scenario_file(folder: Path) -> Path:
    """The default scenario, shorter, with waits long enough for an emulated machine."""
    text = DEFAULT_SCENARIO.read_text()
    text = text.replace("strides = 100", "strides = 12")
    text = text.replace("response_timeout_s = 0.3", "response_timeout_s = 10.0")
    text = text.replace("node_lost_s = 0.6", "node_lost_s = 10.0")
    assert "strides = 12" in text and "node_lost_s = 10.0" in text
    path = folder / "vm.toml"
    path.write_text(text)
    return path


def sil_args(bus: str, scn: Path, out: Path, tag: str) -> list[str]:
    return [str(SLIPSENSE), "sil", "--bus", bus, "--scenario", str(scn), "--quiet",
            "--boot-id", "1", "--record", str(out / f"{tag}.log"),
            "--strides-csv", str(out / f"{tag}.csv")]


def node_frames(log: Path) -> list[tuple[str, str]]:
    """(id, data) of the node's estimate frames in a candump -L recording, in bus order."""
    out = []
    for line in log.read_text().splitlines():
        fid, data = line.split()[2].split("#")
        if fid in NODE_IDS:
            out.append((fid, data))
    return out


def hex_rows(path: Path) -> list[tuple[str, ...]]:
    with open(path, newline="") as f:
        return [tuple(row[c] for c in HEX_COLUMNS) for row in csv.DictReader(f)]


@pytest.mark.slow
def test_vcan_in_the_vm_and_udp_multicast_give_identical_estimate_frames(tmp_path: Path):
    if not NODE_BINARY.is_file():
        pytest.fail(f"{NODE_BINARY} is missing: run `make firmware-host` first")
    scn = scenario_file(tmp_path)
    inside = subprocess.run(
        [str(RUN_SH), "-t", "540", "-w", str(tmp_path), "--",
         *sil_args("socketcan:vcan0", scn, tmp_path, "vcan")],
        cwd=REPO, capture_output=True, text=True, timeout=600)
    # 0: the run showed what it must; 1: it finished with a CHECK (e.g. the test network's
    # estimates do not converge): both ran to the end and are comparable
    assert inside.returncode in (0, 1), inside.stdout + inside.stderr
    assert "on socketcan:vcan0" in inside.stdout
    spec = f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"
    outside = subprocess.run(sil_args(spec, scn, tmp_path, "udp"), cwd=REPO,
                             capture_output=True, text=True, timeout=300)
    assert outside.returncode in (0, 1), outside.stdout + outside.stderr

    vcan_rows, udp_rows = hex_rows(tmp_path / "vcan.csv"), hex_rows(tmp_path / "udp.csv")
    assert len(vcan_rows) == len(udp_rows) == 12
    assert sum(1 for r in udp_rows if r[0]) >= 9  # estimates to compare, not empty rows
    assert vcan_rows == udp_rows
    # what each recorder (slipsense log's recorder) wrote: the same frames in the same order
    vcan_log, udp_log = node_frames(tmp_path / "vcan.log"), node_frames(tmp_path / "udp.log")
    assert len(udp_log) >= 3 * 9
    assert vcan_log == udp_log
