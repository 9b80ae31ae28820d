"""SIL fault injection on the bus: node frames lost, duplicated, reordered and delayed, and the
robot's LEG_COMMAND lost or duplicated, each inside a window of strides.

For each fault: what the node reports, what the controller does, and that the loop is back on the
node's predictions and converged after the window. "Nothing lost": every node frame on the wire is
either received or counted lost by the robot's alive-counter checks.
"""

from __future__ import annotations

import can
import numpy as np
import pytest
from sil_fault_support import STRIDES, node_built, scenario, spec  # noqa: F401

from slipsense.hil_sim.sil.faults import Window, WindowedInjector, run_faulty
from slipsense.hil_sim.sil.link import NODE_FRAMES
from slipsense.hil_sim.sil.report import summarize
from slipsense.hil_sim.sil.robot import SilRun
from slipsense.host.logger.decoder import decode_files

WIN = Window(8, 16)
STALE_CMD = 8  # APEX_ESTIMATE.Status: no LEG_COMMAND since the previous touchdown


def answers(run: SilRun) -> list[dict]:
    return [{n: r.data for n, r in rec.response.items()} for rec in run.records]


def status(run: SilRun) -> list[int | None]:
    return [r.response["APEX_ESTIMATE"].raw["Status"] if "APEX_ESTIMATE" in r.response else None
            for r in run.records]


def flagged(st: list[int | None]) -> list[int]:
    return [i for i, v in enumerate(st) if v is not None and v & STALE_CMD]


def assert_recovered(run: SilRun, after: int) -> None:
    """From stride `after` on: every command from the node's prediction, converged at the end."""
    s = summarize(run)
    assert [r.control_source for r in run.records[after:]] == ["prediction"] * (STRIDES - after)
    assert s.converged and s.strides_run == STRIDES and s.node_lost is None, s.text()


@pytest.fixture(scope="module")
def baseline() -> SilRun:
    run, _ = run_faulty(scenario(), spec())
    s = summarize(run)
    assert s.ok and s.lost == s.duplicated == s.out_of_order == 0, s.text()
    return run


def test_lost_node_frames_are_all_accounted_and_the_loop_recovers():
    inj = WindowedInjector(WIN, drop=0.2, seed=3)
    run, robot = run_faulty(scenario(), spec(), injector=inj)
    s = summarize(run)
    wire, got = robot.faulty_bus.counts.node_on_wire, run.watch.received
    assert inj.counts.dropped >= 8, "the seed drops too little to show anything"
    # nothing lost: sent = received + counted lost (+ drops no later frame could reveal)
    assert sum(wire.values()) == sum(got.values()) + s.lost + inj.undetectable_drops()
    assert sum(wire.values()) - sum(got.values()) == inj.counts.dropped
    assert s.duplicated == s.out_of_order == 0
    # the node cannot know: no status bit, no counter
    assert all(v in (None, 0) for v in status(run))
    assert s.node_counters["TxDropped"] == 0
    # the controller: a stride after a lost APEX_PREDICTION runs on the true state
    recs = run.records
    for prev, r in zip(recs[2:], recs[3:], strict=False):
        want = "prediction" if "APEX_PREDICTION" in prev.response else "no_prediction"
        assert r.control_source == want, r.index
    assert any(r.control_source == "no_prediction" for r in recs[WIN.start:WIN.stop + 1])
    assert_recovered(run, WIN.stop + 1)


def test_a_log_behind_the_lossy_link_decodes_to_the_same_counts(tmp_path):
    """Nothing lost in the logger: the frames that passed the fault, written as a candump log and
    read back by host decode, plus its counter-gap count of lost frames, are what the node sent."""
    inj = WindowedInjector(WIN, drop=0.2, seed=3)
    run, robot = run_faulty(scenario(), spec(), injector=inj)
    log = tmp_path / "behind_the_fault.log"
    with can.Logger(str(log)) as writer:
        for m in inj.passed:
            writer.on_message_received(m)
    dec = decode_files([log], progress=False)
    node_rows = sum(r["frame"] in NODE_FRAMES for r in dec.rows)
    sent = sum(robot.faulty_bus.counts.node_on_wire.values())
    assert inj.counts.dropped >= 8
    assert dec.rejects and {r["kind"] for r in dec.rejects} == {"counter_gap"}  # each gap listed
    assert sent == node_rows + dec.gaps.lost + inj.undetectable_drops()
    assert dec.gaps.lost == summarize(run).lost and dec.gaps.duplicated == 0


