"""Per-frame checks against the DBC: what the decoder rejects and the live view counts.

Every frame gets, in this order: error frame, unknown identifier, wrong length, bad check value
(slipsense.host.protocol.check_ok), out-of-range signal (cantools' physical value against the DBC's
[min|max]), and the alive counter. The first five reject a frame, and a rejected frame counts as
not received for the counter. A counter that does not step by 1 mod 16 is reported and the frame
kept: its data are valid, the event is what matters.

A 4-bit counter cannot see 16 frames lost in a row. Wider counts bound that: NODE_STATUS.Uptime
says how many heartbeats went by (so a wrap there is counted exactly, into `lost`), and the node's
per-stride frames (ONE_PER_STRIDE) come at most once per stride, so their 8-bit Stride tells a
burst of losses from a late frame and bounds what a wrap could hide (`may_hide`). Gaps on other
frames have no such bound (`unbounded`).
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
STRIDE_SIGNAL = "Stride"
STRIDE_MODULO = 256
# The node sends these once per stride (at its liftoff), so their Stride bounds a counter wrap.
ONE_PER_STRIDE = ("APEX_ESTIMATE", "APEX_PREDICTION", "PHASE_TIMING")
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
    lost_in_wraps: int = 0  # of lost: the ones only NODE_STATUS.Uptime showed (a wrapped counter)
    may_hide: int = 0  # at most this many more, hidden by wraps on frames with a Stride
    unbounded: int = 0  # gaps on frames without a wider count: each could hide 16 more per wrap

    def text(self) -> str:
        """One phrase for a summary ("" when there is nothing to say)."""
        if not (self.lost or self.duplicated or self.out_of_order or self.may_hide):
            return ""
        text = (f"counter gaps: {self.lost} lost, {self.duplicated} duplicated, "
                f"{self.out_of_order} out of order")
        if self.lost_in_wraps:
            text += (f" ({self.lost_in_wraps} of the lost behind a wrapped 4-bit counter, "
                     "counted from NODE_STATUS.Uptime)")
        if self.may_hide:
            text += f"; wrapped counters may hide up to {self.may_hide} more (bound from Stride)"
        if self.unbounded:
            text += (f"; {self.unbounded} gaps on frames with no wider count, where a wrapped "
                     "counter could hide 16 more each")
        return text


@dataclass
class FrameChecker:
    """Stateful checker: keeps the last alive counter seen per frame identifier."""

    db: Database = field(default_factory=protocol.database)
    counts: Counter[str] = field(default_factory=Counter)
    gaps: GapCounts = field(default_factory=GapCounts)
    _last_counter: dict[int, int] = field(default_factory=dict)
    _last_wide: dict[int, int] = field(default_factory=dict)  # last Stride / Uptime (ms) per id
    _heartbeat_ms: int | None = None  # the smallest Uptime step between consecutive heartbeats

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
        self._last_wide.clear()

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
        fid = frame.frame_id
        last = self._last_counter.get(fid)
        wide = _wide_count(frame, signals)
        last_wide = self._last_wide.get(fid)
        if wide is not None:
            self._last_wide[fid] = wide
        if last is None:
            self._last_counter[fid] = now
            return None
        step = (now - last) % protocol.COUNTER_MODULO
        elapsed = None if wide is None or last_wide is None else \
            self._elapsed(frame, step, wide - last_wide)
        if elapsed is not None and elapsed >= 1 and (elapsed - step) % protocol.COUNTER_MODULO == 0:
            if elapsed == 1:
                self._last_counter[fid] = now
                return None
            self.gaps.lost += elapsed - 1  # the heartbeats' own clock says how many went by
            self.gaps.lost_in_wraps += elapsed - max(step, 1)
            self._last_counter[fid] = now
            return Problem("counter_gap", f"{frame.name} Counter {last} -> {now}, Uptime "
                           f"+{elapsed} heartbeats: {elapsed - 1} lost")
        by_stride = _stride_losses(frame, step, wide, last_wide)
        if by_stride is not None:  # a burst of losses, bounded by the Stride
            lost, hidden = by_stride
            self.gaps.lost += lost
            self.gaps.may_hide += hidden
            self._last_counter[fid] = now
            if not (lost or hidden):
                return None
            more = f"a wrapped counter may hide up to {hidden} more" if hidden else ""
            return Problem("counter_gap", f"{frame.name} Counter {last} -> {now}: "
                           + ", ".join(w for w in (f"{lost} lost" if lost else "", more) if w))
        if step == 1:
            self._last_counter[fid] = now
            return None
        if wide is None:
            self.gaps.unbounded += 1
        if step == 0:
            self.gaps.duplicated += 1
            what = "duplicated"
        elif step <= _MAX_LOST_STEP:
            self.gaps.lost += step - 1
            self._last_counter[fid] = now
            what = f"{step - 1} lost"
        else:  # a late frame: keep the newest counter so the next in-order frame passes
            self.gaps.out_of_order += 1
            what = "out of order"
        return Problem("counter_gap", f"{frame.name} Counter {last} -> {now}: {what}")

    def _elapsed(self, frame: DbcMessage, step: int, wide_step: int) -> int | None:
        """Heartbeats between two NODE_STATUS frames from their Uptime (None: not a heartbeat, or
        the period is not known yet)."""
        if frame.name != "NODE_STATUS" or wide_step <= 0:
            return None
        if step == 1 and (self._heartbeat_ms is None or wide_step < self._heartbeat_ms):
            self._heartbeat_ms = wide_step
        if self._heartbeat_ms is None:
            return None
        return round(wide_step / self._heartbeat_ms)


def _stride_losses(frame: DbcMessage, step: int, wide: int | None,
                   last_wide: int | None) -> tuple[int, int] | None:
    """For a once-per-stride frame whose Stride went ahead by d: the fewest frames lost that the
    counter step allows, and how many more (whole counter wraps) the d - 1 strides between leave
    room for. None where the Stride does not say (another frame, same Stride: a duplicate, or
    behind: a late frame)."""
    if frame.name not in ONE_PER_STRIDE or wide is None or last_wide is None:
        return None
    strides = (wide - last_wide) % STRIDE_MODULO
    fewest = (step - 1) % protocol.COUNTER_MODULO
    if not fewest < strides < STRIDE_MODULO // 2:
        return None
    return fewest, protocol.COUNTER_MODULO * ((strides - 1 - fewest) // protocol.COUNTER_MODULO)


def _wide_count(frame: DbcMessage, signals: dict) -> int | None:
    """The frame's wider count beside its alive counter: Uptime in ms (NODE_STATUS), Stride."""
    if frame.name == "NODE_STATUS" and "Uptime" in signals:
        return int(round(float(signals["Uptime"]) * 1000))
    if frame.name in ONE_PER_STRIDE:
        return int(signals[STRIDE_SIGNAL])
    return None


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
