"""The frames the C unit tests compare against (firmware/tests/test_frames.h) are what
host.protocol.encode gives today: the header is written by firmware/tests/make_test_frames.py,
and a header that drifted from the Python protocol (or was edited by hand) fails here."""

from __future__ import annotations

import importlib.util
import re

from slipsense.binaries import source_root
from slipsense.host import protocol

ROOT = source_root()
HEADER = ROOT / "firmware" / "tests" / "test_frames.h"
_spec = importlib.util.spec_from_file_location(
    "make_test_frames", ROOT / "firmware" / "tests" / "make_test_frames.py")
assert _spec is not None and _spec.loader is not None
make_test_frames = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_test_frames)


def test_the_committed_header_is_what_the_generator_writes():
    assert HEADER.read_text() == make_test_frames.render(), (
        "firmware/tests/test_frames.h is stale: run .venv/bin/python "
        "firmware/tests/make_test_frames.py")


def test_the_frames_cover_both_directions_and_carry_right_check_values():
    frames = {f[1] for f in make_test_frames.FRAMES}
    assert {"LEG_COMMAND", "APEX_ESTIMATE", "TIMING_BIAS_COMMAND", "TIMING_BIAS"} <= frames
    for name, frame, signals, counter in make_test_frames.FRAMES:
        data = protocol.encode(frame, signals, counter=counter)
        msg = protocol.message(frame)
        assert protocol.check_ok(msg.frame_id, data), name
        decoded = msg.decode(data, decode_choices=False)
        for key, value in signals.items():
            assert abs(float(decoded[key]) - value) < 1e-3, (name, key)
    # TIMING_BIAS both ways: a learned sum below the model's floor, and one above it
    implausible = {f[2]["Implausible"] for f in make_test_frames.FRAMES if f[1] == "TIMING_BIAS"}
    assert implausible == {0, 1}


def test_the_c_test_uses_every_generated_frame():
    c_test = (ROOT / "firmware" / "tests" / "test_app.c").read_text()
    assert '#include "test_frames.h"' in c_test
    for name, *_ in make_test_frames.FRAMES:
        assert re.search(rf"\b{name}\b", c_test), f"{name} is generated but unused"
    assert not re.search(r"static const uint8_t k_\w+_py\w*\[8\] = \{", c_test)
