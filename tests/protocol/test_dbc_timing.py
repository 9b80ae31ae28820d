"""Each frame's timing in the DBC (GenMsgCycleTime, GenMsgSendType, as CANdb++, cantools,
canmatrix and asammdf read them) is what the senders do: the heartbeat frames cycle at the
firmware's heartbeat period (SS_APP_DEFAULT_HEARTBEAT_US in ss_app.h), SIM_CLOCK at the
simulator's default tick, every other frame is an event. Read from the sources, never retyped."""

from __future__ import annotations

import re

import pytest

from slipsense.binaries import source_root
from slipsense.hil_sim.sil.scenario import Clock
from slipsense.host import protocol

ROOT = source_root()
HEARTBEAT_FRAMES = ("NODE_STATUS", "NODE_COUNTERS", "NODE_RX", "NODE_IDENTITY")


def _heartbeat_ms() -> int:
    header = (ROOT / "firmware" / "core" / "include" / "ss_app.h").read_text()
    m = re.search(r"#define SS_APP_DEFAULT_HEARTBEAT_US\s+\(?(\d+)u?\)?", header)
    assert m, "SS_APP_DEFAULT_HEARTBEAT_US is not a plain number in ss_app.h"
    us = int(m[1])
    assert us % 1000 == 0, us  # GenMsgCycleTime is whole milliseconds
    return us // 1000


@pytest.mark.parametrize("name", HEARTBEAT_FRAMES)
def test_heartbeat_frames_cycle_at_the_firmware_heartbeat(name: str) -> None:
    msg = protocol.message(name)
    assert msg.send_type == "Cyclic"
    assert msg.cycle_time == _heartbeat_ms() == 100


def test_sim_clock_cycles_at_the_default_tick() -> None:
    msg = protocol.message("SIM_CLOCK")
    assert msg.send_type == "Cyclic"
    assert msg.cycle_time == round(Clock().tick_s * 1000)


def test_every_frame_has_a_send_type() -> None:
    """Set on each frame, not the default (NoMsgSendType): a frame added without one fails."""
    cyclic = set()
    for msg in protocol.database().messages:
        assert msg.send_type in ("Cyclic", "Event"), msg.name
        assert (msg.send_type == "Cyclic") == (msg.cycle_time is not None), msg.name
        if msg.send_type == "Cyclic":
            cyclic.add(msg.name)
    assert cyclic == {*HEARTBEAT_FRAMES, "SIM_CLOCK"}


def test_the_generated_codec_has_the_cycle_times() -> None:
    header = (ROOT / "firmware" / "gen" / "slipsense.h").read_text()
    found = {m[1]: int(m[2]) for m in
             re.finditer(r"#define SLIPSENSE_(\w+)_CYCLE_TIME_MS \((\d+)u\)", header)}
    assert found == {msg.name: msg.cycle_time for msg in protocol.database().messages
                     if msg.cycle_time is not None}


def test_canmatrix_reads_the_same_timing() -> None:
    formats = pytest.importorskip("canmatrix.formats")
    matrix = formats.loadp_flat(str(protocol.DBC_PATH))
    for msg in protocol.database().messages:
        frame = matrix.frame_by_name(msg.name)
        assert frame is not None and frame.arbitration_id.id == msg.frame_id, msg.name
        assert frame.cycle_time == (msg.cycle_time or 0), msg.name
        assert frame.attribute("GenMsgSendType", db=matrix) == msg.send_type, msg.name
