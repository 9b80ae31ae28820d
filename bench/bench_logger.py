"""Logger figures: decode speed per format against python-can's plain reader, bytes per frame,
and the measured loss window of a recording killed with SIGKILL."""

from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import can

from slipsense.host.logger.decoder import decode_files
from slipsense.host.logger.logread import LogFrame, read_log
from slipsense.host.logger.synthetic import synthetic_run, write_log
from slipsense.host.protocol import bus

ROOT = Path(__file__).resolve().parents[1]
STRIDES = 1500  # about 28 000 frames


def _best(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def decode_speed(tmp: Path) -> None:
    msgs = synthetic_run(STRIDES)
    print(f"decode, {len(msgs)} frames; baseline: list(can.LogReader(file)) on the same file")
    print(f"{'format':>6} {'bytes/frame':>11} {'LogReader s':>11} {'decode s':>9} "
          f"{'ratio':>6} {'frames/s':>9}")
    for suffix in (".blf", ".log", ".asc", ".csv"):
        path = write_log(msgs, tmp / f"bench{suffix}")
        base = _best(lambda p=path: list(can.LogReader(p)))
        ours = _best(lambda p=path: decode_files([p], progress=False))
        print(f"{suffix:>6} {path.stat().st_size / len(msgs):11.1f} {base:11.3f} {ours:9.3f} "
              f"{ours / base:6.1f} {len(msgs) / ours:9.0f}")


def kill_window(tmp: Path, runs: int = 3) -> None:
    """Age at SIGKILL of the oldest frame the file lost, 1 kHz of frames on udp_multicast."""
    for suffix in (".log", ".blf"):
        worst = 0.0
        for r in range(runs):
            spec = f"udp_multicast:239.74.163.2:{40000 + uuid.uuid4().int % 20000}"
            out = tmp / f"kill{r}{suffix}"
            proc = subprocess.Popen([sys.executable, "-m", "slipsense", "log", "--bus", spec,
                                     "--out", str(out)], cwd=ROOT, stderr=subprocess.DEVNULL)
            while not out.exists():
                time.sleep(0.02)
            sent: list[float] = []
            with bus.open_bus(spec) as tx:
                end = time.monotonic() + 1.0
                while time.monotonic() < end:
                    tx.send(can.Message(arbitration_id=0x7A0, is_extended_id=False,
                                        data=len(sent).to_bytes(4, "little")))
                    sent.append(time.monotonic())
                    time.sleep(0.001)
                t_kill = time.monotonic()
                proc.send_signal(signal.SIGKILL)
                proc.wait()
            got = {int.from_bytes(bytes(i.msg.data), "little") for i in read_log(out)
                   if isinstance(i, LogFrame)}
            lost = [t_kill - t for i, t in enumerate(sent) if i not in got]
            worst = max(worst, max(lost, default=0.0))
        print(f"SIGKILL {suffix}: oldest lost frame was {worst * 1000:.0f} ms old "
              f"(worst of {runs} runs, 1 kHz, bound 100 ms)")


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        decode_speed(Path(d))
        kill_window(Path(d))


if __name__ == "__main__":
    main()
