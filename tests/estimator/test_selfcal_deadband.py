"""The self-calibration's deadband: the bias network's own error at a gait is not applied on a
switch without bias, and the committed default's deadband is what its measurement gives."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.model_export.estimator import selfcal
from slipsense.model_export.estimator.card import MODELS_DIR, load_model
from slipsense.model_export.estimator.features import HISTORY_INPUTS
from slipsense.model_export.estimator.selfcal_deadband import (
    deadband_of,
    gait_summary,
    learn_corner,
    main,
    measure_deadband,
    model_gait_windows,
)
from slipsense.model_export.report.selfcal import biased_runs


@pytest.fixture(scope="module")
def default_model():
    return load_model("default")


def test_the_deadband_is_the_quantile_of_the_finite_errors() -> None:
    e = np.array([-4.0, 1.0, np.nan, -2.0, 3.0, np.inf])
    assert deadband_of(e, 0.5) == pytest.approx(2.5)  # |e| of the four finite: 1, 2, 3, 4
    with pytest.raises(ValueError, match="no finite innovation"):
        deadband_of(np.array([np.nan]))


def test_the_default_deadband_covers_its_quantile_of_fresh_noise_free_strides(default_model):
    """Measured again on another draw of flat-ground runs, the deadband is the card's: the
    card holds what its command gives, not a number chosen by hand."""
    card_deadband = default_model.card["self_calibration"]["deadband"]
    fresh, n = measure_deadband(default_model, runners=400, seed=77)
    assert n > 3000
    assert fresh == pytest.approx(card_deadband, rel=0.15)


def _final_corrections(model, runs) -> np.ndarray:
    _, _, bias = selfcal.selfcal_predict(model, runs.X, runs.runs)
    return np.array([bias[runs.runs.run == r][-1] for r in range(runs.runs.n_runs)])


def test_an_ideal_switch_gets_no_correction_at_the_gaits_a_controller_settles_to(
        default_model, monkeypatch):
    """E/R runs settle to a steady gait; with an ideal switch all the filter can learn there is
    the network's own error. The card's deadband keeps it unapplied; without it 7% of the runs
    end with a correction."""
    params = SlipParams(**default_model.card["params"])
    runs = biased_runs(params, "er", 200, 60, seed=4242, edge_bias_max_s=0.0, jitter_s=0.0)
    assert runs.runs.n_runs > 100
    with_deadband = _final_corrections(default_model, runs)
    assert np.mean(with_deadband != 0) <= 0.02

    from_model = selfcal.SelfCalibration.from_model
    monkeypatch.setattr(selfcal.SelfCalibration, "from_model", classmethod(
        lambda cls, model: dataclasses.replace(from_model(model), deadband=0.0)))
    without = _final_corrections(default_model, runs)
    assert np.mean(without != 0) > 0.04


def test_write_stores_the_deadband_in_a_copy_of_the_card(tmp_path, capsys):
    for f in MODELS_DIR.glob("default*"):
        if not f.name.startswith("default_terrain"):
            shutil.copy(f, tmp_path / f.name)
    card = tmp_path / "default.json"
    doc = json.loads(card.read_text())
    del doc["self_calibration"]["deadband"], doc["self_calibration"]["learn_corner"]
    card.write_text(json.dumps(doc, indent=2) + "\n")
    assert main(["--model", str(card), "--runners", "50", "--write"]) == 0
    out = capsys.readouterr().out
    assert "self-calibration deadband" in out and "learn corner: estimates below" in out
    assert "wrote" in out
    sc = json.loads(card.read_text())["self_calibration"]
    assert 0 < sc["deadband"] < 0.01 and len(sc["learn_corner"]) == 2
    assert load_model(card).card["self_calibration"]["deadband"] == sc["deadband"]


def test_train_selfcal_measures_the_deadband_and_corner_and_export_writes_them(tmp_path,
                                                                             capsys):
    from slipsense.host.cli import main as cli

    ds = tmp_path / "ds.npz"
    assert cli(["dataset", "--samples", "3000", "--out", str(ds), "--quiet"]) == 0
    assert cli(["train", "--dataset", str(ds), "--hidden", "8", "--epochs", "2", "--name", "tiny",
                "--out-dir", str(tmp_path / "m"), "--quiet"]) == 0
    card = tmp_path / "m" / "tiny.json"
    assert cli(["train-selfcal", "--model", str(card), "--dataset", str(ds), "--hidden", "8",
                "--epochs", "2", "--quiet"]) == 0
    sc = json.loads(card.read_text())["self_calibration"]
    assert sc["deadband"] > 0
    assert cli(["export", "--model", str(card), "--out", str(tmp_path / "c"), "--quiet"]) == 0
    c_text = (tmp_path / "c" / "model_tiny.c").read_text()
    us = round(sc["deadband"] * 1e6 * np.sqrt(1.0 / 9.81))
    assert f".selfcal_deadband_us = {us}," in c_text
    # what train-selfcal stored is what the measuring command gives for this card
    capsys.readouterr()
    assert main(["--model", str(card)]) == 0
    out = capsys.readouterr().out
    assert f"self-calibration deadband {sc['deadband']:.6f}" in out
    if "learn_corner" in sc:
        cx, cy = sc["learn_corner"]
        assert f"estimates below x' {cx:.3f} and y {cy:.3f}" in out
        assert f".selfcal_corner_raw = {{{round(cx * 9.81**0.5 * 1000)}, " in c_text
    else:
        assert "learn corner: none" in out and "selfcal_corner_raw" not in c_text


def test_a_model_without_a_self_calibration_network_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--model", "four_input"])
    assert exc.value.code == 2
    assert "no self-calibration network" in capsys.readouterr().err


def test_steady_gait_windows_hold_the_gaits_they_name(default_model):
    """Each window repeats one stride (its stance and command twice) and the estimator reads
    it as the apex it was built from: the windows are the gaits the table names."""
    apexes, X = model_gait_windows(default_model, grid=(12, 11))
    assert len(apexes) > 80
    names = list(HISTORY_INPUTS)
    for now, prev in (("t_stance", "t_stance_prev"), ("phi_td", "phi_td_prev"),
                      ("zeta_td", "zeta_td_prev")):
        np.testing.assert_allclose(X[:, names.index(now)], X[:, names.index(prev)], rtol=1e-12)
    err = np.abs(default_model.predict(X)[:, :2] - apexes)
    assert np.median(err) < 0.003


def test_the_deadband_covers_the_bias_networks_error_at_most_steady_gaits(default_model):
    apexes, X = model_gait_windows(default_model)
    e = default_model.bias_innovation(X)
    deadband = default_model.card["self_calibration"]["deadband"]
    assert np.mean(np.abs(e) > deadband) <= 0.05
    text = gait_summary(apexes, e, deadband, ms=1.0, worst=3)
    assert text.count("\n") == 3 and "beyond the deadband" in text


def test_the_card_holds_the_learn_corner_its_command_gives(default_model):
    apexes, X = model_gait_windows(default_model)
    sc = default_model.card["self_calibration"]
    want = learn_corner(apexes, default_model.bias_innovation(X), sc["deadband"],
                        default_model.card["ranges"]["state"])
    assert want is not None and sc["learn_corner"] == pytest.approx(want)
    outside = selfcal.outside_corner(apexes, want)
    e = np.abs(default_model.bias_innovation(X[outside]))
    assert e.max() <= 2 * sc["deadband"]  # what the corner keeps from the filter


def test_an_ideal_switch_learns_nothing_at_steady_gaits_in_the_learn_corner(default_model,
                                                                            monkeypatch):
    """Forty strides of each steady gait the corner holds, an ideal switch: the filter learns
    nothing there; without the corner it learns the network's error at those gaits."""
    apexes, X = model_gait_windows(default_model, grid=(22, 21))
    corner = default_model.card["self_calibration"]["learn_corner"]
    X = np.repeat(X[~selfcal.outside_corner(apexes, corner)], 40, axis=0)
    runs = selfcal.Runs.from_ids(np.arange(len(X)) // 40)
    assert runs.n_runs >= 5
    _, _, bias = selfcal.selfcal_predict(default_model, X, runs)
    assert not bias.any()

    from_model = selfcal.SelfCalibration.from_model
    monkeypatch.setattr(selfcal.SelfCalibration, "from_model", classmethod(
        lambda cls, model: dataclasses.replace(from_model(model), corner=None)))
    _, _, bias = selfcal.selfcal_predict(default_model, X, runs)
    assert np.abs(bias).max() > 2 * default_model.card["self_calibration"]["deadband"]


@pytest.mark.parametrize("corner", [[1.1], [1.1, -0.2], [1.1, "1.2"], "1.1,1.2", [1.1, 1e9]])
def test_a_card_with_a_malformed_learn_corner_is_refused(default_model, corner):
    from slipsense.model_export.estimator.card import ModelError, check_card

    card = json.loads(json.dumps(default_model.card))
    check_card(card, default_model.card_path)  # the committed card is accepted
    card["self_calibration"]["learn_corner"] = corner
    with pytest.raises(ModelError, match="learn_corner must be \\[x', y\\]"):
        check_card(card, default_model.card_path)
