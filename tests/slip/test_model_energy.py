"""The stance equations themselves, and energy conservation without damping."""

import numpy as np

from slipsense.hil_sim.slip import dynamics as dyn
from slipsense.hil_sim.slip import reference
from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.model import ApexState, SlipParams, TouchdownCommand


def test_stance_equations_are_newtons_law_in_polar_form():
    """Independent check of the 1/zeta factors: F = m a in Cartesian, projected on the leg frame.

    Per unit mass: leg force beta*(1 - zeta) - c_zeta*zeta' along the leg, angular damping
    -c_phi*zeta*phi' across it, gravity (0, -1).
    """
    p = SlipParams(beta=23.0, c_zeta=0.3, c_phi=0.07)
    rng = np.random.default_rng(3)
    s = np.stack([rng.uniform(0.5, 1.0, 50), rng.uniform(0.3, 2.8, 50),
                  rng.uniform(-2, 2, 50), rng.uniform(-3, 1, 50)])
    zeta, phi, zd, pd = s
    e_r = np.stack((np.cos(phi), np.sin(phi)))
    e_t = np.stack((-np.sin(phi), np.cos(phi)))
    force = (p.beta * (1 - zeta) - p.c_zeta * zd) * e_r - p.c_phi * zeta * pd * e_t
    acc = force + np.array([[0.0], [-1.0]])
    ds = dyn.stance_rhs(p, s)
    # Polar kinematics: a = (zeta'' - zeta phi'^2) e_r + (zeta phi'' + 2 zeta' phi') e_t.
    a_polar = (ds[2] - zeta * pd**2) * e_r + (zeta * ds[3] + 2 * zd * pd) * e_t
    np.testing.assert_allclose(ds[0], zd)
    np.testing.assert_allclose(ds[1], pd)
    np.testing.assert_allclose(a_polar, acc, atol=1e-12)
    # The batch integrator's Cartesian form (about the foot) is the same law.
    u = dyn.polar_state_to_cartesian(s)
    du = dyn.stance_rhs_cartesian(p, u)
    np.testing.assert_allclose(du[:2], [zd * e_r[0] - zeta * pd * np.sin(phi),
                                        zd * e_r[1] + zeta * pd * np.cos(phi)], atol=1e-12)
    np.testing.assert_allclose(du[2:], acc, atol=1e-12)
    np.testing.assert_allclose(dyn.cartesian_to_polar(u)[[0, 2, 3]], s[[0, 2, 3]], atol=1e-12)
    np.testing.assert_allclose(dyn.leg_force_cartesian(p, u), dyn.leg_force(p, s), atol=1e-12)
    np.testing.assert_allclose(dyn.leg_force_rate_cartesian(p, u, du),
                               dyn.leg_force_rate(p, s, ds), atol=1e-11)


def _energy_td(p, b, zeta_td):
    return 0.5 * (b.xdot_td**2 + b.ydot_td**2) + b.y_td + 0.5 * p.beta * (1 - zeta_td) ** 2


def _energy_lo(p, b):
    return 0.5 * (b.xdot_lo**2 + b.ydot_lo**2) + b.y_lo + 0.5 * p.beta * (1 - b.zeta_lo) ** 2


def test_undamped_stance_conserves_energy():
    p = SlipParams(beta=25.0, c_zeta=0.0, c_phi=0.0)
    rng = np.random.default_rng(11)
    n = 400
    zeta_td = rng.uniform(0.8, 1.0, n)
    b = stride_batch(p, rng.uniform(1.0, 2.5, n), rng.uniform(1.1, 1.8, n),
                     rng.uniform(1.75, 2.1, n), zeta_td)
    ok = b.ok
    assert ok.sum() > n // 2
    # Touchdown energy includes the preload stored in the spring; at liftoff zeta = 1.
    e_td, e_lo = _energy_td(p, b, zeta_td)[ok], _energy_lo(p, b)[ok]
    assert np.max(np.abs(e_lo - e_td)) < 1e-9
    np.testing.assert_allclose(b.zeta_lo[ok], 1.0, atol=1e-9)
    # Flight to the next apex is closed form: same energy there.
    e_next = 0.5 * b.xdot_next**2 + b.y_next
    assert np.max(np.abs(e_next[ok] - e_td)) < 1e-9


def test_undamped_reference_conserves_energy_along_the_whole_stance():
    p = SlipParams(beta=25.0, c_zeta=0.0, c_phi=0.0)
    apex, cmd = ApexState(1.6, 1.3), TouchdownCommand(1.95, 0.92)
    res = reference.stride(p, apex, cmd)
    s0 = dyn.touchdown_polar(apex.xdot, res.touchdown.ydot, cmd.phi_td, cmd.zeta_td)
    sol = reference.solve_stance(p, s0, dense=True)
    zeta, phi, zd, pd = sol.sol(np.linspace(0, sol.t[-1], 200))
    e = 0.5 * (zd**2 + (zeta * pd) ** 2) + zeta * np.sin(phi) + 0.5 * p.beta * (zeta - 1) ** 2
    assert np.ptp(e) < 1e-9


def test_damping_dissipates_and_preload_injects():
    base = dict(xdot=1.6, y=1.3, phi_td=1.95)
    damped = SlipParams(25.0, 0.2, 0.02)
    b = stride_batch(damped, base["xdot"], base["y"], base["phi_td"], 1.0)
    assert _energy_lo(damped, b)[0] < _energy_td(damped, b, 1.0)[0] - 1e-3
    free = SlipParams(25.0, 0.0, 0.0)
    b = stride_batch(free, base["xdot"], base["y"], base["phi_td"], 0.9)
    e_apex = 0.5 * 1.6**2 + 1.3
    assert 0.5 * b.xdot_next[0] ** 2 + b.y_next[0] > e_apex + 0.1  # gained 25/2 * 0.1^2
