"""The committed default says when not to trust it: held-out strides of every controller family
are rarely flagged; strides with a missed pair of switch edges, and gaits outside the trained
state range, nearly always; the float and firmware arithmetic agree on the flag."""

from __future__ import annotations

import numpy as np
import pytest

from slipsense.model_export.estimator import innovation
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


@pytest.mark.parametrize("state", [{"xdot": [2.6, 3.0], "y": [1.2, 2.8]},
                                   {"xdot": [0.3, 0.5], "y": [1.2, 2.8]}])
@pytest.mark.parametrize("backend", ["float", "reference"])
def test_a_gait_outside_the_trained_state_range_is_flagged(state, backend):
    """Faster or slower than trained, the inputs stay inside their box and the check passes;
    the estimate's state range flags most strides, and what it leaves unflagged (apexes within
    the margin of the range) stays within the status targets."""
    from slipsense.model_export.estimator.dataset import generate

    m = load_model("default")
    ranges = {**m.card["ranges"], "state": state}
    ds = generate(1000, seed=981_001, ranges=ranges, chunk_runners=1000, progress=False)
    X = feature_matrix(ds.features(), m.inputs)
    est, st = make_backend(backend, m).estimate(X)
    inputs_inside = np.all((X >= m.card["input_min"]) & (X <= m.card["input_max"]), axis=1)
    assert inputs_inside.mean() > 0.8  # the box alone would pass these
    ok = st == 0
    assert 1 - ok.mean() >= 0.8, 1 - ok.mean()
    err = np.abs(est[ok, :2] - ds.targets[ok, :2])
    assert np.percentile(err, 99, axis=0).max() <= 0.02


def test_steps_are_measured_on_gaits_inside_the_trained_range(ctx):
    """A runner that drifted out of the state range is flagged for that: the step and missed-edge
    strides are taken only where apex i-1 and i are inside, so flat ground flags almost none."""
    m = ctx.models["history"]
    X_prev, X = status.terrain_windows(ctx, m, 60, seed=21, step=0.0)
    assert len(X) > 500 and X_prev.shape == X.shape
    assert (m.status(X) != 0).mean() < 0.02


def test_the_window_before_sees_a_step_the_estimate_absorbs(ctx):
    """Window i's estimate of y_i and window i-1's prediction of it agree on flat ground and
    part by about the step on stepped ground (noise-free)."""
    m = ctx.models["history"]
    flat = np.abs(innovation.pair_innovation(m, *status.terrain_windows(ctx, m, 40, 22, 0.0)))
    limit = np.nanquantile(flat, 0.97)
    assert limit < 0.01
    stepped = np.abs(innovation.pair_innovation(m, *status.terrain_windows(ctx, m, 40, 23,
                                                                             0.05)))
    assert np.mean(stepped > limit) > 0.9
    assert 0.5 * 0.05 < np.nanmedian(stepped) < 1.5 * 0.05


def test_the_two_window_check_flags_steps_and_leaves_flat_ground(ctx):
    """The product status of consecutive strides (status.pair_flags, as the node sets it): the
    two-window check adds 0.15 L steps one window lets through, and on flat ground measured
    with the typical switch it stays within the status target."""
    m = ctx.models["history"]
    switch = status.switch_of(ctx, "typical")[1]
    # the report's draw size (200 runners per family): flags cluster on a few gaits, so a
    # smaller draw's share spreads from 1.3 to 3.1% over seeds
    flat = status.pair_flags(m, status.terrain_windows(ctx, m, 200, 31, 0.0, switch))
    assert flat.mean() < 0.03
    pairs = status.terrain_windows(ctx, m, 60, 32, 0.15)
    assert status.pair_flags(m, pairs).mean() > status._flags(m, pairs.cur).mean() + 0.1


def test_a_rare_step_is_flagged_once_the_limit_has_learned_a_clean_switch(ctx):
    """Runs with a 0.05 L step at every 8th touchdown, noise-free: the learned two-window limit
    flags at least 90% of the steps, and few strides of long flat runs; through the typical
    switch the limit stays near the card's: few flat strides flagged, fewer steps seen."""
    m = ctx.models["history"]
    stepped = status.sparse_step_flags(ctx, m, 40, 33)
    assert len(stepped) > 100 and stepped.mean() >= 0.9
    assert status.long_flat_flags(ctx, m, 40, 35).mean() < 0.03
    typical = status.switch_of(ctx, "typical")[1]
    assert status.long_flat_flags(ctx, m, 40, 36, typical).mean() < 0.03
    assert status.sparse_step_flags(ctx, m, 40, 34, typical).mean() < stepped.mean() - 0.3
