"""Read CAN log files with python-can's readers, surviving damage instead of stopping at it.

Text formats (.log candump -L, .asc, .csv, .trc PEAK) are fed to python-can one line at a time,
so a garbled line is reported with its number and the lines after it still decode; a last line
without its newline is a line the writer never finished (killed mid-write) and is reported as
truncated. A text format may be gzip-compressed (run.log.gz); a compressed file cut short keeps
the frames before the cut and reports truncated_file. Binary formats (.blf, .mf4) decode up to
the first damaged object, which is reported as truncated_file.
"""

from __future__ import annotations

import gzip
import io
import itertools
import logging
import re
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
from can.io.asc import ASCReader
from can.io.canutils import CanutilsLogReader
from can.io.csv import CSVReader
from can.io.trc import TRCReader

TEXT_SUFFIXES = (".log", ".asc", ".csv", ".trc")
BINARY_SUFFIXES = (".blf", ".mf4")
COMPRESSED = ".gz"  # of a text format: run.log.gz
READABLE_SUFFIXES = TEXT_SUFFIXES + BINARY_SUFFIXES + tuple(s + COMPRESSED for s in TEXT_SUFFIXES)
CSV_LOG_HEADER = "timestamp,arbitration_id,extended,remote,error,dlc,data"
# What python-can's ASCReader reads as header (date, base, events, comments) and a triggerblock.
_ASC_HEADER = re.compile(r"^\s*(date\s|base\s|(no\s+)?internal\s+events|//|begin\s+triggerblock)",
                         re.IGNORECASE)
_ASC_EVENTS_LINE = re.compile(r"^\s*(no\s+)?internal\s+events\s+logged", re.IGNORECASE | re.M)
_ASC_DATED = re.compile(r"^\s*(date\s|begin\s+triggerblock)", re.IGNORECASE)
_ASC_EVENT = re.compile(r"^\s*\d+\.\d+")  # a timestamped line: a frame or another event
_ASC_NOT_FRAMES = re.compile(r"^\s*(end\s+triggerblock|\d+\.\d+\s+start of measurement)",
                             re.IGNORECASE)


@dataclass(frozen=True)
class LogFrame:
    msg: can.Message
    where: str  # "file.log:12" (line) or "file.blf#40" (frame index)


@dataclass(frozen=True)
class LogDamage:
    kind: str  # garbled_line, truncated_line or truncated_file
    where: str
    reason: str


def format_suffix(path: Path) -> str:
    """The log format's suffix as python-can reads it: the last one, or the last two for a
    compressed file (".log.gz")."""
    suffixes = [s.lower() for s in Path(path).suffixes]
    if len(suffixes) >= 2 and suffixes[-1] == COMPRESSED:
        return "".join(suffixes[-2:])
    return suffixes[-1] if suffixes else ""


def suffix_of(path: Path) -> str:
    suffix = format_suffix(path)
    if suffix == ".txt":
        raise ValueError(f"{path}: .txt is python-can's printout, which it has no reader for; "
                         "record .log, .asc, .trc, .csv, .blf or .mf4 to decode it later")
    if suffix not in READABLE_SUFFIXES:
        raise ValueError(f"{path}: unknown log format {suffix!r}; readable: "
                         f"{', '.join(READABLE_SUFFIXES)}")
    return suffix


def read_log(path: Path) -> Iterator[LogFrame | LogDamage]:
    """Frames of a log in file order, with damage reported in place."""
    suffix = suffix_of(path)
    if suffix.endswith(COMPRESSED):
        yield from _read_compressed(path, suffix[:-len(COMPRESSED)])
    elif suffix in TEXT_SUFFIXES:
        yield from _read_text(path, suffix)
    else:
        yield from _read_binary(path)


def _read_compressed(path: Path, suffix: str) -> Iterator[LogFrame | LogDamage]:
    """A gzip-compressed text log; a cut or damaged stream ends it with truncated_file."""
    last = f"{path.name}:0"
    try:
        with gzip.open(path, "rt", encoding="utf-8", errors="replace", newline="") as f:
            for item in _read_text_lines(path, suffix, f):
                last = item.where
                yield item
    except (EOFError, OSError, zlib.error) as exc:  # gzip.BadGzipFile is an OSError
        yield LogDamage("truncated_file", last,
                        f"compressed file damaged or cut after {last}: {type(exc).__name__}: "
                        f"{exc}")


class _ShortReadWatch(io.BufferedReader):
    """Notes a read that got fewer bytes than asked for: the file ends inside an object."""

    short = False

    def read(self, size: int | None = -1) -> bytes:
        data = super().read(size)
        if size is not None and size > 0 and 0 < len(data) < size:
            self.short = True
        return data


def _read_binary(path: Path) -> Iterator[LogFrame | LogDamage]:
    n = 0
    watch = None
    try:
        if path.suffix.lower() == ".blf":
            # BLFReader ends quietly at a cut-off container (after the frames it could inflate),
            # so the damage is seen from the short read instead.
            watch = _ShortReadWatch(io.FileIO(path))
            reader = can.BLFReader(watch)
        else:
            reader = can.LogReader(path)
        for msg in reader:
            yield LogFrame(msg, f"{path.name}#{n}")
            n += 1
    except (ImportError, NotImplementedError) as exc:  # python-can's mf4 without asammdf
        raise ValueError(f"{path}: reading {path.suffix} needs an extra package: {exc}") from None
    except Exception as exc:  # every other way a damaged file fails: struct, zlib, parse errors
        yield LogDamage("truncated_file", f"{path.name}#{n}",
                        f"file damaged after frame {n}: {type(exc).__name__}: {exc}")
        return
    finally:
        if watch is not None:
            watch.close()
    if watch is not None and watch.short:
        yield LogDamage("truncated_file", f"{path.name}#{n}",
                        f"file ends inside a BLF object after frame {n}")
    elif watch is not None and reader.file_size > path.stat().st_size:
        # Cut at an object boundary: no short read, but a stopped writer's header has the size.
        yield LogDamage("truncated_file", f"{path.name}#{n}",
                        f"file is {path.stat().st_size} bytes, its header says "
                        f"{reader.file_size}: cut after frame {n}")


