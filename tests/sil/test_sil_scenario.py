"""Scenario files: the shipped ones load, and every kind of bad input names its file and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from slipsense.hil_sim.sil.scenario import (
    DEFAULT_SCENARIO,
    SCENARIO_DIR,
    ScenarioError,
    load_scenario,
)


def test_default_is_the_papers_test_point():
    s = load_scenario(DEFAULT_SCENARIO)
    assert (s.start.xdot, s.start.y) == (1.6, 1.3)
    assert s.strides == 100 and s.mode == "estimate" and s.clock_mode == "lockstep"
    assert s.robot.leg_length_m == 1.0


def test_the_true_leg_differs_from_the_robot_file_only_where_it_says(tmp_path: Path):
    p = tmp_path / "leg.toml"
    p.write_text(GOOD + "[robot]\nbeta = 30\nc_phi = 0.05\n[true_leg]\nc_zeta = 0.3\n")
    s = load_scenario(p)
    assert (s.robot.beta, s.robot.c_zeta, s.robot.c_phi) == (30.0, 0.2, 0.05)
    assert s.true_leg is not None
    assert (s.true_leg.beta, s.true_leg.c_zeta, s.true_leg.c_phi) == (30.0, 0.3, 0.05)
    p.write_text(GOOD)
    assert load_scenario(p).true_leg is None


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_scenario_loads(path):
    assert load_scenario(path).strides >= 2


GOOD = """
strides = 10
[start]
xdot = 1.6
y = 1.3
[setpoint]
xdot = 1.8
y = 1.4
"""


@pytest.mark.parametrize(("text", "message"), [
    ("stride = 3\n" + GOOD, "stride: unknown key"),
    (GOOD + "[robot]\nbeta = 2\nwings = 2\n", "robot.wings: unknown key"),
    (GOOD.replace("strides = 10", "strides = 1"), "strides: must be an integer in 2.."),
    (GOOD.replace("strides = 10", 'strides = "10"'), "strides: must be an integer"),
    (GOOD.replace("strides = 10", ""), "strides: missing"),
    (GOOD.replace("y = 1.3", ""), "start.y: missing"),
    (GOOD.replace("xdot = 1.8", "xdot = -1.8"), "setpoint.xdot: must be finite, > 0"),
    (GOOD + '[robot]\nleg_length = 1.0\n', "robot.leg_length: unknown key"),
    (GOOD + '[robot]\nleg_length_m = 0\n', "robot.leg_length_m: must be finite, > 0"),
    (GOOD + '[robot]\nbeta = nan\n', "robot.beta: must be finite"),
    ('mode = "estimated"\n' + GOOD, "mode: must be one of estimate, truth"),
    (GOOD + '[terrain]\nkind = "steps"\n', "terrain.heights: kind = 'steps' needs"),
    (GOOD + '[terrain]\nkind = "steps"\nheights = [0.0, "x"]\n', "terrain.heights[1]"),
    (GOOD + '[sensor]\nnoise_std_s = -1e-3\n', "sensor.noise_std_s: must be finite, >= 0"),
    (GOOD + '[link]\ndrop = 0.9\n', "link.drop: must be finite, >= 0 and <= 0.2"),
    ("sensor = 3\n" + GOOD, "sensor: must be a table"),
    (GOOD + "[terrain\n", "(at line 9, column 9)"),  # TOML syntax: tomllib's position kept
    (GOOD.replace("xdot = 1.6", "xdot = 1e300"), "start.xdot: must be finite, > 0 and <= 10"),
    (GOOD + '[robot]\nleg_length_m = 6.5535\n',
     "robot.leg_length_m: must be finite, > 0 and <= 6.5"),
    (GOOD + '[robot]\ngravity = 1e-300\n', "robot.gravity: must be finite, >= 0.1"),
    (GOOD + '[filter]\n', "filter.process_std: missing"),
    (GOOD + '[filter]\nprocess_std = -0.1\n', "filter.process_std: must be finite, >= 0"),
    (GOOD + '[filter]\nprocess_std = 0.01\ngain = 1\n', "filter.gain: unknown key"),
    (GOOD + '[filter]\nprocess_std = 1e-300\n', "filter.process_std: must be 0 (off) or >= 1e-06"),
    ("x = " + "[" * 100_000 + "]" * 100_000 + "\n" + GOOD, "nest too deep"),
    (GOOD + '[true_leg]\nc_zeta = -0.1\n', "true_leg.c_zeta: must be finite, >= 0"),
    (GOOD + '[true_leg]\nbeta = 0\n', "true_leg.beta: must be finite, > 0"),
    (GOOD + '[true_leg]\nleg_length_m = 0.9\n', "true_leg.leg_length_m: unknown key"),
])
def test_bad_scenarios_name_the_file_and_key(tmp_path: Path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    assert str(err.value).startswith(f"{p}: ")
    assert message in str(err.value)


def test_scenario_that_is_not_utf8_names_the_line(tmp_path: Path):
    p = tmp_path / "latin.toml"
    p.write_bytes(b'name = "caf\xe9"\n' + GOOD.encode())
    with pytest.raises(ScenarioError, match=r"line 1: not UTF-8"):
        load_scenario(p)


def test_missing_file_is_a_scenario_error(tmp_path: Path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "none.toml")


def test_a_scenario_based_on_another_holds_only_what_differs(tmp_path: Path):
    base = load_scenario(DEFAULT_SCENARIO)
    p = tmp_path / "mine.toml"
    p.write_text('based_on = "default"\n[sensor]\nbias_td_s = 9e-4\n[robot]\nbeta = 18.0\n')
    mine = load_scenario(p)
    assert mine.name == "mine" and mine.strides == base.strides and mine.start == base.start
    assert mine.sensor.bias_td_s == 9e-4 and mine.sensor.quantum_s == base.sensor.quantum_s
    assert mine.robot.beta == 18.0 and mine.robot.c_zeta == base.robot.c_zeta
    # a file beside it as the base, and the errors a base can cause
    (tmp_path / "child.toml").write_text('based_on = "mine.toml"\nstrides = 7\n')
    assert load_scenario(tmp_path / "child.toml").robot.beta == 18.0
    (tmp_path / "loop.toml").write_text('based_on = "loop.toml"\n')
    with pytest.raises(ScenarioError, match="based_on: more than"):
        load_scenario(tmp_path / "loop.toml")
    (tmp_path / "nobase.toml").write_text('based_on = "nope"\n')
    with pytest.raises(ScenarioError, match="based_on: no scenario 'nope'"):
        load_scenario(tmp_path / "nobase.toml")


def test_defaults_live_in_the_code_not_in_the_default_file():
    from slipsense.hil_sim.slip.controller import SETPOINT, TEST_POINT
    from slipsense.hil_sim.slip.model import SlipParams

    s = load_scenario(DEFAULT_SCENARIO)
    assert (s.start.xdot, s.start.y) == TEST_POINT and (s.setpoint.xdot, s.setpoint.y) == SETPOINT
    p = SlipParams()
    assert (s.robot.beta, s.robot.c_zeta, s.robot.c_phi) == (p.beta, p.c_zeta, p.c_phi)
    text = DEFAULT_SCENARIO.read_text()
    assert "[robot]\n" not in text and "[start]\n" not in text and "[setpoint]\n" not in text


def test_the_filter_table_sets_the_stride_filter_and_zero_turns_it_off(tmp_path: Path):
    p = tmp_path / "f.toml"
    p.write_text(GOOD + "[filter]\nprocess_std = 0.004\n")
    assert load_scenario(p).stride_filter.process_std == 0.004
    off = tmp_path / "off.toml"
    off.write_text('based_on = "noisy"\n[filter]\nprocess_std = 0\n')
    assert load_scenario(off).stride_filter is None
    p.write_text(GOOD)
    assert load_scenario(p).stride_filter is None
