"""The two-window check: a stride's apex height against the previous stride's prediction of it.
Consecutive strides of a CSV pair by their *_prev columns; a step of the ground between them sets
STATUS_INCONSISTENT on the float and integer backends alike; the limit follows the switch."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.rollout import rollout
from slipsense.host.cli import main
from slipsense.model_export.estimator import innovation
from slipsense.model_export.estimator.card import STATUS_INCONSISTENT, ModelError, load_model
from slipsense.model_export.estimator.families import FAMILIES
from slipsense.model_export.estimator.features import (
    HISTORY_INPUTS,
    feature_matrix,
    window_features,
)


@pytest.fixture(scope="module")
def model():
    return load_model("default")


def _rows(n: int) -> np.ndarray:
    """n consecutive strides' history inputs: row k's *_prev columns are row k-1's."""
    rng = np.random.default_rng(3)
    cur = rng.uniform(0.5, 1.5, (n + 1, 3))  # t_stance, phi_td, zeta_td of each stride
    col = {name: k for k, name in enumerate(HISTORY_INPUTS)}
    X = np.zeros((n, len(HISTORY_INPUTS)))
    X[:, col["t_flight"]] = rng.uniform(0.5, 1.0, n)
    for k, (name, prev) in enumerate((("t_stance", "t_stance_prev"), ("phi_td", "phi_td_prev"),
                                      ("zeta_td", "zeta_td_prev"))):
        X[:, col[name]] = cur[1:, k]
        X[:, col[prev]] = cur[:-1, k]
    return X


def test_consecutive_rows_pair_and_nothing_else_does():
    X = _rows(6)
    assert innovation.previous_rows(X, HISTORY_INPUTS).tolist() == [-1, 0, 1, 2, 3, 4]
    swapped = X[[0, 1, 3, 2, 4, 5]]
    assert innovation.previous_rows(swapped, HISTORY_INPUTS).tolist() == [-1, 0, -1, -1, -1, 4]
    run = np.array([1, 1, 1, 2, 2, 2])
    assert innovation.previous_rows(X, HISTORY_INPUTS, run).tolist() == [-1, 0, 1, -1, 3, 4]
    four = [0, 1, 2, 3]
    assert innovation.previous_rows(X[:, four], [HISTORY_INPUTS[k] for k in four]).tolist() \
        == [-1] * 6


def test_the_status_is_set_beyond_the_limit_only():
    est = np.zeros((4, 4))
    est[:, 3] = 1.0  # every stride predicts y_next 1.0
    est[:, 1] = [1.0, 1.04, 0.96, 1.2]
    prev = np.array([-1, 0, 1, 2])
    fixed = innovation.InnovationRule(0.05)
    assert innovation.innovation_status(fixed, est, prev).tolist() == \
        [0, 0, 0, STATUS_INCONSISTENT]
    assert innovation.innovation_status(None, est, prev).tolist() == [0, 0, 0, 0]
    assert innovation.innovation_status(fixed, est, np.full(4, -1)).tolist() == [0, 0, 0, 0]


def test_the_limit_is_learned_along_the_rows_of_a_run():
    """Start at the card's limit, then gain x the mean |d| (each clipped at the limit in force),
    never below the floor; a new run starts over, rows without a pair teach nothing."""
    rule = innovation.InnovationRule(0.08, floor=0.006, gain=4.0, rate_shift=2)
    d = np.array([[0.03, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001, 0.03]])
    flags = rule.track(d)[0]
    assert not flags[0] and flags[-1]  # 0.03 passes the card's limit, not the learned one
    # by hand: mean 0.02 -> 0.0225 (0.03 in) -> then a quarter of the way to 0.001 each stride
    mean = 0.02 + (0.03 - 0.02) / 4
    for _ in range(6):
        mean += (0.001 - mean) / 4
    assert 4 * mean < 0.03  # the limit the last stride met
    assert not rule.track(np.array([[0.001] * 30 + [0.0059]]))[0].any()  # the floor holds
    assert rule.track(np.array([[0.001] * 30 + [0.0061]]))[0][-1]
    # a huge innovation is flagged and moves the mean only as one at the limit in force (0.006)
    # would: the limit after it is 4 x (0.001 + 0.005 / 4) = 0.009, not the card's 0.08
    assert rule.track(np.array([[0.001] * 30 + [5.0, 0.0095]]))[0].tolist()[-2:] == [True, True]
    assert rule.track(np.array([[0.001] * 30 + [5.0, 0.0085]]))[0].tolist()[-2:] == [True, False]
    assert not rule.track(np.array([[np.nan] * 30 + [0.03]])).any()  # nothing learned from NaN
    fixed = innovation.InnovationRule(0.08)
    assert not fixed.track(np.array([[0.001] * 30 + [0.03]])).any()
    est = np.zeros((12, 4))
    est[:, 1] = [0.0] + [0.001] * 9 + [0.03, 0.03]
    prev = np.arange(-1, 11)
    run = np.array([1] * 11 + [2])
    st = innovation.innovation_status(rule, est, prev, run)
    assert st[10] == STATUS_INCONSISTENT and st[11] == 0  # run 2 starts at the card's limit
    # rows outside the trained region teach nothing, nor the pair after them: with rows 2..9
    # outside, only the pair of row 1 teaches, and 0.03 still passes at row 10
    outside = np.zeros(12, dtype=bool)
    outside[2:10] = True
    assert innovation.teaching_pairs(prev, outside).tolist() == \
        [True, True] + [False] * 9 + [True]
    st = innovation.innovation_status(rule, est, prev, run, outside)
    assert st[10] == 0


