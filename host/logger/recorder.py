"""Record a bus to a log file with python-can's writers (format by suffix), rotating by size.

The writers buffer (BLF keeps a whole container in memory), so the recorder flushes the writer and
its file every FLUSH_INTERVAL: a recording killed with SIGKILL loses at most that much.
"""

from __future__ import annotations

import copy
import glob
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
from can.util import channel2int

from slipsense.host.logger.logread import format_suffix
from slipsense.host.protocol import bus as bus_module

# python-can's writers by suffix; the text ones also gzip-compressed (run.log.gz); .txt is its
# human-readable printout, which nothing reads back
WRITABLE_SUFFIXES = (".blf", ".asc", ".log", ".csv", ".trc", ".mf4", ".txt", ".log.gz",
                     ".asc.gz", ".csv.gz", ".trc.gz")
FLUSH_INTERVAL = 0.05  # s; the SIGKILL loss bound is this plus one receive wait
RECV_TIMEOUT = 0.02  # s; how long one receive may wait before the loop checks its clocks


@dataclass
class RecordStats:
    frames: int = 0
    seconds: float = 0.0
    stopped_by: str = ""  # duration, frames, stop (signal or caller), interrupt
    bus_errors: int = 0  # receive errors skipped, e.g. a datagram that is not a CAN frame
    files: tuple[Path, ...] = ()
    # frames the kernel dropped before the recorder read them (its socket's queue was full);
    # None where the bus keeps no such counter (virtual)
    kernel_dropped: int | None = None
    most_queued: int = 0  # the deepest the queue between receiving and writing got


def check_out_path(out: Path, max_bytes: int = 0) -> None:
    """ValueError naming the accepted suffixes (and the mf4 extra) before anything is opened."""
    suffix = format_suffix(out)
    if max_bytes > 0 and suffix.endswith(".gz"):
        raise ValueError(f"--out {out}: a compressed log cannot rotate (--max-bytes); record "
                         "uncompressed and compress the parts after")
    if suffix not in WRITABLE_SUFFIXES:
        raise ValueError(f"--out {out}: unknown log format {suffix!r}; "
                         f"use one of {', '.join(WRITABLE_SUFFIXES)}")
    if suffix == ".mf4":
        try:
            import asammdf  # noqa: F401
        except ImportError:
            raise ValueError("--out .mf4 needs python-can's mf4 extra (asammdf), which is not "
                             "installed; use .blf for a binary log") from None
    if not out.parent.is_dir():
        raise ValueError(f"--out {out}: folder {out.parent} does not exist")


def _base(out: Path) -> tuple[str, str]:
    """A log's name without its format suffix, and that suffix: run.log.gz -> (run, .log.gz)."""
    suffix = format_suffix(out)
    return out.name[:len(out.name) - len(suffix)], out.name[len(out.name) - len(suffix):]


def _part_number(out: Path, part: Path) -> int | None:
    base, suffix = _base(out)
    middle = part.name[len(base) + 1:len(part.name) - len(suffix)]
    return int(middle) if part.name.startswith(base + ".") and middle.isdigit() else None


def recording_files(out: Path) -> list[Path]:
    """The files of one recording to ``out`` in recording order: its rotated parts by number
    (oldest first), then ``out`` itself (the newest part)."""
    out = Path(out)
    parts = [p for p in existing_parts(out) if p != out]
    parts.sort(key=lambda p: _part_number(out, p) or 0)
    return parts + ([out] if out.exists() else [])


def existing_parts(out: Path) -> list[Path]:
    """The files a recording to ``out`` would write over: out itself and its rotated parts."""
    out = Path(out)
    base, suffix = _base(out)
    parts = sorted(out.parent.glob(f"{glob.escape(base)}.[0-9][0-9][0-9]*{glob.escape(suffix)}"))
    return ([out] if out.exists() else []) + [p for p in parts
                                              if _part_number(out, p) is not None]


