"""The committed default on controllers it was never trained on (model_export.report.unseen):
the accuracy and status targets hold there too, also where a controller's commands sit on the
command limits (docs/results.md)."""

from __future__ import annotations

import numpy as np
import pytest

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.families import FAMILIES
from slipsense.model_export.report.unseen import AT_THE_LIMITS, UNSEEN, scores, windows

SEED = 970_001  # not the documented table's seed: a fresh draw every family


def _seed(name: str) -> int:
    return SEED + list(UNSEEN).index(name)


def _status_targets_hold(s: dict[str, float]) -> None:
    for out in ("xdot", "y"):
        assert s[f"{out}_p99_unflagged"] <= 0.02, s
    assert s["flagged"] <= 0.03, s


def test_the_unseen_families_are_not_training_families():
    assert not set(UNSEEN) & set(FAMILIES)
    assert set(load_model("default").card["ranges"]["families"]) <= set(FAMILIES)


@pytest.mark.parametrize("name", list(UNSEEN))
def test_the_default_meets_its_targets_on_a_controller_it_never_saw(name):
    s = scores(load_model("default"), name, 2000, _seed(name))
    for out in ("xdot", "y"):
        assert s[f"{out}_mae"] <= 0.0015 and s[f"{out}_p95"] <= 0.004, s
    _status_targets_hold(s)


@pytest.mark.parametrize("name", AT_THE_LIMITS)
def test_the_limit_families_hold_their_commands_on_the_box_edges(name):
    """What makes these two a test of the limits: most windows hold a command on the box's
    edge."""
    model = load_model("default")
    ds = windows(name, SlipParams(**model.card["params"]), 500, _seed(name))
    box = model.card["ranges"]["command_box"]
    on_edge = np.zeros(len(ds), dtype=bool)
    for values, limits in ((ds.phi_td, box["phi_td"]), (ds.zeta_td, box["zeta_td"])):
        for v in limits:
            on_edge |= np.isclose(values, v).any(axis=1)
    assert on_edge.mean() > 0.5, on_edge.mean()
