"""The frames hard-coded in the C unit tests (firmware/tests/test_app.c, lines "py: NAME {signals}
counter=N") are what host.protocol.encode gives today: the C tests check the firmware's packing,
unpacking and check value against them, so C and Python agree on every byte."""

from __future__ import annotations

import json
import re

import pytest

from slipsense.binaries import source_root
from slipsense.host import protocol

ROOT = source_root()
C_TEST = ROOT / "firmware" / "tests" / "test_app.c"
_ENTRY = re.compile(
    r"/\* py: (\w+) (\{.*?\}) counter=(\d+) \*/\s*"
    r"static const uint8_t (\w+)\[8\] = \{([^}]*)\};"
)


def entries() -> list[tuple[str, str, dict[str, float], int, bytes]]:
    found = []
    for frame, signals, counter, name, data in _ENTRY.findall(C_TEST.read_text()):
        values = bytes(int(v, 16) for v in data.split(","))
        found.append((name, frame, json.loads(signals), int(counter), values))
    return found


def test_the_c_test_has_frames_of_both_directions() -> None:
    frames = {e[1] for e in entries()}
    assert {"LEG_COMMAND", "APEX_ESTIMATE"} <= frames


@pytest.mark.parametrize("entry", entries(), ids=lambda e: e[0])
def test_c_constant_equals_python_encoding(entry: tuple) -> None:
    name, frame, signals, counter, data = entry
    assert protocol.encode(frame, signals, counter=counter) == data, (
        f"{name} in firmware/tests/test_app.c no longer matches slipsense.host.protocol.encode"
    )
    assert protocol.check_ok(protocol.message(frame).frame_id, data)