def _read_text(path: Path, suffix: str) -> Iterator[LogFrame | LogDamage]:
    with open(path, encoding="utf-8", errors="replace", newline="") as f:
        yield from _read_text_lines(path, suffix, f)


def _read_text_lines(path: Path, suffix: str,
                     f: Iterable[str]) -> Iterator[LogFrame | LogDamage]:
    lines = iter(enumerate(f, start=1))
    header = ""
    if suffix == ".csv":
        first = next(lines, None)
        if first is None:
            return
        if first[1].strip() != CSV_LOG_HEADER:
            raise ValueError(f"{path}:1: not a python-can CSV log (header must be "
                             f"{CSV_LOG_HEADER!r})")
        header = first[1]
    pending: list[tuple[int, str]] = []
    if suffix == ".trc":  # the header: the leading comment lines (version, columns, start)
        for number, line in lines:
            if line.startswith(";") or not line.strip():
                header += line
            else:
                pending.append((number, line))
                break
    if suffix == ".asc":  # the header: every line before the first timestamped one
        for number, line in lines:
            if _ASC_HEADER.match(line) or not line.strip():
                header += line
            elif _ASC_EVENT.match(line) or not line.endswith("\n"):
                pending.append((number, line))
                break
            else:  # a damaged header line costs itself only: python-can's defaults apply
                yield LogDamage("garbled_line", f"{path.name}:{number}",
                                f"line {number}: unreadable ASC header line, ignored: "
                                f"{line.strip()[:60]!r}")
    try:
        parse = _line_parser(suffix, header)
    except ValueError as exc:  # python-can cannot read the ASC date (a damaged header line)
        line = next((n for n, ln in enumerate(header.splitlines(), 1) if _ASC_DATED.match(ln)),
                    1)
        yield LogDamage("garbled_line", f"{path.name}:{line}",
                        f"line {line}: unreadable ASC header date ({exc}); times are "
                        "relative to the measurement start")
        parse = _line_parser(suffix, _undated(header))
    for number, line in itertools.chain(pending, lines):
        where = f"{path.name}:{number}"
        if not line.endswith("\n"):
            if line.strip():
                yield LogDamage("truncated_line", where,
                                f"line {number} ends without a newline: {line[:60]!r}")
            return
        if not line.strip():
            continue
        yield from _parse_line(parse, suffix, line, where, number)


def _undated(header: str) -> str:
    """An ASC header without its date and triggerblock lines (times relative to the start)."""
    return "".join(ln for ln in header.splitlines(keepends=True) if not _ASC_DATED.match(ln))


def _line_parser(suffix: str, header: str) -> Callable[[str], list[can.Message]]:
    """python-can's reader for one line, given the file's header."""
    if suffix == ".log":
        return lambda line: list(CanutilsLogReader(io.StringIO(line)))
    if suffix == ".csv":
        return lambda line: list(CSVReader(io.StringIO(header + line)))
    if suffix == ".trc":
        # TRCReader logs a warning and skips a line it cannot read: that line is reported here
        logging.getLogger("can.io.trc").setLevel(logging.ERROR)
        return lambda line: list(TRCReader(io.StringIO(header + line)))
    # ASC: the start time comes from the header's date/triggerblock lines, read once (parsing
    # the date tries many formats); each line is then read relative to it.
    start_reader = ASCReader(io.StringIO(header), relative_timestamp=False)
    list(start_reader)
    start = start_reader.start_time
    base = _undated(header)
    if not _ASC_EVENTS_LINE.search(base):  # python-can's header ends at this line: without it
        base += "internal events logged\n"  # (damaged), the first frame would be taken as header

    def parse_asc(line: str) -> list[can.Message]:
        msgs = list(ASCReader(io.StringIO(base + line), relative_timestamp=True))
        for m in msgs:
            m.timestamp = m.timestamp + start
        return msgs

    return parse_asc


def _parse_line(parse: Callable[[str], list[can.Message]], suffix: str, line: str, where: str,
                number: int) -> Iterator[LogFrame | LogDamage]:
    try:
        msgs = parse(line)
    except Exception as exc:
        yield LogDamage("garbled_line", where,
                        f"line {number}: {type(exc).__name__}: {exc}: {line.strip()[:60]!r}")
        return
    unread = (suffix == ".asc" and _ASC_EVENT.match(line) and not _ASC_NOT_FRAMES.match(line)) \
        or (suffix == ".trc" and not line.startswith(";"))  # TRCReader skips what it cannot read
    if not msgs and unread:
        yield LogDamage("garbled_line", where,
                        f"line {number}: not a readable frame: {line.strip()[:60]!r}")
    for msg in msgs:
        if not msg.is_remote_frame and not msg.is_error_frame and msg.dlc != len(msg.data):
            # e.g. an odd number of hex digits in a candump line: the line itself is damaged
            yield LogDamage("garbled_line", where, f"line {number}: length {msg.dlc} but "
                            f"{len(msg.data)} data bytes: {line.strip()[:60]!r}")
            continue
        yield LogFrame(msg, where)
