"""The controller's stride filter: the bound it assumes for one stride's estimate, what it gains
across strides, and how it learns a stride map that is not the robot's."""

import numpy as np
import pytest

from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.controller import ApexController
from slipsense.hil_sim.slip.deadbeat import deadbeat
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.stride_filter import (
    StrideFilter,
    estimate_covariance,
    stride_jacobian,
)

ROBOT = SlipParams()
SETPOINT = (1.8, 1.4)
EDGE_STD = 0.0002 * np.sqrt(9.81)  # 0.2 ms on a 1 m leg, non-dimensional


def test_the_committed_network_reaches_the_bound_of_one_strides_durations():
    """Edge noise through the float network at the set-point's gait: its x' spreads as the
    least-squares bound estimate_covariance computes (so only strides together can do better);
    its y, a tenth of x' in spread, within twice the bound's standard deviation."""
    from slipsense.model_export.estimator.card import load_model

    model = load_model("default")
    db = deadbeat(ROBOT, *SETPOINT)
    phi, zeta = float(db.phi_td[0]), float(db.zeta_td[0])
    b = stride_batch(ROBOT, SETPOINT[0], SETPOINT[1], phi, zeta)
    t_s, t_f = float(b.t_stance[0]), float(b.t_rise[0] + b.t_fall[0])
    rng = np.random.default_rng(3)
    n = 4000
    e = rng.normal(0.0, EDGE_STD, (n, 4))  # touchdown i-1, liftoff i-1, touchdown i, liftoff i
    cols = {"t_stance_prev": t_s + e[:, 1] - e[:, 0], "t_flight": t_f + e[:, 2] - e[:, 1],
            "t_stance": t_s + e[:, 3] - e[:, 2], "phi_td": phi, "zeta_td": zeta,
            "phi_td_prev": phi, "zeta_td_prev": zeta}
    X = np.stack([np.broadcast_to(cols[name], n) for name in model.inputs], axis=1)
    est = model.predict(X)[:, :2]
    bound = estimate_covariance(ROBOT, *SETPOINT, EDGE_STD)
    var = np.var(est, axis=0)
    assert var[0] == pytest.approx(bound[0, 0], rel=0.12)
    assert bound[1, 1] <= var[1] < 4 * bound[1, 1]
    # and the bound scales with the edge variance
    np.testing.assert_allclose(estimate_covariance(ROBOT, *SETPOINT, 2 * EDGE_STD), 4 * bound,
                               rtol=1e-9)


def closed_loop(filter_params: SlipParams, strides: int, edge_std: float, seed: int = 0):
    """The test controller on the filter's predictions, the filter fed the true apex plus noise
    of the bound's covariance: (true apexes, measurements, filtered apexes, predictions), each
    (strides, 2), row i for apex i (predictions: of apex i, made after apex i-1)."""
    rng = np.random.default_rng(seed)
    cov = estimate_covariance(ROBOT, *SETPOINT, edge_std)
    ctl = ApexController(ROBOT, *SETPOINT)
    filt = StrideFilter(filter_params, cov, process_std=0.003)
    apex = np.array([1.6, 1.3])
    target = apex.copy()
    out = np.full((4, strides, 2), np.nan)
    for i in range(strides):
        phi, zeta = (float(v[0]) for v in ctl(i, target[:1], target[1:]))
        z = rng.multivariate_normal(apex, cov)
        pred = filt.step(i, (z[0], z[1]), (phi, zeta))
        assert pred is not None
        out[:, i] = apex, z, filt.apex, target
        target = np.array(pred)
        b = stride_batch(ROBOT, apex[0], apex[1], phi, zeta)
        apex = np.array([b.xdot_next[0], b.y_next[0]])
    return out


