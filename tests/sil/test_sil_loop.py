"""The SIL closed loop over udp_multicast: the node on the bus answers the robot, the answers equal
the same firmware evaluated offline, lockstep runs repeat exactly, and faults are reported.

Every test starts the real node (build/host/slipsense_node, `make firmware-host`) on its own UDP
port, so concurrent runs do not hear each other.
"""

from __future__ import annotations

import dataclasses
import math
import random
import subprocess
import time

import numpy as np
import pytest

from slipsense.binaries import source_root, ss_infer_binary
from slipsense.hil_sim.sil.node import NODE_BINARY, NodeProcess
from slipsense.hil_sim.sil.report import summarize
from slipsense.hil_sim.sil.robot import SilRobot, SilRun
from slipsense.hil_sim.sil.scenario import DEFAULT_SCENARIO, Link, load_scenario
from slipsense.hil_sim.slip.controller import ApexController
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.host.protocol import bus as host_bus

REPO = source_root()
SS_INFER = ss_infer_binary()
GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"
MLP_STATUS_BITS = 1 | 32  # the network's own Status bits (docs/fixedpoint.md)


@pytest.fixture(scope="module", autouse=True)
def _built() -> None:
    for exe in (NODE_BINARY, SS_INFER):
        if not exe.is_file():
            pytest.fail(f"{exe} is missing: run `make firmware-host` first")


def udp_spec() -> str:
    return f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"


def scenario(**changes):
    base = load_scenario(DEFAULT_SCENARIO)
    link = changes.pop("link", None)
    clock = changes.pop("clock", None)
    scn = dataclasses.replace(base, **changes)
    if link is not None:
        scn = dataclasses.replace(scn, link=link)
    if clock is not None:
        scn = dataclasses.replace(scn, clock=clock)
    return scn


def run_loop(scn, spec: str | None = None, boot_id: int = 17, on_stride=None) -> SilRun:
    spec = spec or udp_spec()
    with NodeProcess(spec, lockstep=scn.clock_mode == "lockstep", boot_id=boot_id), \
            host_bus.open_bus(spec) as bus:
        return SilRobot(scn, bus, spec, on_stride=on_stride).run(progress=False)


def offline_firmware(run: SilRun) -> tuple[list[int], np.ndarray]:
    """ss_infer --self-calibrate on the raw inputs the robot put on the bus, for every stride the
    node answered, in order as one run (the node's calibration runs along its strides)."""
    recs = run.records
    rows, idx = [], []
    for i in range(1, len(recs)):
        r, p = recs[i], recs[i - 1]
        if "APEX_ESTIMATE" not in r.response:
            continue
        t_f = (r.t_td_us - p.t_lo_us) % 2**32
        t_s = (r.t_lo_us - r.t_td_us) % 2**32
        t_s_prev = (p.t_lo_us - p.t_td_us) % 2**32
        rows.append(f"0,{t_f},{t_s},{r.cmd_raw[0]},{r.cmd_raw[1]},{t_s_prev},"
                    f"{p.cmd_raw[0]},{p.cmd_raw[1]}")
        idx.append(i)
    out = subprocess.run([str(SS_INFER), "--self-calibrate"], input="\n".join(rows) + "\n",
                         capture_output=True, text=True, check=True).stdout
    return idx, np.array([[int(v) for v in line.split(",")] for line in out.split()])


def raw_inputs(run: SilRun, idx: list[int]) -> np.ndarray:
    """(N, 7) the raw inputs the robot put on the bus for the strides idx (firmware order)."""
    recs, rows = run.records, []
    for i in idx:
        r, p = recs[i], recs[i - 1]
        rows.append([(r.t_td_us - p.t_lo_us) % 2**32, (r.t_lo_us - r.t_td_us) % 2**32,
                     r.cmd_raw[0], r.cmd_raw[1], (p.t_lo_us - p.t_td_us) % 2**32,
                     p.cmd_raw[0], p.cmd_raw[1]])
    return np.array(rows, dtype=np.int64)


