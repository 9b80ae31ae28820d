"""The bus factory: spec parsing, the default, and own-frame semantics on every interface."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import can
import pytest

from slipsense.host.protocol import bus

PY_CAN_GROUP6 = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"  # python-can's documented default


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("socketcan:vcan0", bus.BusSpec("socketcan", "vcan0")),
        ("virtual:sil", bus.BusSpec("virtual", "sil")),
        ("udp_multicast", bus.BusSpec("udp_multicast", PY_CAN_GROUP6, 43113)),
        ("udp_multicast:239.74.163.2", bus.BusSpec("udp_multicast", "239.74.163.2", 43113)),
        ("udp_multicast:239.74.163.2:5000", bus.BusSpec("udp_multicast", "239.74.163.2", 5000)),
        ("udp_multicast:ff15::7", bus.BusSpec("udp_multicast", "ff15::7", 43113)),
        ("udp_multicast:[ff15::7]:6000", bus.BusSpec("udp_multicast", "ff15::7", 6000)),
    ],
)
def test_spec_forms(spec, expected):
    assert bus.parse_bus_spec(spec) == expected
    assert bus.parse_bus_spec(str(expected)) == expected  # str() writes a spec that parses back


@pytest.mark.parametrize(
    ("spec", "why"),
    [
        ("pcan:1", "unknown interface 'pcan'"),
        ("socketcan", "socketcan needs a channel"),
        ("virtual:", "virtual needs a channel"),
        ("udp_multicast:10.0.0.1", "not a multicast group"),
        ("udp_multicast:nowhere", "not an IP address"),
        ("udp_multicast:239.1.1.1:0", "port '0' is not in 1..65535"),
        ("udp_multicast:[ff15::7]6000", "[GROUP]:PORT"),
    ],
)
def test_bad_spec_names_the_accepted_forms(spec, why):
    with pytest.raises(ValueError) as err:
        bus.parse_bus_spec(spec)
    assert why in str(err.value) and "virtual:NAME" in str(err.value)


def test_default_follows_vcan0(monkeypatch, tmp_path: Path):
    monkeypatch.setattr(bus, "VCAN_SYSFS", tmp_path / "vcan0")
    assert bus.default_bus_spec() == "udp_multicast"
    (tmp_path / "vcan0").mkdir()
    assert bus.default_bus_spec() == "socketcan:vcan0"


def _msg(i: int) -> can.Message:
    return can.Message(arbitration_id=0x180 + i, data=bytes([i] * 8), is_extended_id=False)


def _drain(b: can.BusABC, timeout: float = 0.3) -> list[can.Message]:
    out = []
    while (m := b.recv(timeout)) is not None:
        out.append(m)
    return out


def test_virtual_own_frames():
    name = f"t-{uuid.uuid4()}"
    with bus.open_bus(f"virtual:{name}") as a, bus.open_bus(f"virtual:{name}") as b, \
            bus.open_bus(f"virtual:{name}", receive_own_messages=True) as c:
        a.send(_msg(1))
        c.send(_msg(2))
        assert [m.arbitration_id for m in _drain(b, 0.1)] == [0x181, 0x182]
        assert _drain(a, 0.05)[-1].arbitration_id == 0x182  # a sees c's frame, not its own
        assert [m.arbitration_id for m in _drain(c, 0.05)] == [0x181, 0x182]


def _free_port() -> int:
    # A port per test run so parallel sessions on this machine do not hear each other.
    return 40000 + (os.getpid() * 7 + uuid.uuid4().int) % 20000


@pytest.mark.parametrize("group", [f"[{PY_CAN_GROUP6}]", "239.74.163.2"])
def test_udp_multicast_own_frames_dropped_unless_asked(group):
    spec = f"udp_multicast:{group}:{_free_port()}"
    with bus.open_bus(spec) as a, bus.open_bus(spec) as b, \
            bus.open_bus(spec, receive_own_messages=True) as c:
        for i in range(5):
            a.send(_msg(i))
        got_b = _drain(b)
        got_a = _drain(a, 0.1)
        got_c = _drain(c, 0.1)
    assert [m.arbitration_id for m in got_b] == [0x180 + i for i in range(5)]
    assert [bytes(m.data) for m in got_b] == [bytes([i] * 8) for i in range(5)]
    assert got_a == []
    assert len(got_c) == 5  # c hears a; receive_own only matters for c's own sends


def test_udp_multicast_receive_own_delivers_own():
    spec = f"udp_multicast:239.74.163.2:{_free_port()}"
    with bus.open_bus(spec, receive_own_messages=True) as c:
        c.send(_msg(3))
        assert [m.arbitration_id for m in _drain(c)] == [0x183]
