"""Property tests of the integer reference (fixedpoint.qref) against Python big-int arithmetic.

rshift_round_wide and sat16 on arbitrary int64, rshift_round wherever its rounding add fits int64,
and infer (committed models and hypothesis-built models that pass check_model) on arbitrary int32
inputs: bit-equal to docs/fixedpoint.md evaluated in arbitrary-precision integers, outputs always
inside the DBC raw ranges, status bits only from the documented set. Derandomized.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from slipsense.model_export.fixedpoint import qref
from slipsense.model_export.fixedpoint.qref import (
    QDense,
    QModel,
    check_model,
    infer,
    output_raw_ranges,
)

PROPS = settings(max_examples=150, derandomize=True, database=None, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
I64 = st.integers(-(2**63), 2**63 - 1)
I32 = st.integers(-(2**31), 2**31 - 1)
SHIFT = st.integers(qref.SHIFT_MIN, qref.SHIFT_MAX)
STATUS_BITS = qref.STATUS_OUT_OF_REGION | qref.STATUS_SATURATED | qref.STATUS_INCONSISTENT


def rr(v: int, s: int) -> int:
    """docs/fixedpoint.md rshift_round in Python ints: round half up of v / 2^s."""
    return (v + (1 << (s - 1))) >> s


def sat(v: int) -> int:
    return min(max(v, -32768), 32767)


def big_int_infer(q: QModel, raw: list[int]) -> tuple[list[int], int]:
    """docs/fixedpoint.md in arbitrary-precision ints, one row (no int64 anywhere)."""
    region = saturated = False
    x = [0] * q.layers[0].n_in
    for k in range(q.n_inputs):
        region |= not int(q.in_min[k]) <= raw[k] <= int(q.in_max[k])
        v = rr((raw[k] - int(q.in_offset[k])) * int(q.in_mult[k]), int(q.in_shift[k]))
        x[k] = sat(v)
        saturated |= x[k] != v
    for layer in q.layers:
        w, b = layer.weights.tolist(), layer.bias.tolist()
        y = []
        for o in range(layer.n_out):
            v = rr((b[o] + sum(wi * xi for wi, xi in zip(w[o], x, strict=True))) * int(layer.mult),
                   int(layer.shift))
            saturated |= sat(v) != v
            y.append(max(sat(v), 0) if layer.relu else sat(v))
        x = y
    out = []
    for k, (lo, hi) in enumerate(output_raw_ranges()[: q.layers[-1].n_out]):
        v = rr(x[k] * int(q.out_mult[k]), int(q.out_shift[k])) + int(q.out_offset[k])
        saturated |= not lo <= v <= hi
        out.append(min(max(v, lo), hi))
    if q.state_check:  # the apex estimate against the trained state range
        region |= any(not q.state_min[k] <= out[k] <= q.state_max[k] for k in range(2))
    status = (qref.STATUS_OUT_OF_REGION if region else 0) | \
        (qref.STATUS_SATURATED if saturated else 0)
    if q.check is not None:  # the check's residual against its limit; its own bits dropped
        (residual,), _ = big_int_infer(q.check, raw)
        status |= qref.STATUS_INCONSISTENT if abs(residual) > q.check_limit_us else 0
    return out, status


@PROPS
@given(st.lists(st.tuples(I64, SHIFT), min_size=1, max_size=40))
def test_rshift_round_wide_is_round_half_up_on_every_int64(pairs):
    v = np.array([p[0] for p in pairs], dtype=np.int64)
    s = np.array([p[1] for p in pairs], dtype=np.int64)
    assert qref.rshift_round_wide(v, s).tolist() == [rr(a, b) for a, b in pairs]


@st.composite
def _no_overflow_pair(draw) -> tuple[int, int]:
    s = draw(SHIFT)
    return draw(st.integers(-(2**63), 2**63 - 1 - (1 << (s - 1)))), s


@PROPS
@given(st.lists(_no_overflow_pair(), min_size=1, max_size=40))
def test_rshift_round_matches_wherever_its_rounding_add_fits_int64(pairs):
    # The layers' acc*mult (< 2^62 in magnitude) and the outputs' y*out_mult stay far inside.
    v = np.array([p[0] for p in pairs], dtype=np.int64)
    s = np.array([p[1] for p in pairs], dtype=np.int64)
    assert qref.rshift_round(v, s).tolist() == [rr(a, b) for a, b in pairs]


@PROPS
@given(hnp.arrays(np.int64, st.integers(0, 60), elements=I64))
def test_sat16_against_python_ints(v):
    got, clipped = qref._sat16(v)
    assert got.tolist() == [sat(int(a)) for a in v]
    assert clipped.tolist() == [sat(int(a)) != int(a) for a in v]


@pytest.fixture(scope="module", params=["default", "four_input"])
def committed(request) -> QModel:
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.fixedpoint.quantize import Robot, quantize_loaded

    return quantize_loaded(load_model(request.param), Robot())


def _raw_rows(n_inputs: int) -> st.SearchStrategy[np.ndarray]:
    edges = st.sampled_from([-(2**31), -1, 0, 1, 2**31 - 1])
    return hnp.arrays(np.int64, st.tuples(st.integers(1, 8), st.just(n_inputs)),
                      elements=st.one_of(I32, edges, st.integers(-(10**6), 10**6)))


def _check_infer(q: QModel, raw: np.ndarray) -> None:
    out, status = infer(q, raw)
    ranges = np.array(output_raw_ranges())
    assert ((out >= ranges[:, 0]) & (out <= ranges[:, 1])).all()
    assert not (status & ~np.uint8(STATUS_BITS)).any()
    for r, o, s in zip(raw.tolist(), out.tolist(), status.tolist(), strict=True):
        assert (o, s) == big_int_infer(q, r), r


@settings(PROPS, max_examples=60)
@given(data=st.data())
def test_committed_models_on_arbitrary_int32_inputs(committed, data):
    raw = data.draw(_raw_rows(committed.n_inputs))
    _check_infer(committed, raw)
    lo, hi = committed.in_min[: committed.n_inputs], committed.in_max[: committed.n_inputs]
    inside = ((raw >= lo) & (raw <= hi)).all(axis=1)
    out, status = infer(committed, raw)
    assert committed.state_check  # every committed estimator checks its estimate's range
    apex = out[:, :2]
    inside &= ((apex >= committed.state_min) & (apex <= committed.state_max)).all(axis=1)
    assert ((status & qref.STATUS_OUT_OF_REGION) == 0).tolist() == inside.tolist()


@st.composite
def models(draw) -> QModel:
    """Any model check_model accepts: int16 weights cut down row by row to the no-overflow bound,
    full-range int32 scales and offsets, any shift."""
    n_inputs = draw(st.sampled_from([4, 7]))
    first = 8 if n_inputs == 7 else draw(st.sampled_from([4, 6, 8]))
    widths = [first] + [2 * draw(st.integers(1, 4)) for _ in range(draw(st.integers(0, 2)))] + [4]
    layers = []
    for i in range(len(widths) - 1):
        n_in, n_out = widths[i], widths[i + 1]
        w = draw(hnp.arrays(np.int64, (n_out, n_in), elements=st.integers(-32768, 32767)))
        room = 2**31 - 1 - 32768 * np.abs(w).sum(axis=1)
        over = room < 0
        # Truncating by f > sum|W| / 65535 leaves sum|W| <= 65534: 32768 * 65534 < 2^31.
        w[over] = np.fix(w[over] / (np.abs(w[over]).sum(axis=1, keepdims=True) // 65535 + 1))
        room = 2**31 - 1 - 32768 * np.abs(w).sum(axis=1)
        frac = draw(hnp.arrays(float, n_out, elements=st.floats(-1.0, 1.0)))
        b = (frac * room).astype(np.int64)
        layers.append(QDense(w.astype(np.int16), b.astype(np.int32),
                             draw(st.integers(1, 2**31 - 1)), draw(SHIFT), i < len(widths) - 2))

    def vec(n: int, elem) -> np.ndarray:
        return np.array(draw(st.lists(elem, min_size=n, max_size=n)), dtype=np.int64)

    lo, hi = vec(8, I32), vec(8, I32)
    s_lo, s_hi = vec(2, st.integers(-40000, 70000)), vec(2, st.integers(-40000, 70000))
    return QModel(state_check=draw(st.booleans()),
                  state_min=tuple(np.minimum(s_lo, s_hi).tolist()),
                  state_max=tuple(np.maximum(s_lo, s_hi).tolist()),
                  n_inputs=n_inputs, layers=tuple(layers),
                  in_offset=vec(8, I32).astype(np.int32), in_mult=vec(8, I32).astype(np.int32),
                  in_shift=vec(8, SHIFT).astype(np.uint8),
                  in_min=np.minimum(lo, hi).astype(np.int32),
                  in_max=np.maximum(lo, hi).astype(np.int32),
                  out_offset=vec(4, I32).astype(np.int32),
                  out_mult=vec(4, st.integers(1, 2**31 - 1)).astype(np.int32),
                  out_shift=vec(4, SHIFT).astype(np.uint8))


@settings(PROPS, max_examples=100)
@given(models(), st.data())
def test_any_valid_model_on_arbitrary_inputs_matches_big_ints(q, data):
    check_model(q)
    _check_infer(q, data.draw(_raw_rows(q.n_inputs)))
