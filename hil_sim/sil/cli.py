"""`slipsense sil`: run a SIL scenario: the firmware node, the robot and a recorder on one bus."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from slipsense.host.cli import CliError

if TYPE_CHECKING:
    from slipsense.hil_sim.sil.node import NodeProcess
    from slipsense.hil_sim.sil.recorder import BusRecorder
    from slipsense.hil_sim.sil.report import SilSummary
    from slipsense.hil_sim.sil.robot import SilRun

EXIT_CHECK = 1  # the run finished but did not show what it should (see the summary's last line)
EXIT_NODE_LOST = 3


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sil",
        help="software in the loop: the firmware node and the SLIP robot on a CAN bus",
        description=(
            "Runs a scenario in the loop: starts the SIL firmware node (build/host/slipsense_node, "
            "`make firmware-host` builds it), plays the SLIP robot against it on the bus (contact "
            "edges out, estimates in, the test controller on the estimate or the true state, leg "
            "commands out, the true apex in SIM_TRUTH_APEX frames), optionally records the bus, "
            "and prints a summary: estimate error, convergence, frame counts, lost frames, node "
            "health. Exit status 0 when the run shows what it must (converged, every estimate "
            f"answered, one node), {EXIT_CHECK} when it does not, {EXIT_NODE_LOST} when the node "
            "was lost, 2 on bad input."
        ),
    )
    p.add_argument("--bus", default=None, metavar="SPEC",
                   help="socketcan:IFACE, udp_multicast, udp_multicast:GROUP (see `slipsense log "
                   "--help`); default: socketcan:vcan0 when it exists, else a bus of the run's "
                   "own: udp_multicast on the default group at a port no one holds, so runs "
                   "on one machine never meet (printed at the start)")
    p.add_argument("--scenario", type=Path, default=None, metavar="FILE",
                   help="scenario TOML (default: hil_sim/sil/scenarios/default.toml, the paper's "
                   "test point x' = 1.6, y = 1.3, 100 strides); docs/sil.md lists every key")
    p.add_argument("--robot", type=Path, default=None, metavar="FILE",
                   help="robot file (docs/robot.md) or a shipped robot's name: its [robot] "
                   "replaces the scenario's, and its [sensor], if it has one, the scenario's "
                   "switch (default: the scenario's robot, or --model's robot)")
    p.add_argument("--model", default=None, metavar="MODEL",
                   help="the model the node must run: a model folder (`slipsense build-model "
                   "--out DIR`), a card or a committed name. The node is then DIR/build/host/"
                   "slipsense_node (`make firmware-host MODEL=DIR` builds it) and, without "
                   "--robot, the robot is the model's. A node that runs another model, or a "
                   "model made for another robot than the run's, is refused (exit 2)")
    p.add_argument("--strides", type=int, default=None, metavar="N",
                   help="override the scenario's stride count")
    p.add_argument("--mode", choices=("estimate", "truth"), default=None,
                   help="override what the controller acts on: the node's estimates or the true "
                   "state")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default=None,
                   help="override the clock: lockstep (simulated time in the frames, "
                   "deterministic) or realtime (edges paced on the wall clock)")
    p.add_argument("--filter", type=float, default=None, metavar="STD",
                   help="override the scenario's [filter] process_std: the controller acts on "
                   "the stride filter's prediction (the node's estimate fused over strides "
                   "with the SLIP stride map; STD, non-dimensional, is what that map gets "
                   "wrong per stride); 0 turns it off (docs/sil.md)")
    p.add_argument("--node", type=Path, default=None, metavar="PATH",
                   help="the node binary to start (default: slipsense_node in "
                   "$SLIPSENSE_BUILD_DIR, else in the checkout's build/host)")
    p.add_argument("--no-node", action="store_true",
                   help="start no node: use one already on the bus (started by hand, or a board)")
    p.add_argument("--boot-id", type=int, default=None, metavar="N",
                   help="BootId for the node started here (default: drawn by the node)")
    p.add_argument("--record", type=Path, default=None, metavar="FILE",
                   help="record the bus to FILE (.log, .asc, .blf, .csv, .mf4: as `slipsense "
                        "log`); the run fails (exit 1) unless FILE holds exactly the frames the "
                        "node and the robot sent")
    p.add_argument("--record-clock", choices=("sim", "wall"), default="sim",
                   help="timestamps in the recording of a lockstep run: sim (default), the "
                        "simulated time from the robot's SIM_CLOCK/SIM_CONTACT_EDGE frames, "
                        "counted from the wall time of the first frame, so other tools and "
                        "can.player see the run's own time axis; wall, when each frame was "
                        "received (a lockstep run goes faster than real time). A real-time run "
                        "is recorded on the wall clock either way")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="write the run's figure (estimate vs truth, phase times, status flags; "
                   "`slipsense plot` of the recording); needs --record")
    p.add_argument("--json", type=Path, default=None, metavar="FILE",
                   help="write the summary as JSON (- for stdout: the summary text then goes to "
                        "stderr; likewise for --strides-csv and --plot)")
    p.add_argument("--strides-csv", type=Path, default=None, metavar="FILE",
                   help="write one CSV row per stride: truth, command, edge times, the node's "
                   "estimate, prediction and phase times, and their raw frame bytes")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_sil)


def _scenario(args: argparse.Namespace):
    """The scenario with the command line's changes, and what it needs of the node."""
    from dataclasses import replace

    from slipsense.hil_sim.sil.identity import Wanted, model_node
    from slipsense.hil_sim.sil.scenario import (
        DEFAULT_SCENARIO,
        MIN_PROCESS_STD,
        ScenarioError,
        StrideFilterSettings,
        load_scenario,
    )
    from slipsense.hil_sim.slip.robotfile import load_robot

    try:
        scn = load_scenario(args.scenario or DEFAULT_SCENARIO)
        rf = load_robot(args.robot) if args.robot is not None else None
    except ScenarioError as exc:
        raise CliError(str(exc)) from None
    label = f"scenario {scn.name}"
    if rf is not None:
        scn = replace(scn, robot=rf.robot, sensor=rf.sensor or scn.sensor)
        label = f"robot file {args.robot}"
    wanted = Wanted(robot=scn.robot, robot_label=label, known_robots=_known_robots())
    if args.model is not None:
        from slipsense.model_export.estimator.card import ModelError, load_model
        from slipsense.model_export.estimator.robot import robot_of
        from slipsense.model_export.fixedpoint.quantize import QuantizeError, quantize_loaded
        from slipsense.model_export.fixedpoint.quantize import Robot as ExportRobot

        try:
            model = load_model(args.model)
            made_for = robot_of(model.card)
            if rf is None:
                scn = replace(scn, robot=made_for.robot)
                label = f"model {model.name}'s"
            q = quantize_loaded(model, ExportRobot(scn.robot.leg_length_m, scn.robot.gravity))
        except (ModelError, QuantizeError) as exc:
            raise CliError(f"--model {args.model}: {exc}") from None
        node, hint = model_node(model.card_path)
        if args.node is None and node is not None:
            args.node = node
        wanted = Wanted(robot=scn.robot, robot_label=label, model_id=q.model_id,
                        model_label=f"--model {args.model}", build_hint=hint,
                        known_robots=((made_for.robot.robot_hash(), made_for.robot.describe()),
                                      *wanted.known_robots))
    if args.strides is not None:
        if args.strides < 2:
            raise CliError(f"--strides must be >= 2, got {args.strides}")
        scn = replace(scn, strides=args.strides)
    if args.mode is not None:
        scn = replace(scn, mode=args.mode)
    if args.clock is not None:
        scn = replace(scn, clock_mode=args.clock)
    if args.filter is not None:
        if not (math.isfinite(args.filter) and (args.filter == 0.0
                                                or MIN_PROCESS_STD <= args.filter <= 1.0)):
            raise CliError(f"--filter must be 0 (off) or lie in [{MIN_PROCESS_STD:g}, 1], "
                           f"got {args.filter}")
        if args.filter and scn.mode == "truth":
            raise CliError("--filter: in truth mode the controller acts on the true state, so "
                           "there is nothing to filter (use --mode estimate)")
        scn = replace(scn, stride_filter=StrideFilterSettings(args.filter) if args.filter else None)
    return scn, replace(wanted, robot=scn.robot)


