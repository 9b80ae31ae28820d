"""Write the seed corpus of the fuzz harnesses (firmware/fuzz/corpus/<harness>/seed-*).

Each seed is a well-formed input in the harness's byte format (see the top comment of each
fuzz_<harness>.c): real strides, valid leg commands, datagrams as python-can writes them, model
inputs inside and at the edges of the trained region. The fuzzer mutates from there.
Run: .venv/bin/python firmware/fuzz/make_seeds.py
"""

from __future__ import annotations

import struct
from pathlib import Path

import can
from can.interfaces.udp_multicast.utils import pack_message

from slipsense.host.protocol import encode

CORPUS = Path(__file__).resolve().parent / "corpus"
LEG_COMMAND = 0x100


def node_header(debounce_ms: int, stuck_code: int, heartbeat_ms: int, refuse: int,
                start_us: int) -> bytes:
    """fuzz_node.c's config bytes, the send-refusal mask and the start time."""
    cfg = debounce_ms | (stuck_code << 4) | ((heartbeat_ms - 1) << 8)
    return struct.pack("<HII", cfg, refuse, start_us & 0xFFFFFFFF)


FUZZ_BOOT_ID = 0xA5  # the harnesses' node (firmware/fuzz/fuzz_node.c)


def leg_command(phi: float, leg: float, counter: int) -> bytes:
    """A LEG_COMMAND op of fuzz_can_rx (op 0, selector 0, length 8), check value from the host."""
    data = encode("LEG_COMMAND", {"PhiTd": phi, "LegLengthTd": leg, "Stride": 0,
                                  "BootId": FUZZ_BOOT_ID}, counter)
    return bytes((0, 0, 8)) + data


def bias_command(action: int, bias_s: float, counter: int, boot_id: int = FUZZ_BOOT_ID) -> bytes:
    """A TIMING_BIAS_COMMAND op of fuzz_can_rx (op 0, selector 32, length 8)."""
    data = encode("TIMING_BIAS_COMMAND", {"Action": action, "BiasSum": bias_s,
                                          "BootId": boot_id}, counter)
    return bytes((0, 32, 8)) + data


def can_rx_seeds() -> dict[str, bytes]:
    stride = b""
    for _ in range(3):  # touchdown after 400 ms of flight, liftoff after 200 ms of stance
        stride += bytes((3,)) + struct.pack("<H", 25000) + bytes((3,)) + struct.pack("<H", 12500)
    cmds = b"".join(leg_command(1.9, 0.9, c) for c in (1, 2, 3))
    others = (bytes((2, 2)) + struct.pack("<H", 0x123) + bytes((8,)) + bytes(8)  # unknown id
              + bytes((1, 1, 5)) + bytes((8,)) + bytes(8)  # a DBC frame the node ignores
              + bytes((0, 4, 12)) + bytes(8))  # a LEG_COMMAND with length byte 12
    poll = bytes((6,)) + struct.pack("<I", 150000)
    return {
        "commands_strides": node_header(5, 7, 100, 0, 1000) + cmds + stride + poll,
        "wrap_dropped_tx": node_header(5, 7, 100, 0x55555555, -300000) + stride + cmds + stride,
        "bad_frames": node_header(5, 7, 10, 0, 0) + others + poll + leg_command(3.1415, 6.5, 1),
        "bias_commands": node_header(5, 7, 100, 0, 1000) + cmds + stride
        + b"".join(bias_command(a, v, c) for c, (a, v) in
                   enumerate(((0, 0), (2, 0), (2, 0), (1, 0), (4, 0.0015), (3, 0)), start=1))
        + bias_command(4, -0.002, 6) + bias_command(3, 0, 7, boot_id=FUZZ_BOOT_ID ^ 1)
        + stride + poll,
    }


Edge = tuple[int, bool, bool]  # step_us, closed, hold in the ring (no poll after it)
POLL = (-1, False, False)  # a marker: a poll 1 s later


