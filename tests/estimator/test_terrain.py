"""The terrain network: it reads ground steps from the history inputs on runs it never saw, and
with its steps summed a closed loop on stepped ground keeps going about as often as with the
true state, where the flat-ground estimator falls."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slipsense.hil_sim.slip.controller import ApexController
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.terrain import (
    TerrainModelError,
    flat_ground_drift,
    jitter_sensor,
    load_terrain_model,
    stepped_windows,
    terrain_card_path,
)
from slipsense.model_export.report.common import TEST_POINT
from slipsense.model_export.report.loop import WARMUP, run_loop


@pytest.fixture(scope="module")
def terrain():
    return load_terrain_model(terrain_card_path("default"))


@pytest.fixture(scope="module")
def params(terrain):
    p = terrain.card["params"]
    return SlipParams(beta=p["beta"], c_zeta=p["c_zeta"], c_phi=p["c_phi"])


def test_the_step_is_read_on_runs_it_never_saw(terrain, params):
    X, Y = stepped_windows(params, 300, seed=424242)  # a seed no training run uses
    err = np.abs(terrain.predict(X) - Y)
    step_spread = np.mean(np.abs(Y[:, 2]))
    # the step to a few hundredths of L, against steps of about a tenth on average
    assert np.mean(err[:, 2]) < 0.25 * step_spread, (np.mean(err[:, 2]), step_spread)
    assert np.mean(err[:, 1]) < 0.04 and np.mean(err[:, 0]) < 0.04, err.mean(axis=0)


def test_summed_steps_keep_runners_going_on_stepped_ground(terrain, params):
    m, n, s = 120, 30, 0.3
    rng = np.random.default_rng(7)
    ground = rng.uniform(-s, s, (m, n + WARMUP))
    ground[:, :WARMUP] = 0.0
    ctrl = ApexController(params, *TEST_POINT)
    x0, y0 = np.full(m, TEST_POINT[0]), np.full(m, TEST_POINT[1])
    default = load_model("default")

    def kept(est, terr) -> float:
        return float(run_loop(params, ctrl, x0, y0, n, est, ground=ground,
                              terrain=terr).rollout.ok.mean())

    full, flat, tracked = kept(None, None), kept(default, None), kept(default, terrain)
    assert tracked >= full - 0.10, (full, flat, tracked)
    assert flat < full - 0.25, (full, flat, tracked)  # what the flat-ground estimator does


def test_the_tracked_ground_does_not_drift_on_flat_ground(terrain, params):
    """The terrain network's step is off by about 0.01 L a stride at some steady gaits; summed
    over every stride that would walk the tracked ground away on flat ground. Strides the status
    passes count as flat."""
    from slipsense.hil_sim.slip.deadbeat import deadbeat
    from slipsense.hil_sim.slip.rollout import rollout
    from slipsense.model_export.report.loop import ClosedLoopPolicy

    m, n = 20, 100
    ground = np.zeros((m, n + WARMUP))
    x0, y0 = np.full(m, TEST_POINT[0]), np.full(m, TEST_POINT[1])
    db = deadbeat(params, x0, y0)
    policy = ClosedLoopPolicy(params, ApexController(params, *TEST_POINT), db.phi_td,
                              db.zeta_td, load_model("default"), ground=ground, terrain=terrain)
    ro = rollout(params, x0, y0, policy, n + WARMUP, ground)
    assert ro.ok.all()
    assert np.max(np.abs(policy.tracker.height)) < 0.01
    assert np.max(np.abs(ro.y_next[:, -1] - TEST_POINT[1])) < 0.01


def test_flat_ground_stays_flat_on_an_ideal_switch_and_jitter_shows_as_false_steps(terrain,
                                                                                   params):
    default = load_model("default")
    h, taken = flat_ground_drift(params, default, terrain, 40, 40)
    assert len(h) >= 30 and np.max(np.abs(h)) < 0.01 and taken < 0.01, (h, taken)
    # 0.3 ms of jitter on a 1 m leg: the gate lets some strides through as steps
    h, taken = flat_ground_drift(params, default, terrain, 40, 40, jitter_sensor(0.3, 5))
    assert taken > 0.01 and np.max(np.abs(h)) > 0.01, (h, taken)


def test_a_card_that_does_not_match_its_weights_is_refused(tmp_path, terrain):
    src = terrain_card_path("default")
    card = json.loads(src.read_text())
    (tmp_path / card["weights_file"]).write_bytes(
        src.with_name(card["weights_file"]).read_bytes() + b"x")
    bad = tmp_path / src.name
    bad.write_text(json.dumps(card))
    with pytest.raises(TerrainModelError,
                       match="sha256 does not match the card's 'weights_sha256'"):
        load_terrain_model(bad)
    del card["outputs"]
    bad.write_text(json.dumps(card))
    with pytest.raises(TerrainModelError, match=r"missing key\(s\) \['outputs'\]"):
        load_terrain_model(bad)
    bad.write_text("{")
    with pytest.raises(TerrainModelError, match="not a terrain card"):
        load_terrain_model(bad)


def stepped_run_csv(path, params, runners: int = 60, strides: int = 12, s: float = 0.2):
    """A CSV of consecutive strides per runner on stepped ground (ground 0 under stance 0) and
    the truth: per row, the ground under its stance and the coming apex's height on the datum."""
    from slipsense.hil_sim.slip.rollout import rollout
    from slipsense.model_export.estimator.dataset import RANGES
    from slipsense.model_export.estimator.families import FAMILIES
    from slipsense.model_export.estimator.features import HISTORY_INPUTS, feature_matrix
    from slipsense.model_export.report.common import measured_features

    rng = np.random.default_rng(99)
    ground = rng.uniform(-s, s, (runners, strides))
    ground[:, 0] = 0.0
    policy = FAMILIES["er"](params, RANGES, rng)
    ro = rollout(params, rng.uniform(1.4, 2.0, runners), rng.uniform(1.3, 1.8, runners), policy,
                 strides, ground=ground)
    kept = np.flatnonzero(ro.ok)  # runners that fell on the steps have no strides to give
    assert kept.size >= runners // 3
    rows, truth = [], []
    for r in kept:
        for i in range(1, strides):
            x = feature_matrix(measured_features(ro, i), HISTORY_INPUTS)[r]
            rows.append(",".join(f"{v:.12g}" for v in x) + f",{r}")
            truth.append((ro.h[r, i], ro.y_next[r, i]))
    path.write_text(",".join((*HISTORY_INPUTS, "run")) + "\n" + "\n".join(rows) + "\n")
    return np.array(truth)


