"""The dynamics check on a decoded log: only the immediately previous stride's prediction pairs
with an estimate (across the 8-bit stride wrap), both estimates must have status 0, and the leg's
scale comes from a robot file or the shipped robot the node names."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slipsense.hil_sim.slip.robotfile import DEFAULT_ROBOT, load_robot
from slipsense.host.cli import main
from slipsense.host.logger.dynamics import log_dynamics, speed_scale, xdot_innovations


def _est(stride: int, xdot: float, status: int = 0) -> dict[str, object]:
    return {"frame": "APEX_ESTIMATE", "APEX_ESTIMATE.Stride": str(stride),
            "APEX_ESTIMATE.Xdot": f"{xdot:.3f}", "APEX_ESTIMATE.Status": str(status)}


def _pred(stride: int, xdot_next: float) -> dict[str, object]:
    return {"frame": "APEX_PREDICTION", "APEX_PREDICTION.Stride": str(stride),
            "APEX_PREDICTION.XdotNext": f"{xdot_next:.3f}"}


def test_an_estimate_pairs_with_the_previous_strides_prediction_only():
    rows = [_est(254, 5.0), _pred(254, 5.1),
            _est(255, 5.3), _pred(255, 5.4),  # pairs with 254: 5.3 - 5.1
            _pred(0, 5.6), _est(0, 5.5, status=128),  # prediction first; pairs with 255, unclean
            _est(2, 6.0, status=1), _pred(2, 6.1),  # stride 1 missing: no pair
            _est(3, 6.4)]  # pairs with 2, whose estimate was flagged
    d, clean = xdot_innovations(rows)
    np.testing.assert_allclose(d, [5.3 - 5.1, 5.5 - 5.4, 6.4 - 6.1])
    np.testing.assert_array_equal(clean, [True, False, False])


def test_a_stride_256_strides_back_does_not_pair():
    rows = [_est(7, 5.0), _pred(7, 5.1)]
    rows += [_est(s % 256, 5.0) for s in range(9, 9 + 254)]  # predictions lost meanwhile
    rows += [_pred(7, 5.1), _est(8, 5.2)]  # stride 7's estimate was lost this time round
    d, _ = xdot_innovations(rows)
    assert len(d) == 0
    rows = [_est(7, 5.0), _pred(7, 5.1)]
    rows += [_pred(s % 256, 5.0) for s in range(8, 8 + 256)]  # estimates lost meanwhile
    rows += [_est(8, 5.2)]  # the prediction of stride 7 is fresh, its estimate long gone
    d, _ = xdot_innovations(rows)
    assert len(d) == 0
    rows = [_pred(7, 5.1)]
    rows += [_est(s % 256, 5.0) for s in range(8, 8 + 256)]  # predictions lost meanwhile
    rows += [_est(8, 5.2)]  # the estimate of stride 7 is fresh, its prediction long gone
    d, _ = xdot_innovations(rows)
    assert len(d) == 0


def test_the_scale_comes_from_a_robot_file_or_the_nodes_shipped_robot(tmp_path):
    r = load_robot(DEFAULT_ROBOT).robot
    want = math.sqrt(r.gravity * r.leg_length_m)
    assert speed_scale(DEFAULT_ROBOT, None) == (pytest.approx(want), f"robot file {DEFAULT_ROBOT}")
    assert speed_scale(None, r.robot_hash()) == (pytest.approx(want), "shipped robot default")
    scale, why = speed_scale(None, 0x1234)
    assert scale is None and "0x1234 is no shipped robot" in why
    assert speed_scale(None, None) == (None, "no NODE_IDENTITY heard")


def test_a_log_without_a_scale_gives_the_median_and_no_verdict():
    rows = []
    for s in range(40):
        rows += [_est(s, 5.0 - 0.05), _pred(s, 5.0)]  # every estimate 0.05 m/s below
    line = log_dynamics(rows)
    assert "median -0.0500 m/s over 39 pairs" in line and "no verdict" in line
    assert "do not run" not in line
    rows.append({"frame": "NODE_IDENTITY",
                 "NODE_IDENTITY.RobotHash": str(load_robot(DEFAULT_ROBOT).robot.robot_hash())})
    line = log_dynamics(rows)
    assert line.startswith("dynamics check (shipped robot default): ")
    assert "do not run like the model's leg" in line  # 0.05 m/s is 0.016 at L = 1 m
    assert log_dynamics([_est(3, 5.0)]) == ""


def test_decode_refuses_a_bad_robot_file_before_reading(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\nbeta = -1\n")
    log = tmp_path / "x.log"
    log.write_text("(1.0) vcan0 180#0000000000000000\n")
    assert main(["decode", str(log), "--out", str(tmp_path / "x.csv"), "--robot",
                 str(bad)]) != 0
    assert "robot.beta" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
