"""slipsense log: records every frame, rotates, ends cleanly, and survives SIGKILL within 100 ms."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from slipsense.binaries import source_root
from slipsense.host.cli import main
from slipsense.host.logger import recorder
from slipsense.host.logger.logread import LogFrame, read_log
from slipsense.host.logger.synthetic import synthetic_run, write_log
from slipsense.host.protocol import bus

ROOT = source_root()


def _seq_msg(i: int) -> can.Message:
    return can.Message(arbitration_id=0x7A0, data=i.to_bytes(4, "little") + b"\xaa" * 4,
                       is_extended_id=False)


def _frames(path: Path) -> list[can.Message]:
    return [item.msg for item in read_log(path) if isinstance(item, LogFrame)]


def _seqs(paths: list[Path]) -> list[int]:
    return [int.from_bytes(bytes(m.data[:4]), "little") for p in paths for m in _frames(p)]


class _Sender(threading.Thread):
    """Sends numbered frames on a virtual bus until told to stop or n are sent."""

    def __init__(self, spec: str, n: int, period: float = 0.0005) -> None:
        super().__init__(daemon=True)
        self.spec, self.n, self.period = spec, n, period
        self.sent = 0
        self.halt = threading.Event()

    def run(self) -> None:
        with bus.open_bus(self.spec) as b:
            while self.sent < self.n and not self.halt.is_set():
                b.send(_seq_msg(self.sent))
                self.sent += 1
                time.sleep(self.period)


@pytest.mark.parametrize("suffix", [".blf", ".log", ".asc", ".csv", ".trc", ".log.gz",
                                    ".trc.gz"])
def test_frames_limit_records_exactly_n_in_order(tmp_path, suffix):
    spec = f"virtual:{uuid.uuid4()}"
    out = tmp_path / f"rec{suffix}"
    with bus.open_bus(spec) as rx:
        sender = _Sender(spec, 10_000)
        sender.start()
        stats = recorder.record(rx, out, frames=300)
        sender.halt.set()
        sender.join()
    assert stats.stopped_by == "frames" and stats.frames == 300
    seqs = _seqs([out])
    assert seqs == list(range(seqs[0], seqs[0] + 300))


def test_blf_records_frames_whose_channel_name_ends_in_a_big_number(tmp_path):
    # The virtual bus names received frames' channel after itself; BLF keeps numbers in 16 bits.
    spec = f"virtual:t-{uuid.uuid4().hex}-1234567"
    with bus.open_bus(spec) as rx, bus.open_bus(spec) as tx:
        for i in range(3):
            tx.send(_seq_msg(i))
        stats = recorder.record(rx, tmp_path / "ch.blf", frames=3, duration=5)
    assert stats.frames == 3 and _seqs([tmp_path / "ch.blf"]) == [0, 1, 2]


def test_rotation_parts_hold_the_whole_recording_in_order(tmp_path):
    spec = f"virtual:{uuid.uuid4()}"
    out = tmp_path / "rot.log"
    with bus.open_bus(spec) as rx:
        sender = _Sender(spec, 2000, period=0.0)
        stats_holder = {}
        t = threading.Thread(target=lambda: stats_holder.update(
            s=recorder.record(rx, out, frames=2000, max_bytes=8000)))
        t.start()
        sender.start()
        sender.join()
        t.join(timeout=30)
    stats = stats_holder["s"]
    parts = list(stats.files)
    assert len(parts) >= 5  # 2000 lines of ~55 bytes in 8 kB parts
    assert parts[:2] == [tmp_path / "rot.000.log", tmp_path / "rot.001.log"]
    assert parts[-1] == out
    assert all(p.stat().st_size < 8000 + 100 for p in parts)  # one line past the threshold
    assert _seqs(parts) == list(range(2000))


def test_cli_duration_ends_cleanly(tmp_path, capsys):
    spec = f"virtual:{uuid.uuid4()}"
    sender = _Sender(spec, 100_000, period=0.001)
    sender.start()
    try:
        t0 = time.monotonic()
        assert main(["log", "--bus", spec, "--out", str(tmp_path / "d.blf"),
                     "--duration", "0.5"]) == 0
        elapsed = time.monotonic() - t0
    finally:
        sender.halt.set()
        sender.join()
    err = capsys.readouterr().err
    assert "stopped by duration" in err
    assert 0.5 <= elapsed < 5
    assert len(_frames(tmp_path / "d.blf")) > 10


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["log", "--bus", "virtual:x"], "--out FILE is required"),
        (["log", "--bus", "virtual:x", "--out", "r.xyz"], "unknown log format '.xyz'"),
        (["log", "--bus", "virtual:x", "--out", "r.log", "--frames", "0"], "--frames must be"),
        (["log", "--bus", "can:0", "--out", "r.log"], "unknown interface 'can'"),
        (["log", "--bus", "virtual:x", "--out", "nodir/r.log"], "does not exist"),
    ],
)
def test_cli_errors_are_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_records_mf4_that_decodes_to_every_frame(tmp_path):
    # .mf4 through python-can's asammdf writer (asammdf is pinned in requirements.txt)
    run = synthetic_run(5, seed=1)
    with can.Bus(interface="virtual", channel="mf4", preserve_timestamps=True) as tx, \
            bus.open_bus("virtual:mf4") as rx:
        sender = threading.Timer(0.2, lambda: [tx.send(m) for m in run])
        sender.start()
        stats = recorder.record(rx, tmp_path / "r.mf4", frames=len(run), duration=30)
        sender.join()
    assert stats.stopped_by == "frames" and stats.frames == len(run)
    got = [(f.msg.arbitration_id, bytes(f.msg.data)) for f in read_log(tmp_path / "r.mf4")
           if isinstance(f, LogFrame)]
    assert got == [(m.arbitration_id, bytes(m.data)) for m in run]


def _udp_spec() -> str:
    return f"udp_multicast:239.74.163.2:{40000 + uuid.uuid4().int % 20000}"


def _start_recorder(spec: str, out: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "slipsense", "log", "--bus", spec,
                             "--out", str(out)], env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20
    while not out.exists():  # the writer opens the file after the bus has joined the group
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"recorder did not start: {proc.communicate()[1]}")
        time.sleep(0.02)
    return proc


def _send_for(spec: str, seconds: float) -> list[float]:
    times = []
    with bus.open_bus(spec) as tx:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            tx.send(_seq_msg(len(times)))
            times.append(time.monotonic())
            time.sleep(0.001)
    return times


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_sigkill_loses_at_most_the_last_100_ms(tmp_path, suffix):
    spec, out = _udp_spec(), tmp_path / f"killed{suffix}"
    proc = _start_recorder(spec, out)
    with bus.open_bus(spec) as tx:
        sent: list[float] = []
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            tx.send(_seq_msg(len(sent)))
            sent.append(time.monotonic())
            time.sleep(0.002)  # about 400 Hz: light enough for a loaded 2-core machine
        t_kill = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    proc.stderr.close()
    got = set(_seqs([out]))
    must = [i for i, t in enumerate(sent) if t <= t_kill - 0.100]
    missing = [i for i in must if i not in got]
    assert len(must) > 100
    assert missing == [], f"{len(missing)} of {len(must)} frames older than 100 ms were lost"


def test_garbage_datagram_does_not_stop_the_recording(tmp_path):
    import socket

    spec, out = _udp_spec(), tmp_path / "g.log"
    parsed = bus.parse_bus_spec(spec)
    proc = _start_recorder(spec, out)
    with bus.open_bus(spec) as tx:
        tx.send(_seq_msg(0))
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        raw.sendto(b"\x8b\xa9not a frame", (parsed.channel, parsed.port))
        raw.close()
        time.sleep(0.05)
        tx.send(_seq_msg(1))
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "1 unreadable bus messages skipped" in err
    assert _seqs([out]) == [0, 1]


@pytest.mark.parametrize(("sig", "stopped_by"), [(signal.SIGTERM, "stop"),
                                                 (signal.SIGHUP, "interrupt")])
def test_sigterm_or_sighup_ends_cleanly_with_every_frame(tmp_path, sig, stopped_by):
    spec, out = _udp_spec(), tmp_path / "term.blf"
    proc = _start_recorder(spec, out)
    sent = _send_for(spec, 0.5)
    time.sleep(0.2)  # let the datagrams arrive
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err  # a stop on request is a complete recording
    assert f"stopped by {stopped_by}" in err
    assert _seqs([out]) == list(range(len(sent)))
    header = can.BLFReader(out)  # a clean stop writes the file size into the BLF header
    assert header.file_size == out.stat().st_size
    header.stop()


def test_synthetic_run_is_deterministic():
    a, b = synthetic_run(10, seed=1), synthetic_run(10, seed=1)
    assert [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in a] == \
        [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in b]
    c = synthetic_run(10, seed=2)
    assert [bytes(m.data) for m in a] != [bytes(m.data) for m in c]


def test_can_player_replay_records_the_same_frames(tmp_path):
    """Interop: a run replayed with python-can's player onto the bus records to the same frames."""
    run = synthetic_run(8)
    src = write_log(run, tmp_path / "src.log")
    spec, out = _udp_spec(), tmp_path / "replayed.log"
    group, port = bus.parse_bus_spec(spec).channel, bus.parse_bus_spec(spec).port
    proc = _start_recorder(spec, out)
    subprocess.run([sys.executable, "-m", "can.player", "-i", "udp_multicast", "-c", group,
                    "--bus-kwargs", f"port={port}", "--ignore-timestamps", "-g", "0.0005",
                    str(src)], check=True, capture_output=True, timeout=60)
    time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=10)
    got = _frames(out)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, bytes(m.data)) for m in run]


def test_a_compressed_log_cannot_rotate_and_says_so(tmp_path, capsys):
    from slipsense.host.cli import main

    assert main(["log", "--out", str(tmp_path / "x.log.gz"), "--max-bytes", "1000"]) == 2
    assert "a compressed log cannot rotate" in capsys.readouterr().err
    assert not (tmp_path / "x.log.gz").exists()
