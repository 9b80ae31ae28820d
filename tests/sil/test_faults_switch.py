"""SIL fault injection at the switch and the node: a bouncing switch, a stuck switch, edge-time
jitter, and a node restart mid-run, each inside a window of strides.

For each fault: what the node reports (status bits, PHASE_TIMING flags, NODE_COUNTERS, State,
BootId), what the controller does, and that the loop is back on the node's predictions and
converged after the fault.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from sil_fault_support import STRIDES, node_built, scenario, spec  # noqa: F401

from slipsense.hil_sim.sil.faults import SwitchFaults, Window, run_faulty
from slipsense.hil_sim.sil.node import NodeProcess
from slipsense.hil_sim.sil.report import summarize
from slipsense.hil_sim.sil.robot import SilRun

WIN = Window(8, 14)
BOUNCE, STUCK = 2, 64  # APEX_ESTIMATE.Status bits (docs/firmware.md, contact timing)
INCONSISTENT = 128  # APEX_ESTIMATE.Status: the model's consistency check
FLAG_BOUNCE, FLAG_STUCK = 1, 4  # PHASE_TIMING.Flags
STATE_FAULT = 3  # NODE_STATUS.State


def raw(run: SilRun, frame: str, signal: str) -> list[int | None]:
    return [r.response[frame].raw[signal] if frame in r.response else None for r in run.records]


def answers(run: SilRun) -> list[dict]:
    return [{n: r.data for n, r in rec.response.items()} for rec in run.records]


def est_error(run: SilRun) -> np.ndarray:
    """|APEX_ESTIMATE x' - true x'| per stride, m/s (NaN where there is none)."""
    v = math.sqrt(run.scenario.robot.gravity * run.scenario.robot.leg_length_m)
    return np.array([abs(r.est("APEX_ESTIMATE", "Xdot") - r.xdot * v) for r in run.records])


def assert_recovered(run: SilRun, after: int) -> None:
    s = summarize(run)
    assert [r.control_source for r in run.records[after:]] == ["prediction"] * (STRIDES - after)
    assert s.converged and s.strides_run == STRIDES and s.node_lost is None, s.text()


@pytest.fixture(scope="module")
def baseline() -> SilRun:
    run, _ = run_faulty(scenario(), spec())
    assert summarize(run).ok
    return run


def test_bouncing_switch_is_debounced_flagged_and_changes_no_estimate(baseline):
    run, robot = run_faulty(scenario(), spec(), switch=SwitchFaults(bounce=WIN, seed=2))
    n_bounces = robot.chatter // 2  # each bounce is a pair of extra edges
    assert n_bounces == 2 * (WIN.stop - WIN.start)  # every edge in the window chattered
    s = summarize(run)
    assert s.node_counters["DebounceRejects"] == n_bounces
    # flagged from the first bounced stride to the one after the window (its flight began with
    # the window's last, bouncing, liftoff)
    bounced = list(range(WIN.start, WIN.stop + 1))
    st, fl = raw(run, "APEX_ESTIMATE", "Status"), raw(run, "PHASE_TIMING", "Flags")
    assert [i for i, v in enumerate(st) if v and v & BOUNCE] == bounced
    assert [i for i, v in enumerate(fl) if v and v & FLAG_BOUNCE] == bounced
    # the debounce restores the true edges: the estimates equal the clean run's, bit for bit,
    # up to the first bounced stride; the self-calibration does not learn from flagged strides,
    # so after it they differ by what a few strides fewer in its average make (a few mm/s)
    upto = WIN.start + 1
    for frame, sig in (("APEX_ESTIMATE", "Xdot"), ("APEX_PREDICTION", "XdotNext")):
        got, want = raw(run, frame, sig), raw(baseline, frame, sig)
        assert got[:upto] == want[:upto]
        assert all(abs(g - w) <= 10 for g, w in zip(got[upto:], want[upto:], strict=True)
                   if g is not None and w is not None)
    assert all(v in (None, 0) for i, v in enumerate(st) if i not in bounced)
    assert_recovered(run, 3)


def test_stuck_switch_is_reported_and_the_loop_recovers():
    run, robot = run_faulty(scenario(), spec(), switch=SwitchFaults(stuck=WIN))
    states = robot.states
    s = summarize(run)
    # edges of strides 8..13 withheld: a flight of more than the node's 2 s stuck timeout
    assert s.node_counters["StuckSwitch"] == 1
    assert STATE_FAULT in states[WIN.start:WIN.stop] and states[-1] == 2  # fault, then running
    # no answer while the switch is stuck, nor at the liftoff after it (its flight is unknown)
    missing = [r.index for r in run.records if r.index >= 1 and "PHASE_TIMING" not in r.response]
    assert missing == list(range(WIN.start, WIN.stop + 1))
    # the next stride: timing only (the seven-input model needs the stride before), flagged
    first = run.records[WIN.stop + 1]
    assert set(first.response) == {"PHASE_TIMING"}
    assert first.response["PHASE_TIMING"].raw["Flags"] & FLAG_STUCK
    # the first estimate after the gap says "stuck switch", the ones after are clean
    st = raw(run, "APEX_ESTIMATE", "Status")
    assert st[WIN.stop + 2] & STUCK and all(v == 0 for v in st[WIN.stop + 3:])
    # the controller runs on the true state until a prediction comes again
    srcs = [r.control_source for r in run.records]
    assert srcs[WIN.start + 1:WIN.stop + 3] == ["no_prediction"] * (WIN.stop - WIN.start + 2)
    # the node missed touchdowns, so its Stride moved: the robot took the new offset once
    assert run.resyncs == 1
    assert_recovered(run, WIN.stop + 3)


def test_edge_time_jitter_shows_in_the_estimates_not_in_the_status_and_the_loop_recovers(
        baseline):
    run, _ = run_faulty(scenario(), spec(), switch=SwitchFaults(jitter=WIN, jitter_s=0.003,
                                                                seed=5))
    err, err0 = est_error(run), est_error(baseline)
    win = slice(WIN.start, WIN.stop)
    # 3 ms on each edge is a large error in T_f and T_s: the estimates are off by far more
    assert np.nanmax(err[win]) > 10 * np.nanmax(err0[2:])
    # the edge checks cannot tell jitter from motion (no flag, no counter), but 3 ms per edge
    # breaks the consistency of the durations: only INCONSISTENT, only while it lasts
    status = raw(run, "APEX_ESTIMATE", "Status")
    assert all(v in (None, 0, INCONSISTENT) for v in status)
    assert INCONSISTENT in status[WIN.start:WIN.stop + 1]
    assert all(v in (None, 0) for v in status[WIN.stop + 2:])
    assert all(v in (None, 0) for v in raw(run, "PHASE_TIMING", "Flags"))
    c = summarize(run).node_counters
    assert c["DebounceRejects"] == c["MissingEdges"] == c["StuckSwitch"] == 0
    # a few strides after the jitter stops the estimates are as good as the clean run's
    assert np.nanmax(err[WIN.stop + 2:]) <= 2 * np.nanmax(err0[2:])
    assert_recovered(run, 3)


def test_node_restart_mid_run_shows_a_new_boot_id_and_the_loop_recovers():
    bus_spec = spec()
    nodes = [NodeProcess(bus_spec, lockstep=True, boot_id=5).start()]

    def restart_at_10(rec) -> None:
        if rec.index == 10:  # killed like a crashed board, a fresh one comes up at once
            nodes[-1].kill()
            nodes.append(NodeProcess(bus_spec, lockstep=True, boot_id=6).start())

    try:
        run, _ = run_faulty(scenario(), bus_spec, on_stride=restart_at_10, start_node=False)
    finally:
        for n in nodes:
            n.stop()
    s = summarize(run)
    assert s.boot_ids == [5, 6] and run.watch.uptime_backwards == 1
    assert s.second_node and not s.ok  # the summary says so: a restart is not a clean run
    # its alive counters start over: no frame counted lost, duplicated or out of order
    assert s.lost == s.duplicated == s.out_of_order == 0
    # the new node counts strides from 0: the robot re-took the offset once
    assert run.resyncs == 1 and s.node_lost is None
    # the fresh node's first stride had no LEG_COMMAND since boot (status 16) or no flight
    srcs = [r.control_source for r in run.records]
    assert "prediction" not in srcs[12:14]
    assert_recovered(run, 16)