def test_estimate_terrain_sums_each_runs_steps(tmp_path, params):
    from slipsense.host.cli import main

    src, out = tmp_path / "stepped.csv", tmp_path / "out.csv"
    truth = stepped_run_csv(src, params)
    assert main(["estimate", "--in", str(src), "--out", str(out), "--terrain", "--quiet"]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[-4:] == ["ground_step", "ground_height", "terrain_xdot_next", "terrain_y_next"]
    got = np.loadtxt(out, delimiter=",", skiprows=1)
    height, y_next = got[:, header.index("ground_height")], got[:, header.index("terrain_y_next")]
    assert np.mean(np.abs(height - truth[:, 0])) < 0.05, np.mean(np.abs(height - truth[:, 0]))
    assert np.mean(np.abs(y_next - truth[:, 1])) < 0.06
    # the flat-ground network alone misses the datum by about the ground under the stance
    flat = got[:, header.index("y_next")]
    assert np.mean(np.abs(flat - truth[:, 1])) > 2 * np.mean(np.abs(y_next - truth[:, 1]))


@pytest.mark.parametrize(("extra", "message"), [
    (["--backend", "reference"], "--terrain: the terrain network runs on the float backend only"),
    (["--self-calibrate"], "--terrain and --self-calibrate cannot be combined"),
    (["--model", "four_input"], "--terrain needs a history model"),
])
def test_estimate_terrain_refuses_what_it_cannot_do(tmp_path, params, capsys, extra, message):
    from slipsense.host.cli import main

    src, out = tmp_path / "stepped.csv", tmp_path / "out.csv"
    stepped_run_csv(src, params, runners=2, strides=4)
    assert main(["estimate", "--in", str(src), "--out", str(out), "--terrain", *extra]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
