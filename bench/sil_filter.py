"""What the controller's stride filter (hil_sim.slip.stride_filter) buys on a jittery switch, and
what it costs when its stride map is not the robot's.

Runs the `noisy` scenario (0.2 ms jitter, a biased switch the node learns), or another shipped
one, over several sensor seeds, on flat or random ground: the controller on the node's own
prediction, on the stride filter's, and on a filter whose SLIP parameters are wrong (damping and
stiffness off), reporting the true apex's mean and largest distance to the set-point after
stride 30, how many runs converge (the summary's rule: within the scenario's 0.02 from some
stride to the end) and how many stay within it from stride 30 on. Needs
build/host/slipsense_node (`make firmware-host`). Lockstep: the numbers do not depend on the
machine.

    .venv/bin/python -m bench.sil_filter [--scenario NAME] [--seeds N] [--process-std STD[,...]]
        [--terrain-std S] [--wrong-c-zeta C] [--wrong-beta B]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from slipsense.hil_sim.sil.node import NodeProcess
from slipsense.hil_sim.sil.report import summarize
from slipsense.hil_sim.sil.robot import SilRobot
from slipsense.hil_sim.sil.scenario import (
    SCENARIO_DIR,
    StrideFilterSettings,
    Terrain,
    load_scenario,
)
from slipsense.hil_sim.slip.stride_filter import StrideFilter
from slipsense.host.protocol import bus as host_bus

SETTLED = 30  # strides left out of the distance figures: the approach and the bias being learned


def run(scn, wrong_model: dict[str, float] | None) -> tuple[float, float, bool, bool]:
    """(mean, max distance to the set-point after SETTLED, converged, inside the tolerance from
    SETTLED to the end) of one run."""
    spec = host_bus.run_bus_spec()
    with NodeProcess(spec, lockstep=True), host_bus.open_bus(spec) as bus:
        robot = SilRobot(scn, bus, bus_name=spec)
        if wrong_model is not None and robot.filter is not None:
            f = robot.filter
            robot.filter = StrideFilter(dataclasses.replace(robot.params, **wrong_model),
                                        f.measurement_cov, f.process_std)
        result = robot.run(progress=False)
    s = summarize(result)
    d = np.array([math.hypot(r.xdot - scn.setpoint.xdot, r.y - scn.setpoint.y)
                  for r in result.records[SETTLED:]])
    return float(d.mean()), float(d.max()), s.converged, bool(np.all(d <= scn.tolerance))


def filter_cost(params, calls: int = 50) -> tuple[float, float]:
    """(ms per stride_jacobian, ms per one-stride map) at the set-point's gait, this process."""
    from slipsense.hil_sim.slip.batch import stride_batch
    from slipsense.hil_sim.slip.controller import SETPOINT
    from slipsense.hil_sim.slip.deadbeat import deadbeat
    from slipsense.hil_sim.slip.stride_filter import stride_jacobian

    db = deadbeat(params, *SETPOINT)
    u = (float(db.phi_td[0]), float(db.zeta_td[0]))
    apex = np.array(SETPOINT)
    out = []
    for f in (lambda: stride_jacobian(params, apex, u),
              lambda: stride_batch(params, apex[0], apex[1], *u)):
        f()
        t0 = time.perf_counter()
        for _ in range(calls):
            f()
        out.append(1e3 * (time.perf_counter() - t0) / calls)
    return out[0], out[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="noisy",
                    help="a shipped scenario's name (default noisy)")
    ap.add_argument("--seeds", type=int, default=6, help="sensor seeds (default 6)")
    ap.add_argument("--process-std", default=None, metavar="STD[,STD...]",
                    help="the filter's process std(s) (default: the noisy scenario's)")
    ap.add_argument("--terrain-std", type=float, default=0.0,
                    help="random ground under every touchdown, N(0, STD) in units of L, seeded "
                    "like the switch (default 0: flat)")
    ap.add_argument("--wrong-c-zeta", type=float, default=None,
                    help="the wrong filter's leg damping (default: 1.25 times the robot's)")
    ap.add_argument("--wrong-beta", type=float, default=None,
                    help="the wrong filter's leg stiffness (default: 0.9 times the robot's)")
    args = ap.parse_args()
    base = load_scenario(SCENARIO_DIR / f"{args.scenario}.toml")
    stds = ([float(v) for v in args.process_std.split(",")] if args.process_std is not None
            else [(base.stride_filter or StrideFilterSettings(0.003)).process_std])
    p = base.robot.params()
    wrong = {"c_zeta": args.wrong_c_zeta if args.wrong_c_zeta is not None else 1.25 * p.c_zeta,
             "beta": args.wrong_beta if args.wrong_beta is not None else 0.9 * p.beta}
    cases: list[tuple[str, StrideFilterSettings | None, dict[str, float] | None]] = [
        ("the node's prediction", None, None)]
    for std in stds:
        cases.append((f"stride filter (process std {std:g})", StrideFilterSettings(std), None))
        cases.append((f"  the same with c_zeta {wrong['c_zeta']:g}, beta {wrong['beta']:g} "
                      f"(the robot's {p.c_zeta:g}, {p.beta:g})", StrideFilterSettings(std),
                      wrong))
    jac_ms, one_ms = filter_cost(p)
    print(f"the filter's stride_jacobian {jac_ms:.2f} ms (two a stride), one stride map "
          f"{one_ms:.2f} ms (the robot's one a stride), this process")
    ground = "flat ground" if args.terrain_std == 0 else f"ground N(0, {args.terrain_std:g} L)"
    print(f"{base.name} scenario, {ground}, sensor seeds 1-{args.seeds}; distance to the set-point "
          f"after stride {SETTLED}")
    for label, filt, wrong_model in cases:
        out = []
        for seed in range(1, args.seeds + 1):
            terrain = (base.terrain if args.terrain_std == 0 else
                       Terrain(kind="random", std=args.terrain_std, seed=seed))
            scn = dataclasses.replace(base, stride_filter=filt, terrain=terrain,
                                      sensor=dataclasses.replace(base.sensor, seed=seed))
            out.append(run(scn, wrong_model))
        a = np.array(out)
        print(f"{label}: mean {a[:, 0].mean():.4f} (runs {a[:, 0].min():.4f}-{a[:, 0].max():.4f}),"
              f" largest {a[:, 1].max():.4f}; converged {int(a[:, 2].sum())} of {args.seeds}, "
              f"inside {scn.tolerance:g} from stride {SETTLED} on {int(a[:, 3].sum())} of "
              f"{args.seeds}")


if __name__ == "__main__":
    main()
