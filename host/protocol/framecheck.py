"""Per-frame checks against the DBC: what the decoder rejects and the live view counts.

Every frame gets, in this order: error frame, unknown identifier, wrong length, bad check value
(slipsense.host.protocol.check_ok), out-of-range signal (cantools' physical value against the DBC's
[min|max]), and the alive counter. The first five reject a frame, and a rejected frame counts as
not received for the counter. A counter that does not step by 1 mod 16 is reported and the frame
kept: its data are valid, the event is what matters.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import can
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from slipsense.host import protocol

# Reject kinds, in the order a report lists them. The last four come from reading the file.
KINDS = (
    "unknown_id",
    "wrong_length",
    "bad_check",
    "out_of_range",
    "counter_gap",
    "error_frame",
    "garbled_line",
    "truncated_line",
    "truncated_file",
)
COUNTER_SIGNAL = "Counter"
# A counter step of 2..8 is read as frames lost; 9..15 as a frame that came back out of order.
_MAX_LOST_STEP = 8


@dataclass(frozen=True)
class Problem:
    kind: str
    reason: str


@dataclass
class CheckResult:
    """The DBC frame (None if unknown), its decoded signals (None if rejected), its problems."""

    frame: DbcMessage | None
    signals: dict[str, float | int] | None
    problems: list[Problem]


@dataclass
class GapCounts:
    lost: int = 0
    duplicated: int = 0
    out_of_order: int = 0


@dataclass
class FrameChecker:
    """Stateful checker: keeps the last alive counter seen per frame identifier."""

    db: Database = field(default_factory=protocol.database)
    counts: Counter[str] = field(default_factory=Counter)
    gaps: GapCounts = field(default_factory=GapCounts)
    _last_counter: dict[int, int] = field(default_factory=dict)

    def check(self, msg: can.Message) -> CheckResult:
        problems = self._reject_reasons(msg)
        frame = None if problems and problems[0].kind in ("unknown_id", "error_frame") else \
            self.db.get_message_by_frame_id(msg.arbitration_id)
        signals = None
        if not problems and frame is not None:
            signals = frame.decode(bytes(msg.data), decode_choices=False, scaling=True)
            problems.extend(_range_problems(frame, signals))
            if problems:
                signals = None
            else:
                gap = self._counter_step(frame, signals)
                if gap is not None:
                    problems.append(gap)
        for p in problems:
            self.counts[p.kind] += 1
        return CheckResult(frame, signals, problems)

    def forget_counters(self) -> None:
        """The sender restarted: its alive counters start over, so no step to the old ones is a
        gap."""
        self._last_counter.clear()

    def _reject_reasons(self, msg: can.Message) -> list[Problem]:
        if msg.is_error_frame:
            return [Problem("error_frame", "CAN error frame")]
        fid = msg.arbitration_id
        frame = None
        if not (msg.is_extended_id or msg.is_remote_frame):
            try:
                frame = self.db.get_message_by_frame_id(fid)
            except KeyError:
                pass
        if msg.is_remote_frame:
            return [Problem("unknown_id", f"remote frame 0x{fid:X}: the DBC has data frames only")]
        if frame is None:
            kind = "extended " if msg.is_extended_id else ""
            return [Problem("unknown_id", f"{kind}identifier 0x{fid:X} is not in the DBC")]
        if len(msg.data) != frame.length:
            return [Problem("wrong_length",
                            f"{frame.name} is {frame.length} bytes, got {len(msg.data)}")]
        if not protocol.check_ok(fid, bytes(msg.data)):
            want = protocol.frame_check_value(fid, bytes(msg.data))
            return [Problem("bad_check",
                            f"{frame.name} Crc 0x{msg.data[7]:02X}, expected 0x{want:02X}")]
        return []

    def _counter_step(self, frame: DbcMessage, signals: dict) -> Problem | None:
        if COUNTER_SIGNAL not in signals:
            return None
        now = int(signals[COUNTER_SIGNAL])
        last = self._last_counter.get(frame.frame_id)
        if last is None:
            self._last_counter[frame.frame_id] = now
            return None
        step = (now - last) % protocol.COUNTER_MODULO
        if step == 1:
            self._last_counter[frame.frame_id] = now
            return None
        if step == 0:
            self.gaps.duplicated += 1
            what = "duplicated"
        elif step <= _MAX_LOST_STEP:
            self.gaps.lost += step - 1
            self._last_counter[frame.frame_id] = now
            what = f"{step - 1} lost"
        else:  # a late frame: keep the newest counter so the next in-order frame passes
            self.gaps.out_of_order += 1
            what = "out of order"
        return Problem("counter_gap", f"{frame.name} Counter {last} -> {now}: {what}")


def _range_problems(frame: DbcMessage, signals: dict) -> list[Problem]:
    out = []
    for sig in frame.signals:
        value = signals[sig.name]
        tol = abs(sig.scale) / 2  # the DBC's limits are on the physical grid
        lo, hi = sig.minimum, sig.maximum
        if (lo is not None and value < lo - tol) or (hi is not None and value > hi + tol):
            out.append(Problem("out_of_range",
                               f"{frame.name}.{sig.name} = {value:g} outside [{lo:g}|{hi:g}]"))
    return out
