"""Dead-beat gaits: fixed points of the stride map, checked with the independent reference."""

import math

import numpy as np
import pytest

from slipsense.hil_sim.slip import reference
from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.deadbeat import deadbeat
from slipsense.hil_sim.slip.model import (
    PHI_TD_MAX,
    PHI_TD_MIN,
    ZETA_TD_MIN,
    ApexState,
    Failure,
    SlipParams,
    TouchdownCommand,
)


def _ref_residual(params, xdot, y, phi, zeta, h=0.0):
    r = reference.stride(params, ApexState(xdot, y), TouchdownCommand(phi, zeta), h)
    assert r.ok, r.failure
    return max(abs(r.next_apex.xdot - xdot), abs(r.next_apex.y - y))


def test_paper_test_point_has_a_preloaded_gait():
    p = SlipParams()
    db = deadbeat(p, 1.6, 1.3)
    assert db.failure[0] == Failure.NONE
    assert db.zeta_td[0] < 1.0  # energy comes from the preload
    assert math.pi / 2 < db.phi_td[0] < math.pi  # the leg reaches forward
    assert _ref_residual(p, 1.6, 1.3, db.phi_td[0], db.zeta_td[0]) <= 1e-10


def test_grid_of_gaits_are_fixed_points():
    p = SlipParams()
    xd, y = np.meshgrid([0.8, 1.6, 2.4], [1.1, 1.5, 1.9])
    db = deadbeat(p, xd.ravel(), y.ravel())
    assert db.ok.all()
    for i in range(xd.size):
        assert _ref_residual(p, xd.flat[i], y.flat[i], db.phi_td[i], db.zeta_td[i]) <= 1e-10
    # Faster running at the same height needs more energy in, i.e. more preload.
    zeta = db.zeta_td.reshape(xd.shape)
    assert (np.diff(zeta, axis=1) < 0).all()


def test_gait_on_raised_ground():
    p = SlipParams()
    db = deadbeat(p, 1.6, 1.4, h=0.1)
    assert db.ok[0]
    assert _ref_residual(p, 1.6, 1.4, db.phi_td[0], db.zeta_td[0], h=0.1) <= 1e-10


def test_no_gait_is_named():
    # A leg this damped loses more energy in stance than the largest preload within the limits
    # stores: no command returns the runner to its apex energy (checked over a command grid).
    p = SlipParams(beta=25.0, c_zeta=8.0, c_phi=0.0)
    grid = np.linspace(PHI_TD_MIN, PHI_TD_MAX, 60), np.linspace(ZETA_TD_MIN, 1, 60)
    phi, zeta = np.meshgrid(*grid)
    b = stride_batch(p, 1.6, 1.3, phi.ravel(), zeta.ravel())
    assert np.nanmax(0.5 * b.xdot_next**2 + b.y_next) < 0.5 * 1.6**2 + 1.3
    db = deadbeat(p, np.array([1.6, math.nan]), 1.3)
    assert list(db.failure) == [Failure.NO_GAIT, Failure.INVALID_INPUT]
    assert np.isnan(db.phi_td).all() and np.isnan(db.zeta_td).all() and np.isnan(db.residual).all()


def test_shape_errors():
    with pytest.raises(ValueError, match=r"broadcast to \(N,\)"):
        deadbeat(SlipParams(), np.ones((2, 2)), 1.3)
