"""Property tests of the log readers (logger.logread.read_log) on arbitrary, truncated and corrupted
files of every supported format (.log, .asc, .csv, .blf, .mf4).

Never raises (a .csv whose first line is not python-can's header is refused with a ValueError
naming the file: it is not a log); decodes up to the damage: a cut file gives a prefix of the
frames, a corrupted text line costs that line only. Derandomized, no example database.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slipsense.host.logger.decoder import decode_frames
from slipsense.host.logger.logread import LogDamage, LogFrame, read_log
from slipsense.host.logger.synthetic import synthetic_run, write_log
from slipsense.host.protocol.framecheck import KINDS

PROPS = settings(max_examples=60, derandomize=True, database=None, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SUFFIXES = (".log", ".asc", ".csv", ".blf", ".mf4")
TEXT = (".log", ".asc", ".csv")
_DIR = Path(tempfile.mkdtemp(prefix="props_logread_"))


def _full(suffix: str) -> bytes:
    path = _DIR / f"full{suffix}"
    if suffix == ".blf":  # small containers, as `slipsense log` leaves them (50 ms flushes)
        writer = can.BLFWriter(path)
        writer.max_container_size = 512
        for m in synthetic_run(6, seed=11):
            writer.on_message_received(m)
        writer.stop()
    else:
        write_log(synthetic_run(6, seed=11), path)
    return path.read_bytes()


FULL = {s: _full(s) for s in SUFFIXES}


def _read(suffix: str, content: bytes) -> list[LogFrame | LogDamage]:
    path = _DIR / f"case{suffix}"
    path.write_bytes(content)
    items = list(read_log(path))
    for it in items:
        assert isinstance(it, LogFrame | LogDamage)
        if isinstance(it, LogDamage):
            assert it.kind in KINDS and it.reason and it.where.startswith(path.name)
    decode_frames(items)  # and the decoder takes whatever the reader gave
    return items


def _key(m: can.Message) -> tuple:
    return (round(m.timestamp, 6), m.arbitration_id, bytes(m.data), m.is_error_frame)


def _frames(items) -> list[tuple]:
    return [_key(it.msg) for it in items if isinstance(it, LogFrame)]


REFERENCE = {s: _frames(_read(s, FULL[s])) for s in SUFFIXES}


def _read_or_refused(suffix: str, content: bytes) -> list[LogFrame | LogDamage] | None:
    try:
        return _read(suffix, content)
    except ValueError as exc:  # only the CSV header check may refuse a file
        assert suffix == ".csv" and "not a python-can CSV log" in str(exc)
        return None


def test_reference_files_decode_whole():
    for s in SUFFIXES:
        assert len(REFERENCE[s]) > 50
    assert REFERENCE[".log"] == REFERENCE[".csv"] == REFERENCE[".blf"]


@PROPS
@given(st.sampled_from(SUFFIXES), st.binary(max_size=600))
def test_arbitrary_bytes_never_raise(suffix, content):
    _read_or_refused(suffix, content)


@PROPS
@given(st.sampled_from(SUFFIXES), st.data())
def test_arbitrary_text_after_a_valid_header_never_raises(suffix, data):
    # Past the header, so the line parsers (not the header check) see the garbage.
    full = FULL[suffix]
    head = full[: full.index(b"\n") + 1] if suffix == ".csv" else b""
    if suffix == ".asc":
        head = full[: _body_start(suffix)]
    if suffix in (".blf", ".mf4"):
        head = full[:144]  # the file header (BLF), the identification block and more (MF4)
    lines = data.draw(st.lists(st.one_of(st.text(max_size=40), st.sampled_from(
        ["(1.5) vcan0 180#", "(nan) vcan0 7FF#00", "1.0 1 180 Rx d 9 00", "1,0x180,0,0,0,8,zz",
         "   1.000000 CANFD 1 Rx 180 0 0 8 8 00 00", "(1e400) x 1#R", "0.5 1 Statistic: D 0"])),
        max_size=8))
    body = "\n".join(lines).encode("utf-8", "surrogatepass") + data.draw(st.binary(max_size=20))
    _read(suffix, head + body)


@PROPS
@given(st.sampled_from(SUFFIXES), st.data())
def test_a_cut_file_decodes_a_prefix_of_its_frames(suffix, data):
    full = FULL[suffix]
    cut = data.draw(st.integers(0, len(full)))
    items = _read_or_refused(suffix, full[:cut])
    if items is None:
        assert cut < len(b"timestamp,arbitration_id,extended,remote,error,dlc,data\n")
        return
    got = _frames(items)
    assert got == REFERENCE[suffix][: len(got)]
    damage = [it for it in items if isinstance(it, LogDamage)]
    if suffix in TEXT:
        if suffix == ".asc" and cut < _body_start(suffix):
            assert not got  # cut in the header: at most a garbled (cut) date line is reported
            assert all(d.kind == "garbled_line" for d in damage)
            return
        assert all(d.kind == "truncated_line" for d in damage) and len(damage) <= 1
        partial = not full[:cut].endswith(b"\n") and full[:cut].rsplit(b"\n", 1)[-1].strip()
        assert bool(damage) == bool(partial)
    elif cut < len(full):
        # Binary: the damage is reported whenever frames were lost.
        assert damage or len(got) == len(REFERENCE[suffix]), (cut, len(got))


def _body_start(suffix: str) -> int:
    full = FULL[suffix]
    if suffix == ".asc":
        return full.index(b"\n", full.lower().index(b"begin triggerblock")) + 1
    return full.index(b"\n") + 1 if suffix == ".csv" else 0


@PROPS
@given(st.sampled_from(TEXT), st.data())
def test_a_corrupted_text_line_costs_that_line_only(suffix, data):
    full = bytearray(FULL[suffix])
    start = _body_start(suffix)
    # Bytes within lines (a corrupted line end merges two lines: both are then that one line).
    spots = [i for i in range(start, len(full)) if full[i] not in b"\n\r"]
    hits = data.draw(st.lists(st.sampled_from(spots), min_size=1, max_size=4))
    for pos in hits:
        full[pos] = data.draw(st.integers(0, 255).filter(lambda b: b not in b"\n\r"))
    items = _read(suffix, bytes(full))
    hit_lines = {bytes(full[:p]).count(b"\n") + 1 for p in hits}
    ref = {it.where: _key(it.msg) for it in _read(suffix, FULL[suffix])
           if isinstance(it, LogFrame)}
    got = {it.where: _key(it.msg) for it in items if isinstance(it, LogFrame)}
    for where, key in ref.items():
        if int(where.rsplit(":", 1)[1]) not in hit_lines:
            assert got.get(where) == key, where
    damaged = {int(it.where.rsplit(":", 1)[1]) for it in items if isinstance(it, LogDamage)}
    assert damaged <= hit_lines



# Regression tests for what the properties above found (fixed in host/logger/logread.py).


def test_asc_with_a_cut_date_line_reports_it_and_decodes_the_frames():
    full = FULL[".asc"]
    line_end = full.index(b"\n")
    assert full.startswith(b"date ")
    items = _read(".asc", b"date Mon D" + full[line_end:])  # python-can cannot parse the date
    damage = [it for it in items if isinstance(it, LogDamage)]
    assert [(d.kind, d.where) for d in damage] == [("garbled_line", "case.asc:1")]
    assert "unreadable ASC header date" in damage[0].reason
    # Every frame is still there, with times relative to the measurement start.
    got = [k[1:] for k in _frames(items)]
    assert got == [k[1:] for k in REFERENCE[".asc"]]


def test_blf_cut_at_an_object_boundary_is_reported():
    full = FULL[".blf"]
    cut = full.index(b"LOBJ", full.index(b"LOBJ", 144) + 4)  # after the first container
    items = _read(".blf", full[:cut])
    got = _frames(items)
    assert 0 < len(got) < len(REFERENCE[".blf"]) and got == REFERENCE[".blf"][: len(got)]
    damage = [it for it in items if isinstance(it, LogDamage)]
    assert [d.kind for d in damage] == ["truncated_file"]
    assert f"file is {cut} bytes, its header says {len(full)}" in damage[0].reason
