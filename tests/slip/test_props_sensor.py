"""Property tests of the contact-switch model (hil_sim.slip.sensor) on arbitrary edge times.

Bias moves one phase by exactly the bias difference and the other by its negative; quantization
floors onto the tick grid; T_f and T_s follow docs/architecture.md's definitions; bounce keeps the
true edge sequence; bad parameters are refused naming the field. Derandomized, no example database.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from slipsense.hil_sim.slip.sensor import SensorModel, phase_durations

PROPS = settings(max_examples=120, derandomize=True, database=None, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow])
EPS = np.finfo(float).eps


@st.composite
def strides(draw, max_n: int = 12, runners: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """True (t_td, t_lo) of shape (m, n): alternating, increasing edges with arbitrary gaps."""
    m = draw(st.integers(1, runners))
    n = draw(st.integers(1, max_n))
    gaps = draw(hnp.arrays(float, (m, 2 * n), elements=st.floats(1e-4, 10.0)))
    start = draw(st.floats(0.0, 1e4))
    t = start + np.cumsum(gaps, axis=1)
    return t[:, 0::2], t[:, 1::2]


BIAS = st.floats(-0.05, 0.05)


@PROPS
@given(strides(), BIAS, BIAS)
def test_bias_moves_each_phase_by_exactly_the_bias_difference(edges, b_td, b_lo):
    t_td, t_lo = edges
    f0, s0 = phase_durations(t_td, t_lo)
    f, s = phase_durations(*SensorModel(bias_td=b_td, bias_lo=b_lo).edge_times(t_td, t_lo))
    # Exact in real numbers; in float64 each edge sum rounds once (half an ulp of the time).
    tol = 4 * EPS * (np.abs(t_lo).max() + 0.05)
    np.testing.assert_allclose(s, s0 + (b_lo - b_td), rtol=0, atol=tol)
    np.testing.assert_allclose(f[:, 1:], f0[:, 1:] + (b_td - b_lo), rtol=0, atol=tol)
    assert np.isnan(f[:, 0]).all()


@PROPS
@given(hnp.arrays(float, st.integers(0, 50), elements=st.floats(-1e6, 1e6)),
       st.floats(1e-7, 1.0))
def test_quantization_floors_onto_the_tick_grid(t, q):
    meas, _ = SensorModel(quantum=q).edge_times(t, t)
    ticks = np.rint(meas / q)
    # On the grid (to the rounding of one product), never later than the true time, and at
    # most one tick earlier (less than one in real numbers; the float difference can round up).
    np.testing.assert_allclose(meas, ticks * q, rtol=4 * EPS, atol=0)
    slack = 4 * EPS * (np.abs(t) + q)
    assert (meas <= t + slack).all()
    assert (t - meas <= q + slack).all()


@PROPS
@given(hnp.arrays(float, st.tuples(st.integers(1, 3), st.integers(1, 10)),
                  elements=st.floats(allow_nan=True, allow_infinity=True)),
       hnp.arrays(float, st.tuples(st.integers(1, 3), st.integers(1, 10)),
                  elements=st.floats(allow_nan=True, allow_infinity=True)))
def test_phase_durations_follow_the_design_definitions(t_td, t_lo):
    if t_td.shape != t_lo.shape:
        with pytest.raises(ValueError, match="t_td, t_lo: shapes differ"):
            phase_durations(t_td, t_lo)
        return
    with np.errstate(invalid="ignore", over="ignore"):
        t_f, t_s = phase_durations(t_td, t_lo)
    m, n = t_td.shape
    with np.errstate(invalid="ignore", over="ignore"):
        for r in range(m):
            for i in range(n):
                # T_s,i = t_lo,i - t_td,i ; T_f,i = t_td,i - t_lo,i-1 (no flight before the first)
                np.testing.assert_equal(t_s[r, i], t_lo[r, i] - t_td[r, i])
                want = np.nan if i == 0 else t_td[r, i] - t_lo[r, i - 1]
                np.testing.assert_equal(t_f[r, i], want)


@PROPS
@given(strides(), st.floats(0.0, 1.0), st.floats(0.0, 0.05), st.integers(0, 2**32 - 1),
       st.sampled_from([0.0, 1e-4]))
def test_bounce_keeps_the_true_edges_and_alternates(edges, prob, duration, seed, q):
    t_td, t_lo = edges
    s = SensorModel(bounce_prob=prob, bounce_duration=duration, quantum=q, seed=seed)
    t_td, t_lo = s.edge_times(t_td, t_lo)
    out = s.bouncing_edges(t_td, t_lo)
    m, n = t_td.shape
    extra = out.time.size - 2 * m * n
    assert extra >= 0 and extra % 2 == 0 and extra <= 4 * m * n
    if prob == 0.0:
        assert extra == 0
    true_t = np.stack((t_td, t_lo), axis=-1).reshape(m, 2 * n)
    for r in range(m):
        sel = out.runner == r
        tr, cl = out.time[sel], out.closed[sel]
        assert (np.diff(tr) >= 0).all()
        assert cl[0] and (cl[1:] != cl[:-1]).all()  # a contact first, then levels alternate
        # Every true edge is there, and each bounce lies within bounce_duration after one.
        assert np.isin(true_t[r], tr).all()
        idx = np.searchsorted(true_t[r], tr, side="right") - 1
        assert (idx >= 0).all()
        assert (tr - true_t[r][idx] <= duration + 1e-9).all()


NAMES = ("noise_std", "bias_td", "bias_lo", "quantum", "bounce_prob", "bounce_duration")


@PROPS
@given(st.sampled_from(NAMES), st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                         st.sampled_from(["", "x", "1e-3", "nan", "-inf"])))
def test_bad_parameters_are_refused_naming_the_field(name, value):
    try:
        v = float(value)
    except ValueError:
        v = None
    ok = v is not None and np.isfinite(v)
    if ok and name in ("noise_std", "quantum", "bounce_duration"):
        ok = v >= 0
    if ok and name == "bounce_prob":
        ok = 0.0 <= v <= 1.0
    if ok:
        SensorModel(**{name: value})
    else:
        with pytest.raises(ValueError, match=f"^{name}: "):
            SensorModel(**{name: value})


def test_regression_quantized_bounce_never_lands_before_its_true_edge():
    # Found by the bounce property: re-flooring an already quantized edge time lost a tick, so
    # the chatter sorted before the true edge and the levels no longer alternated.
    s = SensorModel(bounce_prob=1.0, bounce_duration=1e-270, quantum=1e-4, seed=0)
    t_td, t_lo = s.edge_times(np.array([[1.015625, 1.046875]]), np.array([[1.03125, 1.0625]]))
    out = s.bouncing_edges(t_td, t_lo)
    assert out.time.size == 12  # every edge bounced once: 4 true + 8 chatter
    assert out.closed[0] and (out.closed[1:] != out.closed[:-1]).all()
    true_t = np.stack((t_td, t_lo), axis=-1).ravel()
    assert (out.time[0::3] == true_t).all()  # each true edge, then its two chatter edges
