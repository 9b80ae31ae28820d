"""What learning the switch's timing bias costs a run that has no bias: the SIL's estimate error
with the node learning (its default) against the node frozen at zero, over start points around
the default scenario's, on an ideal switch and on a jittery one (0.15 ms per edge, no bias).

One run is one closed-loop path: a tiny change in one estimate moves every later command and
state, so single runs differ by path alone; the mean over start points says whether learning
costs anything. `--gaits` instead holds one gait per run (start = set-point) over a grid of
set-points on an ideal switch: what the node learns there is the bias network's own error at
that gait, and the table says what applying it costs. Needs build/host/slipsense_node (`make
firmware-host`). Lockstep: the numbers do not depend on the machine.

    .venv/bin/python -m bench.sil_selfcal [--starts N] [--gaits]
"""

from __future__ import annotations

import argparse
import dataclasses
import random

import numpy as np

from slipsense.hil_sim.sil.node import NodeProcess
from slipsense.hil_sim.sil.report import summarize
from slipsense.hil_sim.sil.robot import SilRobot
from slipsense.hil_sim.sil.scenario import DEFAULT_SCENARIO, Apex, load_scenario
from slipsense.host.protocol import bus as host_bus

# Set-points of the --gaits grid (non-dimensional), inside the default's trained state range.
GAIT_XDOT = (0.6, 1.0, 1.4, 1.8, 2.2)
GAIT_Y = (1.0, 1.2, 1.5, 1.9)


def summary(scn, frozen: bool):
    """The SIL summary of one run, the node learning or frozen at zero."""
    spec = host_bus.run_bus_spec()
    extra = ("--timing-bias-frozen",) if frozen else ()
    with NodeProcess(spec, lockstep=True, extra=extra), host_bus.open_bus(spec) as bus:
        result = SilRobot(scn, bus, bus_name=spec).run(progress=False)
    return summarize(result)


def run(scn, frozen: bool) -> tuple[float, float, bool]:
    """(x' RMS m/s, y RMS m, the run's verdict) of the estimate over one run."""
    s = summary(scn, frozen)
    return s.est_xdot_rms, s.est_y_rms, s.ok


def gaits(base) -> None:
    """One steady gait per set-point, ideal switch: the bias learned and the x' RMS it costs."""
    print("| set-point x', y | bias learned (ms) | x' RMS learning / frozen (m/s) |")
    print("|---|---|---|")
    for xdot in GAIT_XDOT:
        for y in GAIT_Y:
            apex = Apex(xdot=xdot, y=y)
            scn = dataclasses.replace(base, start=apex, setpoint=apex)
            learn, frozen = summary(scn, frozen=False), summary(scn, frozen=True)
            print(
                f"| {xdot}, {y} | {learn.node_timing_bias_ms:+.3f} | "
                f"{learn.est_xdot_rms:.4f} / {frozen.est_xdot_rms:.4f} |"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=8, help="start points (default 8)")
    ap.add_argument(
        "--gaits",
        action="store_true",
        help="one steady gait per set-point of a grid instead (ideal switch)",
    )
    args = ap.parse_args()
    base = load_scenario(DEFAULT_SCENARIO)
    if args.gaits:
        gaits(base)
        return
    rng = random.Random(0)
    starts = [
        Apex(
            xdot=base.start.xdot + rng.uniform(-0.15, 0.15),
            y=base.start.y + rng.uniform(-0.08, 0.08),
        )
        for _ in range(args.starts)
    ]
    for label, noise in (("ideal switch", 0.0), ("0.15 ms jitter", 0.15e-3)):
        learn, frozen = [], []
        for st in starts:
            scn = dataclasses.replace(
                base, start=st, sensor=dataclasses.replace(base.sensor, noise_std_s=noise)
            )
            learn.append(run(scn, frozen=False))
            frozen.append(run(scn, frozen=True))
        la, fa = np.array(learn), np.array(frozen)
        lx, fx, ly, fy = la[:, 0], fa[:, 0], la[:, 1], fa[:, 1]
        print(
            f"{label}, {len(starts)} start points: x' RMS learning {lx.mean():.4f} m/s "
            f"(runs {lx.min():.4f}-{lx.max():.4f}), frozen {fx.mean():.4f} "
            f"({fx.min():.4f}-{fx.max():.4f}); y RMS learning {ly.mean():.4f} m, frozen "
            f"{fy.mean():.4f}; learning worse in {int((lx > fx).sum())} of {len(starts)}; "
            f"runs OK: learning {int(la[:, 2].sum())}, frozen {int(fa[:, 2].sum())}"
        )


if __name__ == "__main__":
    main()
