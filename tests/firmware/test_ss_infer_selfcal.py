"""build/host/ss_infer --self-calibrate: the node's whole stride path (ss_selfcal_estimate) on runs
of strides. Its line format, where a run starts over, and its errors; the numbers are checked bit
for bit against the Python reference by the fixed-point tests."""

from __future__ import annotations

import re
import subprocess

import pytest

from slipsense.binaries import ss_infer_binary

SS_INFER = ss_infer_binary()
STRIDE = "402500,147500,19000,9000,147500,19000,9000"  # 2.5 ms of timing bias in the durations
MAX_BIAS_US = 20000


def run(stdin: str, *args: str) -> subprocess.CompletedProcess[str]:
    assert SS_INFER.exists(), f"{SS_INFER} is missing: run `make firmware-host`"
    return subprocess.run([str(SS_INFER), *args], input=stdin, capture_output=True, text=True,
                          timeout=30)


def rows(p: subprocess.CompletedProcess[str]) -> list[list[int]]:
    assert p.returncode == 0, p.stderr
    return [[int(f) for f in line.split(",")] for line in p.stdout.splitlines()]


def test_one_line_per_stride_with_the_bias_estimate() -> None:
    p = run(f"# run,inputs\n1,{STRIDE}\n\n1,{STRIDE}\r\n1,{STRIDE}\n", "--self-calibrate")
    out = rows(p)
    assert len(out) == 3
    for line in p.stdout.splitlines():
        assert re.fullmatch(r"(-?\d+,){5}-?\d+", line), line
    for r in out:
        assert 0 <= r[4] <= 255 and r[4] & ~(1 | 32 | 128) == 0
        assert -MAX_BIAS_US <= r[5] <= MAX_BIAS_US


def test_a_new_run_id_starts_the_filter_again() -> None:
    # strides a self-calibrating model learns from (with one that cannot, the bias stays 0)
    strides = ["320000,210000,19000,9000,150000,19000,9000",
               "300000,220000,19000,9000,160000,19000,9000",
               "320000,220000,19000,9000,170000,19000,9000"]
    one = rows(run("".join(f"7,{s}\n" for s in strides), "--self-calibrate"))
    # the same strides as run -3 after another run: the same answers, line for line
    two = rows(run("".join(f"5,{s}\n" for s in strides[::-1])
                   + "".join(f"-3,{s}\n" for s in strides), "--self-calibrate"))
    assert two[3:] == one
    # every stride its own run: each answers like a first stride
    alone = rows(run("".join(f"{k},{strides[0]}\n" for k in range(4)), "--self-calibrate"))
    assert all(r == one[0] for r in alone)
    # a run id that comes back after another one is a new run too
    back = rows(run(f"1,{strides[0]}\n2,{strides[1]}\n1,{strides[0]}\n", "--self-calibrate"))
    assert back[2] == one[0]


def test_without_the_option_nothing_changed() -> None:
    plain = run(f"{STRIDE}\n")
    assert plain.returncode == 0, plain.stderr
    assert len(plain.stdout.strip().split(",")) == 5
    # a run id is an input field too many there
    bad = run(f"1,{STRIDE}\n")
    assert bad.returncode == 2
    assert "field 7 (leg_length_td_prev): trailing characters" in bad.stderr


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (STRIDE, "field 7 (phi_td_prev): expected 8 comma-separated fields"),
        (f"1,{STRIDE},5", "field 8 (leg_length_td_prev): trailing characters"),
        (f"x,{STRIDE}", "field 1 (run): expected an integer"),
        (f"99999999999999999999,{STRIDE}", "field 1 (run): 99999999999999999999 is outside int64"),
        ("1,2147483648,0,0,0,0,0,0", "field 2 (t_flight): 2147483648 is outside int32"),
    ],
)
def test_bad_line_names_line_and_field(line: str, message: str) -> None:
    p = run(f"1,{STRIDE}\n{line}\n1,{STRIDE}\n", "--self-calibrate")
    assert p.returncode == 2
    assert p.stderr.strip() == f"ss_infer: line 2: {message}"
    assert len(p.stdout.splitlines()) == 1


def test_help_documents_the_option() -> None:
    h = run("", "--help")
    assert h.returncode == 0
    for word in ("--self-calibrate", "run,t_flight", "out0,out1,out2,out3,status,bias_us"):
        assert word in h.stdout
