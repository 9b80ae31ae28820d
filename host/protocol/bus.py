"""The bus factory: every Python participant on the slipsense bus opens it here.

Spec strings (``--bus`` on the command line):

- ``socketcan:IFACE``                 a kernel CAN interface (``vcan0``, ``can0``)
- ``udp_multicast``                   python-can's UDP multicast bus on its default IPv6 group
- ``udp_multicast:GROUP``             the same on another group (IPv4 ``239.74.163.2`` or IPv6)
- ``udp_multicast:GROUP:PORT``        IPv4 group with a port (default 43113)
- ``udp_multicast:[GROUP]:PORT``      IPv6 group with a port
- ``virtual:NAME``                    python-can's in-process bus (tests)

udp_multicast is what machines without kernel CAN use; the firmware's POSIX port speaks the same
msgpack wire format. Multicast loopback hands a sender its own datagrams back, and python-can's
UdpMulticastBus refuses ``receive_own_messages=True``, so this module wraps it: own frames are
dropped by default and delivered when asked for, the same semantics as socketcan and virtual.
"""

from __future__ import annotations

import copy
import ipaddress
import socket
import struct
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import can
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

DEFAULT_UDP_GROUP = UdpMulticastBus.DEFAULT_GROUP_IPv6
DEFAULT_UDP_PORT = 43113
VCAN_SYSFS = Path("/sys/class/net/vcan0")

SPEC_FORMS = (
    "socketcan:IFACE (e.g. socketcan:vcan0), udp_multicast, udp_multicast:GROUP, "
    "udp_multicast:GROUP:PORT (IPv4), udp_multicast:[GROUP]:PORT (IPv6), virtual:NAME"
)

# getsockopt(SOL_SOCKET, SO_MEMINFO) (Linux >= 4.6): nine u32, the last (SK_MEMINFO_DROPS) the
# socket's receive drop count, the counter SO_RXQ_OVFL reports, for UDP and CAN_RAW sockets alike.
SO_MEMINFO = 55
_MEMINFO_FIELDS = 9

# Own datagrams not yet seen coming back; bounded so lost loopback copies cannot grow it.
_MAX_PENDING_OWN = 4096
# Receive queue asked of the kernel for a UDP bus socket (it grants up to net.core.rmem_max): a
# SIL run in lockstep sends thousands of frames a second, and a reader the scheduler holds off
# for a moment on a loaded machine must find them queued, not dropped.
RECEIVE_BUFFER_BYTES = 4 << 20


@dataclass(frozen=True)
class BusSpec:
    """A parsed bus spec: the python-can interface, its channel and (udp_multicast) port."""

    interface: str
    channel: str
    port: int | None = None

    def __str__(self) -> str:
        if self.interface != "udp_multicast":
            return f"{self.interface}:{self.channel}"
        host = f"[{self.channel}]" if ":" in self.channel else self.channel
        return f"udp_multicast:{host}:{self.port}"


def default_bus_spec() -> str:
    """``socketcan:vcan0`` where the kernel has that interface, else default UDP multicast."""
    return "socketcan:vcan0" if VCAN_SYSFS.exists() else "udp_multicast"


def run_bus_spec() -> str:
    """The bus a run of its own gets when none is named: ``socketcan:vcan0`` where the kernel has
    it (one kernel bus, which runs on this host share), else udp_multicast on the default group
    at a port no socket on this host holds now, so two runs on one machine never meet."""
    if VCAN_SYSFS.exists():
        return "socketcan:vcan0"
    for family, anywhere in ((socket.AF_INET6, "::"), (socket.AF_INET, "0.0.0.0")):
        try:
            with socket.socket(family, socket.SOCK_DGRAM) as probe:
                probe.bind((anywhere, 0))  # the kernel's pick: a port nobody has bound
                port = probe.getsockname()[1]
            break
        except OSError:  # no IPv6 on this host: ask IPv4 for a free port
            port = DEFAULT_UDP_PORT
    return str(BusSpec("udp_multicast", DEFAULT_UDP_GROUP, port))


def _bad(spec: str, why: str) -> ValueError:
    return ValueError(f"bad bus spec {spec!r}: {why}; accepted forms: {SPEC_FORMS}")


