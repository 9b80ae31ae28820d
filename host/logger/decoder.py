"""Decode CAN logs through the DBC into a table of physical values, plus a list of rejects.

One row per accepted frame: ``t`` (seconds since the first frame), ``timestamp`` (the receive
time the log holds), ``frame`` and ``frame_id``, then one column per DBC signal named
``FRAME.Signal`` (empty where the row is another frame). Rejected frames and log damage go to a
second table with their kind and reason (host.protocol.framecheck.KINDS); nothing stops the decoder.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from slipsense import progress as progress_bar
from slipsense.host import protocol
from slipsense.host.logger.logread import LogDamage, LogFrame, read_log
from slipsense.host.protocol.framecheck import KINDS, FrameChecker, GapCounts

BASE_COLUMNS = ("t", "timestamp", "frame", "frame_id")
REJECT_COLUMNS = ("where", "timestamp", "frame_id", "dlc", "data", "kind", "reason")


def signal_columns() -> list[str]:
    """Every DBC signal as FRAME.Signal, frames by identifier, signals in DBC order."""
    db = protocol.database()
    return [f"{m.name}.{s.name}" for m in sorted(db.messages, key=lambda m: m.frame_id)
            for s in m.signals]


@dataclass
class DecodeResult:
    rows: list[dict[str, object]] = field(default_factory=list)
    rejects: list[dict[str, object]] = field(default_factory=list)
    counts: Counter[str] = field(default_factory=Counter)
    gaps: GapCounts = field(default_factory=GapCounts)
    frames_read: int = 0

    def summary(self) -> str:
        parts = [f"{self.frames_read} frames read, {len(self.rows)} decoded, "
                 f"{len(self.rejects)} rejects"]
        parts += [f"{k}: {self.counts[k]}" for k in KINDS if self.counts[k]]
        if gaps := self.gaps.text():
            parts.append(gaps)
        return "; ".join(parts)


def _fmt(value: float | int) -> str:
    return str(value) if isinstance(value, int) else f"{value:.10g}"


# A timestamp that leaves its neighbours by more than this and comes back is a damaged byte in
# that line, not a gap in the recording (a real gap stays: the frames after it agree with it).
TIMESTAMP_JUMP_S = 3600.0


def _damaged_timestamps(frames: list[LogFrame]) -> set[int]:
    """Indices of frames whose timestamp is not finite, or jumps away from its neighbours (the
    last good one before and the next one after; at the start, the next two) while they agree."""
    ts = [f.msg.timestamp for f in frames]
    bad: set[int] = set()
    prev: float | None = None
    for i, t in enumerate(ts):
        if not math.isfinite(t):
            bad.add(i)
            continue
        ahead = [x for x in ts[i + 1:i + 3] if math.isfinite(x)]
        if prev is None:
            pair = (ahead[0], ahead[1]) if len(ahead) == 2 else None
        else:
            pair = (prev, ahead[0]) if ahead else None
        if pair is not None and abs(pair[0] - pair[1]) <= TIMESTAMP_JUMP_S \
                and abs(t - pair[0]) > TIMESTAMP_JUMP_S:
            bad.add(i)
            continue
        prev = t
    return bad


def decode_frames(items: Iterable[LogFrame | LogDamage]) -> DecodeResult:
    """Decode a stream of frames (and damage reports) as read_log yields them. A frame whose
    timestamp is damaged (not finite, or a jump its neighbours do not share) is rejected as a
    garbled line, so one bad byte costs that frame only."""
    checker = FrameChecker()
    result = DecodeResult(counts=checker.counts, gaps=checker.gaps)
    items = list(items)
    frames = [it for it in items if isinstance(it, LogFrame)]
    damaged = {id(frames[i]) for i in _damaged_timestamps(frames)}
    t0: float | None = None
    for item in items:
        if isinstance(item, LogFrame) and id(item) in damaged:
            result.frames_read += 1
            checker.counts["garbled_line"] += 1
            result.rejects.append({"where": item.where, "kind": "garbled_line",
                                   "timestamp": f"{item.msg.timestamp:.6f}",
                                   "reason": f"damaged timestamp {item.msg.timestamp!r}: not "
                                             "finite, or far from the frames around it"})
            continue
        if isinstance(item, LogDamage):
            checker.counts[item.kind] += 1
            result.rejects.append({"where": item.where, "kind": item.kind,
                                   "reason": item.reason})
            continue
        msg = item.msg
        result.frames_read += 1
        if t0 is None:
            t0 = msg.timestamp
        check = checker.check(msg)
        for p in check.problems:
            result.rejects.append({
                "where": item.where, "timestamp": f"{msg.timestamp:.6f}",
                "frame_id": f"0x{msg.arbitration_id:03X}", "dlc": msg.dlc,
                "data": bytes(msg.data).hex(), "kind": p.kind, "reason": p.reason})
        if check.signals is None or check.frame is None:
            continue
        row: dict[str, object] = {
            "t": f"{msg.timestamp - t0:.6f}", "timestamp": f"{msg.timestamp:.6f}",
            "frame": check.frame.name, "frame_id": f"0x{check.frame.frame_id:03X}"}
        name = check.frame.name
        row.update({f"{name}.{k}": _fmt(v) for k, v in check.signals.items()})
        result.rows.append(row)
    return result


def decode_files(paths: Sequence[Path], progress: bool = True) -> DecodeResult:
    """Decode logs in the given order (rotated parts oldest first) as one recording."""
    def items() -> Iterable[LogFrame | LogDamage]:
        for p in paths:
            if not p.is_file():
                raise ValueError(f"{p}: no such log file")
            yield from read_log(p)
    bar = progress_bar.bar(items(), unit=" frames", desc="decode", leave=False, show=progress)
    return decode_frames(bar)


def rejects_path(out: Path) -> Path:
    """run.csv (or run.parquet) -> run.rejects.csv, next to the decoded table."""
    return out.with_name(out.stem + ".rejects.csv")


def write_csv(result: DecodeResult, out: Path, inputs: tuple[Path, ...] = ()) -> Path | None:
    """Write the decoded table to ``out`` and the rejects next to it; returns the rejects path
    (None when ``out`` is `-`, stdout: no rejects file). Each file is complete or not written
    (slipsense.outputs); an input is never overwritten."""
    from slipsense.outputs import is_stdout, output_file

    columns = list(BASE_COLUMNS) + signal_columns()
    with output_file(out, "w", inputs, newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, lineterminator="\n")
        w.writeheader()
        w.writerows(result.rows)
    return None if is_stdout(out) else _write_rejects(result, out, inputs)


def _write_rejects(result: DecodeResult, out: Path, inputs: tuple[Path, ...] = ()) -> Path:
    from slipsense.outputs import output_file

    rej = rejects_path(out)
    with output_file(rej, "w", inputs, newline="") as f:
        w = csv.DictWriter(f, fieldnames=REJECT_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(result.rejects)
    return rej


def write_parquet(result: DecodeResult, out: Path, inputs: tuple[Path, ...] = ()) -> Path:
    """The same table as Parquet (needs pyarrow); rejects still go to a CSV next to it."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ValueError("writing .parquet needs pyarrow, which is not installed "
                         "(pip install pyarrow), or write .csv") from None
    columns = list(BASE_COLUMNS) + signal_columns()
    table = pa.table({c: [r.get(c) for r in result.rows] for c in columns})
    from slipsense.outputs import output_file

    with output_file(out, "wb", inputs) as f:
        pq.write_table(table, f)
    return _write_rejects(result, out, inputs)