def _known_robots() -> tuple[tuple[int, str], ...]:
    """The shipped robots, by hash, so a mismatch can name the node's robot."""
    from slipsense.hil_sim.slip.robotfile import shipped_robots

    return tuple((r.robot_hash(), f"the shipped robot {name}: {r.describe()}")
                 for name, r in shipped_robots())


def _report(args: argparse.Namespace, run: SilRun, name: str, node: NodeProcess | None,
            rec: BusRecorder | None, robot_dropped: int | None) -> SilSummary:
    """Summary (stdout, --json), --strides-csv and --plot (drawn from the recording before it is
    published). The stack closed in reverse: robot bus, node (its stop line), then the recorder
    (after a linger for frames in flight), so every count here is final."""
    from slipsense.hil_sim.sil.report import FrameAccount, summarize, write_strides_csv
    from slipsense.host.logger import decoder, runplot

    summary = summarize(run, FrameAccount(
        node_sent=node.frames_sent() if node else None,
        node_rx_lost=node.kernel_dropped() if node else run.watch.last_rx_lost,
        robot_kernel_dropped=robot_dropped,
        recorded=rec.frames if rec else None,
        recorder_kernel_dropped=rec.kernel_dropped if rec else None))
    print(summary.text(), file=args.text_out)
    if args.json is not None:
        summary.to_json(args.json)
    if args.strides_csv is not None:
        write_strides_csv(run, args.strides_csv)
    if args.plot is not None and rec is not None and rec.written is not None:
        result = decoder.decode_files([rec.written], progress=False)
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        plot = runplot.plot_run(result.rows, args.plot, title=f"slipsense sil: {name}",
                                rejects=len(result.rejects))
        print(f"plot: {plot.text()} -> {args.plot}", file=args.text_out)
    return summary