def _run_csv(path, model, ground_step: float, seed: int, n: int = 8, at: int = 4,
             m: int = 30) -> tuple[np.ndarray, int]:
    """One CSV of the consecutive strides of m runners (a step of ground_step at touchdown
    `at` of n), each runner's strides in order; returns the rows and the index of each
    runner's stepped stride in them (as a mask)."""
    params = SlipParams(**model.card["params"])
    rng = np.random.default_rng(seed)
    ground = np.zeros((m, n))
    ground[:, at:] = ground_step
    s = model.card["ranges"]["state"]
    ro = rollout(params, rng.uniform(1.0, 2.0, m), rng.uniform(1.5, 2.5, m),
                 FAMILIES["deadbeat_noise"](params, model.card["ranges"], rng), n, ground=ground)
    rows, stepped = [], []
    for r in range(m):
        ok = [i for i in range(1, n) if ro.failure[r, i] == 0 and np.isfinite(ro.t_lo[r, i])
              and s["y"][0] <= ro.y[r, i] <= s["y"][1]]
        if len(ok) < n - 1:
            continue
        for i in range(1, n):
            w = slice(i - 1, i + 1)
            f = window_features(*(a[r:r + 1, w] for a in (ro.t_td, ro.t_lo, ro.phi_td,
                                                            ro.zeta_td)))
            rows.append(feature_matrix(f, HISTORY_INPUTS)[0])
            stepped.append(i == at)
    X = np.array(rows)
    path.write_text(",".join(HISTORY_INPUTS) + "\n"
                    + "".join(",".join(f"{v:.12g}" for v in row) + "\n" for row in X))
    return X, np.array(stepped)


def _status(path, out, backend: str) -> np.ndarray:
    assert main(["estimate", "--in", str(path), "--out", str(out), "--backend", backend,
                 "--quiet"]) == 0
    return np.loadtxt(out, delimiter=",", skiprows=1)[:, 4].astype(int)


def test_a_step_between_consecutive_strides_is_flagged_alike_on_every_backend(model, tmp_path):
    X, stepped = _run_csv(tmp_path / "step.csv", model, 0.2, seed=12)
    assert stepped.sum() >= 10
    got = {b: _status(tmp_path / "step.csv", tmp_path / f"{b}.csv", b)
           for b in ("float", "reference")}
    # the same rows one by one: no stride has its previous one before it
    alone = tmp_path / "alone.csv"
    alone.write_text("\n".join((tmp_path / "step.csv").read_text().splitlines()[:1]
                               + (tmp_path / "step.csv").read_text().splitlines()[1:][::-1])
                     + "\n")
    single = _status(alone, tmp_path / "single.csv", "float")[::-1]
    paired, alone_flags = (got["float"] & STATUS_INCONSISTENT) != 0, \
        (single & STATUS_INCONSISTENT) != 0
    assert (~alone_flags[stepped]).sum() >= 2  # steps one window's check lets through ...
    assert paired[stepped].all()  # ... the two windows flag
    # and add nothing on flat strides but the one after the step, whose window before it read
    # the stepped flight
    after = np.roll(stepped, 1)
    assert not (paired & ~alone_flags)[~stepped & ~after].any()
    # the integer backend compares raw units as the node does: the same flags here
    assert (got["reference"][stepped] & STATUS_INCONSISTENT).all()
    assert np.mean(got["float"] == got["reference"]) > 0.97


def test_a_small_step_after_flat_strides_is_flagged_by_the_learned_limit(model, tmp_path):
    """A 0.05 L step after 16 flat strides, noise-free: the limit the node has learned from the
    flat strides flags (nearly) every step the card's starting limit would let through; float
    and reference agree."""
    X, stepped = _run_csv(tmp_path / "step.csv", model, 0.05, seed=14, n=20, at=17, m=120)
    assert stepped.sum() >= 8
    got = {b: (_status(tmp_path / "step.csv", tmp_path / f"{b}.csv", b) & STATUS_INCONSISTENT)
           != 0 for b in ("float", "reference")}
    prev = innovation.previous_rows(X, model.inputs)
    d = np.abs(innovation.innovation(model.predict(X), prev))
    assert not (d[stepped] > model.innovation_limit).any()  # the card's limit sees none
    for flags in got.values():
        assert flags[stepped].mean() >= 0.9
        assert flags[~stepped].mean() < 0.05
    assert np.mean(got["float"] == got["reference"]) > 0.98


