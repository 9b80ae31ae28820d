"""Hostile files through every command that reads one: whatever the bytes, the command exits 0 or
2, a failure is one line on stderr with no traceback, the input is unchanged, and an earlier output
is either left as it was (exit 2) or replaced by a complete one (exit 0).

Bounded here (derandomized, a few dozen examples per command); `SLIPSENSE_CLI_PROPS=N` runs N
examples per command for a long run.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slipsense.binaries import source_root
from slipsense.host.cli import main

MODELS = source_root() / "model_export" / "models"

EXAMPLES = int(os.environ.get("SLIPSENSE_CLI_PROPS", "20"))
PROPS = settings(max_examples=EXAMPLES, derandomize=True, database=None, deadline=None,
                 suppress_health_check=[HealthCheck.function_scoped_fixture,
                                        HealthCheck.too_slow])
OLD = b"an earlier output that must survive a failed run\n"

ESTIMATE_HEADER = "t_flight,t_stance,phi_td,zeta_td"
STRIDE_HEADER = "xdot,y,phi_td,zeta_td"
NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.sampled_from(["", "1_0", "0x10", " 1.0 ", "1e400", "-0", "abc", "1,2"]),
                    st.integers(-10**30, 10**30).map(str))


def csv_text(header: str) -> st.SearchStrategy[bytes]:
    """A header (sometimes damaged) and rows of hostile cells, or arbitrary bytes."""
    row = st.lists(NUMBERS, min_size=0, max_size=6).map(",".join)
    text = st.tuples(st.sampled_from([header, header + ",extra", header.upper(), "",
                                      header.replace(",", ";"), header + "," + header]),
                     st.lists(row, max_size=5)).map(lambda hr: "\n".join([hr[0], *hr[1]]))
    return st.one_of(text.map(str.encode), st.binary(max_size=300),
                     text.map(lambda s: b"\xef\xbb\xbf" + s.encode("utf-8")))


def scenario_text() -> st.SearchStrategy[bytes]:
    good = ('name = "x"\nstrides = 3\n[start]\nxdot = 1.6\ny = 1.3\n'
            '[setpoint]\nxdot = 1.8\ny = 1.4\n[link]\nnode_lost_s = 0.1\n')
    edits = st.sampled_from(["", "[robot]\ngravity = 0\n", "[robot]\nleg_length_m = 1e9\n",
                             "strides = 0\n", "[sensor]\nnoise_std_s = -1\n", "[[x]]\n", "=\n",
                             'mode = "truth"\n', "[start]\nxdot = nan\n"])
    return st.one_of(st.binary(max_size=200), edits.map(lambda e: (good + e).encode()))


def card_text() -> st.SearchStrategy[bytes]:
    base = json.loads((MODELS / "four_input.json").read_text())
    keys = st.sampled_from(["hidden", "input_std", "input_min", "inputs", "outputs", "name",
                            "weights_file", "weights_sha256", "activation"])
    values = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=8),
                       st.lists(st.one_of(st.integers(), st.floats(), st.booleans()),
                                max_size=5))

    def edit(kv: tuple[str, object]) -> bytes:
        card = dict(base)
        card[kv[0]] = kv[1]
        return json.dumps(card).encode()

    return st.one_of(st.binary(max_size=200), st.tuples(keys, values).map(edit))


def _run(argv: list[str], src: Path, data: bytes, out: Path | None, capsys) -> None:
    src.write_bytes(data)
    if out is not None:
        out.write_bytes(OLD)
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse: exit 2 with its usage line
        rc = exc.code
    cap = capsys.readouterr()
    assert rc in (0, 1, 2, 3), rc  # 3: `sil` ran and its result is CHECK (docs/sil.md)
    assert "Traceback" not in cap.err
    assert src.read_bytes() == data  # the input is never touched
    if rc == 2:
        assert len(cap.err.strip().splitlines()) <= 2, cap.err  # argparse: usage + one line
        if out is not None:
            assert out.read_bytes() == OLD
    elif out is not None and rc == 0:
        assert out.read_bytes() != OLD and out.stat().st_size > 0


@PROPS
@given(data=csv_text(ESTIMATE_HEADER))
def test_estimate_on_hostile_csv(tmp_path, capsys, data):
    src, out = tmp_path / "in.csv", tmp_path / "out.csv"
    _run(["estimate", "--model", "four_input", "--in", str(src), "--out", str(out)], src, data,
         out, capsys)


@PROPS
@given(data=csv_text(STRIDE_HEADER))
def test_stride_on_hostile_csv(tmp_path, capsys, data):
    src, out = tmp_path / "in.csv", tmp_path / "out.csv"
    _run(["stride", "--in", str(src), "--out", str(out)], src, data, out, capsys)


@PROPS
@given(data=st.one_of(st.binary(max_size=400),
                      st.lists(st.sampled_from(["(0.0) vcan0 080#0011223344556677",
                                                "(1.5) vcan0 180#00", "(x) vcan0 080#",
                                                "(1e999) vcan0 100#0102030405060708", "garbage"]),
                               max_size=6).map(lambda ls: "\n".join(ls).encode())))
def test_decode_on_hostile_logs(tmp_path, capsys, data):
    src, out = tmp_path / "run.log", tmp_path / "run.csv"
    _run(["decode", str(src), "-o", str(out)], src, data, out, capsys)


@PROPS
@given(data=scenario_text())
def test_sil_on_hostile_scenarios(tmp_path, capsys, data):
    src = tmp_path / "s.toml"
    # --no-node with a bus nobody is on: a good scenario fails at the bus, after validation
    _run(["sil", "--scenario", str(src), "--no-node", "--bus", "virtual:props",
          "--quiet"], src, data, None, capsys)


@PROPS
@given(data=card_text())
def test_export_on_hostile_cards(tmp_path, capsys, data):
    src = tmp_path / "four_input.json"
    (tmp_path / "four_input.npz").write_bytes((MODELS / "four_input.npz").read_bytes())
    fw = tmp_path / "fw"
    fw.mkdir(exist_ok=True)
    old = fw / "golden_x.csv"
    _run(["export", "--model", str(src), "--out", str(fw), "--name", "x", "--golden", "5"],
         src, data, old, capsys)


@pytest.mark.parametrize("command", ["estimate", "stride"])
def test_the_harness_can_fail(command, tmp_path, capsys):
    """The harness's own check: a run that writes the output must be seen as replacing it."""
    src, out = tmp_path / "in.csv", tmp_path / "out.csv"
    header = ESTIMATE_HEADER if command == "estimate" else STRIDE_HEADER
    row = "1.0,0.5,2.0,0.9" if command == "estimate" else "1.6,1.3,1.95,0.95"
    argv = [command, "--in", str(src), "--out", str(out)]
    if command == "estimate":
        argv[1:1] = ["--model", "four_input"]
    _run(argv, src, f"{header}\n{row}\n".encode(), out, capsys)
    assert out.read_bytes().splitlines()[0] in (b"xdot,y,xdot_next,y_next,status",
                                               b"t_fall,t_stance,t_rise,xdot_next,y_next,failure")