def pair_noise_us(q, raw: np.ndarray, bias_after: np.ndarray, k: np.ndarray) -> np.ndarray:
    """The switch-noise residual the node computes for each consecutive pair (k-1, k): both
    windows' durations corrected by the bias its estimate of k used (the bias after k-1)."""
    from slipsense.model_export.fixedpoint.qref import noise_residual, pair_raw
    from slipsense.model_export.fixedpoint.qselfcal import correct

    b = bias_after[k - 1]
    return noise_residual(q, pair_raw(correct(raw[k - 1], b), correct(raw[k], b)))


def bus_outputs(run: SilRun, idx: list[int]) -> np.ndarray:
    out = []
    for i in idx:
        e = run.records[i].response["APEX_ESTIMATE"].raw
        p = run.records[i].response["APEX_PREDICTION"].raw
        out.append([e["Xdot"], e["Y"], p["XdotNext"], p["YNext"], e["Status"]])
    return np.array(out)


def test_truth_mode_converges_and_every_liftoff_is_answered():
    s = summarize(run_loop(scenario(strides=40, mode="truth")))
    assert s.strides_run == 40 and s.converged, s.text()
    assert s.missing_responses == 0 and s.lost == 0 and s.node_lost is None
    assert s.boot_ids == [17] and not s.second_node
    # the node answers every stride with a flight before it: PHASE_TIMING for strides 1..39
    assert s.frames_received["PHASE_TIMING"] == 39
    assert s.frames_sent["LEG_COMMAND"] == 40 and s.frames_sent["SIM_CONTACT_EDGE"] == 80


def test_bus_estimates_equal_offline_firmware_across_a_timer_wrap():
    # start 2 s before the 32-bit microsecond timer wraps: strides straddle the wrap
    scn = scenario(strides=25, mode="truth",
                   clock=dataclasses.replace(load_scenario(DEFAULT_SCENARIO).clock,
                                             start_s=4292.9))
    run = run_loop(scn)
    assert any(r.t_lo_us < r.t_td_us for r in run.records) or any(
        b.t_td_us < a.t_lo_us for a, b in zip(run.records, run.records[1:], strict=False)), \
        "the run did not cross the timer wrap"
    idx, want = offline_firmware(run)
    got = bus_outputs(run, idx)
    assert len(idx) >= 20
    np.testing.assert_array_equal(got[:, :4], want[:, :4])
    np.testing.assert_array_equal(got[:, 4] & MLP_STATUS_BITS, want[:, 4])
    assert not np.any(got[:, 4] & (8 | 16)), "a stride ran on a stale or default command"


def test_a_biased_switch_is_learned_and_the_loop_converges():
    # touchdown seen 0.9 ms late, liftoff 0.5 ms early: a 1.4 ms bias sum unknown to the node
    scn = load_scenario(REPO / "hil_sim" / "sil" / "scenarios" / "biased.toml")
    s = summarize(run_loop(scn))
    assert s.ok, s.text()
    assert s.true_timing_bias_ms == pytest.approx(1.4)
    assert s.node_timing_bias_state == "learning"
    assert abs(s.node_timing_bias_ms - 1.4) < 0.1, s.text()
    assert s.final_distance < 0.02
    # the switch-noise network reads the durations without the learned bias, so the learned
    # two-window limit follows the switch's 0.15 ms jitter, not its 1.4 ms bias (the card's
    # 76.8 mm)
    assert s.node_step_limit_m < 0.02, s.text()


def test_an_ideal_switch_learns_nothing_at_a_gait_in_the_learn_corner():
    # a slow, low gait where the bias network misjudges the stride by about 1.3 ms
    # (selfcal_deadband --gaits): learning it would pull the estimate 0.1 m/s off
    from slipsense.hil_sim.sil.scenario import Apex

    apex = Apex(xdot=0.6, y=1.0)
    s = summarize(run_loop(scenario(start=apex, setpoint=apex)))
    assert s.ok, s.text()
    assert s.node_timing_bias_state == "learning"
    assert s.node_timing_bias_ms == 0.0, s.text()
    assert s.est_xdot_rms < 0.03, s.text()


