"""The committed models meet their accuracy targets (docs/results.md) on a fresh dataset (a seed
the models were not trained on), fit the MCU budget, and flag inputs outside their trained
region."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slipsense.host.cli import main as slipsense
from slipsense.model_export.estimator.card import MODELS_DIR, REQUIRED_KEYS, load_model, state_box
from slipsense.model_export.estimator.dataset import generate
from slipsense.model_export.estimator.features import FOUR_INPUTS, HISTORY_INPUTS, feature_matrix
from slipsense.model_export.estimator.train import MAX_HIDDEN_LAYERS, MAX_HIDDEN_WIDTH

# Targets (noise-free, sensor-realistic T_f), MAE and p95 for x' and y, on every controller family
# of the dataset (docs/estimator.md); report.families scores each family on its own.
TARGETS = {"default": (0.0015, 0.004), "four_input": (0.01, 0.03)}
# The firmware's budget for the network's constants (flash): int16 weights, int32 biases.
FLASH_BYTES_MAX = 64 * 1024


def _fresh(name: str):
    """Strides of every controller family over the model's own ranges. The four-input model
    cannot know stride i-1, so commands drawn afresh every stride (the `uniform` and
    `at_limits` families) are outside what it promises (docs/estimator.md): its targets hold on
    the other families."""
    ranges = dict(json.loads((MODELS_DIR / f"{name}.json").read_text())["ranges"])
    if name == "four_input":
        ranges["families"] = {f: w for f, w in ranges["families"].items()
                              if f not in ("uniform", "at_limits")}
    return generate(4000, seed=2024, ranges=ranges, chunk_runners=2000, progress=False)


@pytest.fixture(scope="module")
def fresh():
    return _fresh("default")


@pytest.fixture(scope="module")
def fresh_four():
    return _fresh("four_input")


@pytest.mark.parametrize(
    ("name", "inputs"), [("default", HISTORY_INPUTS), ("four_input", FOUR_INPUTS)]
)
def test_committed_model_accuracy_and_budget(fresh, fresh_four, name, inputs):
    data = fresh if name == "default" else fresh_four
    m = load_model(name)
    assert m.inputs == inputs
    card = json.loads((MODELS_DIR / f"{name}.json").read_text())
    assert all(
        k in card for k in (*REQUIRED_KEYS, "ranges", "sensor", "seed", "dataset", "metrics")
    )
    assert len(card["hidden"]) <= MAX_HIDDEN_LAYERS and max(card["hidden"]) <= MAX_HIDDEN_WIDTH
    nets = [m.net] + ([m.check.net] if m.check is not None else [])
    n_bytes = sum(2 * p.numel() if p.ndim == 2 else 4 * p.numel() for n in nets
                  for p in n.parameters())
    assert n_bytes < FLASH_BYTES_MAX
    assert card["dataset"]["seed"] != 2024

    X = feature_matrix(data.features(), m.inputs)
    err = np.abs(m.predict(X) - data.targets)
    mae_max, p95_max = TARGETS[name]
    for k, out in enumerate(("xdot", "y")):
        assert err[:, k].mean() <= mae_max, (out, err[:, k].mean())
        assert np.percentile(err[:, k], 95) <= p95_max, (out, np.percentile(err[:, k], 95))
    assert np.mean(m.status(X) == 0) > 0.98


def test_default_beats_four_input(fresh_four):
    # On the four-input model's own range, which the default's range contains.
    h, f = load_model("default"), load_model("four_input")
    cols, truth = fresh_four.features(), fresh_four.targets
    e_h = np.abs(h.predict(feature_matrix(cols, h.inputs)) - truth)[:, :2]
    e_f = np.abs(f.predict(feature_matrix(cols, f.inputs)) - truth)[:, :2]
    assert np.all(e_h.mean(axis=0) < e_f.mean(axis=0))


def test_estimate_cli_end_to_end_with_default(fresh, tmp_path, capsys):
    X = feature_matrix(fresh.features(), HISTORY_INPUTS)[:50]
    X[-1, 0] = 5.0  # a flight far longer than any in training
    inp = tmp_path / "in.csv"
    inp.write_text(
        ",".join(HISTORY_INPUTS)
        + "\n"
        + "".join(",".join(f"{v:.9f}" for v in row) + "\n" for row in X)
    )
    out = tmp_path / "out.csv"
    assert slipsense(["estimate", "--in", str(inp), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "with a nonzero status" in err
    assert "do not fit one flat-ground stride" not in err  # its own robot's strides: no hint
    got = np.loadtxt(out, delimiter=",", skiprows=1)
    assert got.shape == (50, 5)
    np.testing.assert_allclose(got[:-1, :2], fresh.targets[:49, :2], atol=0.02)
    # Apex i+1 is looser over the wide range: near x' 0.5 a stride can nearly stop the runner.
    np.testing.assert_allclose(got[:-1, 2:4], fresh.targets[:49, 2:4], atol=0.05)
    # strides the SLIP ran are trusted; the far-off flight is outside the region (bit 1)
    assert np.mean(got[:-1, 4] == 0) >= 0.95 and int(got[-1, 4]) & 1


def _csv(path, X):
    path.write_text(",".join(HISTORY_INPUTS) + "\n"
                    + "".join(",".join(f"{v:.9f}" for v in row) + "\n" for row in X))
    return path


def test_strides_of_another_robot_are_named_as_such(tmp_path, capsys):
    from slipsense.hil_sim.slip.model import SlipParams

    other = generate(400, SlipParams(beta=18.0, c_zeta=0.35, c_phi=0.01), seed=7, progress=False)
    inp = _csv(tmp_path / "other.csv", feature_matrix(other.features(), HISTORY_INPUTS)[:200])
    out = tmp_path / "out.csv"
    assert slipsense(["estimate", "--in", str(inp), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "rows do not fit one flat-ground stride of the robot model 'default' was made for" in err
    assert "slipsense build-model" in err


@pytest.mark.parametrize("backend", ["float", "reference"])
def test_estimates_outside_the_trained_state_range_are_named(fresh, tmp_path, capsys, backend):
    """A gait faster than the trained range keeps its inputs inside their box and passes the
    consistency check; the estimate's state range sets bit 1 on every backend, and the command
    says it in words."""
    card_ranges = load_model("default").card["ranges"]
    fast = generate(300, seed=31, progress=False,
                    ranges={**card_ranges, "state": {"xdot": [2.8, 3.2], "y": [1.2, 2.0]}})
    out = tmp_path / "out.csv"
    inp = _csv(tmp_path / "fast.csv", feature_matrix(fast.features(), HISTORY_INPUTS)[:100])
    argv = ["estimate", "--in", str(inp), "--out", str(out), "--backend", backend]
    assert slipsense(argv) == 0
    err = capsys.readouterr().err
    assert "rows have an apex estimate outside the state range model 'default' was trained on" \
        in err, err
    n = int(err.split(" of 100 rows have an apex estimate")[0].rsplit("warning: ", 1)[1])
    assert n >= 50, err
    got = np.loadtxt(out, delimiter=",", skiprows=1)
    lo, hi = state_box(load_model("default").card)
    apex_outside = np.any((got[:, :2] < lo) | (got[:, :2] > hi), axis=1)
    assert apex_outside.sum() == n
    assert np.all(got[apex_outside, 4].astype(int) & 1)  # each of them out_of_region
    own = _csv(tmp_path / "own.csv", feature_matrix(fresh.features(), HISTORY_INPUTS)[:100])
    assert slipsense(["estimate", "--in", str(own), "--out", str(out), "--backend", backend]) == 0
    assert "outside the state range" not in capsys.readouterr().err
