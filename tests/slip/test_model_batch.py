"""The batch stride map against the scipy reference, and its failure rules."""

import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from slipsense.hil_sim.slip import reference
from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.model import (
    PHI_TD_MAX,
    PHI_TD_MIN,
    XDOT_RANGE,
    Y_RANGE,
    ZETA_TD_MAX,
    ZETA_TD_MIN,
    ApexState,
    Failure,
    SlipParams,
    TouchdownCommand,
)

N_RANDOM = 10_000
H_RANGE = (-0.1, 0.1)


def _ref_columns(params, xd, y, ph, z, h, processes=1):
    """Reference results; split over processes (the reference is slow: ~3 ms a stride)."""
    if processes == 1:
        ref = reference.stride_arrays(params, xd, y, ph, z, h)
    else:
        ctx = multiprocessing.get_context("spawn")  # no fork of a process that has threads
        chunks = np.array_split(np.arange(len(xd)), processes)
        with ProcessPoolExecutor(processes, mp_context=ctx) as pool:
            parts = list(pool.map(reference.stride_arrays, [params] * processes,
                                  *([a[c] for c in chunks] for a in (xd, y, ph, z, h))))
        ref = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return ref, ref.pop("failure")


@pytest.mark.slow
def test_batch_agrees_with_reference_on_random_strides():
    rng = np.random.default_rng(20261214)
    params = SlipParams()
    xd = rng.uniform(*XDOT_RANGE, N_RANDOM)
    y = rng.uniform(*Y_RANGE, N_RANDOM)
    ph = rng.uniform(PHI_TD_MIN, PHI_TD_MAX, N_RANDOM)
    z = rng.uniform(ZETA_TD_MIN, ZETA_TD_MAX, N_RANDOM)
    h = rng.uniform(*H_RANGE, N_RANDOM)
    b = stride_batch(params, xd, y, ph, z, h)
    ref, ref_fail = _ref_columns(params, xd, y, ph, z, h, processes=2)

    np.testing.assert_array_equal(b.failure, ref_fail)
    # The sample must exercise the verdicts, not only clean strides.
    seen = set(np.unique(ref_fail).tolist())
    assert {Failure.NONE, Failure.BOUNCES_BACK, Failure.NO_FLIGHT} <= seen
    assert (ref_fail == Failure.NONE).sum() > N_RANDOM // 4
    for name, tol in (("t_fall", 1e-8), ("t_stance", 1e-9), ("xdot_next", 1e-8), ("y_next", 1e-8)):
        got, want = getattr(b, name), ref[name]
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=name)
        both = ~np.isnan(want)
        assert np.max(np.abs(got[both] - want[both])) <= tol, name


def test_batch_agrees_with_reference_for_other_params():
    # Stiffer, more damped and undamped legs: not only the defaults.
    rng = np.random.default_rng(7)
    for params in (SlipParams(40.0, 0.5, 0.1), SlipParams(15.0, 0.0, 0.0)):
        n = 60
        xd, y = rng.uniform(*XDOT_RANGE, n), rng.uniform(*Y_RANGE, n)
        ph, z = rng.uniform(PHI_TD_MIN, PHI_TD_MAX, n), rng.uniform(ZETA_TD_MIN, ZETA_TD_MAX, n)
        h = np.zeros(n)
        b = stride_batch(params, xd, y, ph, z, h)
        ref, ref_fail = _ref_columns(params, xd, y, ph, z, h)
        np.testing.assert_array_equal(b.failure, ref_fail)
        ok = ref_fail == 0
        assert ok.sum() > 5
        for name in ("t_stance", "xdot_next", "y_next"):
            assert np.max(np.abs(getattr(b, name)[ok] - ref[name][ok])) <= 1e-8, name


def test_liftoff_is_where_the_leg_force_vanishes():
    p = SlipParams()
    b = stride_batch(p, np.full(5, 1.6), 1.3, np.linspace(1.85, 2.0, 5), 0.9)
    assert b.ok.all()
    # Leg velocity along the leg at liftoff, from the Cartesian liftoff state and the foot.
    rx, ry = b.x_lo - b.x_foot, b.y_lo
    zeta = np.hypot(rx, ry)
    zeta_dot = (rx * b.xdot_lo + ry * b.ydot_lo) / zeta
    np.testing.assert_allclose(zeta, b.zeta_lo, atol=1e-12)
    force = p.beta * (1 - zeta) - p.c_zeta * zeta_dot
    assert np.max(np.abs(force)) < 1e-9
    # With radial damping the foot leaves the ground before the leg is back at rest length.
    assert (b.zeta_lo < 1.0).all()


def test_touchdown_geometry_and_closed_form_fall():
    b = stride_batch(SlipParams(), 1.6, 1.3, 2.0, 0.9, h=0.05)
    y_td = 0.05 + 0.9 * math.sin(2.0)
    assert b.y_td[0] == pytest.approx(y_td, abs=1e-15)
    assert b.t_fall[0] == pytest.approx(math.sqrt(2 * (1.3 - y_td)), abs=1e-14)
    assert b.ydot_td[0] == pytest.approx(-b.t_fall[0])
    assert b.x_foot[0] == pytest.approx(1.6 * b.t_fall[0] - 0.9 * math.cos(2.0))


