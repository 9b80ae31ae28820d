"""The recorder cannot fall behind silently: a slow writer queues frames, and what the kernel
dropped before the recorder read them is counted, exactly."""

from __future__ import annotations

import multiprocessing
import socket
import threading
import time
import uuid
from pathlib import Path

import can

from slipsense.host.logger import recorder
from slipsense.host.protocol import bus


def _udp_spec() -> str:
    return f"udp_multicast:239.74.163.2:{40000 + uuid.uuid4().int % 20000}"


def _msg(i: int) -> can.Message:
    return can.Message(arbitration_id=0x7F0, data=i.to_bytes(4, "little"), is_extended_id=False)


def _flood(spec: str, n: int, burst: int = 0) -> None:
    """n frames as fast as possible, or in bursts of `burst` about 2.5 ms apart (about 20,000
    frames/s, twice what a lockstep SIL run sends)."""
    with bus.open_bus(spec) as tx:
        for i in range(n):
            tx.send(_msg(i))
            if burst and i % burst == burst - 1:
                time.sleep(0.0025)


def test_kernel_drops_counts_what_an_unread_socket_lost():
    spec = _udp_spec()
    with bus.open_bus(spec) as rx:
        # the kernel's default queue, not the one the bus asks for: 3000 frames overflow it
        rx._multicast._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 212992)
        assert bus.kernel_drops(rx) == 0
        _flood(spec, 3000)
        time.sleep(0.2)
        dropped = bus.kernel_drops(rx)
        read = 0
        while rx.recv(0.05) is not None:
            read += 1
    assert dropped is not None and dropped > 0
    assert read + dropped == 3000


def test_kernel_drops_is_none_on_a_bus_without_a_counter():
    with bus.open_bus(f"virtual:{uuid.uuid4()}") as v:
        assert bus.kernel_drops(v) is None


class _StalledBus(can.BusABC):
    """A udp bus whose receiving stalls until released: the kernel's queue overflows."""

    def __init__(self, inner: can.BusABC, release: threading.Event) -> None:
        self.inner, self.release = inner, release
        self._multicast = inner._multicast  # type: ignore[attr-defined]
        super().__init__(channel="stalled")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self.release.wait()
        return self.inner.recv(timeout), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise NotImplementedError


def test_a_stalled_recorder_reports_every_frame_the_kernel_dropped(tmp_path, monkeypatch):
    spec = _udp_spec()
    release = threading.Event()
    with bus.open_bus(spec) as inner:
        inner._multicast._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        monkeypatch.setattr(bus, "_receive_socket", lambda b: b._multicast._socket)
        stalled = _StalledBus(inner, release)
        done: dict[str, recorder.RecordStats] = {}
        stop = threading.Event()
        thread = threading.Thread(target=lambda: done.update(stats=recorder.record(
            stalled, tmp_path / "r.log", should_stop=stop.is_set)))
        thread.start()
        time.sleep(0.1)
        _flood(spec, 500)
        time.sleep(0.1)
        release.set()
        time.sleep(0.3)
        stop.set()
        thread.join(10)
    stats = done["stats"]
    assert stats.kernel_dropped is not None and stats.kernel_dropped > 0
    assert stats.frames + stats.kernel_dropped == 500
    assert sum(1 for _ in can.LogReader(tmp_path / "r.log")) == stats.frames


def test_a_slow_writer_queues_frames_and_loses_none():
    spec = _udp_spec()
    seen: list[int] = []

    def slow_write(msg: can.Message) -> None:  # a writer far slower than the burst
        time.sleep(0.002)
        seen.append(int.from_bytes(msg.data, "little"))

    with bus.open_bus(spec) as rx:
        # another process floods, as the node and the robot do: a sender thread here would hold
        # the interpreter while the receiving thread needs it
        sender = multiprocessing.get_context("fork").Process(target=_flood,
                                                             args=(spec, 2000, 50))
        sender.start()
        stats = recorder.record(rx, None, frames=2000, duration=30, on_message=slow_write)
        sender.join()
    assert stats.kernel_dropped == 0
    assert stats.most_queued > 100  # the queue, not the kernel, took the burst
    assert seen == list(range(2000))


def test_a_udp_bus_asks_the_kernel_for_a_deep_receive_queue():
    """A reader held off for a moment keeps what came meanwhile: the bus asks for
    RECEIVE_BUFFER_BYTES, and the kernel grants it up to net.core.rmem_max (doubled for its
    bookkeeping)."""
    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    with bus.open_bus(_udp_spec()) as rx:
        got = rx._multicast._socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    assert got >= 2 * min(bus.RECEIVE_BUFFER_BYTES, rmem_max)
