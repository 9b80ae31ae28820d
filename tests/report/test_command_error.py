"""report.command_error: the logged commands are moved as asked, and a model reading commands
that are not the leg's gets worse with the size of the error."""

from __future__ import annotations

import numpy as np
import pytest

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.dataset import generate
from slipsense.model_export.report.command_error import logged_inputs, scores


@pytest.fixture(scope="module")
def windows():
    return generate(600, SlipParams(), seed=424_243, progress=False)


def test_a_bias_moves_both_strides_commands_and_nothing_else(windows):
    cols = windows.features()
    moved = logged_inputs(cols, "zeta_td", "bias", 0.003, np.random.default_rng(0))
    for name, v in cols.items():
        want = v + 0.003 if name in ("zeta_td", "zeta_td_prev") else v
        np.testing.assert_array_equal(moved[name], want)


def test_white_error_has_the_asked_spread(windows):
    cols = windows.features()
    moved = logged_inputs(cols, "phi_td", "noise", 0.01, np.random.default_rng(1))
    d = moved["phi_td"] - cols["phi_td"]
    assert abs(np.std(d) - 0.01) < 0.002 and abs(np.mean(d)) < 0.002
    assert not np.array_equal(moved["phi_td_prev"] - cols["phi_td_prev"], d)


def test_the_estimate_gets_worse_as_the_logged_angle_leaves_the_applied_one(windows):
    model, rng = load_model("default"), np.random.default_rng(2)
    cols = windows.features()
    mae = [scores(model, logged_inputs(cols, "phi_td", "bias", b, rng), windows.targets)
           ["xdot_mae"] for b in (0.0, 0.002, 0.005)]
    assert mae[0] < mae[1] < mae[2], mae
    assert mae[2] > 4 * mae[0], mae


def test_unknown_commands_and_kinds_are_refused(windows):
    cols = windows.features()
    with pytest.raises(ValueError, match="command must be one of"):
        logged_inputs(cols, "t_stance", "bias", 0.1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="kind 'bias' or 'noise'"):
        logged_inputs(cols, "phi_td", "drift", 0.1, np.random.default_rng(0))


@pytest.mark.parametrize("argv, message", [(["--phi-rad", "x"], "not a comma-separated list"),
                                           (["--zeta", "0.001,-1"], "must be > 0")])
def test_bad_error_sizes_are_one_line_errors(argv, message, capsys):
    from slipsense.model_export.report.command_error import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err