def test_failure_rules_and_no_nan_without_reason():
    p = SlipParams()
    cases = {
        # (xdot, y, phi_td, zeta_td, h): expected failure
        (1.6, 1.3, 1.93291539, 0.90284158, 0.0): Failure.NONE,
        (math.nan, 1.3, 1.9, 0.9, 0.0): Failure.INVALID_INPUT,
        (1.6, 1.3, 1.9, 0.9, math.inf): Failure.INVALID_INPUT,
        (1.6, 1.3, 3.0, 0.9, 0.0): Failure.COMMAND_OUT_OF_LIMITS,
        (1.6, 1.3, 1.9, 1.05, 0.0): Failure.COMMAND_OUT_OF_LIMITS,
        (1.6, 1.3, -1.0, 0.9, 0.0): Failure.COMMAND_OUT_OF_LIMITS,
        (1.6, 0.85, 1.9, 0.95, 0.0): Failure.APEX_BELOW_TOUCHDOWN,
        (1.6, 1.3, 1.9, 0.9, 0.5): Failure.APEX_BELOW_TOUCHDOWN,  # raised ground
        (0.5, 1.0, 2.0224778, 0.7, 0.0): Failure.BOUNCES_BACK,  # slow, leg forward: vaults back
        (0.5, 1.0, 2.7, 0.7, 0.0): Failure.BODY_TOUCHES_GROUND,  # leg far forward: falls back
        (3.0, 1.0, 1.6, 0.9, 0.0): Failure.NO_FLIGHT,  # fast, leg nearly vertical
    }
    args = np.array(list(cases)).T
    b = stride_batch(p, *args)
    np.testing.assert_array_equal(b.failure, [int(f) for f in cases.values()])
    bad = b.failure != 0
    for name in ("t_rise", "xdot_next", "y_next", "x_next"):
        assert np.isnan(getattr(b, name)[bad]).all()
        assert np.isfinite(getattr(b, name)[~bad]).all()


def test_body_touching_the_ground_is_named():
    # A very soft leg collapses: the body reaches the ground before the leg can push it up.
    p = SlipParams(beta=3.0, c_zeta=0.0, c_phi=0.0)
    b = stride_batch(p, 1.0, 1.5, 1.8, 0.95)
    r = reference.stride(p, ApexState(1.0, 1.5), TouchdownCommand(1.8, 0.95))
    assert b.failure[0] == r.failure == Failure.BODY_TOUCHES_GROUND
    assert np.isnan(b.t_stance[0]) and np.isfinite(b.t_fall[0])


def test_no_liftoff_is_named():
    # So much damping that the leg never extends again within T_STANCE_MAX: it settles.
    p = SlipParams(beta=25.0, c_zeta=60.0, c_phi=20.0)
    b = stride_batch(p, 0.6, 1.2, 1.6, 0.9)
    r = reference.stride(p, ApexState(0.6, 1.2), TouchdownCommand(1.6, 0.9))
    assert b.failure[0] == r.failure == Failure.NO_LIFTOFF


def test_broadcasting_and_shape_errors():
    b = stride_batch(SlipParams(), np.array([1.5, 1.6, 1.7]), 1.3, 1.95, 0.9)
    assert len(b) == 3 and b.ok.all()
    assert len(b.take(b.ok)) == 3
    with pytest.raises(ValueError, match=r"broadcast to \(N,\)"):
        stride_batch(SlipParams(), np.ones((2, 2)), 1.3, 1.9, 0.9)


def test_reference_rejects_non_finite_ground():
    with pytest.raises(ValueError, match="^h: must be finite"):
        reference.stride(SlipParams(), ApexState(1.6, 1.3), TouchdownCommand(1.9, 0.9), math.nan)


def test_threads_do_not_change_results():
    rng = np.random.default_rng(9)
    n = 5000  # above the threading threshold
    args = (rng.uniform(*XDOT_RANGE, n), rng.uniform(*Y_RANGE, n),
            rng.uniform(PHI_TD_MIN, PHI_TD_MAX, n), rng.uniform(ZETA_TD_MIN, ZETA_TD_MAX, n))
    one = stride_batch(SlipParams(), *args, workers=1)
    two = stride_batch(SlipParams(), *args, workers=2)
    for name in ("t_stance", "xdot_next", "y_next", "zeta_lo", "failure"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    # And a stride's result does not depend on which other strides share its batch.
    some = np.flatnonzero(one.ok)[:40]
    alone = stride_batch(SlipParams(), *(a[some] for a in args), workers=1)
    np.testing.assert_array_equal(alone.t_stance, one.t_stance[some])
    np.testing.assert_array_equal(alone.y_next, one.y_next[some])
