"""Parameters, states, commands and failure codes: validation and the stable CSV words."""

import math

import pytest

from slipsense.hil_sim.slip.model import (
    PHI_TD_MAX,
    PHI_TD_MIN,
    ZETA_TD_MAX,
    ZETA_TD_MIN,
    ApexState,
    Failure,
    SlipParams,
    TouchdownCommand,
)
from slipsense.hil_sim.slip.units import Units


def test_failure_codes_are_stable():
    # These numbers go into datasets, CSV files and CAN frames: changing one breaks them.
    assert {f.name: int(f) for f in Failure} == {
        "NONE": 0, "BODY_TOUCHES_GROUND": 1, "BOUNCES_BACK": 2, "NO_LIFTOFF": 3,
        "APEX_BELOW_TOUCHDOWN": 4, "COMMAND_OUT_OF_LIMITS": 5, "NO_FLIGHT": 6,
        "INVALID_INPUT": 7, "NO_GAIT": 8,
    }


def test_failure_words_round_trip():
    assert Failure.NONE.word == ""
    assert Failure.BOUNCES_BACK.word == "bounces_back"
    for f in Failure:
        assert Failure.from_word(f.word) is f
    with pytest.raises(ValueError, match="unknown failure word 'slipped'"):
        Failure.from_word("slipped")


@pytest.mark.parametrize(
    "kwargs, field",
    [({"beta": 0.0}, "beta"), ({"beta": -3.0}, "beta"), ({"beta": math.nan}, "beta"),
     ({"c_zeta": -0.1}, "c_zeta"), ({"c_phi": math.inf}, "c_phi"), ({"c_phi": -1e-9}, "c_phi")],
)
def test_params_reject_bad_values_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}: "):
        SlipParams(**kwargs)


def test_default_params_are_damped():
    p = SlipParams()
    assert p.beta > 0 and p.c_zeta > 0 and p.c_phi > 0


@pytest.mark.parametrize(
    "phi, zeta, field",
    [(math.nan, 0.9, "phi_td"), (0.0, 0.9, "phi_td"), (math.pi, 0.9, "phi_td"),
     (-1.0, 0.9, "phi_td"), (2.0, 0.0, "zeta_td"), (2.0, math.inf, "zeta_td")],
)
def test_command_rejects_meaningless_values(phi, zeta, field):
    with pytest.raises(ValueError, match=f"^{field}: "):
        TouchdownCommand(phi, zeta)


@pytest.mark.parametrize("xdot, y, field", [(math.nan, 1.0, "xdot"), (1.0, -math.inf, "y")])
def test_apex_rejects_non_finite(xdot, y, field):
    with pytest.raises(ValueError, match=f"^{field}: must be finite"):
        ApexState(xdot, y)


def test_command_limits_are_sane():
    assert math.pi / 2 <= PHI_TD_MIN < PHI_TD_MAX < math.pi
    assert 0 < ZETA_TD_MIN < ZETA_TD_MAX <= 1.0


def test_units_scale_as_design_says():
    u = Units(leg_length=0.5, g=9.81)
    assert u.time_scale == pytest.approx(math.sqrt(0.5 / 9.81))
    assert u.speed_scale == pytest.approx(math.sqrt(9.81 * 0.5))
    # A non-dimensional speed of 1.6 on a 0.5 m leg: 1.6 * sqrt(9.81 * 0.5) m/s.
    assert float(u.speed_to_si(1.6)) == pytest.approx(3.5436, abs=1e-4)
    assert float(u.time_from_si(u.time_to_si(2.5))) == pytest.approx(2.5)
    assert float(u.length_to_si(1.3)) == pytest.approx(0.65)
    assert u.stiffness_to_si(25.0, 2.0) == pytest.approx(25.0 * 2.0 * 9.81 / 0.5)


@pytest.mark.parametrize("length", [0.0, -1.0, math.nan])
def test_units_reject_non_positive_leg_length(length):
    with pytest.raises(ValueError, match="^leg_length: "):
        Units(length)