def contact_ops(events: list[Edge]) -> bytes:
    """fuzz_contact.c ops: edges as op 1 (2-byte step x 16 us), POLL as op 3 (x 64 us)."""
    out = b""
    for step, closed, hold in events:
        if step < 0:
            out += bytes((3,)) + struct.pack("<H", 1_000_000 // 64)
            continue
        op = 1 | (4 if closed else 0) | (8 if hold else 0)
        out += bytes((op,)) + struct.pack("<H", step // 16)
    return out


def contact_seeds() -> dict[str, bytes]:
    run = [(400000, True, False), (200000, False, False)] * 4
    bounce = [(400000, True, False), (2000, False, False), (1000, True, False),
              (200000, False, False)] * 2
    missing = run[:2] + [(400000, False, False)] + run
    burst = [(300000, k % 2 == 0, True) for k in range(40)]
    stuck = run[:3] + [POLL, POLL] + run
    return {
        "strides": node_header(5, 7, 100, 0, 0) + contact_ops(run),
        "wrap": node_header(5, 7, 100, 0, -500000) + contact_ops(run),
        "bounce": node_header(5, 7, 100, 0, 0) + contact_ops(bounce),
        "missing": node_header(5, 7, 100, 0, 0) + contact_ops(missing),
        "ring_overflow": node_header(5, 7, 100, 0, 0) + contact_ops(burst) + contact_ops(run),
        "stuck": node_header(5, 3, 100, 3, 0) + contact_ops(stuck),
    }


def mlp_seeds() -> dict[str, bytes]:
    typical7 = (400000, 150000, 19000, 9000, 150000, 19000, 9000)
    typical4 = typical7[:4] + (0, 0, 0)
    return {
        "default_typical": bytes((0,)) + struct.pack("<7i", *typical7),
        "four_input_typical": bytes((1,)) + struct.pack("<7i", *typical4),
        "extremes": bytes((0,)) + struct.pack("<7i", -2**31, 2**31 - 1, 0, -1, 2**31 - 1, 1,
                                              -2**31),
    }


def selfcal_header(model: int, frozen: bool, initial_us: int, window: int, clip: int,
                   noise: int, deadband: int = 0) -> bytes:
    """fuzz_selfcal.c's config byte, start bias, window, clip, noise and deadband."""
    return bytes((model | (4 if frozen else 0),)) + struct.pack(
        "<iHHHH", initial_us, window - 1, clip - 1, noise, deadband)


def selfcal_stride(raw: tuple[int, ...], usable: bool = True) -> bytes:
    return bytes((0 | (4 if usable else 0),)) + struct.pack("<7i", *raw)


def selfcal_drift(delta_us: int, usable: bool = True) -> bytes:
    """The previous stride again, with t_flight + delta and t_stance - delta."""
    return bytes((8 | (4 if usable else 0),)) + struct.pack("<h", delta_us)


def selfcal_command(action: int, value: int = 0) -> bytes:
    op = bytes((2 | (action << 2),))
    return op + (struct.pack("<i", value) if action == 4 else b"")


def selfcal_seeds() -> dict[str, bytes]:
    typical = (400000, 150000, 19000, 9000, 150000, 19000, 9000)
    biased = (402500, 147500, 19000, 9000, 147500, 19000, 9000)  # 2.5 ms of bias
    drift = b"".join(selfcal_drift(d) for d in (40, -25, 10, 0, -60, 35) * 4)
    updates = b"".join(bytes((1 | 4,)) + struct.pack("<i", e)
                       for e in (300, -299, 32767, -32768, 2**31 - 1, -2**31, 0, 1))
    commands = b"".join(selfcal_command(a, v) for a, v in
                        ((2, 0), (1, 0), (4, 1234), (0, 0), (3, 0), (4, -2**31), (1, 0)))
    extremes = (-2**31, 2**31 - 1, 0, -1, 2**31 - 1, 1, -2**31)
    correct = bytes((3, 255)) + struct.pack("<7i", *extremes)
    return {
        "learning_drift": selfcal_header(1, False, 0, 16, 5000, 300, 150) + selfcal_stride(biased)
        + drift + selfcal_stride(biased, usable=False) + drift,
        "default_strides": selfcal_header(0, False, -800, 64, 3000, 300)
        + selfcal_stride(typical) + selfcal_stride(biased) + drift,
        "commands": selfcal_header(1, True, 1500, 8, 1000, 200) + updates + commands + updates
        + selfcal_stride(biased) + drift,
        "four_input": selfcal_header(2, False, 700, 1, 1, 0) + selfcal_stride(typical)
        + commands + correct,
        "extremes": selfcal_header(1, False, 2**31 - 1, 1024, 32767, 32767)
        + selfcal_stride(extremes) + correct + updates + selfcal_stride(extremes),
    }


def msgpack_seeds() -> dict[str, bytes]:
    frames = {
        "leg_command": can.Message(arbitration_id=LEG_COMMAND, data=bytes(range(8)),
                                   is_extended_id=False, timestamp=12.5),
        "empty": can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        "extended": can.Message(arbitration_id=0x1ABCDE, data=b"\x01\x02", is_extended_id=True),
        "remote": can.Message(arbitration_id=0x10, is_remote_frame=True, is_extended_id=False),
    }
    return {name: pack_message(m) for name, m in frames.items()}


def main() -> None:
    sets = {"can_rx": can_rx_seeds(), "contact": contact_seeds(), "mlp": mlp_seeds(),
            "msgpack": msgpack_seeds(), "selfcal": selfcal_seeds()}
    for harness, seeds in sets.items():
        d = CORPUS / harness
        d.mkdir(parents=True, exist_ok=True)
        for name, blob in seeds.items():
            (d / f"seed-{name}").write_bytes(blob)
        print(f"{d}: {len(seeds)} seeds")


if __name__ == "__main__":
    main()
