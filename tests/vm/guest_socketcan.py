"""Runs inside the micro-VM: a python-can SocketCAN round trip on vcan0 through protocol.bus.

Prints a JSON report on stdout; tests/vm/test_vm_vcan.py asserts on it on the host side.
"""

from __future__ import annotations

import json

import can

from slipsense.host.protocol.bus import default_bus_spec, open_bus

# (arbitration id, extended, data): a standard and an extended frame, full and empty payloads.
FRAMES = [(0x180, False, bytes(range(8))), (0x1ABCDE0, True, b"\x5a\xa5"), (0x300, False, b"")]


def main() -> None:
    report: dict[str, object] = {"default_bus_spec": default_bus_spec(), "received": []}
    with open_bus("socketcan:vcan0") as tx, open_bus("socketcan:vcan0") as rx:
        report["bus_class"] = type(tx).__name__
        for arb, ext, data in FRAMES:
            tx.send(can.Message(arbitration_id=arb, is_extended_id=ext, data=data))
            got = rx.recv(timeout=5.0)
            report["received"].append(
                None
                if got is None
                else {
                    "id": got.arbitration_id,
                    "extended": got.is_extended_id,
                    "data": got.data.hex(),
                }
            )
        # open_bus's default: a bus does not hear its own frames.
        report["own_frame_heard"] = tx.recv(timeout=0.2) is not None
    print(json.dumps(report))


if __name__ == "__main__":
    main()
