"""Stamp recorded frames with the simulated time of a lockstep SIL run instead of the wall clock.

In lockstep the robot is the clock master: simulated time exists only in its SIM_CLOCK.SimTime and
SIM_CONTACT_EDGE.EdgeTime frames (32-bit microseconds, wrapping), and the run goes as fast as the
machine allows, so wall-clock stamps squash 80 s of running into a fraction of a second. Here each
frame is stamped with the latest simulated time heard (frames between two time frames share it;
the node answers at the instant of the edge it answers), counted from the wall-clock time of the
first frame, so the file keeps a real date and every tool (can.player, cantools, asammdf) sees the
run's own time axis.
"""

from __future__ import annotations

import copy

import can

from slipsense.host import protocol

_TIME_SIGNAL = {protocol.message("SIM_CLOCK").frame_id: 0,  # SimTime, bits 0..31
                protocol.message("SIM_CONTACT_EDGE").frame_id: 0}  # EdgeTime, bits 0..31
_WRAP = 1 << 32
_US = 1e-6


class SimTimeStamps:
    """Callable: a frame in, the same frame stamped with the run's simulated time out."""

    def __init__(self) -> None:
        self.base: float | None = None  # wall time of the first frame
        self.sim_us = 0  # simulated time since the first time frame, unwrapped
        self._last_raw: int | None = None
        self.time_frames = 0

    def _heard(self, raw: int) -> None:
        if self._last_raw is not None:
            step = (raw - self._last_raw) % _WRAP
            if step < _WRAP // 2:  # forward (a wrap included); a step back keeps the time
                self.sim_us += step
        self._last_raw = raw
        self.time_frames += 1

    def __call__(self, msg: can.Message) -> can.Message:
        if self.base is None:
            self.base = msg.timestamp
        if (msg.arbitration_id in _TIME_SIGNAL and not msg.is_extended_id
                and len(msg.data) >= 4 and not msg.is_remote_frame):
            self._heard(int.from_bytes(bytes(msg.data[:4]), "little"))
        stamped = copy.copy(msg)
        stamped.timestamp = self.base + self.sim_us * _US
        return stamped
