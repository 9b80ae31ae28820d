"""`slipsense log`, `slipsense decode`, `slipsense plot`: record, decode and picture the bus.

Handlers import their modules late so `slipsense --help` stays fast.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from slipsense.host.cli import CliError

if TYPE_CHECKING:
    import can

EXIT_INCOMPLETE = 1  # `log` recorded, but the kernel dropped frames before the recorder read them
LOG_FORMATS = ".blf (Vector BLF), .asc (Vector ASCII), .log (candump -L), .csv (python-can), " \
              ".trc (PEAK), .mf4 (needs asammdf); the text ones also gzip-compressed " \
              "(.log.gz, .asc.gz, .csv.gz, .trc.gz)"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "log", help="record the bus to a log file (and/or watch it live)",
        description="Record every frame on the bus with python-can's writers; the format follows "
                    f"the suffix of --out: {LOG_FORMATS}, or .txt (a printout, not read back). "
                    "Ends cleanly on --duration, --frames, "
                    "Ctrl-C or SIGTERM; the file is flushed every 50 ms, so a killed recording "
                    "keeps all but the last 50-100 ms. Frames are received on their own thread, "
                    "so a slow writer queues them instead of losing them; frames the kernel "
                    "dropped before the recorder read them (socketcan and udp_multicast count "
                    "them) are reported, and make the exit status 1.")
    p.add_argument("--bus", default=None, metavar="SPEC",
                   help="bus to listen on: socketcan:IFACE, udp_multicast, udp_multicast:GROUP"
                        "[:PORT] ([GROUP]:PORT for IPv6), virtual:NAME (default: socketcan:vcan0 "
                        "if vcan0 exists, else udp_multicast)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="log file to write (required unless --live)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: run until Ctrl-C/SIGTERM)")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="stop after N frames have been recorded")
    p.add_argument("--max-bytes", type=int, default=0, metavar="B",
                   help="rotate the log when it reaches B bytes: FILE keeps the newest part, "
                        "older parts are FILE-stem.000.suffix, .001, ... (default 0: no rotation)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing recording at --out (and its rotated parts); "
                        "without it an existing file is refused")
    p.add_argument("--sim-time", action="store_true",
                   help="stamp frames with the simulated time a lockstep SIL run carries in its "
                        "SIM_CLOCK/SIM_CONTACT_EDGE frames (from the wall time of the first "
                        "frame) instead of the receive time, as `sil --record` does")
    p.add_argument("--live", action="store_true",
                   help="show a terminal view refreshed at 4 Hz: latest decoded signals per frame, "
                        "frame rates, error and counter-gap counts, the node's status")
    p.add_argument("--robot", type=Path, default=None, metavar="FILE",
                   help="with --live: the robot file (or a shipped robot's name) whose leg length "
                        "and gravity scale the dynamics check of the node's answers (default: "
                        "the shipped robot whose hash the node's NODE_IDENTITY names)")
    p.set_defaults(func=_log)

    d = sub.add_parser(
        "decode", help="decode log files through the DBC into a CSV of physical values",
        description="Decode every frame through host/protocol/slipsense.dbc: one row per frame, "
                    "the "
                    "columns t (s since the first frame), timestamp (receive time), frame, "
                    "frame_id and one column per signal (FRAME.Signal). Frames with an unknown "
                    "identifier, wrong length, bad check value or out-of-range signal, counter "
                    "gaps and damaged log lines go to OUT-stem.rejects.csv with their reason. "
                    f"Reads {LOG_FORMATS}.")
    d.add_argument("files", nargs="+", type=Path, metavar="FILE",
                   help="log file(s), in recording order; a recording made with --max-bytes is "
                        "named by its FILE alone: its rotated parts FILE-stem.NNN.suffix are "
                        "found and read first, oldest first")
    d.add_argument("--out", "-o", type=Path, required=True, metavar="OUT",
                   help="decoded table: .csv, or .parquet when pyarrow is installed; - for CSV "
                        "on stdout (the rejects are then counted, not written)")
    d.add_argument("--robot", type=Path, default=None, metavar="FILE",
                   help="the robot file (or a shipped robot's name) whose leg length and "
                        "gravity scale the dynamics check of the node's estimates (default: the "
                        "shipped robot whose hash the node's NODE_IDENTITY names)")
    d.set_defaults(func=_decode)

    q = sub.add_parser(
        "plot", help="one picture of a run: estimate vs truth, phase times, status flags",
        description="Plot APEX_ESTIMATE against SIM_TRUTH_APEX (matched by Stride) for x' and "
                    "y, PHASE_TIMING's TFlight/TStance and the Status bits over the strides; "
                    "the title says GOOD or CHECK with the RMS errors and reject count.")
    q.add_argument("file", type=Path, metavar="FILE",
                   help="a log file or a CSV written by `slipsense decode`")
    q.add_argument("-o", "--out", type=Path, required=True, metavar="PNG",
                   help="image to write (.png, .svg or .pdf)")
    q.set_defaults(func=_plot)


def _log(args: argparse.Namespace) -> int:
    from slipsense import progress
    from slipsense.host.logger import recorder
    from slipsense.host.logger.live import LiveScreen, LiveView
    from slipsense.host.logger.simtime import SimTimeStamps
    from slipsense.host.protocol import bus

    if args.out is None and not args.live:
        raise CliError("--out FILE is required (or --live to only watch)")
    if args.robot is not None:
        _check_robot(args.robot)
    for name, value in (("--duration", args.duration), ("--frames", args.frames)):
        if value is not None and not (value > 0 and math.isfinite(value)):
            raise CliError(f"{name} must be a positive finite number, got {value}")
    if args.max_bytes < 0:
        raise CliError(f"--max-bytes must be >= 0, got {args.max_bytes}")
    if args.out is not None:
        try:
            recorder.check_out_path(args.out, args.max_bytes)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        existing = recorder.existing_parts(args.out)
        if existing and not args.force:
            raise CliError(f"--out {args.out}: {existing[0]} exists (a recording is never "
                           "overwritten silently); choose another name or add --force")
        if args.force:
            for part in existing:
                part.unlink()
    try:
        can_bus = bus.open_bus(args.bus)
    except ValueError as exc:
        raise CliError(f"--bus: {exc}") from None
    except Exception as exc:  # python-can's own errors: interface missing, no permission
        spec = args.bus or bus.default_bus_spec()
        hint = " (multicast needs an interface with a route for the group; try " \
            "udp_multicast:239.74.163.2)" if spec.startswith("udp_multicast") else ""
        raise CliError(f"--bus {spec}: cannot open it: {exc}{hint}") from None

    stop = {"flag": False}
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    view = LiveView(robot_file=args.robot) if args.live else None
    screen = LiveScreen(view) if view else None
    bar = progress.bar(unit=" frames", desc="log", show=not args.live)

    def on_message(msg: can.Message) -> None:
        bar.update()
        if view is not None:
            view.update(msg)

    try:
        with can_bus:  # out None: watch only
            stats = recorder.record(
                can_bus, args.out, duration=args.duration, frames=args.frames,
                max_bytes=args.max_bytes, on_message=on_message,
                should_stop=lambda: stop["flag"], on_tick=screen.tick if screen else None,
                stamp=SimTimeStamps() if args.sim_time else None)
    finally:
        signal.signal(signal.SIGTERM, previous)
        bar.close()
    files = ", ".join(str(f) for f in stats.files) or "no file"
    skipped = f", {stats.bus_errors} unreadable bus messages skipped" if stats.bus_errors else ""
    print(f"slipsense log: {stats.frames} frames in {stats.seconds:.1f} s "
          f"(stopped by {stats.stopped_by}){skipped}, {dropped_text(stats.kernel_dropped)} "
          f"-> {files}", file=sys.stderr)
    if stats.kernel_dropped:
        print(f"slipsense log: error: the recording is incomplete: the kernel dropped "
              f"{stats.kernel_dropped} frames before the recorder read them", file=sys.stderr)
        return EXIT_INCOMPLETE
    return 0


def dropped_text(dropped: int | None) -> str:
    """The kernel's drop count for a summary line (None: the bus keeps no such counter)."""
    if dropped is None:
        return "kernel drops not counted on this bus"
    return f"{dropped} dropped by the kernel"


