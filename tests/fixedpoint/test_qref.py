"""The integer reference against the arithmetic of docs/fixedpoint.md, written out again here in
plain Python integers (arbitrary precision, one row at a time), and against hand-computed cases."""

from __future__ import annotations

import binascii

import numpy as np
import pytest

from slipsense.model_export.fixedpoint.qref import (
    STATUS_OUT_OF_REGION,
    STATUS_SATURATED,
    QDense,
    QModel,
    check_model,
    infer,
    output_raw_ranges,
    rshift_round,
    rshift_round_wide,
)

I32 = np.int32


def _model(layers, n_inputs=4, in_mult=None, in_shift=None, in_offset=None, lo=None, hi=None,
           out_offset=(0, 0, 0, 0), out_mult=(1, 1, 1, 1), out_shift=(1, 1, 1, 1)) -> QModel:
    def pad(v, fill=0):
        a = np.full(8, fill, dtype=np.int64)
        if v is not None:
            a[: len(v)] = v
        return a

    return QModel(
        n_inputs=n_inputs,
        layers=tuple(layers),
        in_offset=pad(in_offset).astype(I32),
        in_mult=pad(in_mult if in_mult is not None else [1] * n_inputs).astype(I32),
        in_shift=pad(in_shift if in_shift is not None else [1] * n_inputs).astype(np.uint8),
        in_min=pad(lo if lo is not None else [-(2**31)] * n_inputs).astype(I32),
        in_max=pad(hi if hi is not None else [2**31 - 1] * n_inputs).astype(I32),
        out_offset=np.array(out_offset, dtype=I32),
        out_mult=np.array(out_mult, dtype=I32),
        out_shift=np.array(out_shift, dtype=np.uint8),
    )


def _dense(w, b, mult, shift, relu) -> QDense:
    return QDense(np.array(w, dtype=np.int16), np.array(b, dtype=np.int32), mult, shift, relu)


def _python_infer(q: QModel, raw: list[int]) -> tuple[list[int], int]:
    """docs/fixedpoint.md, line by line, in Python ints."""

    def rr(v: int, s: int) -> int:
        return (v + (1 << (s - 1))) >> s

    def sat(v: int) -> tuple[int, bool]:
        c = min(max(v, -32768), 32767)
        return c, c != v

    status, saturated = 0, False
    x = []
    for k in range(q.layers[0].n_in):
        if k >= q.n_inputs:
            x.append(0)
            continue
        if not int(q.in_min[k]) <= raw[k] <= int(q.in_max[k]):
            status |= 1
        v, c = sat(rr((raw[k] - int(q.in_offset[k])) * int(q.in_mult[k]), int(q.in_shift[k])))
        saturated |= c
        x.append(v)
    for layer in q.layers:
        y = []
        for o in range(layer.n_out):
            acc = int(layer.bias[o])
            acc += sum(int(w) * xi for w, xi in zip(layer.weights[o], x, strict=True))
            assert -(2**31) <= acc < 2**31
            v, c = sat(rr(acc * int(layer.mult), int(layer.shift)))
            saturated |= c
            y.append(max(v, 0) if layer.relu else v)
        x = y
    out = []
    for k, (lo, hi) in enumerate(((-32768, 32767), (0, 65535), (-32768, 32767), (0, 65535))):
        v = rr(x[k] * int(q.out_mult[k]), int(q.out_shift[k])) + int(q.out_offset[k])
        saturated |= not lo <= v <= hi
        out.append(min(max(v, lo), hi))
    return out, status | (32 if saturated else 0)


def test_rshift_round_is_round_half_up_for_python_ints():
    rng = np.random.default_rng(1)
    v = rng.integers(-(2**61), 2**61, size=5000)
    s = rng.integers(1, 63, size=5000)
    got = rshift_round(v, s)
    want = [(int(a) + (1 << (int(b) - 1))) >> int(b) for a, b in zip(v, s, strict=True)]
    assert got.tolist() == want
    # Hand-computed: 5/2 = 2.5 -> 3, -5/2 = -2.5 -> -2 (half up), 7/4 = 1.75 -> 2, -7/4 -> -2.
    assert rshift_round(np.array([5, -5, 7, -7]), np.array([1, 1, 2, 2])).tolist() == [3, -2, 2, -2]


def test_rshift_round_wide_matches_over_the_full_int64_range():
    rng = np.random.default_rng(2)
    v = np.concatenate([rng.integers(-(2**63), 2**63 - 1, size=5000, dtype=np.int64),
                        np.array([-(2**63), 2**63 - 1, -1, 0, 1], dtype=np.int64)])
    s = rng.integers(1, 63, size=v.size)
    got = rshift_round_wide(v, s)
    want = [(int(a) + (1 << (int(b) - 1))) >> int(b) for a, b in zip(v, s, strict=True)]
    assert got.tolist() == want


def test_output_ranges_come_from_the_dbc_signals():
    assert output_raw_ranges() == ((-32768, 32767), (0, 65535), (-32768, 32767), (0, 65535))


def test_hand_computed_single_layer():
    # 4 inputs, one layer 4 -> 4: y = sat16(rr((b + W x) * 3, 2)); inputs x = rr((raw - 10) * 1, 1).
    w = [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, -1, 0], [1, 1, 1, 1]]
    q = _model([_dense(w, [0, 1, 0, 100], 3, 2, False)], in_offset=[10, 10, 10, 10],
               out_mult=[2, 2, 2, 2], out_shift=[1, 1, 1, 1], out_offset=[0, 5, 0, 5])
    raw = np.array([[20, 30, 40, 50]])
    # x = rr(10,1)=5, rr(20,1)=10, rr(30,1)=15, rr(40,1)=20
    # acc = 5, 21, -15, 150 -> *3 = 15, 63, -45, 450 -> rr(.,2) = 4, 16, -11, 113
    # out = rr(2*y, 1) + off = 4, 16+5, -11, 113+5
    out, status = infer(q, raw)
    assert out.tolist() == [[4, 21, -11, 118]]
    assert status.tolist() == [0]


