"""The E/R test controller in closed loop with the true state."""

import numpy as np
import pytest

from slipsense.hil_sim.slip.controller import ApexController, energy_ratio
from slipsense.hil_sim.slip.model import (
    PHI_TD_MAX,
    PHI_TD_MIN,
    ZETA_TD_MAX,
    ZETA_TD_MIN,
    SlipParams,
)
from slipsense.hil_sim.slip.rollout import rollout


@pytest.fixture(scope="module")
def ctrl():
    return ApexController(SlipParams(), 1.8, 1.2)


def test_energy_ratio():
    e, r = energy_ratio(np.array([2.0]), np.array([1.0]))
    assert e[0] == 3.0 and r[0] == 0.5


def test_brings_the_runner_to_a_nearby_setpoint(ctrl):
    ro = rollout(SlipParams(), 1.6, 1.3, ctrl, 25)
    assert ro.ok[0]
    err = np.hypot(ro.xdot_next[0] - 1.8, ro.y_next[0] - 1.2)  # after each stride
    assert err[-1] < 1e-6
    assert (np.diff(np.append(np.hypot(0.2, 0.1), err[:15])) < 0).all()  # monotone approach


def test_setpoint_is_a_fixed_point(ctrl):
    phi, zeta = ctrl(0, np.array([1.8]), np.array([1.2]))
    assert phi[0] == pytest.approx(ctrl.phi_d) and zeta[0] == pytest.approx(ctrl.zeta_d)
    ro = rollout(SlipParams(), 1.8, 1.2, ctrl, 3)
    np.testing.assert_allclose(ro.xdot_next[0], 1.8, atol=1e-9)
    np.testing.assert_allclose(ro.y_next[0], 1.2, atol=1e-9)


def test_basin_covers_a_useful_region(ctrl):
    # Every start within +-0.3 in x' and +-0.2 in y of the set-point converges.
    xd, y = np.meshgrid(np.linspace(1.5, 2.1, 7), np.linspace(1.0, 1.4, 5))
    ro = rollout(SlipParams(), xd.ravel(), y.ravel(), ctrl, 30)
    assert ro.ok.all()
    err = np.hypot(ro.xdot_next[:, -1] - 1.8, ro.y_next[:, -1] - 1.2)
    assert err.max() < 1e-6


def test_commands_stay_in_limits_far_from_the_setpoint(ctrl):
    xd = np.array([0.5, 3.0, 1.0, 2.8])
    y = np.array([2.0, 1.0, 1.0, 2.0])
    phi, zeta = ctrl(0, xd, y)
    assert ((phi >= PHI_TD_MIN) & (phi <= PHI_TD_MAX)).all()
    assert ((zeta >= ZETA_TD_MIN) & (zeta <= ZETA_TD_MAX)).all()


def test_works_on_an_estimated_state(ctrl):
    # A biased estimate (x' read 2% low) still gives a stable gait, offset from the set-point.
    def biased(i, xdot, y):
        return ctrl(i, 0.98 * xdot, y)

    ro = rollout(SlipParams(), 1.6, 1.3, biased, 30)
    assert ro.ok[0]
    assert abs(ro.xdot_next[0, -1] - ro.xdot_next[0, -2]) < 1e-6
    assert ro.xdot_next[0, -1] > 1.8  # it believes it is slower than it is


def test_bad_setpoints():
    with pytest.raises(ValueError, match="^xdot_d: "):
        ApexController(SlipParams(), -1.0, 1.2)
    with pytest.raises(ValueError, match="^rate: "):
        ApexController(SlipParams(), 1.8, 1.2, rate=1.0)
    with pytest.raises(ValueError, match="^setpoint: no dead-beat gait"):
        ApexController(SlipParams(beta=25.0, c_zeta=8.0, c_phi=0.0), 1.6, 1.3)
