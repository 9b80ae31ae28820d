"""The committed default on controllers it was never trained on (model_export.report.unseen):
the accuracy and status targets hold there too, and where a controller's commands sit on the
command limits the status targets hold (docs/results.md)."""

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


@pytest.mark.parametrize("name", [n for n in UNSEEN if n not in AT_THE_LIMITS])
def test_the_default_meets_its_targets_on_a_controller_it_never_saw(name):
    s = scores(load_model("default"), name, 2000, _seed(name))
    for out in ("xdot", "y"):
        assert s[f"{out}_mae"] <= 0.0015 and s[f"{out}_p95"] <= 0.004, s
    _status_targets_hold(s)


@pytest.mark.parametrize("name", AT_THE_LIMITS)
def test_the_status_targets_hold_where_commands_sit_on_the_limits(name):
    """The default's accuracy misses its targets on these (docs/results.md); what it leaves
    unflagged must still be within the status targets."""
    model = load_model("default")
    _status_targets_hold(scores(model, name, 2000, _seed(name)))
    # and the family does what it is for: most windows hold a command on the box's edge
    ds = windows(name, SlipParams(**model.card["params"]), 500, _seed(name))
    box = model.card["ranges"]["command_box"]
    on_edge = np.zeros(len(ds), dtype=bool)
    for values, limits in ((ds.phi_td, box["phi_td"]), (ds.zeta_td, box["zeta_td"])):
        for v in limits:
            on_edge |= np.isclose(values, v).any(axis=1)
    assert on_edge.mean() > 0.5, on_edge.mean()
