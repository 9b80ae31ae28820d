"""The committed default says when not to trust it: held-out strides of every controller family
are rarely flagged, strides with a missed pair of switch edges nearly always, and the float and
firmware arithmetic agree on the flag."""

from __future__ import annotations

import numpy as np
import pytest

from slipsense.model_export.estimator.card import STATUS_INCONSISTENT, load_model
from slipsense.model_export.estimator.families import FAMILIES
from slipsense.model_export.estimator.features import feature_matrix
from slipsense.model_export.fixedpoint.backends import make_backend
from slipsense.model_export.report import families, status
from slipsense.model_export.report.run import make_context


@pytest.fixture(scope="module")
def ctx():
    c = make_context("default", "four_input", "/tmp", quick=True)
    c.models.pop("four_input")
    c.model_names.pop("four_input")
    return c


@pytest.mark.parametrize("family", list(FAMILIES))
def test_held_out_strides_of_every_family_are_rarely_flagged(ctx, family):
    ds = families.held_out(ctx, family, 1500, seed=777 + len(family))
    m = ctx.models["history"]
    X = feature_matrix(ds.features(), m.inputs)
    flagged = m.status(X) != 0
    assert flagged.mean() <= 0.03
    err = np.abs(m.predict(X[~flagged])[:, :2] - ds.targets[~flagged, :2])
    assert np.percentile(err, 99, axis=0).max() <= 0.02


def test_missed_edges_are_flagged(ctx):
    m = ctx.models["history"]
    for case, X in status.missed_edge_inputs(ctx, m, 60, seed=5).items():
        X = X[np.isfinite(X).all(axis=1)]
        assert len(X) > 100
        assert (m.status(X) != 0).mean() >= 0.9, case


def test_float_and_integer_agree_on_the_inconsistent_flag(ctx):
    m = load_model("default")
    ds = families.held_out(ctx, "uniform", 1500, seed=4242)
    X = feature_matrix(ds.features(), m.inputs)
    X = np.vstack([X, *status.missed_edge_inputs(ctx, m, 20, seed=9).values()])
    X = X[np.isfinite(X).all(axis=1)]
    f = (m.status(X) & STATUS_INCONSISTENT) != 0
    i = (make_backend("reference", m).estimate(X)[1] & STATUS_INCONSISTENT) != 0
    assert f.sum() > 100 and (~f).sum() > 100
    assert np.mean(f != i) < 0.01  # only rows within a few microseconds of the limit differ