def _parse_udp(spec: str, rest: str) -> BusSpec:
    if not rest:
        return BusSpec("udp_multicast", DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT)
    port_text = None
    if rest.startswith("["):  # [IPv6]:PORT
        host, sep, tail = rest[1:].partition("]")
        if not sep or (tail and not tail.startswith(":")):
            raise _bad(spec, "an IPv6 group with a port is written [GROUP]:PORT")
        port_text = tail[1:] if tail else None
    elif rest.count(":") == 1:  # IPv4:PORT
        host, port_text = rest.split(":")
    else:  # a bare IPv4 or IPv6 group
        host = rest
    try:
        group = ipaddress.ip_address(host)
    except ValueError:
        raise _bad(spec, f"{host!r} is not an IP address") from None
    if not group.is_multicast:
        raise _bad(spec, f"{host} is not a multicast group (224.0.0.0/4 or ff00::/8)")
    port = DEFAULT_UDP_PORT
    if port_text is not None:
        if not port_text.isdigit() or not 0 < int(port_text) < 65536:
            raise _bad(spec, f"port {port_text!r} is not in 1..65535")
        port = int(port_text)
    return BusSpec("udp_multicast", str(group), port)


def parse_bus_spec(spec: str) -> BusSpec:
    """Parse a spec string; ValueError naming the accepted forms when it is not one of them."""
    kind, _, rest = spec.strip().partition(":")
    if kind == "udp_multicast":
        return _parse_udp(spec, rest)
    if kind in ("socketcan", "virtual"):
        if not rest or any(c.isspace() for c in rest):
            raise _bad(spec, f"{kind} needs a channel name")
        return BusSpec(kind, rest)
    raise _bad(spec, f"unknown interface {kind!r}")


class OwnFilteringUdpMulticastBus(UdpMulticastBus):
    """UdpMulticastBus that drops (or, when asked, keeps) the datagrams it sent itself."""

    def __init__(self, channel: str, port: int, *, receive_own_messages: bool = False) -> None:
        super().__init__(channel=channel, port=port)
        sock = _receive_socket(self)
        if sock is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        self._receive_own = receive_own_messages
        self._pending_own: deque[bytes] = deque(maxlen=_MAX_PENDING_OWN)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.timestamp == 0.0:  # a send time makes our datagram bytes unique on the group
            msg = copy.copy(msg)
            msg.timestamp = time.time()
        data = pack_message(msg)
        if not self._receive_own:
            self._pending_own.append(data)
        self._multicast.send(data, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            result = self._multicast.recv(remaining)
            if not result:
                return None, False
            data, _, timestamp = result
            if self._pending_own and data in self._pending_own:
                self._pending_own.remove(data)
                continue
            try:
                msg = unpack_message(data, replace={"timestamp": timestamp}, check=True)
            except Exception as exc:
                raise can.CanOperationError("could not unpack received datagram") from exc
            return msg, False


def open_bus(spec: str | None = None, *, receive_own_messages: bool = False) -> can.BusABC:
    """Open the bus a spec names (None: ``default_bus_spec()``)."""
    parsed = parse_bus_spec(default_bus_spec() if spec is None else spec)
    if parsed.interface == "udp_multicast":
        assert parsed.port is not None
        return OwnFilteringUdpMulticastBus(
            parsed.channel, parsed.port, receive_own_messages=receive_own_messages
        )
    return can.Bus(
        interface=parsed.interface,
        channel=parsed.channel,
        receive_own_messages=receive_own_messages,
    )


def _receive_socket(bus: can.BusABC) -> socket.socket | None:
    if isinstance(bus, UdpMulticastBus):
        sock = getattr(bus._multicast, "_socket", None)
    else:
        sock = getattr(bus, "socket", None)  # python-can's SocketcanBus
    return sock if isinstance(sock, socket.socket) else None


def kernel_drops(bus: can.BusABC) -> int | None:
    """Frames the kernel dropped on this bus's receive socket since it opened (its queue was full
    when they came), or None where the bus has no such counter (virtual, a non-Linux kernel)."""
    sock = _receive_socket(bus)
    if sock is None:
        return None
    try:
        info = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * _MEMINFO_FIELDS)
    except OSError:
        return None
    if len(info) < 4 * _MEMINFO_FIELDS:
        return None
    return int(struct.unpack_from(f"{_MEMINFO_FIELDS}I", info)[-1])
