"""`slipsense simulate` and `slipsense stride`: the SLIP model from the command line.

Heavy imports (scipy, matplotlib) stay inside the handlers so `slipsense --help` is fast.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from slipsense.hil_sim.slip.controller import SETPOINT
from slipsense.host.cli import CliError

DEFAULT_START = (1.6, 1.3)
DEFAULT_SETPOINT = SETPOINT


def _add_params(p: argparse.ArgumentParser) -> None:
    from slipsense.hil_sim.slip.model import SlipParams  # light: dataclasses and numpy only

    d = SlipParams()
    g = p.add_argument_group("robot (non-dimensional SLIP parameters)")
    g.add_argument("--beta", type=float, default=d.beta, metavar="B",
                   help=f"leg stiffness k*L/(m*g), > 0 (default {d.beta})")
    g.add_argument("--c-zeta", type=float, default=d.c_zeta, metavar="C",
                   help=f"radial (leg) damping, >= 0 (default {d.c_zeta})")
    g.add_argument("--c-phi", type=float, default=d.c_phi, metavar="D",
                   help=f"angular damping, >= 0 (default {d.c_phi})")


def _option_error(exc: ValueError, option: str | None = None) -> CliError:
    """A model ValueError ("field: why") as a CLI error naming the option ("--field: why")."""
    field, _, why = str(exc).partition(": ")
    return CliError(f"--{option or field.replace('_', '-')}: {why}")


def _params(args):
    from slipsense.hil_sim.slip.model import SlipParams

    try:
        return SlipParams(args.beta, args.c_zeta, args.c_phi)
    except ValueError as exc:
        raise _option_error(exc) from None


def register(subparsers) -> None:
    from slipsense.hil_sim.slip.model import PHI_TD_MAX, PHI_TD_MIN, ZETA_TD_MAX, ZETA_TD_MIN

    sim = subparsers.add_parser(
        "simulate",
        help="run N strides of the damped SLIP under the test controller or a fixed command",
        description=(
            "Simulate N strides of the non-dimensional damped SLIP (docs/model.md) from an apex "
            "state, under the paper's E/R test controller (default) or a fixed touchdown "
            "command, and print one table row per stride. Exit status 1 if the runner fails."
        ),
    )
    sim.add_argument("--strides", type=int, default=20, metavar="N",
                     help="number of strides, >= 1 (default 20)")
    sim.add_argument("--xdot", type=float, default=DEFAULT_START[0], metavar="X",
                     help=f"initial apex horizontal speed x' (default {DEFAULT_START[0]})")
    sim.add_argument("--y", type=float, default=DEFAULT_START[1],
                     help=f"initial apex height y, ground datum 0 (default {DEFAULT_START[1]})")
    sim.add_argument("--setpoint", type=float, nargs=2, metavar=("XD", "YD"),
                     default=DEFAULT_SETPOINT,
                     help="the controller's apex set-point x'_d y_d "
                          f"(default {DEFAULT_SETPOINT[0]} {DEFAULT_SETPOINT[1]})")
    sim.add_argument("--rate", type=float, default=0.3, metavar="R",
                     help="controller: linearized error decay per stride, in [0, 1) (default 0.3)")
    sim.add_argument("--fixed-command", type=float, nargs=2, metavar=("PHI", "ZETA"),
                     help=f"use this touchdown command every stride instead of the controller: "
                          f"leg angle PHI in [{PHI_TD_MIN:.4f}, {PHI_TD_MAX}] rad from +x, "
                          f"preload length ZETA in [{ZETA_TD_MIN}, {ZETA_TD_MAX}]")
    sim.add_argument("--plot", type=Path, metavar="FILE.png",
                     help="draw the body path and the apex states to this PNG (folders created)")
    sim.add_argument("--leg-length", type=float, metavar="L",
                     help="also print the apex speed [m/s] and height [m] for a leg of L metres")
    _add_params(sim)
    sim.set_defaults(func=_simulate)

    st = subparsers.add_parser(
        "stride",
        help="one stride per CSV row through the batch path",
        description=(
            "Read IN.csv with columns xdot,y,phi_td,zeta_td (and optionally h, the ground height "
            "of that touchdown; y is absolute), run one stride per row with the batch integrator "
            "and write OUT.csv with columns t_fall,t_stance,t_rise,xdot_next,y_next,failure: "
            "t_fall is apex to touchdown, t_rise liftoff to the next apex, failure empty or the "
            "reason word (undefined numbers are nan). A malformed row stops with an error naming "
            "its line and field; OUT.csv is then left untouched."
        ),
    )
    st.add_argument("--in", dest="inp", type=Path, required=True, metavar="IN.csv",
                    help="input CSV with a header line")
    st.add_argument("--out", type=Path, required=True, metavar="OUT.csv",
                    help="output CSV (written atomically; folders created)")
    _add_params(st)
    st.set_defaults(func=_stride)


def _simulate(args) -> int:
    import numpy as np

    from slipsense.hil_sim.slip.controller import ApexController, FixedCommand
    from slipsense.hil_sim.slip.model import ApexState, Failure, TouchdownCommand, command_in_limits
    from slipsense.hil_sim.slip.rollout import rollout
    from slipsense.hil_sim.slip.units import Units

    params = _params(args)
    if args.strides < 1:
        raise CliError(f"--strides: must be >= 1, got {args.strides}")
    try:
        ApexState(args.xdot, args.y)
    except ValueError as exc:
        raise _option_error(exc) from None
    units = None
    if args.leg_length is not None:
        try:
            units = Units(args.leg_length)
        except ValueError as exc:
            raise _option_error(exc, "leg-length") from None
    if args.fixed_command is not None:
        try:
            cmd = TouchdownCommand(*args.fixed_command)
        except ValueError as exc:
            raise CliError(f"--fixed-command: {exc}") from None  # names phi_td or zeta_td
        if not command_in_limits(cmd.phi_td, cmd.zeta_td):
            raise CliError("--fixed-command: outside the command limits (see --help)")
        policy = FixedCommand(cmd.phi_td, cmd.zeta_td)
        setpoint = None
    else:
        setpoint = tuple(args.setpoint)
        try:
            policy = ApexController(params, *setpoint, rate=args.rate)
        except ValueError as exc:
            raise _option_error(exc, None if str(exc).startswith("rate") else "setpoint") from None

    ro = rollout(params, args.xdot, args.y, policy, args.strides, progress=args.strides > 200)
    head = f"{'stride':>6} {'t_apex':>9} {'xdot':>8} {'y':>8} {'phi_td':>8} {'zeta_td':>8} " \
           f"{'t_fall':>8} {'t_stance':>8} {'t_rise':>8}"
    if units:
        head += f" {'xdot[m/s]':>9} {'y[m]':>7}"
    print(head + "  failure")
    for i in range(args.strides):
        if math.isnan(ro.xdot[0, i]):
            break
        row = f"{i:>6} {ro.t_apex[0, i]:>9.4f} {ro.xdot[0, i]:>8.5f} {ro.y[0, i]:>8.5f} " \
              f"{ro.phi_td[0, i]:>8.5f} {ro.zeta_td[0, i]:>8.5f} {ro.t_fall[0, i]:>8.5f} " \
              f"{ro.t_stance[0, i]:>8.5f} {ro.t_rise[0, i]:>8.5f}"
        if units:
            row += f" {float(units.speed_to_si(ro.xdot[0, i])):>9.4f}" \
                   f" {float(units.length_to_si(ro.y[0, i])):>7.4f}"
        print(row + "  " + Failure(int(ro.failure[0, i])).word)
    if args.plot:
        from slipsense.hil_sim.slip.plot import plot_rollout

        plot_rollout(params, ro, args.plot, setpoint=setpoint)
        print(f"plot: {args.plot}")
    if not ro.ok[0]:
        j = int(ro.failed_at[0])
        print(f"runner failed at stride {j}: {Failure(int(ro.failure[0, j])).word}")
        return 1
    xd, yy = ro.xdot_next[0, -1], ro.y_next[0, -1]
    line = f"final apex: xdot = {xd:.6f}, y = {yy:.6f}"
    if setpoint:
        line += f", distance to the set-point {np.hypot(xd - setpoint[0], yy - setpoint[1]):.2e}"
    print(line)
    return 0


def _stride(args) -> int:
    from slipsense.hil_sim.slip.stride_csv import read_strides, run_strides, write_results
    from slipsense.outputs import check_output

    params = _params(args)
    try:
        check_output(args.out, [args.inp])
        rows = read_strides(args.inp)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    results = run_strides(params, rows)
    try:
        write_results(args.out, results, (Path(args.inp),))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    n_fail = int((results["failure"] != 0).sum())
    print(f"{len(results['failure'])} strides, {n_fail} failed -> {args.out}", file=sys.stderr)
    return 0
