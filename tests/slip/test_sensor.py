"""Contact-switch model: docs/architecture.md's T_f and T_s, bias, jitter, quantization, bounce."""

import numpy as np
import pytest

from slipsense.hil_sim.slip.controller import FixedCommand
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.rollout import rollout
from slipsense.hil_sim.slip.sensor import SensorModel, phase_durations

GAIT = (1.93291539, 0.90284158)


@pytest.fixture(scope="module")
def ro():
    rng = np.random.default_rng(5)
    return rollout(SlipParams(), rng.uniform(1.55, 1.65, 20), rng.uniform(1.27, 1.33, 20),
                   FixedCommand(*GAIT), 5)


def test_ideal_switch_gives_design_definitions(ro):
    t_td, t_lo = SensorModel().edge_times(ro)
    np.testing.assert_array_equal(t_td, ro.t_td)
    t_f, t_s = phase_durations(t_td, t_lo)
    # Built from the per-stride durations, not from the edge times: T_s is the stance time,
    # T_f[i] the whole flight holding apex i: the rise after stance i-1 plus the fall of stride i.
    np.testing.assert_allclose(t_s, ro.t_stance, atol=1e-12)
    np.testing.assert_allclose(t_f[:, 1:], ro.t_rise[:, :-1] + ro.t_fall[:, 1:], atol=1e-12)
    assert np.isnan(t_f[:, 0]).all()
    assert (t_f[:, 1:] > ro.t_fall[:, 1:]).all()  # it is not the apex-to-touchdown time


def test_threshold_bias_shortens_stance_and_lengthens_flight(ro):
    b = 0.004
    t_f0, t_s0 = phase_durations(ro.t_td, ro.t_lo)
    s = SensorModel(bias_td=b, bias_lo=-b)  # closes late, opens early
    t_f, t_s = s.phase_durations(*s.edge_times(ro))
    np.testing.assert_allclose(t_s, t_s0 - 2 * b, atol=1e-12)
    np.testing.assert_allclose(t_f[:, 1:], t_f0[:, 1:] + 2 * b, atol=1e-12)


def test_quantization_floors_to_the_tick(ro):
    q = 1e-3
    t_td, t_lo = SensorModel(quantum=q).edge_times(ro)
    for meas, true in ((t_td, ro.t_td), (t_lo, ro.t_lo)):
        ticks = meas / q
        np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-6)
        assert ((true - meas) >= -1e-12).all() and ((true - meas) < q + 1e-12).all()


def test_noise_has_the_requested_spread():
    t = np.linspace(0, 100, 20001)
    s = SensorModel(noise_std=0.01, seed=1)
    t_td, t_lo = s.edge_times(t, t + 0.5)
    err = np.concatenate((t_td - t, t_lo - t - 0.5))
    assert abs(err.mean()) < 0.0005
    assert err.std() == pytest.approx(0.01, rel=0.03)
    again = SensorModel(noise_std=0.01, seed=1).edge_times(t, t + 0.5)
    np.testing.assert_array_equal(again[0], t_td)  # the seed makes runs repeatable


def test_nan_events_stay_nan():
    t_td, t_lo = SensorModel(noise_std=0.01, quantum=1e-3).edge_times(
        np.array([1.0, np.nan]), np.array([1.5, np.nan]))
    assert np.isfinite(t_td[0]) and np.isnan(t_td[1]) and np.isnan(t_lo[1])


def test_bounce_edge_list(ro):
    s = SensorModel(bounce_prob=0.5, bounce_duration=0.01, seed=2)
    t_td, t_lo = s.edge_times(ro)
    edges = s.bouncing_edges(t_td, t_lo)
    m, n = ro.shape
    n_extra = edges.time.size - 2 * m * n
    assert n_extra % 2 == 0  # each bounce is a pair: opposite edge, then the true level again
    assert 0.3 * 2 * m * n < n_extra // 2 < 0.7 * 2 * m * n  # about half of the 2*m*n edges
    for r in range(m):
        sel = edges.runner == r
        tr, cl = edges.time[sel], edges.closed[sel]
        assert (np.diff(tr) >= 0).all()
        assert (cl[1:] != cl[:-1]).all() and cl[0]  # levels alternate, first is a contact
        # Every true edge is present, and each extra edge lies within bounce_duration after one.
        true = np.sort(np.concatenate((t_td[r], t_lo[r])))
        assert np.isin(true, tr).all()
        extra = np.setdiff1d(tr, true)
        lag = extra - true[np.searchsorted(true, extra) - 1]
        assert (lag >= 0).all() and (lag <= 0.01).all()


def test_no_bounce_gives_the_true_edges():
    edges = SensorModel().bouncing_edges(np.array([1.0, 3.0]), np.array([1.5, 3.5]))
    np.testing.assert_array_equal(edges.time, [1.0, 1.5, 3.0, 3.5])
    np.testing.assert_array_equal(edges.closed, [True, False, True, False])


@pytest.mark.parametrize("kw, field", [({"noise_std": -1.0}, "noise_std"),
                                        ({"bounce_prob": 1.5}, "bounce_prob"),
                                        ({"quantum": float("nan")}, "quantum")])
def test_bad_sensor_settings(kw, field):
    with pytest.raises(ValueError, match=f"^{field}: "):
        SensorModel(**kw)