def _check_outputs(args: argparse.Namespace) -> None:
    """The output options make sense together; sets args.text_out (an output on stdout moves
    the summary text to stderr, so stdout holds that output alone)."""
    from slipsense.outputs import is_stdout

    if args.plot is not None and args.record is None:
        raise CliError("--plot needs --record FILE (the figure is drawn from the recording)")
    if is_stdout(args.record):
        raise CliError("--record -: a recording needs a file (its format is the suffix)")
    stdout_used = any(is_stdout(v) for v in (args.plot, args.json, args.strides_csv))
    args.text_out = sys.stderr if stdout_used else sys.stdout
    outs = [(n, Path(v).resolve()) for n, v in (("--record", args.record), ("--plot", args.plot),
            ("--json", args.json), ("--strides-csv", args.strides_csv)) if v is not None]
    for i, (name, path) in enumerate(outs):
        for other, path2 in outs[:i]:
            if path == path2:
                raise CliError(f"{name} and {other} are the same file {path}")
        if path.is_dir():
            raise CliError(f"{name} {path}: is a folder, not a file")


def _sil(args: argparse.Namespace) -> int:
    from contextlib import ExitStack

    import can

    from slipsense.hil_sim.sil import identity
    from slipsense.hil_sim.sil.node import NodeProcess, NodeStartError
    from slipsense.hil_sim.sil.recorder import BusRecorder
    from slipsense.hil_sim.sil.robot import SilRobot
    from slipsense.host.protocol import bus as host_bus

    scn, wanted = _scenario(args)
    _check_outputs(args)
    if args.boot_id is not None and not 0 <= args.boot_id <= 255:
        raise CliError(f"--boot-id must be 0..255, got {args.boot_id}")
    spec = args.bus or host_bus.run_bus_spec()
    try:
        host_bus.parse_bus_spec(spec)
    except ValueError as exc:
        raise CliError(f"--bus: {exc}") from None
    if not args.quiet:
        whose = "named by --bus" if args.bus else "this run's own"
        print(f"bus: {spec} ({whose}; watch it with `slipsense log --bus {spec} --live`)",
              file=args.text_out, flush=True)
    rec: BusRecorder | None = None
    node: NodeProcess | None = None
    try:
        with ExitStack() as stack:
            if args.record is not None:
                sim_time = scn.clock_mode == "lockstep" and args.record_clock == "sim"
                rec = stack.enter_context(BusRecorder(spec, args.record, sim_time=sim_time))
            if not args.no_node:
                node = NodeProcess(spec, lockstep=scn.clock_mode == "lockstep",
                                   binary=args.node, boot_id=args.boot_id,
                                   missing_hint=wanted.build_hint)
                stack.enter_context(node)
                said = identity.from_ready_line(node.ready_line)
                if said is not None:
                    identity.check(wanted, *said)
            can_bus = stack.enter_context(host_bus.open_bus(spec))
            try:
                robot = SilRobot(scn, can_bus, bus_name=spec)
            except ValueError as exc:  # e.g. no dead-beat gait at the set-point
                raise CliError(f"scenario {scn.name}: {exc}") from None
            run = robot.run(progress=not args.quiet)
            robot_dropped = host_bus.kernel_drops(can_bus)
    except identity.NodeMismatch as exc:
        raise CliError(f"refused: {exc}") from None
    except (NodeStartError, RuntimeError) as exc:
        raise CliError(str(exc)) from None
    except (OSError, ValueError, can.CanError) as exc:
        raise CliError(f"--bus {spec}: {exc}") from None
    if args.no_node and run.watch.identity is not None:  # a node started elsewhere
        try:
            identity.check(wanted, *run.watch.identity[:2])
        except identity.NodeMismatch as exc:
            if rec is not None:
                print(f"recording: {rec.publish()}", file=args.text_out)
            raise CliError(f"refused: {exc}") from None
    try:
        summary = _report(args, run, scn.name, node, rec, robot_dropped)
    finally:  # the recording replaces an earlier one only now, complete, whatever happened
        if rec is not None:
            print(f"recording: {rec.publish()}", file=args.text_out)
    sys.stdout.flush()
    if run.node_lost is not None:
        return EXIT_NODE_LOST
    return 0 if summary.ok else EXIT_CHECK
