"""slipsense decode: formats agree, every kind of bad frame is counted with its reason, damage is
survived. Bad frames are built here by hand on purpose: they are what the DBC encoder refuses."""

from __future__ import annotations

import csv
import math
import shutil
import subprocess
from pathlib import Path

import can
import pytest

from slipsense.host import protocol
from slipsense.host.cli import main
from slipsense.host.logger.decoder import decode_files, rejects_path, write_csv
from slipsense.host.logger.synthetic import START_TIME, synthetic_run, write_log

STRIDES = 30


@pytest.fixture(scope="module")
def run() -> list[can.Message]:
    return synthetic_run(STRIDES, seed=3)


def _table(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _decode_to_csv(log: Path, out: Path) -> Path:
    write_csv(decode_files([log], progress=False), out)
    return out


def test_three_formats_decode_to_identical_csv(run, tmp_path):
    outs = [_decode_to_csv(write_log(run, tmp_path / f"run.{s}"), tmp_path / f"{s}.csv")
            for s in ("blf", "log", "csv")]
    texts = [o.read_bytes() for o in outs]
    assert texts[0] == texts[1] == texts[2]
    rows = _table(outs[0])
    assert len(rows) == len(run)
    assert float(rows[0]["timestamp"]) == pytest.approx(START_TIME + 0.05, abs=1e-6)
    # The generator's truth is 1.5 + 0.2 sin(k/7) m/s; the DBC resolution is 1 mm/s.
    truth = [r for r in rows if r["frame"] == "SIM_TRUTH_APEX"]
    assert len(truth) == STRIDES
    for r in truth:
        k = int(r["SIM_TRUTH_APEX.Stride"])
        assert float(r["SIM_TRUTH_APEX.Xdot"]) == pytest.approx(1.5 + 0.2 * math.sin(k / 7),
                                                                abs=0.0006)
        assert r["APEX_ESTIMATE.Xdot"] == ""  # other frames' columns stay empty
    assert rejects_path(outs[0]).read_text().splitlines() == [
        "where,timestamp,frame_id,dlc,data,kind,reason"]


@pytest.mark.parametrize("suffix", [".trc", ".log.gz", ".csv.gz", ".trc.gz"])
def test_trc_and_compressed_logs_decode_like_the_log(run, tmp_path, suffix):
    want = _decode_to_csv(write_log(run, tmp_path / "run.log"), tmp_path / "log.csv")
    got = _decode_to_csv(write_log(run, tmp_path / f"run{suffix}"), tmp_path / "got.csv")
    # .trc keeps microseconds: compare every column but the absolute receive time
    strip = [{k: v for k, v in r.items() if k != "timestamp"} for r in _table(want)]
    assert [{k: v for k, v in r.items() if k != "timestamp"} for r in _table(got)] == strip
    assert len(strip) == len(run)


def test_a_cut_compressed_log_keeps_the_frames_before_the_cut(run, tmp_path):
    full = write_log(run, tmp_path / "full.log.gz")
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size * 2 // 3])
    result = decode_files([cut], progress=False)
    assert [r["kind"] for r in result.rejects][-1:] == ["truncated_file"]
    whole = decode_files([full], progress=False).rows
    assert 0 < len(result.rows) < len(whole) and result.rows == whole[: len(result.rows)]


def test_a_txt_printout_is_refused_with_the_reason(tmp_path):
    path = tmp_path / "run.txt"
    path.write_text("Timestamp: 1.0 ID: 180\n")
    with pytest.raises(ValueError, match="no reader for"):
        decode_files([path], progress=False)


def test_asc_matches_except_absolute_time(run, tmp_path):
    # python-can 4.6.1's ASCWriter writes the header milliseconds unpadded, so .asc absolute
    # times can be off by up to 0.9 s; times relative to the first frame (t) are exact.
    ref = _table(_decode_to_csv(write_log(run, tmp_path / "r.blf"), tmp_path / "blf.csv"))
    asc = _table(_decode_to_csv(write_log(run, tmp_path / "r.asc"), tmp_path / "asc.csv"))
    strip = [{k: v for k, v in r.items() if k != "timestamp"} for r in ref]
    assert [{k: v for k, v in r.items() if k != "timestamp"} for r in asc] == strip


def test_handwritten_candump_line_decodes(tmp_path):
    # candump -L format as can-utils writes it; APEX_ESTIMATE Xdot=1.234 m/s, Y=1.05 m, stride 9.
    data = protocol.encode("APEX_ESTIMATE", {"Xdot": 1.234, "Y": 1.05, "Stride": 9, "Status": 0},
                           counter=4)
    log = tmp_path / "c.log"
    log.write_text(f"(1800000001.250000) vcan0 180#{data.hex().upper()}\n")
    rows = decode_files([log], progress=False).rows
    assert len(rows) == 1
    assert rows[0]["APEX_ESTIMATE.Xdot"] == "1.234" and rows[0]["APEX_ESTIMATE.Y"] == "1.05"
    assert rows[0]["timestamp"] == "1800000001.250000" and rows[0]["frame_id"] == "0x180"


def test_odd_hex_digits_and_remote_frames(tmp_path):
    data = protocol.encode("APEX_ESTIMATE", {"Xdot": 1.0, "Y": 1.0, "Stride": 1, "Status": 0},
                           counter=0).hex()
    log = tmp_path / "odd.log"
    log.write_text(f"(1.000000) vcan0 180#{data[:-1]}\n(1.100000) vcan0 180#R\n"
                   f"(1.200000) vcan0 180#{data}\n")
    result = decode_files([log], progress=False)
    assert [(r["kind"], r["where"]) for r in result.rejects] == [
        ("garbled_line", "odd.log:1"), ("unknown_id", "odd.log:2")]
    assert "remote frame 0x180" in result.rejects[1]["reason"]
    assert len(result.rows) == 1


def test_mf4_decodes_like_blf(run, tmp_path):
    # .mf4 goes through python-can's asammdf-based reader (requirements.txt pins asammdf)
    blf = _decode_to_csv(write_log(run, tmp_path / "run.blf"), tmp_path / "blf.csv")
    mf4 = _decode_to_csv(write_log(run, tmp_path / "run.mf4"), tmp_path / "mf4.csv")
    assert mf4.read_bytes() == blf.read_bytes()
    assert len(_table(mf4)) == len(run)


def test_parquet_needs_pyarrow(tmp_path, capsys):
    try:
        import pyarrow  # noqa: F401
        pytest.skip("pyarrow is installed; .parquet works")
    except ImportError:
        pass
    log = write_log(synthetic_run(2), tmp_path / "r.log")
    assert main(["decode", str(log), "--out", str(tmp_path / "r.parquet")]) == 2
    assert "writing .parquet needs pyarrow" in capsys.readouterr().err


def _frame(name: str, data: bytes, t: float) -> can.Message:
    return can.Message(timestamp=t, arbitration_id=protocol.message(name).frame_id, data=data,
                       is_extended_id=False)


def _index(run, name: str, nth: int) -> int:
    fid = protocol.message(name).frame_id
    return [i for i, m in enumerate(run) if m.arbitration_id == fid][nth]


def _with_bad_frames(run: list[can.Message]) -> tuple[list[can.Message], int]:
    """The run with one frame of each bad kind added; returns it and the number of good frames."""
    msgs = list(run)
    t = msgs[100].timestamp
    good = len(msgs)
    est = bytes(msgs[_index(msgs, "APEX_ESTIMATE", 5)].data)
    leg = protocol.message("LEG_COMMAND")
    bad_range = bytearray(leg.encode({"PhiTd": 6.0, "LegLengthTd": 0.9, "Stride": 1, "BootId": 0,
                                      "Counter": 0, "Crc": 0}, strict=False))  # 6 rad > 3.1415
    bad_range[7] = protocol.frame_check_value(leg.frame_id, bytes(bad_range))
    corrupt = bytearray(est)
    corrupt[0] ^= 0x10
    extra = [
        can.Message(timestamp=t, arbitration_id=0x7FF, data=b"\x00" * 8, is_extended_id=False),
        _frame("APEX_ESTIMATE", est[:6], t),                 # wrong length
        _frame("APEX_ESTIMATE", bytes(corrupt), t),          # bad check value
        _frame("LEG_COMMAND", bytes(bad_range), t),          # out of range, valid Crc
        can.Message(timestamp=t, is_error_frame=True),
    ]
    msgs[101:101] = extra
    # A lost PHASE_TIMING (counter jumps by 2) and a duplicated APEX_PREDICTION.
    del msgs[_index(msgs, "PHASE_TIMING", 10)]
    dup = _index(msgs, "APEX_PREDICTION", 12)
    msgs.insert(dup + 1, msgs[dup])
    return msgs, good  # one frame deleted, one duplicated


def test_each_bad_kind_counted_with_reason(run, tmp_path):
    msgs, good = _with_bad_frames(run)
    result = decode_files([write_log(msgs, tmp_path / "bad.blf")], progress=False)
    kinds = {r["kind"]: r["reason"] for r in result.rejects}
    assert "0x7FF is not in the DBC" in kinds["unknown_id"]
    assert kinds["wrong_length"] == "APEX_ESTIMATE is 8 bytes, got 6"
    assert kinds["bad_check"].startswith("APEX_ESTIMATE Crc 0x")
    assert "LEG_COMMAND.PhiTd = 6 outside [0.0001|3.1415]" in kinds["out_of_range"]
    assert kinds["error_frame"] == "CAN error frame"
    gaps = [r["reason"] for r in result.rejects if r["kind"] == "counter_gap"]
    assert len(gaps) == 2
    assert any(g.startswith("PHASE_TIMING Counter") and g.endswith("1 lost") for g in gaps)
    assert any(g.startswith("APEX_PREDICTION") and g.endswith("duplicated") for g in gaps)
    assert result.gaps.lost == 1 and result.gaps.duplicated == 1
    assert all(result.counts[k] == 1 for k in ("unknown_id", "wrong_length", "bad_check",
                                               "out_of_range", "error_frame"))
    # Nothing stopped it: every good frame (one deleted, one duplicated) is in the table.
    assert len(result.rows) == good
    assert result.frames_read == len(msgs)


def test_out_of_order_counter(run):
    from slipsense.host.logger.decoder import decode_frames
    from slipsense.host.logger.logread import LogFrame

    msgs = list(run)
    a, b = _index(msgs, "APEX_ESTIMATE", 7), _index(msgs, "APEX_ESTIMATE", 8)
    msgs[a], msgs[b] = msgs[b], msgs[a]
    result = decode_frames(LogFrame(m, f"#{i}") for i, m in enumerate(msgs))
    assert result.gaps.out_of_order == 1
    assert result.gaps.lost == 1  # seen at the early arrival, before the late one came


def test_cli_reports_and_keeps_going(run, tmp_path, capsys):
    msgs, _ = _with_bad_frames(run)
    log = write_log(msgs, tmp_path / "bad.log")
    assert main(["decode", str(log), "--out", str(tmp_path / "out.csv")]) == 0
    err = capsys.readouterr().err
    for kind in ("unknown_id: 1", "wrong_length: 1", "bad_check: 1", "out_of_range: 1",
                 "counter_gap: 2", "counter gaps: 1 lost, 1 duplicated"):
        assert kind in err
    rejects = _table(tmp_path / "out.rejects.csv")
    assert {r["kind"] for r in rejects} == {"unknown_id", "wrong_length", "bad_check",
                                            "out_of_range", "counter_gap", "error_frame"}
    assert all(r["where"].startswith("bad.log:") for r in rejects)


def _lines(run, tmp_path, suffix: str) -> list[str]:
    return write_log(run, tmp_path / f"full{suffix}").read_text().splitlines(keepends=True)


@pytest.mark.parametrize("suffix", [".log", ".csv", ".asc", ".trc"])
def test_garbled_line_reported_with_number_and_rest_decoded(run, tmp_path, suffix):
    lines = _lines(run, tmp_path, suffix)
    mid = len(lines) // 2  # a frame line in every format
    lines[mid] = lines[mid][:12] + "zz#garbage\n"
    path = tmp_path / f"damaged{suffix}"
    path.write_text("".join(lines))
    result = decode_files([path], progress=False)
    garbled = [r for r in result.rejects if r["kind"] == "garbled_line"]
    assert len(garbled) == 1
    assert garbled[0]["where"] == f"damaged{suffix}:{mid + 1}"
    # One frame replaced by garbage, every other frame decoded (plus the counter gap it leaves).
    assert len(result.rows) == len(run) - 1


@pytest.mark.parametrize("suffix", [".log", ".csv", ".asc", ".trc"])
def test_truncated_text_file_decodes_up_to_the_damage(run, tmp_path, suffix):
    text = write_log(run, tmp_path / f"full{suffix}").read_text()
    if suffix == ".asc":
        text = text[: text.rindex("End TriggerBlock")]
    cut = text.rindex("\n", 0, len(text) * 2 // 3) + 20  # 20 characters into a frame line
    path = tmp_path / f"cut{suffix}"
    path.write_text(text[:cut])
    result = decode_files([path], progress=False)
    assert [r["kind"] for r in result.rejects] == ["truncated_line"]
    full = decode_files([tmp_path / f"full{suffix}"], progress=False).rows
    assert result.rows == full[: len(result.rows)]
    assert len(full) // 2 < len(result.rows) < len(full)


def test_truncated_blf_decodes_up_to_the_damage(run, tmp_path):
    # Small containers, as `slipsense log` leaves them by flushing every 50 ms.
    writer = can.BLFWriter(tmp_path / "full.blf")
    writer.max_container_size = 2048
    for m in run:
        writer.on_message_received(m)
    writer.stop()
    full = (tmp_path / "full.blf").read_bytes()
    path = tmp_path / "cut.blf"
    path.write_bytes(full[: len(full) * 2 // 3])
    result = decode_files([path], progress=False)
    ref = decode_files([tmp_path / "full.blf"], progress=False).rows
    assert len(ref) == len(run)
    assert result.rows == ref[: len(result.rows)]
    assert len(run) // 2 < len(result.rows) < len(run)
    assert [r["kind"] for r in result.rejects] == ["truncated_file"]


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils not installed")
def test_can_utils_log2asc_and_asc2log_output_decodes(run, tmp_path):
    log = write_log(run, tmp_path / "run.log")
    asc = tmp_path / "run.asc"
    subprocess.run(["log2asc", "-I", str(log), "-O", str(asc), "vcan0"], check=True)
    ours = _table(_decode_to_csv(log, tmp_path / "a.csv"))
    theirs = _table(_decode_to_csv(asc, tmp_path / "b.csv"))
    # log2asc keeps whole seconds in its date line, so compare everything but absolute time.
    assert [{k: v for k, v in r.items() if k != "timestamp"} for r in theirs] == \
        [{k: v for k, v in r.items() if k != "timestamp"} for r in ours]
    # And back: a candump -L log written by can-utils' asc2log decodes to the same.
    back = tmp_path / "back.log"
    subprocess.run(["asc2log", "-I", str(asc), "-O", str(back)], check=True, capture_output=True)
    assert back.read_text().startswith("(") and " can" in back.read_text().splitlines()[0]
    again = _table(_decode_to_csv(back, tmp_path / "c.csv"))
    assert [{k: v for k, v in r.items() if k != "timestamp"} for r in again] == \
        [{k: v for k, v in r.items() if k != "timestamp"} for r in ours]


def test_bad_arguments_are_one_line_errors(tmp_path, capsys):
    assert main(["decode", str(tmp_path / "none.log"), "--out", str(tmp_path / "o.csv")]) == 2
    assert "none.log: no such log file" in capsys.readouterr().err
    (tmp_path / "x.trc2").write_text("")
    assert main(["decode", str(tmp_path / "x.trc2"), "--out", str(tmp_path / "o.csv")]) == 2
    assert "unknown log format '.trc2'" in capsys.readouterr().err
    log = write_log(synthetic_run(2), tmp_path / "r.log")
    assert main(["decode", str(log), "--out", str(tmp_path / "o.json")]) == 2
    assert "write .csv or .parquet" in capsys.readouterr().err


def test_a_damaged_timestamp_costs_its_frame_only(tmp_path):
    """One corrupted digit in the first timestamp, or an unreadable one in the middle, rejects
    that frame; every other frame keeps its time since the first good frame."""
    frames = synthetic_run(strides=8)
    clean = tmp_path / "clean.log"
    write_log(frames, clean)
    lines = clean.read_text().splitlines(keepends=True)
    first_t = lines[0][1:lines[0].index(")")]
    damaged = [lines[0].replace(first_t, str(float(first_t) + 1e9), 1), *lines[1:]]
    mid = len(damaged) // 2
    mid_t = damaged[mid][1:damaged[mid].index(")")]
    damaged[mid] = damaged[mid].replace(mid_t, "1e999", 1)
    bad = tmp_path / "bad.log"
    bad.write_text("".join(damaged))
    good_rows = decode_files([clean], progress=False).rows
    result = decode_files([bad], progress=False)
    by_ts = {r["timestamp"]: r["t"] for r in result.rows}
    t_first_good = float(good_rows[1]["timestamp"])
    for r in good_rows[1:]:
        if r["timestamp"] in by_ts:  # the same frame: its time counts from the first good one
            assert abs(float(by_ts[r["timestamp"]]) - (float(r["timestamp"]) - t_first_good)) \
                < 1e-6
    assert len(result.rows) >= len(good_rows) - 2
    reasons = [r["reason"] for r in result.rejects if r["kind"] == "garbled_line"]
    assert sum("damaged timestamp" in x for x in reasons) == 2


def test_a_corrupted_asc_header_byte_costs_no_frame(tmp_path):
    """Any byte of the date, base and events lines replaced: every frame still decodes with the
    same time since the first frame (a damaged line is ignored and reported, python-can's
    defaults stand in for it)."""
    log = tmp_path / "run.asc"
    write_log(synthetic_run(strides=6), log)
    raw = log.read_bytes()
    good = [(r["frame"], r["t"]) for r in decode_files([log], progress=False).rows]
    header = len(b"\n".join(raw.split(b"\n")[:3]))
    for i in range(header):
        damaged = bytearray(raw)
        damaged[i] = ord("x") if damaged[i] != ord("x") else ord("y")
        bad = tmp_path / "bad.asc"
        bad.write_bytes(bytes(damaged))
        rows = [(r["frame"], r["t"]) for r in decode_files([bad], progress=False).rows]
        assert rows == good, f"byte {i} ({chr(raw[i])!r}) cost frames"