def test_status_bits_region_and_saturation():
    q = _model([_dense(np.eye(4, dtype=int).tolist(), [0] * 4, 1, 1, False)],
               lo=[0, 0, 0, 0], hi=[100, 100, 100, 100])
    # in region, small: no bits; one input at 101: region bit; 2^20 saturates the input sat16;
    # a negative Y output is clamped to 0 (saturated).
    raw = np.array([[10, 10, 10, 10], [101, 10, 10, 10], [10, 2**20, 10, 10], [10, -8, 10, 10]])
    out, status = infer(q, raw)
    assert status.tolist() == [0, STATUS_OUT_OF_REGION, STATUS_OUT_OF_REGION | STATUS_SATURATED,
                               STATUS_OUT_OF_REGION | STATUS_SATURATED]
    assert out[3, 1] == 0  # Y clamped at the DBC minimum


def test_relu_layer_saturation_counts_even_below_zero():
    # The firmware counts every sat16 clip, also one the ReLU then zeroes (ss_mlp.c sat16).
    hidden = _dense([[-32767, 0, 0, 0]] * 4, [0] * 4, 1, 1, True)
    last = _dense(np.eye(4, dtype=int).tolist(), [0] * 4, 1, 1, False)
    q = _model([hidden, last])
    out, status = infer(q, np.array([[8, 0, 0, 0], [0, 0, 0, 0]]))
    assert out.tolist() == [[0, 0, 0, 0], [0, 0, 0, 0]]
    assert status.tolist() == [STATUS_SATURATED, 0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_infer_matches_python_ints_on_random_models(seed):
    rng = np.random.default_rng(seed)
    n_in = 8 if seed % 2 else 4
    widths = [n_in, 6, 10, 4]
    layers = []
    for i in range(3):
        w = rng.integers(-3000, 3000, size=(widths[i + 1], widths[i]))
        b = rng.integers(-10**6, 10**6, size=widths[i + 1])
        mult, shift = int(rng.integers(1, 2**31 - 1)), int(rng.integers(40, 47))
        layers.append(_dense(w, b, mult, shift, i < 2))
    n = 7 if n_in == 8 else 4
    q = _model(layers, n_inputs=n, in_offset=rng.integers(-1000, 1000, size=n),
               in_mult=rng.integers(-(2**31) + 1, 2**31 - 1, size=n),
               in_shift=rng.integers(30, 36, size=n),
               lo=rng.integers(-10**6, 0, size=n), hi=rng.integers(0, 10**6, size=n),
               out_offset=rng.integers(20000, 30000, size=4),
               out_mult=rng.integers(1, 2**12, size=4), out_shift=rng.integers(8, 12, size=4))
    check_model(q)
    raw = np.vstack([rng.integers(-(2**31), 2**31 - 1, size=(150, n), endpoint=True),
                     rng.integers(-(2**20), 2**20, size=(150, n)),
                     rng.integers(-1000, 1000, size=(150, n)),
                     np.full((1, n), -(2**31)), np.full((1, n), 2**31 - 1)])
    out, status = infer(q, raw)
    for r, o, s in zip(raw.tolist(), out.tolist(), status.tolist(), strict=True):
        assert (o, s) == _python_infer(q, r)
    assert (status & STATUS_SATURATED).any() and not (status & STATUS_SATURATED).all()


def test_check_model_rejects_what_the_firmware_rejects():
    ok = _dense(np.eye(4, dtype=int).tolist(), [0] * 4, 1, 1, False)
    check_model(_model([ok]))
    over = _dense([[32767, 32767, 2, 0]] + [[0] * 4] * 3, [0] * 4, 1, 1, False)
    with pytest.raises(ValueError, match="overflow"):
        check_model(_model([over]))
    with pytest.raises(ValueError, match="shift"):
        check_model(_model([_dense(np.eye(4, dtype=int).tolist(), [0] * 4, 1, 63, False)]))
    with pytest.raises(ValueError, match="ReLU"):
        check_model(_model([_dense(np.eye(4, dtype=int).tolist(), [0] * 4, 1, 1, True)]))
    odd = _dense(np.ones((4, 5), dtype=int).tolist(), [0] * 4, 1, 1, False)
    with pytest.raises(ValueError, match="odd|n_in"):
        check_model(_model([odd]))
    with pytest.raises(ValueError, match="SS_MLP_MAX_WIDTH"):
        wide = [_dense(np.ones((66, 4), dtype=int).tolist(), [0] * 66, 1, 1, True),
                _dense(np.ones((4, 66), dtype=int).tolist(), [0] * 4, 1, 1, False)]
        check_model(_model(wide), max_width=64)


def test_model_id_is_crc16_ccitt_false_of_the_descriptor():
    assert binascii.crc_hqx(b"123456789", 0xFFFF) == 0x29B1  # the CRC's catalogue check value
    base = _model([_dense(np.eye(4, dtype=int).tolist(), [0] * 4, 1, 1, False)])
    w = np.eye(4, dtype=np.int16)
    w[2, 3] = 1
    other = _model([QDense(w, np.zeros(4, np.int32), 1, 1, False)])
    assert base.model_id == binascii.crc_hqx(base.descriptor_bytes(), 0xFFFF)
    assert base.model_id != other.model_id