def test_a_jittery_switch_converges_through_the_stride_filter():
    # 0.2 ms of jitter: the node's prediction alone leaves the loop 0.03 from the set-point; the
    # controller's stride filter, fed the node's estimates, keeps it within the tolerance
    scn = load_scenario(REPO / "hil_sim" / "sil" / "scenarios" / "noisy.toml")
    assert scn.stride_filter is not None
    run = run_loop(scn)
    s = summarize(run)
    assert s.ok, s.text()
    assert s.controlled_on.get("filtered", 0) >= 95 and s.steered_fraction == 1.0
    # the filter's apex is closer to the truth than the node's estimate it was made from
    assert s.filtered_xdot_rms < 0.7 * s.est_xdot_rms, s.text()
    assert sum(r.filtered is not None for r in run.records) >= 95


def test_the_stride_filter_carries_a_lost_estimate_on_its_prior():
    scn = load_scenario(REPO / "hil_sim" / "sil" / "scenarios" / "noisy.toml")
    scn = dataclasses.replace(scn, link=Link(drop=0.05, seed=3))
    s = summarize(run_loop(scn))
    # the strides after a lost answer are steered by the filter alone, and counted as fallbacks
    assert s.controlled_on.get("filter_only", 0) > 0, s.text()
    assert "no_prediction" not in s.controlled_on, s.text()
    assert s.fallbacks == s.controlled_on["filter_only"]
    assert not s.ok and s.final_distance < 0.02, s.text()


def test_a_run_the_estimator_did_not_steer_is_not_ok():
    # a robot with a 1.2 m leg against a node for a 1.0 m leg: the node refuses every command
    # (longer than its leg), its estimates carry the default command, the controller falls back
    base = load_scenario(DEFAULT_SCENARIO)
    scn = dataclasses.replace(base, strides=30,
                              robot=dataclasses.replace(base.robot, leg_length_m=1.2))
    s = summarize(run_loop(scn))
    assert not s.ok
    assert s.steered_fraction < 0.95 and s.fallbacks > 0
    assert any("steered" in p for p in s.problems()), s.problems()
    assert "result: CHECK: " in s.text()


def test_lockstep_runs_repeat_exactly():
    # a loaded machine must not turn a late answer into a missing one: only the node's
    # arithmetic is under test here, so the robot waits up to 5 s for each
    base = scenario(strides=15, mode="truth")
    scn = scenario(strides=15, mode="truth",
                   link=dataclasses.replace(base.link, response_timeout_s=5.0))
    a, b = run_loop(scn), run_loop(scn, boot_id=99)
    frames = [[(n, tuple(sorted(r.response[n].raw.items()))) for n in sorted(r.response)]
              for r in a.records], \
             [[(n, tuple(sorted(r.response[n].raw.items()))) for n in sorted(r.response)]
              for r in b.records]
    assert frames[0] == frames[1]
    assert sum(len(r.response) for r in a.records) >= 3 * 13


def test_estimate_mode_commands_come_from_the_nodes_predictions():
    """The wiring of the estimator-in-the-loop, whatever the model: command i is the controller's
    answer to the APEX_PREDICTION the node sent at liftoff i-1, converted from SI."""
    scn = scenario(strides=12)
    run = run_loop(scn)
    recs = run.records
    ctl = ApexController(SlipParams(), scn.setpoint.xdot, scn.setpoint.y)
    v, L = math.sqrt(scn.robot.gravity * scn.robot.leg_length_m), scn.robot.leg_length_m
    used = 0
    for prev, r in zip(recs, recs[1:], strict=False):
        pred = prev.response.get("APEX_PREDICTION")
        if pred is None:
            assert r.control_source == "warmup"
            continue
        phi, zeta = ctl(r.index, np.array([pred.phys["XdotNext"] / v]),
                        np.array([pred.phys["YNext"] / L]))
        assert r.control_source == "prediction"
        assert (r.phi_td, r.zeta_td) == pytest.approx((phi[0], zeta[0]), abs=1e-12)
        used += 1
    assert recs[0].control_source == "warmup" and used >= 5


