"""The few-strides path of stride_batch (one stance at a time on Python floats) against the
vectorized path: the same integrator, so the same bits, failures included."""

from dataclasses import fields

import numpy as np
import pytest

from slipsense.hil_sim.slip import batch
from slipsense.hil_sim.slip.batch import BatchStrides, stride_batch
from slipsense.hil_sim.slip.model import Failure, SlipParams

N = 300  # > batch.SMALL_N: one vectorized call


def _draw(seed: int, n: int = N):
    """States and commands a little beyond the documented ranges (so every failure kind shows up),
    ground heights, and a few non-finite inputs."""
    rng = np.random.default_rng(seed)
    xd, y = rng.uniform(0.2, 3.5, n), rng.uniform(0.8, 2.2, n)
    phi, zeta = rng.uniform(1.5, 2.8, n), rng.uniform(0.55, 1.02, n)
    h = rng.uniform(-0.1, 0.1, n)
    xd[:3] = (np.nan, np.inf, 1.0)
    h[2] = np.nan
    return xd, y, phi, zeta, h


def _one_by_one(p: SlipParams, args) -> BatchStrides:
    rows = [stride_batch(p, *(a[i] for a in args)) for i in range(len(args[0]))]
    return BatchStrides(**{f.name: np.concatenate([getattr(r, f.name) for r in rows])
                           for f in fields(BatchStrides)})


def _assert_identical(small: BatchStrides, large: BatchStrides) -> None:
    for f in fields(BatchStrides):
        a, b = getattr(small, f.name), getattr(large, f.name)
        assert a.dtype == b.dtype, f.name
        np.testing.assert_array_equal(a, b, err_msg=f.name, strict=True)


def _count_vectorized(monkeypatch) -> list[int]:
    calls: list[int] = []
    real = batch._stance_batch

    def counted(params, s0):
        calls.append(s0.shape[1])
        return real(params, s0)

    monkeypatch.setattr(batch, "_stance_batch", counted)
    return calls


@pytest.mark.parametrize(("params", "seed", "codes"), [
    (SlipParams(), 1, {Failure.NONE, Failure.BODY_TOUCHES_GROUND, Failure.BOUNCES_BACK,
                       Failure.APEX_BELOW_TOUCHDOWN, Failure.COMMAND_OUT_OF_LIMITS,
                       Failure.NO_FLIGHT, Failure.INVALID_INPUT}),
    # Heavy damping: stances that never lift off, and bodies that reach the ground.
    (SlipParams(beta=5.0, c_zeta=3.0, c_phi=0.5), 2, {Failure.NONE, Failure.NO_LIFTOFF,
                                                      Failure.BODY_TOUCHES_GROUND}),
])
def test_single_strides_equal_the_vectorized_batch_bit_for_bit(monkeypatch, params, seed, codes):
    args = _draw(seed)
    calls = _count_vectorized(monkeypatch)
    large = stride_batch(params, *args)
    assert calls and min(calls) > batch.SMALL_N  # the vectorized stepping ran
    calls.clear()
    small = _one_by_one(params, args)
    assert calls == []  # ... and here it did not
    assert codes <= {Failure(c) for c in large.failure}  # the comparison covers these verdicts
    _assert_identical(small, large)


def test_a_few_strides_at_once_equal_the_vectorized_batch():
    args = _draw(3, n=batch.SMALL_N)
    large = stride_batch(SlipParams(), *(np.tile(a, 2) for a in args)).take(slice(0, batch.SMALL_N))
    _assert_identical(stride_batch(SlipParams(), *args), large)


def test_zero_division_on_floats_falls_back_to_the_vectorized_stance(monkeypatch):
    """Where zeta or an event rate is exactly 0 the float path raises; the stride then goes
    through the vectorized stance and still gets its result."""
    args = [a[3:13] for a in _draw(4)]
    expected = stride_batch(SlipParams(), *(np.tile(a, 3) for a in args)).take(slice(0, 10))

    def boom(params, s):
        raise ZeroDivisionError

    monkeypatch.setattr(batch, "_stance_one", boom)
    _assert_identical(_one_by_one(SlipParams(), args), expected)
