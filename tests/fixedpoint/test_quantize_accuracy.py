"""The quantized committed models lose at most max(10% of the float MAE, 0.0002) per
output against the true apex. Measured on a fresh dataset (a seed the training set does not use,
so every runner is held out); docs/results.md has the figures on the training run's test split."""

from __future__ import annotations

import numpy as np
import pytest

from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.dataset import generate
from slipsense.model_export.fixedpoint.backends import compare_on_test_set
from slipsense.model_export.fixedpoint.quantize import Robot


@pytest.mark.parametrize("name", ["default", "four_input"])
def test_quantized_mae_within_allowance(name):
    model = load_model(name)
    # Over the model's own state range (four_input keeps the older, narrower one).
    fresh_dataset = generate(20000, seed=90210, ranges=model.card["ranges"], progress=False)
    r = compare_on_test_set(model, fresh_dataset, Robot(), test_only=False)
    excess = r["quantized_mae"] - r["float_mae"]
    assert np.all(excess <= r["allowance"]), (
        f"{name}: float MAE {r['float_mae']}, quantized {r['quantized_mae']}, "
        f"allowed excess {r['allowance']}"
    )
    # The float model itself must be the trained one, not a constant (guards the comparison).
    assert np.all(r["float_mae"] < 0.05)