def test_the_limit_follows_the_switch_and_a_clean_switch_sees_small_steps(model):
    ideal = innovation.measure_limit(model, None, runners=60)
    robot = innovation.measure_limit(model, innovation.switch_of(model.card, "robot"),
                                     runners=60)
    assert ideal["limit"] < 0.2 * robot["limit"]
    assert ideal["floor"] == ideal["limit"] and robot["floor"] == pytest.approx(ideal["limit"])
    params = SlipParams(**model.card["params"])
    pairs = {step: innovation.window_pairs(params, model.card["ranges"], model.inputs, 40, 77,
                                           step) for step in (0.0, 0.05)}
    d = {step: np.abs(innovation.pair_innovation(model, *p)) for step, p in pairs.items()}
    assert np.nanmean(d[0.0] > ideal["limit"]) < 0.03
    assert np.nanmean(d[0.05] > ideal["limit"]) > 0.9


def test_a_bad_limit_in_the_card_is_named(model, tmp_path):
    card = json.loads(model.card_path.read_text())
    for name in ("weights_file",):
        (tmp_path / card[name]).write_bytes((model.card_path.parent / card[name]).read_bytes())
    for bad in ({"limit": -1.0}, {"limit": "x"}, 3.0,
                {"limit": 0.05, "floor": 0.06, "gain": 5.0, "rate_shift": 1},  # above the limit
                {"limit": 0.05, "floor": 0.006},  # no gain, no rate
                {"limit": 0.05, "floor": 0.006, "gain": 5.0, "rate_shift": 1.5},
                {"limit": 0.05, "floor": 0.006, "gain": 0.5, "rate_shift": 1}):
        card["innovation"] = bad
        (tmp_path / "m.json").write_text(json.dumps(card))
        with pytest.raises(ModelError, match="'innovation'"):
            load_model(tmp_path / "m.json")


def test_the_command_writes_the_limit_into_a_card_and_refuses_bad_options(model, tmp_path,
                                                                          capsys):
    card = json.loads(model.card_path.read_text())
    for key in ("weights_file",):
        (tmp_path / card[key]).write_bytes((model.card_path.parent / card[key]).read_bytes())
    for sub in ("consistency", "self_calibration"):
        name = card[sub]["weights_file"]
        (tmp_path / name).write_bytes((model.card_path.parent / name).read_bytes())
    # without a two-window check, and so without the network that would teach it
    (tmp_path / "m.json").write_text(json.dumps({k: v for k, v in card.items()
                                                 if k not in ("innovation", "switch_noise")}))
    assert load_model(tmp_path / "m.json").innovation_limit is None
    assert innovation.main(["--model", str(tmp_path / "m.json"), "--switch", "ideal",
                            "--runners", "20", "--write"]) == 0
    written = load_model(tmp_path / "m.json")
    assert 0 < written.innovation_limit < 0.2 * model.innovation_limit
    assert written.card["innovation"]["switch"]["noise_std"] == 0.0
    assert "wrote" in capsys.readouterr().out
    for bad in (["--quantile", "1.5"], ["--runners", "3"]):
        with pytest.raises(SystemExit) as exc:
            innovation.main(["--model", str(tmp_path / "m.json"), *bad])
        assert exc.value.code == 2
    assert "--runners must be at least 10" in capsys.readouterr().err


def test_a_switch_noise_scale_teaches_the_limit_with_the_residual_not_with_d():
    """A rule with a switch-noise scale learns scale x |residual|, however large |d| is: steps
    at every touchdown (|d| 0.05) through a clean switch (residual 0.0002) bring the limit to
    the floor, where |d| itself would keep it at the card's; a NaN residual teaches nothing."""
    d = np.full((1, 12), 0.05)
    noise = np.full((1, 12), 0.0002)
    learns_d = innovation.InnovationRule(0.08, floor=0.006, gain=5.0, rate_shift=1)
    learns_noise = innovation.InnovationRule(0.08, floor=0.006, gain=5.0, rate_shift=1,
                                             noise_scale=5.0)
    assert learns_d.track(d).sum() == 0  # 0.05 stays under the card's 0.08
    flags = learns_noise.track(d, noise=noise)[0]
    assert not flags[0] and flags[3:].all()  # 5 x 5 x 0.0002 = 0.005: the floor, 0.006
    assert not learns_noise.track(d, noise=np.full((1, 12), np.nan)).any()
    # what teaches is clipped at the limit in force, like |d|
    assert learns_noise.track(np.full((1, 3), 0.079), noise=np.full((1, 3), 1.0)).sum() == 0
    with pytest.raises(ValueError, match="switch-noise"):
        learns_noise.track(d)


def test_the_card_carries_the_switch_noise_scale_into_its_rule(model):
    """InnovationRule.from_entry takes the scale from the card's switch_noise entry, and only
    for a learned limit."""
    entry = {"limit": 0.08, "floor": 0.006, "gain": 5.0, "rate_shift": 1}
    assert innovation.InnovationRule.from_entry(entry, {"scale": 4.5}).noise_scale == 4.5
    assert innovation.InnovationRule.from_entry(entry).noise_scale is None
    fixed = innovation.InnovationRule.from_entry({"limit": 0.08}, {"scale": 4.5})
    assert fixed.noise_scale is None
