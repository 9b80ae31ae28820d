"""Property tests of the stride map (slip.batch.stride_batch) on arbitrary and hostile inputs.

Every stride ends either with finite outputs or with a named failure code, never with a NaN that
no code explains; the batch agrees with the scipy reference; stance does not create energy.
Hypothesis runs derandomized (fixed examples, so CI is reproducible) with no example database.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slipsense.hil_sim.slip.batch import SMALL_N, BatchStrides, stride_batch
from slipsense.hil_sim.slip.model import (
    PHI_TD_MAX,
    PHI_TD_MIN,
    XDOT_RANGE,
    Y_RANGE,
    ZETA_TD_MAX,
    ZETA_TD_MIN,
    Failure,
    SlipParams,
)
from slipsense.hil_sim.slip.reference import stride_arrays


def props(n: int) -> settings:
    return settings(max_examples=n, derandomize=True, database=None, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


ANY = st.floats(allow_nan=True, allow_infinity=True)


def _near(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Mostly plausible values (so strides reach stance), sometimes anything at all."""
    return st.one_of(st.floats(lo, hi), st.floats(lo - 1.0, hi + 1.0), ANY)


ROW = st.tuples(_near(*XDOT_RANGE), _near(*Y_RANGE), _near(PHI_TD_MIN, PHI_TD_MAX),
                _near(ZETA_TD_MIN, ZETA_TD_MAX), st.one_of(st.just(0.0), _near(-0.1, 0.1)))
PARAMS = st.builds(SlipParams, beta=st.floats(5.0, 60.0), c_zeta=st.floats(0.0, 1.0),
                   c_phi=st.floats(0.0, 0.2))
# Stages a stride reaches before each failure: the outputs past that stage are NaN.
_NO_FLIGHT_REACHED = {Failure.INVALID_INPUT, Failure.COMMAND_OUT_OF_LIMITS,
                      Failure.APEX_BELOW_TOUCHDOWN}
_LIFTED = {Failure.NONE, Failure.BOUNCES_BACK, Failure.NO_FLIGHT}
# Beyond this magnitude squares overflow float64 inside the stride (see the overflow test).
HUGE = 1e100
_ALL_FIELDS = [f for f in BatchStrides.__dataclass_fields__ if f != "failure"]


def _run(params: SlipParams, rows: list[tuple[float, ...]]) -> tuple[BatchStrides, np.ndarray]:
    a = np.array(rows, dtype=float).T
    with np.errstate(all="ignore"):
        return stride_batch(params, *a), a


@props(150)
@given(PARAMS, st.lists(ROW, min_size=1, max_size=6))
def test_every_stride_has_outputs_or_a_named_failure(params, rows):
    res, (xdot, y, phi, zeta, h) = _run(params, rows)
    fail = res.failure
    assert fail.dtype == np.int8 and len(res) == len(rows)
    assert set(fail.tolist()) <= {int(f) for f in Failure} - {Failure.NO_GAIT}
    finite = np.isfinite(np.stack((xdot, y, phi, zeta, h))).all(axis=0)
    np.testing.assert_array_equal(fail == Failure.INVALID_INPUT, ~finite)
    in_limits = (phi >= PHI_TD_MIN) & (phi <= PHI_TD_MAX) & (zeta >= ZETA_TD_MIN) & \
        (zeta <= ZETA_TD_MAX)
    np.testing.assert_array_equal(fail == Failure.COMMAND_OUT_OF_LIMITS, finite & ~in_limits)
    for i, code in enumerate(Failure(int(c)) for c in fail):
        values = {f: float(getattr(res, f)[i]) for f in _ALL_FIELDS}
        if code is Failure.NONE:
            bad = [f for f, v in values.items() if not math.isfinite(v)]
            assert not bad, f"row {rows[i]}: ok stride with non-finite {bad}"
            assert values["t_fall"] > 0 and values["t_stance"] > 0 and values["t_rise"] > 0
            assert values["xdot_next"] > 0 and values["y_next"] > values["y_lo"]
        else:
            for f in ("t_rise", "xdot_next", "y_next", "x_next"):
                assert math.isnan(values[f]), f"row {rows[i]}: {code.name} but {f} = {values[f]}"
        if max(abs(v) for v in rows[i]) > HUGE:
            continue  # float overflow inside the stride: a code, not always the right stage
        # What a stride reached is finite; what it never reached is NaN (the code says why).
        assert math.isfinite(values["t_fall"]) == (code not in _NO_FLIGHT_REACHED), (rows[i], code)
        lifted = code in _LIFTED
        for f in ("t_stance", "x_lo", "y_lo", "xdot_lo", "ydot_lo", "zeta_lo", "phi_lo"):
            assert math.isfinite(values[f]) == lifted, (rows[i], code, f, values[f])
        if lifted:  # 0 only where the leg force is 0 at touchdown (zeta_td = 1, no damping)
            assert values["t_stance"] >= 0