def test_duplicated_node_frames_are_counted_and_change_nothing(baseline):
    inj = WindowedInjector(WIN, duplicate=0.2, seed=4)
    run, _ = run_faulty(scenario(), spec(), injector=inj)
    s = summarize(run)
    assert inj.counts.duplicated >= 8
    assert s.duplicated == inj.counts.duplicated and s.lost == s.out_of_order == 0
    # the robot keeps the first copy: the same answers, bit for bit, as without the fault
    assert answers(run) == answers(baseline)
    assert_recovered(run, 3)


def test_reordered_node_frames_are_counted_and_the_loop_recovers():
    inj = WindowedInjector(WIN, reorder=0.2, seed=6)
    run, _ = run_faulty(scenario(), spec(), injector=inj)
    s = summarize(run)
    assert inj.counts.reordered >= 5
    assert s.out_of_order == inj.counts.reordered and s.duplicated == 0
    # an answer frame held back past its stride comes late: missing now, stale later
    assert s.missing_responses >= 1 and s.stale_frames >= 1
    assert_recovered(run, WIN.stop + 1)


def test_delayed_node_frames_miss_their_stride_and_the_loop_recovers():
    run, robot = run_faulty(scenario(), spec(),
                            bus_faults={"rx_delay_s": 0.2, "rx_window": WIN})
    s = summarize(run)
    assert robot.faulty_bus.counts.delayed > 0
    # answers inside the window come after the robot's 150 ms wait: missing, then stale (the
    # first stride after it may queue behind the last delayed frames). The delay is wall time, so
    # on a loaded machine a stride or two of the window may still be answered in time: the test
    # asserts the window, not the exact count.
    missing = [r.index for r in run.records if r.index >= 1 and "PHASE_TIMING" not in r.response]
    assert set(missing) <= set(range(WIN.start, WIN.stop + 2)), missing
    assert len(missing) >= (WIN.stop - WIN.start) // 2, missing
    assert s.missing_responses == len(missing) and s.stale_frames >= 3
    assert s.lost == s.duplicated == s.out_of_order == 0  # late, but in order and complete
    # the controller: the stride after each missing answer runs on the true state
    srcs = [r.control_source for r in run.records]
    assert all(srcs[i + 1] == "no_prediction" for i in missing)
    assert_recovered(run, WIN.stop + 2)


def test_lost_leg_commands_are_flagged_and_the_controller_ignores_those_predictions(baseline):
    short = Window(8, 12)
    run, robot = run_faulty(scenario(), spec(),
                            bus_faults={"cmd_drop": True, "tx_window": short})
    assert robot.faulty_bus.counts.cmd_dropped == 4
    st = status(run)
    # exactly the strides whose command was lost carry "stale command": the node estimated with
    # the last command it accepted, so its answers differ from the baseline's
    assert flagged(st) == list(range(short.start, short.stop))
    assert summarize(run).node_counters["CmdRejected"] == 0
    assert answers(run)[short.start] != answers(baseline)[short.start]
    # the controller does not act on those predictions: the stride after runs on the true state
    srcs = [r.control_source for r in run.records]
    assert srcs[short.start + 1:short.stop + 1] == ["stale_command"] * 4
    assert_recovered(run, short.stop + 1)


def test_eight_lost_leg_commands_cost_one_more_then_the_counter_resyncs():
    """After 8 lost commands the next counter is 9 ahead, which reads as an old frame and is
    refused; the one after it follows it, so the node resynchronises (docs/firmware.md) instead of
    refusing good commands until the 4-bit step wraps back into 1..8."""
    run, _ = run_faulty(scenario(), spec(), bus_faults={"cmd_drop": True, "tx_window": WIN})
    lost = WIN.stop - WIN.start
    assert lost == 8
    assert summarize(run).node_counters["CmdRejected"] == 1
    assert flagged(status(run)) == list(range(WIN.start, WIN.stop + 1))
    assert_recovered(run, WIN.stop + 1 + 1)


def test_duplicated_leg_commands_are_rejected_and_change_nothing(baseline):
    run, robot = run_faulty(scenario(), spec(),
                            bus_faults={"cmd_duplicate": True, "tx_window": WIN})
    n = robot.faulty_bus.counts.cmd_duplicated
    assert n == WIN.stop - WIN.start
    s = summarize(run)
    assert s.node_counters["CmdRejected"] == n  # the repeated alive counter
    assert answers(run) == answers(baseline)
    assert np.all(np.array([v or 0 for v in status(run)]) == 0)
    assert_recovered(run, 3)
