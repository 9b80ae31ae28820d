"""SIL benchmarks over udp_multicast: lockstep closed-loop throughput (goal >= 200 strides/s), the
real-time delay from a liftoff edge to its frames on the bus, and how fast a killed node is
reported lost. Needs build/host/slipsense_node (`make firmware-host`).

Baseline in the same run: the SLIP stride map alone (slip.batch.stride_batch, N = 1, plus the
controller), which every closed-loop stride has to run once; the ratio says what the bus, the
node and the robot's bookkeeping add on top of it.
"""

from __future__ import annotations

import dataclasses
import random
import statistics
import time

import numpy as np

from slipsense.hil_sim.sil.node import NodeProcess
from slipsense.hil_sim.sil.report import summarize
from slipsense.hil_sim.sil.robot import SilRobot
from slipsense.hil_sim.sil.scenario import DEFAULT_SCENARIO, load_scenario
from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.controller import ApexController
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.host.protocol import bus as host_bus

GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"


def _spec() -> str:
    return f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"


def physics_only(n: int) -> float:
    """Strides/s of the controller + stride map alone, from the default start."""
    p = SlipParams()
    ctl = ApexController(p, 1.8, 1.4)
    x, y = 1.6, 1.3
    t = time.perf_counter()
    for i in range(n):
        phi, zeta = ctl(i, np.array([x]), np.array([y]))
        s = stride_batch(p, x, y, phi, zeta)
        x, y = float(s.xdot_next[0]), float(s.y_next[0])
    return n / (time.perf_counter() - t)


def lockstep(n: int):
    """The default scenario (estimator in the loop), n strides."""
    scn = dataclasses.replace(load_scenario(DEFAULT_SCENARIO), strides=n)
    spec = _spec()
    with NodeProcess(spec, lockstep=True), host_bus.open_bus(spec) as bus:
        return SilRobot(scn, bus, spec).run(progress=False)


def realtime_delays(n: int) -> list[float]:
    base = load_scenario(DEFAULT_SCENARIO)
    scn = dataclasses.replace(base, strides=n, mode="truth", clock_mode="realtime",
                              robot=dataclasses.replace(base.robot, leg_length_m=0.1))
    spec = _spec()
    with NodeProcess(spec, lockstep=False), host_bus.open_bus(spec) as bus:
        run = SilRobot(scn, bus, spec).run(progress=False)
    return [r.response[name].t_bus - r.lo_sent_wall for r in run.records
            for name in ("APEX_ESTIMATE",) if name in r.response]


def lost_latency() -> float:
    spec = _spec()
    scn = dataclasses.replace(load_scenario(DEFAULT_SCENARIO), strides=500, mode="truth")
    node = NodeProcess(spec, lockstep=True).start()
    t_kill: list[float] = []

    def kill(rec) -> None:
        if rec.index == 5:
            node.kill()
            t_kill.append(time.monotonic())

    try:
        with host_bus.open_bus(spec) as bus:
            run = SilRobot(scn, bus, spec, on_stride=kill).run(progress=False)
            t_seen = time.monotonic()
    finally:
        node.stop()
    assert run.node_lost is not None
    return t_seen - t_kill[0]


def main() -> None:
    base = physics_only(100)
    run = lockstep(200)
    sil_rate = len(run.records) / run.wall_s
    bus_part = run.wall_s - run.physics_s
    print(f"lockstep udp_multicast, default scenario, 200 strides (estimator in the loop, "
          f"{'converged' if summarize(run).converged else 'NOT converged'}): "
          f"{sil_rate:.0f} strides/s closed loop "
          f"(goal >= 200); stride map + controller alone: {base:.0f} strides/s; "
          f"ratio {sil_rate / base:.2f}")
    print(f"  of {run.wall_s:.2f} s: physics {run.physics_s:.2f} s, bus + node + robot "
          f"{bus_part:.2f} s = {len(run.records) / bus_part:.0f} strides/s without the physics")
    d = sorted(realtime_delays(30))
    print(f"real time, liftoff edge sent -> APEX_ESTIMATE received (kernel timestamp), "
          f"{len(d)} strides: median {statistics.median(d) * 1e3:.2f} ms, "
          f"p90 {d[int(0.9 * (len(d) - 1))] * 1e3:.2f} ms, max {d[-1] * 1e3:.2f} ms")
    lat = [lost_latency() for _ in range(3)]
    print(f"node killed (SIGKILL) -> robot reports it lost: "
          f"{', '.join(f'{v:.2f}' for v in lat)} s (limit 1 s; silence threshold 0.6 s)")


if __name__ == "__main__":
    main()
