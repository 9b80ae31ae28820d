"""`-` is the standard output for every command that writes a file, and then stdout holds that
output alone (messages go to stderr); no file named "-" is ever made."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import can
import pytest

from slipsense.host.logger.synthetic import synthetic_run, write_log
from slipsense.model_export.estimator.dataset import generate
from slipsense.model_export.estimator.features import HISTORY_INPUTS, feature_matrix

SLIPSENSE = Path(sys.executable).parent / "slipsense"
GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"


def run(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[bytes]:
    r = subprocess.run([str(SLIPSENSE), *args], capture_output=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr.decode()
    assert not (tmp_path / "-").exists()
    return r


def test_estimate_to_stdout(tmp_path):
    X = feature_matrix(generate(30, seed=3, progress=False).features(), HISTORY_INPUTS)
    src = tmp_path / "in.csv"
    src.write_text(",".join(HISTORY_INPUTS) + "\n"
                   + "".join(",".join(f"{v:.9f}" for v in r) + "\n" for r in X))
    lines = run(tmp_path, "estimate", "--in", str(src), "--out", "-").stdout.decode().splitlines()
    assert lines[0].startswith("xdot,y,xdot_next,y_next,status") and len(lines) == len(X) + 1


def test_stride_to_stdout(tmp_path):
    src = tmp_path / "in.csv"
    src.write_text("xdot,y,phi_td,zeta_td\n1.6,1.3,1.95,0.95\n1.8,1.4,2.0,0.97\n")
    lines = run(tmp_path, "stride", "--in", str(src), "--out", "-").stdout.decode().splitlines()
    assert len(lines) == 3 and "xdot_next" in lines[0]


def test_decode_and_plot_to_stdout(tmp_path):
    log = write_log(synthetic_run(20, seed=2), tmp_path / "run.log")
    r = run(tmp_path, "decode", str(log), "-o", "-")
    lines = r.stdout.decode().splitlines()
    assert lines[0].startswith("t,timestamp,frame,frame_id")
    assert len(lines) - 1 == sum(1 for _ in can.LogReader(log))
    assert b"rejects not written" in r.stderr
    png = run(tmp_path, "plot", str(log), "-o", "-").stdout
    assert png.startswith(b"\x89PNG\r\n") and len(png) > 10_000


@pytest.mark.usefixtures("node_binary")
def test_sil_json_to_stdout_leaves_the_summary_on_stderr(tmp_path):
    spec = f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"
    r = run(tmp_path, "sil", "--bus", spec, "--strides", "10", "--quiet", "--json", "-")
    summary = json.loads(r.stdout)
    assert summary["strides_run"] == 10 and summary["ok"] is True
    assert b"result: OK" in r.stderr
