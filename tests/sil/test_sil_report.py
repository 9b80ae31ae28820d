"""The SIL summary's self-calibration line, from the node's last TIMING_BIAS (no run needed: the
frame is encoded by the Python protocol, as the node packs it)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from slipsense.hil_sim.sil.link import Received
from slipsense.hil_sim.sil.report import SilSummary, _timing_bias
from slipsense.host import protocol


def _run_with_bias(implausible: int) -> SimpleNamespace:
    signals = {"BiasSum": -0.0011, "BiasStd": 0.00005, "Strides": 64, "Stride": 80, "State": 1,
               "Implausible": implausible}
    data = protocol.encode("TIMING_BIAS", signals, counter=3)
    msg = protocol.message("TIMING_BIAS")
    raw = msg.decode(data, decode_choices=False, scaling=False)
    phys = msg.decode(data, decode_choices=False)
    rec = Received("TIMING_BIAS", {k: int(v) for k, v in raw.items()}, dict(phys), 0.0, 0.0, data)
    sensor = SimpleNamespace(bias_td_s=0.0, bias_lo_s=0.0)
    return SimpleNamespace(scenario=SimpleNamespace(sensor=sensor),
                           watch=SimpleNamespace(last_timing_bias=rec))


def _summary(**fields) -> SilSummary:
    base = dict(
        scenario="s", bus="udp", clock="lockstep", mode="prediction", strides_planned=10,
        strides_run=10, wall_s=1.0, strides_per_s=10.0, failure="", estimates=9,
        est_xdot_rms=0.0, est_xdot_max=0.0, est_y_rms=0.0, est_y_max=0.0, pred_xdot_rms=0.0,
        pred_y_rms=0.0, final_xdot=0.0, final_y=0.0, final_distance=0.0, converged=True,
        converged_at=1, controlled_on={}, frames_sent={}, frames_received={}, lost=0,
        duplicated=0, out_of_order=0, rejected={}, missing_responses=0, stale_frames=0,
        injected={}, boot_ids=[1], model_ids=[0x1EB7], second_node=False, node_lost=None,
        node_counters={}, flagged_estimates=0)
    return SilSummary(**{**base, **fields})


def _bias_line(text: str) -> str:
    return next(line for line in text.splitlines() if line.startswith("self-calibration ("))


@pytest.mark.parametrize("implausible", [0, 1])
def test_the_line_says_when_the_learned_sum_is_below_the_floor(implausible):
    fields = _timing_bias(_run_with_bias(implausible))
    assert fields["node_timing_bias_implausible"] is bool(implausible)
    assert fields["node_timing_bias_strides"] == 64
    assert abs(fields["node_timing_bias_ms"] + 1.1) < 1e-9
    line = _bias_line(_summary(**fields).text())
    assert line.startswith("self-calibration (learning, 64 strides averaged): the node's "
                           "timing-bias sum -1.100 ms (+- 0.050), the switch's true sum 0.000 ms")
    assert line.endswith(", implausible: below the floor") is bool(implausible)


def test_no_timing_bias_heard_is_not_implausible():
    run = _run_with_bias(1)
    run.watch.last_timing_bias = None
    fields = _timing_bias(run)
    assert "node_timing_bias_implausible" not in fields
    assert "implausible" not in _bias_line(_summary(**fields).text())


@pytest.mark.parametrize("limit,line", [
    (0.0061, "terrain-step check: the node's two-window limit 6.1 mm (NODE_RX.StepLimit; "
             "learned from this run's switch between the model's floor and its card's limit)"),
    (0.0, None), (None, None)])
def test_the_summary_says_which_step_limit_the_node_has_learned(limit, line):
    got = [ln for ln in _summary(node_step_limit_m=limit).text().splitlines()
           if ln.startswith("terrain-step check")]
    assert got == ([] if line is None else [line])


@pytest.mark.parametrize("median,pairs,problem,verdict", [
    (-0.02, 97, True, "do not run like the model's leg"),
    (0.001, 97, False, "run like the model's leg"),
    (-0.02, 5, False, "too few to tell"),
])
def test_the_summary_tells_a_leg_unlike_the_models(median, pairs, problem, verdict):
    s = _summary(dynamics_median=median, dynamics_bound=0.004, dynamics_pairs=pairs,
                 speed_scale=3.0)
    line = next(ln for ln in s.text().splitlines() if ln.startswith("dynamics check: "))
    assert verdict in line
    if pairs >= 20:
        assert f"median {median * 3.0:+.4f} m/s over {pairs}" in line
    assert ("the robot does not run like the model's leg" in s.problems()) is problem
    result = s.text().splitlines()[-1]
    assert ("the robot does not run like the model's leg" in result) is problem
