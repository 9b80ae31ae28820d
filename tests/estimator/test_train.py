"""Training smoke test: a small model learns the real stride map end to end (dataset from
hil_sim, training, card, loader), far better than predicting the mean."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.dataset import TYPICAL_SENSOR, generate
from slipsense.model_export.estimator.features import (
    FEATURES,
    FOUR_INPUTS,
    HISTORY_INPUTS,
    feature_matrix,
)
from slipsense.model_export.estimator.train import (
    MAX_HIDDEN_WIDTH,
    TrainConfig,
    fit,
    split_runners,
    train_on_dataset,
)


@pytest.fixture(scope="module")
def small_ds():
    return generate(12_000, seed=3, chunk_runners=3000, progress=False)


def test_small_model_learns_end_to_end(small_ds, tmp_path):
    cfg = TrainConfig(
        hidden=[16, 16], max_epochs=40, patience=40, lr=5e-3, batch_size=256, max_seconds=60
    )
    path = train_on_dataset(
        small_ds,
        "smoke",
        HISTORY_INPUTS,
        cfg,
        tmp_path,
        TYPICAL_SENSOR,
        progress=False,
        log=lambda _: None,
    )
    m = load_model(path)
    card = json.loads(path.read_text())
    assert card["inputs"] == list(FEATURES) and card["hidden"] == [16, 16]
    assert card["params"] == small_ds.meta["params"] and card["sensor"]["typical"]["noise_std"] > 0

    # Independent check on a fresh dataset (another seed): error far below the mean predictor.
    fresh = generate(2000, seed=99, chunk_runners=1000, progress=False)
    X = feature_matrix(fresh.features(), m.inputs)
    err = np.abs(m.predict(X) - fresh.targets).mean(axis=0)
    trivial = np.abs(fresh.targets - small_ds.targets.mean(axis=0)).mean(axis=0)
    assert np.all(err < 0.1 * trivial), (err, trivial)
    assert err[0] < 0.03 and err[1] < 0.03
    # In-distribution inputs are in the trained region; a far-out flight time is not.
    assert np.mean(m.status(X) == 0) > 0.95
    X[0, 0] = 10.0
    assert m.status(X)[0] == 1


def test_training_is_deterministic_and_split_by_runner(small_ds):
    tr, va, te = split_runners(small_ds.runner, seed=0)
    assert not (tr & va).any() and not (tr & te).any() and (tr | va | te).all()
    assert not set(small_ds.runner[tr]) & set(small_ds.runner[te])
    X = feature_matrix(small_ds.features(), FOUR_INPUTS)[:1500]
    Y = small_ds.targets[:1500]
    cfg = TrainConfig(hidden=[8], max_epochs=3, patience=3)
    a = fit(X[:1000], Y[:1000], X[1000:], Y[1000:], cfg, progress=False)
    b = fit(X[:1000], Y[:1000], X[1000:], Y[1000:], cfg, progress=False)
    for (ka, va_), (kb, vb) in zip(
        a.net.state_dict().items(), b.net.state_dict().items(), strict=True
    ):
        assert ka == kb and torch.equal(va_, vb)


@pytest.mark.parametrize("hidden", [[], [129], [8, 8, 8, 8]])
def test_mcu_size_limits(hidden):
    with pytest.raises(ValueError, match="hidden"):
        TrainConfig(hidden=hidden)


def test_firmware_max_width_accepted():
    # the engine's limit is read from its header, not copied
    from slipsense.model_export.fixedpoint.exporter import header_limits

    width = header_limits()["SS_MLP_MAX_WIDTH"]
    assert MAX_HIDDEN_WIDTH == width == 128
    assert TrainConfig(hidden=[width] * 3).hidden == [width] * 3
    with pytest.raises(ValueError, match="widths"):
        TrainConfig(hidden=[width + 1])


def test_cli_errors_are_one_line(tmp_path, capsys):
    from slipsense.host.cli import main as slipsense

    assert slipsense(["train", "--dataset", str(tmp_path / "absent.npz")]) == 2
    assert "absent.npz: dataset file not found" in capsys.readouterr().err
    (tmp_path / "bad.npz").write_text("not an npz")
    assert slipsense(["train", "--dataset", str(tmp_path / "bad.npz")]) == 2
    assert "not a slipsense dataset" in capsys.readouterr().err
    assert slipsense(["dataset", "--samples", "0", "--out", str(tmp_path / "d.npz")]) == 2
    assert "--samples must be >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        slipsense(["train", "--inputs", "t_flight,nope"])
    assert "unknown input feature" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        slipsense(["train", "--hidden", "32,x"])
    assert "--hidden" in capsys.readouterr().err
