"""build/host/ss_infer, the firmware's inference as a CSV filter: its input rules and errors.
(Its numbers are checked bit for bit against the Python reference in
tests/fixedpoint/test_bitexact.py.)"""

from __future__ import annotations

import re
import subprocess

import pytest

from slipsense.binaries import source_root, ss_infer_binary

ROOT = source_root()
SS_INFER = ss_infer_binary()
GOOD = "400000,150000,18000,9000,200000,19000,9500"


def run(stdin: str, *args: str) -> subprocess.CompletedProcess[str]:
    assert SS_INFER.exists(), f"{SS_INFER} is missing: run `make firmware-host`"
    return subprocess.run([str(SS_INFER), *args], input=stdin, capture_output=True, text=True,
                          timeout=30)


def test_one_output_line_per_vector_skipping_comments_and_blanks() -> None:
    p = run(f"# header\n{GOOD}\n\n{GOOD}\r\n")
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert len(lines) == 2
    assert lines[0] == lines[1]  # deterministic
    fields = lines[0].split(",")
    assert len(fields) == 5 and all(re.fullmatch(r"-?\d+", f) for f in fields)
    assert 0 <= int(fields[4]) <= 255


def test_extreme_int32_values_are_accepted() -> None:
    p = run("-2147483648," * 6 + "2147483647\n")
    assert p.returncode == 0, p.stderr
    status = int(p.stdout.strip().split(",")[4])
    assert status & 1  # far outside the trained region


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("1,2,3,4,5,6", "field 6 (phi_td_prev): expected 7 comma-separated fields"),
        ("1,2,3,4,5,6,7,8", "field 7 (leg_length_td_prev): trailing characters"),
        ("1,2,x,4,5,6,7", "field 3 (phi_td): expected an integer"),
        ("1,2,3,4,5,6,2147483648", "field 7 (leg_length_td_prev): 2147483648 is outside int32"),
        (",2,3,4,5,6,7", "field 1 (t_flight): expected an integer"),
    ],
)
def test_bad_line_names_line_and_field_and_keeps_earlier_output(line: str, message: str) -> None:
    p = run(f"{GOOD}\n# note\n{line}\n{GOOD}\n")
    assert p.returncode == 2
    assert p.stderr.strip() == f"ss_infer: line 3: {message}"
    assert len(p.stdout.splitlines()) == 1  # the vector before the bad line was answered


def test_help_and_info() -> None:
    h = run("", "--help")
    assert h.returncode == 0
    for word in ("--help", "--info", "t_flight", "out0,out1,out2,out3,status"):
        assert word in h.stdout
    i = run("", "--info")
    assert i.returncode == 0
    assert re.fullmatch(r"model_id=0x[0-9a-f]{4} n_inputs=[47] layers=(\d+x\d+,?)+ macs=\d+\n",
                        i.stdout), i.stdout
    bad = run("", "--bogus")
    assert bad.returncode == 2 and "unknown option --bogus" in bad.stderr
