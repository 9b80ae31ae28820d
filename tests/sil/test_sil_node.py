"""The SIL node process (build/host/slipsense_node): options, clean shutdown, and what it takes
from a udp_multicast bus that python-can participants share."""

from __future__ import annotations

import random
import re
import signal
import socket
import subprocess
import time
import tomllib

import can
import cantools
import pytest

from slipsense.binaries import source_root
from slipsense.hil_sim.sil.link import NodeWatch
from slipsense.hil_sim.sil.node import NODE_BINARY, NodeProcess
from slipsense.host import protocol
from slipsense.host.protocol import bus as host_bus

GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"


@pytest.fixture(scope="module", autouse=True)
def _built() -> None:
    if not NODE_BINARY.is_file():
        pytest.fail(f"{NODE_BINARY} is missing: run `make firmware-host` first")


def udp_spec() -> tuple[str, int]:
    port = random.randint(20000, 60000)
    return f"udp_multicast:[{GROUP}]:{port}", port


def send(bus: can.BusABC, name: str, signals: dict, raw: bool = False, counter=None) -> None:
    msg = protocol.message(name)
    data = msg.encode(signals, scaling=False) if raw else protocol.encode(name, signals, counter)
    bus.send(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False))


def test_help_names_every_option():
    out = subprocess.run([str(NODE_BINARY), "--help"], capture_output=True, text=True, check=True)
    for opt in ("--bus", "--lockstep", "--edge-time", "--boot-id", "--debounce-us",
                "--stuck-timeout-us", "--heartbeat-us", "--leg-length-m", "--quiet", "--help"):
        assert opt in out.stdout


@pytest.mark.parametrize(("args", "words"), [
    (["--boot-id", "256"], "--boot-id"),
    (["--edge-time", "later"], "--edge-time"),
    (["--heartbeat-us", "10"], "--heartbeat-us"),
    (["--leg-length-m", "7"], "--leg-length-m"),
    (["--bus", "can0"], "bad bus spec 'can0'"),
    (["--bus", "udp_multicast:10.1.2.3"], "not an IPv4 multicast group"),
    (["--bus", "udp_multicast:[ff15::1]:99999"], "port must be 1..65535"),
    (["surplus"], "unexpected argument 'surplus'"),
])
def test_bad_options_are_refused_with_the_option_named(args, words):
    r = subprocess.run([str(NODE_BINARY), *args], capture_output=True, text=True, timeout=10)
    assert r.returncode != 0
    assert words in r.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_signal_shuts_the_node_down_cleanly(sig):
    spec, _ = udp_spec()
    node = NodeProcess(spec, lockstep=False).start()
    assert node.proc is not None
    node.proc.send_signal(sig)
    assert node.proc.wait(timeout=5) == 0
    node.stop()
    assert any(f"stopped ({sig.name})" in line for line in node.output)


def test_node_takes_only_foreign_classic_frames_and_survives_garbage():
    spec, port = udp_spec()
    with NodeProcess(spec, lockstep=True, boot_id=42) as node:
        raw = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        for junk in (b"", b"\x00", b"\x8b\xa9timestamp", bytes(range(256)), b"\xc1" * 40):
            raw.sendto(junk, (GROUP, port))
        raw.close()
        bus = host_bus.open_bus(spec)  # after the garbage: python-can would raise on it
        # an extended-id frame and a remote frame: valid datagrams, but not for the node
        bus.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=True))
        bus.send(can.Message(arbitration_id=0x100, is_remote_frame=True, dlc=8,
                             is_extended_id=False))
        for k in range(3):
            send(bus, "LEG_COMMAND", {"PhiTd": 1.95, "LegLengthTd": 0.9, "Stride": k,
                                      "BootId": 42}, counter=k)
        send(bus, "SIM_CLOCK", {"SimTime": 5_000_000}, raw=True)
        # the heartbeat that follows the clock frame: the node has read every frame before it
        # (one socket, in order), so the counts below are complete when it stops
        status = None
        deadline = time.monotonic() + 10.0
        while status is None and time.monotonic() < deadline:
            m = bus.recv(0.2)
            if m is not None and m.arbitration_id == protocol.message("NODE_STATUS").frame_id:
                beat = protocol.message("NODE_STATUS").decode(m.data)
                status = beat if beat["Uptime"] >= 5.0 else None
        bus.shutdown()
        assert status is not None and status["BootId"] == 42
    stop_line = next(line for line in node.output if "stopped" in line)
    # the application saw exactly our three commands: not its own looped-back frames
    assert "3 frames to the app" in stop_line
    assert "1 clock ticks" in stop_line
    assert re.search(r"\b5 malformed datagrams", stop_line), stop_line


