"""The inversion baseline recovers apex states that the rollouts produced (truth from hil_sim)."""

from __future__ import annotations

import numpy as np
import pytest

from slipsense.hil_sim.slip.deadbeat import deadbeat
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.rollout import rollout
from slipsense.hil_sim.slip.sensor import SensorModel
from slipsense.model_export.estimator.baseline import invert_history, invert_steady
from slipsense.model_export.estimator.dataset import SensorSpec, generate
from slipsense.model_export.estimator.features import FOUR_INPUTS, HISTORY_INPUTS, feature_matrix


def test_history_inversion_recovers_rollout_apexes():
    ds = generate(40, seed=11, chunk_runners=40, progress=False)
    X = feature_matrix(ds.features(), HISTORY_INPUTS)
    inv = invert_history(SlipParams(**ds.meta["params"]), X)
    assert inv.converged.all()
    np.testing.assert_allclose(inv.estimate, ds.targets, atol=1e-7)
    assert np.all(np.isfinite(inv.sensitivity) & (inv.sensitivity > 0))


def test_steady_inversion_is_exact_on_dead_beat_gaits():
    params = SlipParams()
    xdot = np.array([1.2, 1.6, 2.0, 2.3])
    y = np.array([1.15, 1.3, 1.45, 1.25])
    db = deadbeat(params, xdot, y)
    assert db.ok.all()

    def policy(i, xd, yy):
        return db.phi_td, db.zeta_td

    ro = rollout(params, xdot, y, policy, 2)
    t_f, t_s = SensorModel().phase_durations(ro.t_td, ro.t_lo)
    X = np.column_stack([t_f[:, 1], t_s[:, 1], db.phi_td, db.zeta_td])
    inv = invert_steady(params, X)
    assert inv.converged.all()
    np.testing.assert_allclose(inv.estimate[:, :2], np.column_stack([xdot, y]), atol=1e-7)
    np.testing.assert_allclose(inv.estimate[:, 2:], np.column_stack([xdot, y]), atol=1e-7)


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="expected \\(N, 4\\)"):
        invert_steady(SlipParams(), np.zeros((3, 7)))
    with pytest.raises(ValueError, match="expected \\(N, 7\\)"):
        invert_history(SlipParams(), np.zeros((3, len(FOUR_INPUTS))))


def test_history_inconsistency_is_edge_jitter_in_edge_time():
    """On flat ground the statistic is 0 noise-free and carries exactly the edge jitter's std
    under independent edge jitter (its scale is derived, not fitted); a flight moved by a step
    of the ground moves it in proportion."""
    ds = generate(300, seed=12, chunk_runners=150, progress=False)
    params = SlipParams(**ds.meta["params"])
    X = feature_matrix(ds.features(), HISTORY_INPUTS)
    clean = invert_history(params, X).inconsistency
    assert np.max(np.abs(clean)) < 1e-8

    sigma = 2e-4
    jitter = SensorSpec(noise_std=sigma)
    z = invert_history(params, feature_matrix(ds.features(jitter, seed=3), HISTORY_INPUTS))
    z = z.inconsistency[np.isfinite(z.inconsistency)]
    assert len(z) > 250
    assert 0.85 * sigma < np.std(z) < 1.15 * sigma  # chi2: +-15% is beyond 3 sigma at n=300
    assert abs(np.mean(z)) < 4 * sigma / np.sqrt(len(z))

    t_f = HISTORY_INPUTS.index("t_flight")
    moved = [invert_history(params, X + np.eye(len(HISTORY_INPUTS))[t_f] * d).inconsistency
             for d in (0.002, 0.004)]
    linear = np.abs(moved[1] - 2 * moved[0]) <= 0.05 * np.abs(moved[1]) + 1e-7
    assert linear.mean() > 0.95  # a few strides sit where the surface curves within 0.004
    assert np.median(np.abs(moved[0])) > 1e-5