def test_float_overflow_still_ends_in_a_failure_code():
    # Finite inputs whose flight or stance overflows float64: no outputs and a nonzero code (the
    # code names the stage where the overflow surfaced, documented in docs/reliability.md).
    rows = [(1.6, 1e308, 2.0, 0.9, -1e308), (1e200, 1.3, 2.0, 0.9, 0.0),
            (1.6, 1e300, 2.0, 0.9, 0.0)]
    res, _ = _run(SlipParams(), rows)
    assert (res.failure != Failure.NONE).all()
    assert np.isnan(res.xdot_next).all() and np.isnan(res.y_next).all()


@props(25)
@given(PARAMS, st.lists(ROW, min_size=SMALL_N + 1, max_size=SMALL_N + 4))
def test_vectorized_and_one_by_one_paths_give_the_same_bits(params, rows):
    whole, _ = _run(params, rows)  # more than SMALL_N strides: the vectorized path
    for i, row in enumerate(rows):
        one, _ = _run(params, [row])
        for f in _ALL_FIELDS + ["failure"]:
            np.testing.assert_array_equal(getattr(one, f), getattr(whole, f)[i : i + 1],
                                          err_msg=f"{f} of row {row}")


OPERATING = st.tuples(st.floats(*XDOT_RANGE), st.floats(*Y_RANGE),
                      st.floats(PHI_TD_MIN, PHI_TD_MAX), st.floats(ZETA_TD_MIN, ZETA_TD_MAX),
                      st.floats(-0.1, 0.1))


@props(8)
@given(OPERATING)
def test_batch_agrees_with_the_reference(row):
    params = SlipParams()
    res, _ = _run(params, [row])
    ref = stride_arrays(params, *row)
    assert int(res.failure[0]) == int(ref["failure"][0]), row
    for f in ("t_fall", "t_stance", "t_rise", "xdot_next", "y_next"):
        np.testing.assert_allclose(getattr(res, f), ref[f], rtol=0, atol=1e-8, err_msg=f)


def _stance_energies(params: SlipParams, res: BatchStrides, zeta_td: np.ndarray):
    """Mechanical energy (kinetic + gravity + spring) just after touchdown and at liftoff."""
    spring = 0.5 * params.beta
    e_td = 0.5 * (res.xdot_td**2 + res.ydot_td**2) + res.y_td + spring * (zeta_td - 1) ** 2
    e_lo = 0.5 * (res.xdot_lo**2 + res.ydot_lo**2) + res.y_lo + spring * (res.zeta_lo - 1) ** 2
    return e_td, e_lo


@props(40)
@given(PARAMS, st.lists(OPERATING, min_size=1, max_size=4), st.booleans())
def test_stance_energy_does_not_increase_and_is_kept_without_damping(params, rows, undamped):
    if undamped:
        params = SlipParams(beta=params.beta, c_zeta=0.0, c_phi=0.0)
    res, (_, _, _, zeta, _) = _run(params, rows)
    lifted = np.isfinite(res.t_stance)
    e_td, e_lo = _stance_energies(params, res, zeta)
    scale = np.maximum(1.0, np.abs(e_td))
    if undamped:
        np.testing.assert_allclose(e_lo[lifted], e_td[lifted], rtol=0, atol=1e-8)
    else:
        assert (e_lo[lifted] <= e_td[lifted] + 1e-9 * scale[lifted]).all()
    ok = res.ok
    # Flight after liftoff is ballistic: the next apex has the liftoff's energy exactly.
    e_apex = 0.5 * res.xdot_next[ok] ** 2 + res.y_next[ok]
    e_flight = 0.5 * (res.xdot_lo[ok] ** 2 + res.ydot_lo[ok] ** 2) + res.y_lo[ok]
    np.testing.assert_allclose(e_apex, e_flight, rtol=1e-14, atol=1e-14)
