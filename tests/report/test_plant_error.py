"""report.plant_error: the committed default on a leg that is not its card's. A stiffness error
shows in the durations (the status flags it); a damping error moves x' and is not flagged, and
the dynamics check tells it on long runs."""

from __future__ import annotations

import dataclasses

import pytest

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.report.plant_error import parse_changes, score


@pytest.fixture(scope="module")
def model():
    return load_model("default")


def test_changes_are_parsed_and_bad_ones_named():
    p = SlipParams()
    assert parse_changes("beta=24, c_zeta=0.25,", p) == [("beta", 24.0), ("c_zeta", 0.25)]
    with pytest.raises(ValueError, match="FIELD one of"):
        parse_changes("gamma=1", p)
    with pytest.raises(ValueError, match="not a number"):
        parse_changes("beta=soft", p)
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        parse_changes("beta", p)


def test_a_stiffer_leg_is_flagged_and_a_more_damped_one_costs_x_speed(model):
    own = SlipParams(**model.card["params"])
    card = score(model, own, 80, 1)
    stiff = score(model, dataclasses.replace(own, beta=own.beta * 1.12), 80, 1)
    damped = score(model, dataclasses.replace(own, c_zeta=own.c_zeta * 1.5), 80, 1)
    assert card["flagged"] < 0.03 and card["xdot_mae"] < 0.0015
    assert stiff["flagged"] > 0.9
    assert damped["xdot_mae"] > 5 * card["xdot_mae"]


def test_the_default_changes_are_factors_on_the_cards_own_leg():
    from slipsense.model_export.report.plant_error import default_changes

    own = parse_changes(default_changes(SlipParams(beta=18.0, c_zeta=0.35, c_phi=0.01)),
                        SlipParams())
    values = {k: [v for name, v in own if name == k] for k in ("beta", "c_zeta", "c_phi")}
    assert values["beta"] == pytest.approx([18.0 * f for f in (0.99, 1.01, 0.98, 1.02, 0.96,
                                                                 1.04, 0.88, 1.12)])
    assert values["c_zeta"] == pytest.approx([0.35 * f for f in (0.9, 1.1, 0.75, 1.25, 1.5)])
    assert values["c_phi"] == pytest.approx([0.0, 0.025])
    assert len(own) == 15


def test_the_dynamics_check_tells_a_more_damped_leg_on_self_calibrated_runs(model):
    from slipsense.model_export.report.plant_error import selfcal_score

    own = SlipParams(**model.card["params"])
    card = selfcal_score(model, own, 40, 3)
    damped = selfcal_score(model, dataclasses.replace(own, c_zeta=own.c_zeta * 1.5), 40, 3)
    # the status passes both legs; the check calls the damped one not the model's
    assert card["flagged"] < 0.03 and damped["flagged"] < 0.05
    assert card["told"] <= 0.1, card
    assert damped["told"] >= 0.6, damped


def test_the_dynamics_mode_calls_a_damped_leg_and_not_the_cards(model, monkeypatch):
    from slipsense.model_export.report import plant_error

    monkeypatch.setattr(plant_error, "DYNAMICS_RUNS", 20)
    own = SlipParams(**model.card["params"])
    card = plant_error.dynamics_score(model, own, 150e-6, 5)
    damped = plant_error.dynamics_score(model, dataclasses.replace(own, c_zeta=own.c_zeta * 1.25),
                                        150e-6, 5)
    assert card["runs"] >= 10 and damped["runs"] >= 10
    assert card["told"] <= 0.1 and card["max"] < 0.01, card
    assert damped["told"] >= 0.8 and damped["q50"] > 0.015, damped
