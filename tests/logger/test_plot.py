"""slipsense plot: one picture of a run, from a log or a decoded CSV, with a verdict."""

from __future__ import annotations

import numpy as np
import pytest

from slipsense.host import protocol
from slipsense.host.cli import main
from slipsense.host.logger.decoder import decode_files, write_csv
from slipsense.host.logger.runplot import plot_run, unwrap_strides
from slipsense.host.logger.synthetic import synthetic_run, write_log

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_unwrap_strides_across_the_8_bit_wrap():
    assert unwrap_strides(np.array([253, 254, 255, 0, 1, 2])).tolist() == [253, 254, 255, 256,
                                                                             257, 258]


def test_plot_from_log_and_from_decoded_csv(tmp_path, capsys):
    log = write_log(synthetic_run(30, seed=5), tmp_path / "run.blf")
    assert main(["plot", str(log), "-o", str(tmp_path / "a.png")]) == 0
    from_log = capsys.readouterr().err
    write_csv(decode_files([log], progress=False), tmp_path / "run.csv")
    assert main(["plot", str(tmp_path / "run.csv"), "-o", str(tmp_path / "b.png")]) == 0
    from_csv = capsys.readouterr().err
    for png in ("a.png", "b.png"):
        data = (tmp_path / png).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 20_000
    # Same run, same verdict, whichever input.
    assert from_log.split("->")[0] == from_csv.split("->")[0]
    assert "GOOD: 30 strides matched" in from_log


def test_summary_numbers_and_bad_run_verdict(tmp_path):
    msgs = synthetic_run(200, seed=1)
    rows = decode_files([write_log(msgs, tmp_path / "r.log")], progress=False).rows
    s = plot_run(rows, tmp_path / "r.png", title="r")
    # The generator's estimate noise is N(0, 0.01) m/s and N(0, 0.004) m, quantized by the DBC.
    assert s.strides == 200 and s.good()
    assert 0.007 < s.xdot_rms < 0.013 and 0.0028 < s.y_rms < 0.0052
    # A simulator failure on one stride turns the verdict.
    truth = protocol.message("SIM_TRUTH_APEX")
    i = next(k for k, m in enumerate(msgs) if m.arbitration_id == truth.frame_id)
    values = truth.decode(bytes(msgs[i].data))
    values["Failure"] = 2
    msgs[i].data = bytearray(protocol.encode("SIM_TRUTH_APEX", values))
    rows = decode_files([write_log(msgs, tmp_path / "f.log")], progress=False).rows
    bad = plot_run(rows, tmp_path / "f.png", title="f")
    assert bad.failures == 1 and not bad.good() and bad.text().startswith("CHECK")


def test_stride_wrap_still_matches(tmp_path):
    rows = decode_files([write_log(synthetic_run(300), tmp_path / "w.log")], progress=False).rows
    s = plot_run(rows, tmp_path / "w.png", title="w")
    assert s.strides == 300 and s.xdot_rms < 0.02  # mismatched strides would give ~0.2


@pytest.mark.parametrize(("argv", "message"), [
    (["plot", "missing.blf", "-o", "x.png"], "missing.blf: no such file"),
])
def test_plot_errors(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert message in capsys.readouterr().err