def _check_robot(path: Path) -> None:
    """A --robot that is no readable robot file is an error before anything is opened."""
    from slipsense.hil_sim.slip.robotfile import RobotFileError, load_robot

    try:
        load_robot(path)
    except RobotFileError as exc:
        raise CliError(str(exc)) from None


def _decode(args: argparse.Namespace) -> int:
    from slipsense.host.logger import decoder
    from slipsense.host.logger.dynamics import log_dynamics
    from slipsense.host.logger.recorder import recording_files
    from slipsense.outputs import check_output, is_stdout

    to_stdout = is_stdout(args.out)
    suffix = ".csv" if to_stdout else args.out.suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise CliError(f"--out {args.out}: write .csv or .parquet, not {suffix!r}")

    files: list[Path] = []
    for f in args.files:  # a recording's name brings its rotated parts, each file once
        for part in recording_files(f) or [Path(f)]:
            if part not in files:
                files.append(part)
    args.files = files
    inputs = tuple(files)
    if args.robot is not None:
        _check_robot(args.robot)
    try:
        check_output(args.out, inputs)
        if not to_stdout:
            check_output(decoder.rejects_path(args.out), inputs)
        result = decoder.decode_files(args.files)
        write = decoder.write_parquet if suffix == ".parquet" else decoder.write_csv
        rejects = write(result, args.out, inputs)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(f"slipsense decode: {result.summary()}", file=sys.stderr)
    if line := log_dynamics(result.rows, args.robot):
        print(f"slipsense decode: {line}", file=sys.stderr)
    if rejects is None:
        print(f"slipsense decode: wrote the table to stdout; {len(result.rejects)} rejects not "
              "written (name an --out file to get OUT.rejects.csv)", file=sys.stderr)
    else:
        print(f"slipsense decode: wrote {args.out} and {rejects}", file=sys.stderr)
    return 0


def _plot(args: argparse.Namespace) -> int:
    from slipsense.host.logger import decoder, runplot

    if not args.file.is_file():
        raise CliError(f"{args.file}: no such file")
    try:
        if args.file.suffix.lower() == ".csv" and runplot.is_decoded_csv(args.file):
            rows: list = runplot.read_decoded_csv(args.file)
            rej = decoder.rejects_path(args.file)
            rejects = len(runplot.read_decoded_csv(rej)) if rej.exists() else 0
        else:
            result = decoder.decode_files([args.file])
            rows, rejects = result.rows, len(result.rejects)
        if not rows:
            raise ValueError("no slipsense frame in it: nothing to plot (is it a bus log?)")
        summary = runplot.plot_run(rows, args.out, title=str(args.file), rejects=rejects)
    except (ValueError, KeyError) as exc:
        raise CliError(f"{args.file}: {exc}") from None
    print(f"slipsense plot: {summary.text()} -> {args.out}", file=sys.stderr)
    return 0