def test_closed_loop_converges_with_the_estimator_in_the_loop():
    """What the SIL must show: 100 strides from (1.6, 1.3) to the set-point on the node's
    predictions (the trained model exported as ss_model_default)."""
    s = summarize(run_loop(scenario()))
    assert s.controlled_on.get("prediction", 0) >= 95, s.text()
    assert s.converged and s.strides_run == 100 and not s.failure, s.text()
    # the robot is the model's: the dynamics check has enough pairs and finds nothing
    assert s.dynamics.pairs >= 90 and not s.dynamics.mismatch, s.text()


def test_a_leg_unlike_the_models_is_told_by_the_dynamics_check_not_the_status():
    # radial damping 25% above the robot file's: each stride fits a damped SLIP, so the
    # per-stride status stays quiet while every prediction of the next apex is too fast
    scn = load_scenario(REPO / "hil_sim" / "sil" / "scenarios" / "leg_mismatch.toml")
    assert scn.true_leg is not None and scn.true_leg.c_zeta > scn.robot.c_zeta
    s = summarize(run_loop(scn))
    assert s.flagged_estimates <= 5, s.text()
    assert s.est_xdot_rms > 0.02, s.text()  # m/s: the estimates are off by more than the floor
    check = s.dynamics
    assert check.mismatch and check.median < -check.bound, s.text()
    assert "the robot does not run like the model's leg" in s.problems()
    assert "dynamics check: " in s.text() and "do not run like the model's leg" in s.text()


def test_killed_node_is_reported_lost_within_a_second():
    spec = udp_spec()
    scn = scenario(strides=200, mode="truth")
    node = NodeProcess(spec, lockstep=True, boot_id=3).start()
    killed: dict[str, float] = {}

    def kill_at_10(rec) -> None:
        if rec.index == 10:
            node.kill()
            killed["t"] = time.monotonic()

    try:
        with host_bus.open_bus(spec) as bus:
            run = SilRobot(scn, bus, spec, on_stride=kill_at_10).run(progress=False)
            noticed = time.monotonic()
    finally:
        node.stop()
    assert run.node_lost is not None and "no frame from the node" in run.node_lost
    assert 10 < len(run.records) < 200
    # the report comes from the silence limit (0.6 s in the default scenario, under the 1 s a
    # controller can wait), not from a hang; the measured latency is in bench/bench_sil.py
    assert scn.link.node_lost_s < 1.0
    assert noticed - killed["t"] < 5.0


def test_no_node_at_all_is_reported_lost():
    spec = udp_spec()
    with host_bus.open_bus(spec) as bus:
        run = SilRobot(scenario(strides=20, mode="truth"), bus, spec).run(progress=False)
    assert run.node_lost is not None and "never heard" in run.node_lost


def test_dropped_and_duplicated_frames_are_counted():
    link = Link(response_timeout_s=0.05, drop=0.04, duplicate=0.04, seed=5)
    run = run_loop(scenario(strides=40, mode="truth", link=link))
    s = summarize(run)
    inj = run.injector.counts
    assert inj.dropped >= 5 and inj.duplicated >= 5  # the seed gives enough of each
    assert s.duplicated == inj.duplicated
    assert s.lost == inj.dropped - run.injector.undetectable_drops()
    assert s.out_of_order == 0


def test_reordered_frames_are_counted():
    link = Link(response_timeout_s=0.05, reorder=0.05, seed=11)
    run = run_loop(scenario(strides=40, mode="truth", link=link))
    s = summarize(run)
    assert run.injector.counts.reordered >= 5
    assert s.out_of_order == run.injector.counts.reordered
    assert s.duplicated == 0


def test_second_node_on_the_bus_is_detected():
    spec = udp_spec()
    scn = scenario(strides=10, mode="truth")
    with NodeProcess(spec, lockstep=True, boot_id=1), NodeProcess(spec, lockstep=True, boot_id=2), \
            host_bus.open_bus(spec) as bus:
        run = SilRobot(scn, bus, spec).run(progress=False)
    s = summarize(run)
    assert s.second_node and sorted(s.boot_ids) == [1, 2]
    assert "SECOND NODE" in s.text() and not s.ok
    assert s.duplicated > 0  # two senders of one frame: their alive counters collide


