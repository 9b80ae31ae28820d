"""What the controller's stride filter (hil_sim.slip.stride_filter) buys on a jittery switch, and
what it costs when its stride map is not the robot's.

Runs the `noisy` scenario (0.2 ms jitter, a biased switch the node learns) over several sensor
seeds: the controller on the node's own prediction, on the stride filter's, and on a filter whose
SLIP parameters are wrong (damping and stiffness off), reporting the true apex's mean and largest
distance to the set-point after stride 30 and how many runs converge (the scenario's 0.02 to the
end). Needs build/host/slipsense_node (`make firmware-host`). Lockstep: the numbers do not depend
on the machine.

    .venv/bin/python -m bench.sil_filter [--seeds N] [--process-std STD] [--wrong-c-zeta C]
        [--wrong-beta B]
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from slipsense.hil_sim.sil.node import NodeProcess
from slipsense.hil_sim.sil.report import summarize
from slipsense.hil_sim.sil.robot import SilRobot
from slipsense.hil_sim.sil.scenario import SCENARIO_DIR, StrideFilterSettings, load_scenario
from slipsense.hil_sim.slip.stride_filter import StrideFilter
from slipsense.host.protocol import bus as host_bus

SETTLED = 30  # strides left out of the distance figures: the approach and the bias being learned


def run(scn, wrong_model: dict[str, float] | None) -> tuple[float, float, bool]:
    """(mean, max distance to the set-point after SETTLED, converged) of one run."""
    spec = host_bus.run_bus_spec()
    with NodeProcess(spec, lockstep=True), host_bus.open_bus(spec) as bus:
        robot = SilRobot(scn, bus, bus_name=spec)
        if wrong_model is not None and robot.filter is not None:
            f = robot.filter
            robot.filter = StrideFilter(dataclasses.replace(robot.params, **wrong_model),
                                        f.measurement_cov, f.process_std)
        result = SilRobot.run(robot, progress=False)
    s = summarize(result)
    d = np.array([math.hypot(r.xdot - scn.setpoint.xdot, r.y - scn.setpoint.y)
                  for r in result.records[SETTLED:]])
    return float(d.mean()), float(d.max()), s.converged


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=6, help="sensor seeds (default 6)")
    ap.add_argument("--process-std", type=float, default=None,
                    help="the filter's process std (default: the noisy scenario's)")
    ap.add_argument("--wrong-c-zeta", type=float, default=None,
                    help="the wrong filter's leg damping (default: 1.25 times the robot's)")
    ap.add_argument("--wrong-beta", type=float, default=None,
                    help="the wrong filter's leg stiffness (default: 0.9 times the robot's)")
    args = ap.parse_args()
    base = load_scenario(SCENARIO_DIR / "noisy.toml")
    settings = base.stride_filter or StrideFilterSettings(0.003)
    if args.process_std is not None:
        settings = StrideFilterSettings(args.process_std)
    p = base.robot.params()
    wrong = {"c_zeta": args.wrong_c_zeta if args.wrong_c_zeta is not None else 1.25 * p.c_zeta,
             "beta": args.wrong_beta if args.wrong_beta is not None else 0.9 * p.beta}
    cases = (
        ("the node's prediction", None, None),
        (f"stride filter (process std {settings.process_std:g})", settings, None),
        (f"filter with c_zeta {wrong['c_zeta']:g}, beta {wrong['beta']:g} (robot {p.c_zeta:g}, "
         f"{p.beta:g})", settings, wrong),
    )
    for label, filt, wrong in cases:
        out = []
        for seed in range(1, args.seeds + 1):
            scn = dataclasses.replace(base, stride_filter=filt,
                                      sensor=dataclasses.replace(base.sensor, seed=seed))
            out.append(run(scn, wrong))
        a = np.array(out)
        print(f"{label}, {args.seeds} seeds: distance after stride {SETTLED} mean "
              f"{a[:, 0].mean():.4f} (runs {a[:, 0].min():.4f}-{a[:, 0].max():.4f}), largest "
              f"{a[:, 1].max():.4f}; converged {int(a[:, 2].sum())} of {args.seeds}")


if __name__ == "__main__":
    main()
