"""SimTimeStamps: frames carry the lockstep run's simulated time, across the 32-bit wrap."""

from __future__ import annotations

import can

from slipsense.host import protocol
from slipsense.host.logger.simtime import SimTimeStamps

CLOCK = protocol.message("SIM_CLOCK").frame_id
EDGE = protocol.message("SIM_CONTACT_EDGE").frame_id


def _frame(fid: int, t_us: int | None = None, wall: float = 0.0) -> can.Message:
    data = (t_us % 2**32).to_bytes(4, "little") + bytes(4) if t_us is not None else bytes(8)
    return can.Message(arbitration_id=fid, data=data, timestamp=wall, is_extended_id=False)


def test_frames_take_the_latest_simulated_time_from_the_first_frames_wall_time():
    stamp = SimTimeStamps()
    wall0 = 1_700_000_000.0
    got = [stamp(_frame(0x300, wall=wall0)).timestamp,            # before any time frame
           stamp(_frame(CLOCK, 1_000_000, wall0 + 0.001)).timestamp,
           stamp(_frame(0x180, wall=wall0 + 0.002)).timestamp,     # between time frames
           stamp(_frame(EDGE, 1_250_000, wall0 + 0.003)).timestamp,
           stamp(_frame(CLOCK, 3_000_000, wall0 + 0.004)).timestamp]
    assert [round(t - wall0, 6) for t in got] == [0.0, 0.0, 0.0, 0.25, 2.0]


def test_the_32_bit_wrap_keeps_time_going_forward_and_a_step_back_holds_it():
    stamp = SimTimeStamps()
    times = [2**32 - 200_000, 2**32 - 100_000, 0, 100_000, 50_000]  # wrap, then a step back
    got = [stamp(_frame(CLOCK, t)).timestamp for t in times]
    assert [round(t, 6) for t in got] == [0.0, 0.1, 0.2, 0.3, 0.3]


def test_the_original_frame_is_left_as_it_was():
    msg = _frame(CLOCK, 5_000_000, 123.0)
    stamped = SimTimeStamps()(msg)
    assert msg.timestamp == 123.0 and stamped.data == msg.data