def test_realtime_mode_answers_each_liftoff():
    # a 0.1 m leg: strides of about 0.25 s, so a few take a second of wall time
    base = load_scenario(DEFAULT_SCENARIO)
    scn = dataclasses.replace(base, strides=5, mode="truth", clock_mode="realtime",
                              robot=dataclasses.replace(base.robot, leg_length_m=0.1))
    run = run_loop(scn)
    answered = [r for r in run.records[1:] if "PHASE_TIMING" in r.response]
    assert len(answered) == 4 and run.node_lost is None
    # the frame came after its liftoff edge went out (bus time and wall time share time.time())
    assert all(r.response["PHASE_TIMING"].t_bus > r.lo_sent_wall for r in answered)
    # the node timed the phases on its own clock: stance durations are positive and flagged clean
    assert all(r.response["PHASE_TIMING"].raw["TStance"] > 0 for r in answered)


def test_the_node_flags_a_step_between_strides_as_the_reference_does():
    """On ground that steps 0.2 L up and down, the node's Status 128 is the consistency check
    of each window or the two-window check of consecutive strides, its limit learned along the
    run, exactly as the integer reference computes both from the same inputs; the two-window
    check flags the strides whose touchdown met a step and, of the others, at most the one
    after a step, whose window before it read the stepped flight. (Near this set-point the
    consistency check flags these steps too; tests/estimator/test_innovation.py has steps only
    two windows see, and firmware/tests/test_app.c the node's rule on a network whose outputs
    it sets.)"""
    from slipsense.hil_sim.sil.scenario import Terrain
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.fixedpoint.qref import (
        innovation_limit_now,
        innovation_start,
        innovation_step,
        innovation_track,
    )
    from slipsense.model_export.fixedpoint.quantize import Robot, quantize_loaded

    q = quantize_loaded(load_model("default"), Robot())  # what the node links
    assert q.innovation_limit_raw > 0
    terrain = Terrain(kind="steps", heights=(0.0, 0.0, 0.0, 0.0, 0.2, 0.2, 0.2, 0.2))
    run = run_loop(scenario(strides=40, mode="truth", terrain=terrain))
    idx, want = offline_firmware(run)
    got = bus_outputs(run, idx)
    assert len(idx) >= 35
    follows = np.array([k > 0 and idx[k] == idx[k - 1] + 1 for k in range(len(idx))])
    k = np.flatnonzero(follows)
    two_window = np.zeros(len(idx), dtype=bool)
    outside = (want[:, 4] & 1) != 0  # the node learns only from pairs inside the region
    learn = ~outside[k - 1] & ~outside[k]
    noise = pair_noise_us(q, raw_inputs(run, idx), want[:, 5], k)
    two_window[k] = innovation_track(q, want[k - 1, 3], want[k, 1], learn=learn,
                                     noise_us=noise)[0] != 0
    check = (want[:, 4] & 128) != 0
    np.testing.assert_array_equal((got[:, 4] & 128) != 0, check | two_window)
    stepped = np.array([run.records[i].h != run.records[i - 1].h for i in idx])
    after = np.array([run.records[i - 1].h != run.records[i - 2].h for i in idx])
    assert stepped.sum() >= 8 and two_window[stepped].all()
    assert not two_window[~stepped & ~after].any(), "a flat-ground stride flagged by two windows"
    # the limit the node says it has learned (NODE_RX.StepLimit, its last heartbeat) is the
    # reference's after one of the last strides
    mean, limits = innovation_start(q), []
    for j, teach, r in zip(k, learn, noise, strict=True):
        mean = innovation_step(q, mean, int(want[j - 1, 3]), int(want[j, 1]), bool(teach),
                               int(r))[1]
        limits.append(innovation_limit_now(q, mean))
    assert run.watch.last_step_limit_m is not None
    assert round(run.watch.last_step_limit_m * 1e4) in limits[-3:]
    assert min(limits) < q.innovation_limit_raw  # it learned something
