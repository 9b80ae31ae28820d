"""The committed default on controllers it was never trained on (model_export.report.unseen):
the accuracy and status targets hold there too (docs/results.md)."""

from __future__ import annotations

import pytest

from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.families import FAMILIES
from slipsense.model_export.report.unseen import UNSEEN, scores

SEED = 970_001  # not the documented table's seed: a fresh draw every family


def test_the_unseen_families_are_not_training_families():
    assert not set(UNSEEN) & set(FAMILIES)
    assert set(load_model("default").card["ranges"]["families"]) <= set(FAMILIES)


@pytest.mark.parametrize("name", list(UNSEEN))
def test_the_default_meets_its_targets_on_a_controller_it_never_saw(name):
    s = scores(load_model("default"), name, 2000, SEED + list(UNSEEN).index(name))
    for out in ("xdot", "y"):
        assert s[f"{out}_mae"] <= 0.0015 and s[f"{out}_p95"] <= 0.004, s
        assert s[f"{out}_p99_unflagged"] <= 0.02, s
    assert s["flagged"] <= 0.03, s