class _RotatingNames:
    """run.blf rotates to run.000.blf, run.001.blf, ... so parts sort in recording order."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.parts: list[Path] = []

    def __call__(self, _default: str) -> str:
        base, suffix = _base(self.out)
        part = self.out.with_name(f"{base}.{len(self.parts):03d}{suffix}")
        self.parts.append(part)
        return str(part)


def _open_writer(out: Path, max_bytes: int) -> tuple[can.Listener, _RotatingNames | None]:
    if max_bytes > 0:
        logger = can.SizedRotatingLogger(base_filename=out, max_bytes=max_bytes)
        names = _RotatingNames(out)
        logger.namer = names
        return logger, names
    return can.Logger(out), None


def flush_writer(listener: can.Listener) -> None:
    """Push what a python-can writer holds to the OS (BLF: close the open container first)."""
    writer = getattr(listener, "writer", listener)  # a rotating logger wraps its current writer
    pending = getattr(writer, "_flush", None)  # BLFWriter compresses its buffer here
    if callable(pending):
        pending()
    file = getattr(writer, "file", None)
    if file is not None and not file.closed:
        file.flush()


def _writable(msg: can.Message) -> can.Message:
    """BLF stores the channel number (python-can's channel2int of the name, + 1) in 16 bits: a
    name ending in a large number (a virtual bus's UUID) would abort the writer, so drop it."""
    number = channel2int(msg.channel)
    if number is not None and not 0 <= number < 0xFFFF:
        msg = copy.copy(msg)
        msg.channel = None
    return msg


class _Receiver(threading.Thread):
    """Takes frames off the bus into a queue as fast as they come, so a slow writer (MF4, a
    flush) makes the queue grow instead of the kernel's socket buffer overflow."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(name="slipsense-recorder-rx", daemon=True)
        self.bus = bus
        # queue.Queue, not SimpleQueue: a signal (SIGTERM, SIGHUP) landing in a timed
        # SimpleQueue.get can leave it a negative time left, which CPython 3.11 waits out forever
        self.frames: queue.Queue[can.Message] = queue.Queue()
        self.bus_errors = 0
        self.failure: BaseException | None = None
        self._stop_after_drain = threading.Event()

    def run(self) -> None:
        try:
            while True:
                draining = self._stop_after_drain.is_set()
                try:
                    # Stopping: take what the bus already holds (no wait), then end, so a
                    # recorder that lags a busy run does not drop its tail.
                    msg = self.bus.recv(0.0 if draining else RECV_TIMEOUT)
                except can.CanOperationError:  # one bad datagram must not end the recording
                    self.bus_errors += 1
                    continue
                if msg is not None:
                    self.frames.put(msg)
                elif draining:
                    return
        except BaseException as exc:  # handed to the writer, which raises it
            self.failure = exc

    def finish(self) -> None:
        self._stop_after_drain.set()
        self.join()


def record(
    bus: can.BusABC,
    out: Path | None,
    *,
    duration: float | None = None,
    frames: int | None = None,
    max_bytes: int = 0,
    on_message: Callable[[can.Message], None] | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    on_tick: Callable[[], None] | None = None,
    stamp: Callable[[can.Message], can.Message] | None = None,
) -> RecordStats:
    """Record until duration/frames is reached, should_stop() says so or Ctrl-C; the file is
    always closed cleanly (BLF header written) unless the process is killed. With out=None
    nothing is written (the live view's watch-only mode). Receiving runs on its own thread,
    writing on this one; the stats say what the kernel dropped before either saw it. `stamp`
    gives each frame the time it is written with (simtime.SimTimeStamps for a lockstep run)."""
    listener: can.Listener | None = None
    names = None
    if out is not None:
        check_out_path(out, max_bytes)
        listener, names = _open_writer(out, max_bytes)
    stats = RecordStats()
    drops_before = bus_module.kernel_drops(bus)
    receiver = _Receiver(bus)
    start = last_flush = time.monotonic()
    dirty = False

    def write(msg: can.Message) -> None:
        nonlocal dirty
        if listener is not None:
            listener.on_message_received(_writable(stamp(msg) if stamp else msg))
            dirty = True
        stats.frames += 1
        if on_message is not None:
            on_message(msg)

    def full() -> bool:
        return frames is not None and stats.frames >= frames

    receiver.start()
    try:
        while True:
            now = time.monotonic()
            if duration is not None and now - start >= duration:
                stats.stopped_by = "duration"
                break
            if full():
                stats.stopped_by = "frames"
                break
            if should_stop():
                stats.stopped_by = "stop"
                break
            if receiver.failure is not None:
                raise receiver.failure
            try:
                write(receiver.frames.get(timeout=RECV_TIMEOUT))
            except queue.Empty:
                pass
            stats.most_queued = max(stats.most_queued, receiver.frames.qsize())
            if dirty and listener is not None and time.monotonic() - last_flush >= FLUSH_INTERVAL:
                flush_writer(listener)
                last_flush, dirty = time.monotonic(), False
            if on_tick is not None:
                on_tick()
    except KeyboardInterrupt:
        stats.stopped_by = "interrupt"
    finally:
        receiver.finish()
        while not receiver.frames.empty() and not full():  # what was received goes to the file
            write(receiver.frames.get())
        if listener is not None:
            listener.stop()
        stats.seconds = time.monotonic() - start
        stats.bus_errors = receiver.bus_errors
        drops_after = bus_module.kernel_drops(bus)
        if drops_before is not None and drops_after is not None:
            stats.kernel_dropped = drops_after - drops_before
    parts = tuple(names.parts) if names else ()
    stats.files = parts + ((out,) if out is not None and out.exists() else ())
    return stats
