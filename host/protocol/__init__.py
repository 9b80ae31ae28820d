"""The slipsense CAN protocol as seen from Python.

Frame layouts live only in ``slipsense.dbc`` (next to this file); this module loads it with cantools
and adds the two things a DBC cannot express: the CRC-8 check value and the alive counter.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache
from importlib import resources
from pathlib import Path

import cantools
from cantools.database.can import Database, Message
from crccheck.crc import Crc8SaeJ1850

DBC_PATH = Path(str(resources.files(__name__).joinpath("slipsense.dbc")))

# Frames whose Crc/Counter signals protect data that control depends on.
CHECKED_FRAMES = ("LEG_COMMAND", "TIMING_BIAS_COMMAND", "APEX_ESTIMATE", "APEX_PREDICTION",
                  "TIMING_BIAS")
COUNTER_MODULO = 16

def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected (check 0x4B)."""
    return int(Crc8SaeJ1850.calc(data))


def frame_check_value(frame_id: int, data: bytes) -> int:
    """Check value of a checked frame: CRC over the identifier (2 bytes LE) and data bytes 0..6."""
    if len(data) != 8:
        raise ValueError(f"checked frames are 8 bytes long, got {len(data)}")
    return crc8_sae_j1850(bytes((frame_id & 0xFF, (frame_id >> 8) & 0xFF)) + bytes(data[:7]))


@cache
def database() -> Database:
    """The project's DBC, loaded once."""
    return cantools.database.load_file(str(DBC_PATH), strict=True)


def message(name_or_id: str | int) -> Message:
    db = database()
    if isinstance(name_or_id, int):
        return db.get_message_by_frame_id(name_or_id)
    return db.get_message_by_name(name_or_id)


def encode(name: str, signals: Mapping[str, float], counter: int | None = None) -> bytes:
    """Encode a frame through the DBC; checked frames get their Counter and Crc filled in."""
    msg = message(name)
    values = dict(signals)
    if name in CHECKED_FRAMES:
        if counter is None:
            raise ValueError(f"{name} is a checked frame: pass its alive counter")
        values["Counter"] = counter % COUNTER_MODULO
        values["Crc"] = 0
    data = bytearray(msg.encode(values, strict=True))
    if name in CHECKED_FRAMES:
        data[7] = frame_check_value(msg.frame_id, bytes(data))
    return bytes(data)


def check_ok(frame_id: int, data: bytes) -> bool:
    """True when a checked frame's Crc matches; frames without a check value always pass."""
    msg = message(frame_id)
    if msg.name not in CHECKED_FRAMES:
        return True
    return len(data) == 8 and data[7] == frame_check_value(frame_id, data)


def choices(frame: str, signal: str) -> dict[str, int]:
    """A signal's VAL_ table as name -> value: what each state or status bit means is written
    once, in the DBC, and read from here (the firmware uses the names cantools generates)."""
    table = message(frame).get_signal_by_name(signal).choices
    if not table:
        raise KeyError(f"{frame}.{signal} has no VAL_ table in {DBC_PATH.name}")
    return {str(name): int(value) for value, name in table.items()}


def status_bit(name: str) -> int:
    """One bit of APEX_ESTIMATE.Status (and APEX_PREDICTION.Status), by its DBC name."""
    return choices("APEX_ESTIMATE", "Status")[name]