def test_node_frames_decode_as_python_can_frames():
    """The C msgpack encoder: python-can unpacks the node's datagrams with check=True."""
    spec, _ = udp_spec()
    with NodeProcess(spec, lockstep=True, boot_id=9), host_bus.open_bus(spec) as bus:
        send(bus, "SIM_CLOCK", {"SimTime": 1_000}, raw=True)
        got = []
        deadline = time.monotonic() + 3.0
        while len(got) < 4 and time.monotonic() < deadline:
            m = bus.recv(0.2)
            if m is not None:
                got.append(m)
    names = sorted(protocol.message(m.arbitration_id).name for m in got)
    assert names == ["NODE_COUNTERS", "NODE_IDENTITY", "NODE_RX", "NODE_STATUS"]
    for m in got:
        assert not m.is_extended_id and not m.is_fd and m.dlc == len(m.data) == 8


def test_node_identity_names_the_linked_model_and_the_package_version():
    """NODE_IDENTITY, decoded straight from the DBC, says what the ready line says: the model id,
    the robot hash, and the firmware version, which is pyproject.toml's."""
    version = tomllib.loads((source_root() / "pyproject.toml").read_text())["project"]["version"]
    db = cantools.database.load_file(str(protocol.DBC_PATH), strict=True)
    frame = db.get_message_by_name("NODE_IDENTITY")
    spec, _ = udp_spec()
    watch = NodeWatch()
    with NodeProcess(spec, lockstep=True) as node, host_bus.open_bus(spec) as bus:
        for t in (1_000, 101_000, 201_000):  # heartbeats, whether or not one went out at 0
            send(bus, "SIM_CLOCK", {"SimTime": t}, raw=True)
        got = []
        deadline = time.monotonic() + 3.0
        while len(got) < 2 and time.monotonic() < deadline:
            m = bus.recv(0.2)
            if m is None:
                continue
            watch.take(m)
            if m.arbitration_id == frame.frame_id:
                got.append(frame.decode(bytes(m.data), decode_choices=False))
    ready = re.search(r"model id 0x([0-9a-f]{4}), robot hash 0x([0-9a-f]{4}), "
                      r"firmware (\d+\.\d+\.\d+)$", node.ready_line)
    assert ready, node.ready_line
    model_id, robot_hash = int(ready[1], 16), int(ready[2], 16)
    assert ready[3] == version
    assert len(got) == 2, watch.received  # one per heartbeat
    for ident in got:
        assert ident["ModelId"] == model_id
        assert ident["RobotHash"] == robot_hash
        assert f"{ident['FwMajor']}.{ident['FwMinor']}.{ident['FwPatch']}" == version
    assert got[1]["Counter"] == (got[0]["Counter"] + 1) % protocol.COUNTER_MODULO
    assert watch.identity == (model_id, robot_hash, version)


def test_node_counts_the_frames_the_kernel_dropped_before_it_read_them():
    spec, _ = udp_spec()
    n = 3000  # far beyond what the node's socket queue holds
    with NodeProcess(spec, lockstep=True) as node, host_bus.open_bus(spec) as bus:
        assert node.proc is not None
        node.proc.send_signal(signal.SIGSTOP)  # a node that cannot read for a while
        for k in range(n):
            bus.send(can.Message(arbitration_id=0x7F0, data=k.to_bytes(2, "little"),
                                 is_extended_id=False))
        time.sleep(0.2)
        node.proc.send_signal(signal.SIGCONT)
        time.sleep(0.5)
    to_app = node._stop_count(r"(\d+) frames to the app")
    dropped = node.kernel_dropped()
    assert to_app is not None and dropped is not None, node.output
    sent = node.frames_sent()
    assert sent is not None and sent > 0  # its heartbeats
    # every flood frame was read or counted; the count may also hold the node's own looped-back
    # heartbeats, which the full queue dropped too
    assert dropped > 0 and n <= to_app + dropped <= n + sent
