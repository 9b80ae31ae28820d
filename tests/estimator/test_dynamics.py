"""The dynamics check: a run whose x' estimates sit off the previous strides' predictions of them,
the same way stride after stride, does not run like the model's leg; jitter and a few terrain
steps do not move the verdict, and `slipsense estimate` warns where the leg's damping is not the
card's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.rollout import rollout
from slipsense.host.cli import main
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.dynamics import (
    MIN_PAIRS,
    TOLERANCE,
    clean_pairs,
    dynamics_check,
)
from slipsense.model_export.estimator.families import FAMILIES
from slipsense.model_export.estimator.features import (
    HISTORY_INPUTS,
    feature_matrix,
    window_features,
)
from slipsense.model_export.estimator.innovation import innovation


def test_an_offset_beyond_the_tolerance_and_the_noise_is_a_mismatch():
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 0.002, 200)
    assert not dynamics_check(noise).mismatch
    assert dynamics_check(noise + 2 * TOLERANCE).mismatch
    assert dynamics_check(noise - 2 * TOLERANCE).mismatch
    assert not dynamics_check(noise + 0.5 * TOLERANCE).mismatch


def test_a_noisy_switch_widens_the_bound_and_steps_do_not_move_the_median():
    rng = np.random.default_rng(2)
    jitter = rng.normal(0.0, 0.05, 40)  # the bound grows as sqrt(pi/2) sigma / sqrt(n)
    check = dynamics_check(jitter + 1.5 * TOLERANCE)
    assert check.bound > 2 * TOLERANCE and not check.mismatch
    flat = rng.normal(0.0, 0.001, 100)
    flat[::10] = 0.2  # one stride in ten lands on a step
    assert abs(dynamics_check(flat).median) < 0.001


def test_few_pairs_give_no_verdict_and_unclean_pairs_do_not_count():
    d = np.full(MIN_PAIRS, 0.1)
    assert dynamics_check(d).mismatch
    short = dynamics_check(d[:-1])
    assert not short.decided and not short.mismatch and short.pairs == MIN_PAIRS - 1
    d = np.r_[np.full(30, 0.1), np.full(30, np.nan)]
    clean = np.r_[np.zeros(25, bool), np.ones(35, bool)]
    assert dynamics_check(d, clean).pairs == 5
    assert dynamics_check(np.array([])).pairs == 0


def test_a_pair_is_clean_when_both_strides_have_status_zero():
    status = np.array([0, 0, 128, 0, 0, 1])
    prev = np.array([-1, 0, 1, 2, -1, 4])
    np.testing.assert_array_equal(clean_pairs(status, prev),
                                  [False, True, False, False, False, False])


def test_the_x_innovation_is_the_estimate_less_the_previous_prediction():
    est = np.array([[1.0, 2.0, 1.1, 2.1], [1.3, 2.2, 1.4, 2.3], [1.5, 2.5, 1.6, 2.6]])
    prev = np.array([-1, 0, -1])
    np.testing.assert_allclose(innovation(est, prev, "xdot"), [np.nan, 1.3 - 1.1, np.nan])
    np.testing.assert_allclose(innovation(est, prev), [np.nan, 2.2 - 2.1, np.nan])


@pytest.fixture(scope="module")
def model():
    return load_model("default")


def _runs_csv(path, model, leg: SlipParams, m: int = 30, n: int = 10, seed: int = 5) -> int:
    """The consecutive strides of m runners of the Raibert family on `leg`, each runner's in
    order; returns the number of rows."""
    rng = np.random.default_rng(seed)
    ro = rollout(leg, rng.uniform(1.0, 2.0, m), rng.uniform(1.5, 2.5, m),
                 FAMILIES["raibert"](leg, model.card["ranges"], rng), n)
    rows = []
    for r in range(m):
        for i in range(1, n):
            if ro.failure[r, i] != 0 or not np.isfinite(ro.t_lo[r, i]):
                break
            f = window_features(*(a[r:r + 1, i - 1:i + 1] for a in (ro.t_td, ro.t_lo, ro.phi_td,
                                                                     ro.zeta_td)))
            rows.append(feature_matrix(f, HISTORY_INPUTS)[0])
    path.write_text(",".join(HISTORY_INPUTS) + "\n"
                    + "".join(",".join(f"{v:.12g}" for v in row) + "\n" for row in rows))
    return len(rows)


@pytest.mark.parametrize("backend", ["float", "reference"])
def test_estimate_warns_where_the_legs_damping_is_not_the_cards(model, tmp_path, capsys,
                                                                backend):
    card_leg = SlipParams(**model.card["params"])
    for name, leg, warned in (("card", card_leg, False),
                              ("damped", dataclasses.replace(card_leg, c_zeta=0.25), True)):
        assert _runs_csv(tmp_path / f"{name}.csv", model, leg) > 100
        assert main(["estimate", "--in", str(tmp_path / f"{name}.csv"), "--out",
                     str(tmp_path / f"{name}_out.csv"), "--backend", backend, "--quiet"]) == 0
        err = capsys.readouterr().err
        assert ("do not run like the model's leg" in err) is warned, err
    assert "m/s over" in err and "--self-calibrate" in err


def test_a_switch_bias_warns_until_it_is_self_calibrated(model, tmp_path, capsys):
    from slipsense.model_export.estimator.innovation import switch_of

    params = SlipParams(**model.card["params"])
    rng = np.random.default_rng(5)
    m, n = 12, 60
    ro = rollout(params, rng.uniform(1.4, 1.8, m), rng.uniform(1.3, 1.6, m),
                 FAMILIES["er"](params, model.card["ranges"], rng), n)
    t_td, t_lo = switch_of(model.card, "robot", seed=2).edge_times(ro)  # the typical switch
    lines = []
    for r in range(m):
        for i in range(1, n):
            if ro.failure[r, i] != 0 or not np.isfinite(ro.t_lo[r, i]):
                break
            f = window_features(*(a[r:r + 1, i - 1:i + 1] for a in (t_td, t_lo, ro.phi_td,
                                                                     ro.zeta_td)))
            lines.append(f"{r}," + ",".join(f"{v:.12g}" for v in
                                            feature_matrix(f, HISTORY_INPUTS)[0]))
    assert len(lines) > 300
    path = tmp_path / "typical.csv"
    path.write_text("run," + ",".join(HISTORY_INPUTS) + "\n" + "\n".join(lines) + "\n")
    for extra, warned in (([], True), (["--self-calibrate"], False)):
        assert main(["estimate", "--in", str(path), "--out", str(tmp_path / "out.csv"),
                     "--quiet", *extra]) == 0
        err = capsys.readouterr().err
        assert ("do not run like the model's leg" in err) is warned, err