def test_the_filter_beats_one_strides_estimate_in_closed_loop():
    truth, meas, filtered, _ = closed_loop(ROBOT, 150, EDGE_STD)
    settled = slice(30, None)
    rms_meas = np.sqrt(np.mean((meas - truth)[settled] ** 2, axis=0))
    rms_filt = np.sqrt(np.mean((filtered - truth)[settled] ** 2, axis=0))
    assert rms_filt[0] < 0.6 * rms_meas[0], (rms_filt, rms_meas)
    assert rms_filt[1] <= 1.2 * rms_meas[1], (rms_filt, rms_meas)


def test_a_stride_map_that_is_not_the_robots_is_learned_as_an_offset():
    wrong = SlipParams(beta=0.9 * ROBOT.beta, c_zeta=1.25 * ROBOT.c_zeta, c_phi=ROBOT.c_phi)
    truth, _, _, pred = closed_loop(wrong, 120, 0.1 * EDGE_STD)
    # the wrong map alone misses the next apex by far more than the filter's prediction does
    db = deadbeat(ROBOT, *SETPOINT)
    alone = stride_jacobian(wrong, np.array(SETPOINT), (float(db.phi_td[0]), float(db.zeta_td[0])))
    assert alone is not None
    assert np.max(np.abs(alone[0] - SETPOINT)) > 0.02
    err = np.abs(pred - truth)[60:]
    assert err.max() < 0.005, err.max(axis=0)
    assert np.hypot(*(truth[-1] - SETPOINT)) < 0.01


def test_a_gap_restarts_from_the_measurement():
    cov = estimate_covariance(ROBOT, *SETPOINT, EDGE_STD)
    filt = StrideFilter(ROBOT, cov, process_std=0.003)
    db = deadbeat(ROBOT, *SETPOINT)
    u = (float(db.phi_td[0]), float(db.zeta_td[0]))
    filt.step(0, (1.8, 1.4), u)
    z = (1.75, 1.45)
    got = filt.step(5, z, u)  # apex 5 after apex 0: nothing to carry forward
    want = stride_jacobian(ROBOT, np.array(z), u)
    assert want is not None
    assert got == pytest.approx(tuple(want[0]), abs=1e-12)
    np.testing.assert_array_equal(filt.offset, [0.0, 0.0])
    filt.reset()
    assert filt.apex is None and filt.offset is None


def test_a_lost_estimate_is_carried_by_the_prior():
    cov = estimate_covariance(ROBOT, *SETPOINT, EDGE_STD)
    filt = StrideFilter(ROBOT, cov, process_std=0.003)
    db = deadbeat(ROBOT, *SETPOINT)
    u = (float(db.phi_td[0]), float(db.zeta_td[0]))
    first = filt.step(0, (1.79, 1.41), u)
    spread = np.trace(filt.cov[:2, :2])
    got = filt.step(1, None, u)  # no estimate of apex 1: apex 1 is the prior, and it is less sure
    assert first is not None and got is not None
    np.testing.assert_allclose(filt.apex, first, atol=1e-12)
    assert np.trace(filt.cov[:2, :2]) > spread
    want = stride_jacobian(ROBOT, np.array(first), u)
    assert want is not None
    assert got == pytest.approx(tuple(want[0] + filt.offset), abs=1e-12)
    # nothing to carry: no state and no estimate
    filt.reset()
    assert filt.step(7, None, u) is None and filt.apex is None


@pytest.mark.parametrize(("cov", "std", "message"), [
    (np.eye(3), 0.01, "measurement_cov: need a finite 2x2 matrix"),
    (np.full((2, 2), np.nan), 0.01, "measurement_cov: need a finite 2x2 matrix"),
    (np.eye(2), 0.0, "process_std: must be > 0"),
])
def test_bad_settings_are_refused(cov, std, message):
    with pytest.raises(ValueError, match=message):
        StrideFilter(ROBOT, cov, std)


def test_no_gait_no_bound():
    with pytest.raises(ValueError, match="no dead-beat gait"):
        estimate_covariance(ROBOT, 0.05, 1.0, EDGE_STD)
    with pytest.raises(ValueError, match="edge_std: must be >= 0"):
        estimate_covariance(ROBOT, *SETPOINT, -1.0)
