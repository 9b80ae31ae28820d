"""The integer self-calibration (fixedpoint.qselfcal): rounding, limits, the order of steps."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from slipsense.model_export.estimator.selfcal import Runs
from slipsense.model_export.fixedpoint.qselfcal import (
    SELFCAL_MAX_BIAS_US,
    STD_UNKNOWN,
    IntFilter,
    correct,
)


@pytest.fixture(scope="module")
def default_q():
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.fixedpoint.quantize import Robot, quantize_loaded

    return quantize_loaded(load_model("default"), Robot())


def _filter(window: int = 1024, clip: int = 30000, noise: int = 300, runs: int = 1,
            deadband: int = 0) -> IntFilter:
    z = np.zeros(runs, np.int64)
    return IntFilter(window, clip, noise, deadband, z.copy(), z.copy(), z.copy())


def _step(f: IntFilter, e: int, n_before: int) -> int:
    f.n[:] = n_before
    f.bias_q8[:] = 0
    f.update(np.array([0]), np.array([e]), np.array([True]))
    return int(f.bias_q8[0])


def test_each_step_is_256_e_over_n_rounded_half_away_from_zero() -> None:
    f = _filter()
    assert _step(f, 3, 1) == 384  # 768 / 2
    assert _step(f, -3, 1) == -384
    assert _step(f, 1, 2) == 85  # 256 / 3 = 85.33
    assert _step(f, -1, 2) == -85
    assert _step(f, 2, 2) == 171  # 512 / 3 = 170.67
    assert _step(f, 1, 511) == 1  # 256 / 512 = 0.5 rounds away from zero
    assert _step(f, -1, 511) == -1
    assert _step(f, 1, 512) == 0  # 256 / 513 < 0.5


def test_the_correction_in_us_rounds_half_up() -> None:
    f = _filter(noise=0, runs=4)  # without noise an average is applied whole
    f.n[:] = 1
    f.bias_q8[:] = [128, 127, -128, -129]
    assert f.bias_us(np.arange(4)).tolist() == [1, 0, 0, -1]


def test_window_clip_and_limit() -> None:
    f = _filter(window=4, clip=1000)
    r, ok = np.array([0]), np.array([True])
    for _ in range(10):
        f.update(r, np.array([800]), ok)
    assert f.n[0] == 4
    f.update(r, np.array([1001]), ok)  # beyond the clip: no update
    assert f.n[0] == 4
    g = _filter(window=1, clip=30000)
    for _ in range(3):
        g.update(r, np.array([30000]), ok)
    assert g.bias_q8[0] == SELFCAL_MAX_BIAS_US * 256


def test_a_deviation_within_the_deadband_is_not_applied() -> None:
    """The same hand-worked numbers as firmware/tests/test_selfcal.c: std 100 us, deadband
    120 us, so nothing within sqrt(10000 + 14400) = 156.2 us is applied, and beyond it the
    shrink is var / d alone."""
    f = _filter(noise=400, runs=5, deadband=120)
    f.n[:] = 16
    f.bias_q8[:] = np.array([150, -156, 157, 400, -400]) * 256
    want = [0, 0, 157 * 256 - 16305, 375 * 256, -375 * 256]  # 16305 = 10000 * 65536 // 40192
    assert f.applied_q8(np.arange(5)).tolist() == want
    g = _filter(noise=400, runs=1)  # without the deadband one std is the bound
    g.n[:] = 16
    g.bias_q8[:] = 150 * 256
    assert g.applied_q8(np.arange(1)).tolist() == [150 * 256 - 17066]


def test_std_is_noise_over_root_n_floored() -> None:
    f = _filter(noise=300, runs=3)
    f.n[:] = [0, 1, 7]
    assert f.std_us(np.arange(3)).tolist() == [STD_UNKNOWN, 300, 113]  # isqrt(90000 // 7)


def test_correct_moves_flight_and_stances_and_saturates() -> None:
    raw = np.array([[1000, 2000, 3, 4, 2500, 6, 7], [5, 2**31 - 2, 3, 4, 2**31 - 1, 6, 7]])
    out = correct(raw, np.array([10, 10]))
    assert out[0].tolist() == [990, 2010, 3, 4, 2510, 6, 7]
    assert out[1].tolist() == [-5, 2**31 - 1, 3, 4, 2**31 - 1, 6, 7]


def test_a_model_without_selfcal_only_applies_the_configured_bias(default_q) -> None:
    from slipsense.model_export.fixedpoint.qref import infer
    from slipsense.model_export.fixedpoint.qselfcal import selfcal_infer

    q = replace(default_q, selfcal_window=0)
    raw = np.array([[400000, 250000, 19000, 9500, 250000, 19000, 9500]] * 3)
    runs = Runs.from_ids(np.zeros(3, np.int64))
    out, status, bias = selfcal_infer(q, raw, runs)
    ref_out, ref_status = infer(q, raw)
    assert np.array_equal(out, ref_out) and np.array_equal(status, ref_status)
    assert bias.tolist() == [0, 0, 0]
    out2, _, bias2 = selfcal_infer(q, raw, runs, initial_us=600)
    assert bias2.tolist() == [600] * 3
    assert np.array_equal(out2, infer(q, correct(raw, np.full(3, 600)))[0])


def test_outliers_are_gated_and_a_moved_bias_reacquired() -> None:
    # the same steps as the C test (firmware/tests/test_selfcal.c), worked out by hand
    f = _filter(window=64, clip=5000, noise=100)  # gate 400 us
    r = np.array([0])

    def step(e: int, usable: bool = True) -> None:
        f.update(r, np.array([e]), np.array([usable]))

    step(4000)
    assert f.bias_us(r)[0] == 3998  # the average 4000 less 100^2 / 4000 = 2.5 us
    step(400)  # measured 4398, 398 from the average: taken
    assert f.bias_us(r)[0] == 4198  # 4199 less 100^2 / 2 / 4199
    for k in range(1, 8):
        step(-401)  # 402 from the average
        assert f.outliers[0] == k
    step(-401, usable=False)
    step(5001)
    assert f.outliers[0] == 7 and f.n[0] == 2 and f.bias_us(r)[0] == 4198
    step(-3000)
    assert f.n[0] == 1 and f.outliers[0] == 0 and f.bias_q8[0] == 1198 * 256
    assert f.bias_us(r)[0] == 1190  # less 100^2 / 1198 = 8.3 us
    step(900)
    step(900)
    step(100)
    assert f.outliers[0] == 0 and f.n[0] == 2


def test_the_correction_is_the_average_shrunk_towards_the_prior() -> None:
    # the same values as the C test (firmware/tests/test_selfcal.c)
    f = _filter(window=64, clip=5000, noise=400, runs=7)
    f.prior_q8[:] = 1000 * 256
    f.n[:] = [16, 16, 16, 16, 16, 16, 0]  # std 100 us
    f.bias_q8[:] = [1050 * 256, 1100 * 256, 1400 * 256, 600 * 256, 1003 * 256 + 7,
                    1003 * 256 + 7, 1400 * 256]
    runs = np.arange(7)
    got = f.applied_q8(runs)
    assert got[:4].tolist() == [1000 * 256, 1000 * 256, 1375 * 256, 625 * 256]
    assert got[6] == 1000 * 256  # nothing averaged: the prior
    g = _filter(noise=4)  # std 1 us at n = 16: var / d = 65536 / 775 = 84.56 -> 84
    g.prior_q8[:], g.n[:], g.bias_q8[:] = 1000 * 256, 16, 1003 * 256 + 7
    assert g.applied_q8(np.array([0]))[0] == 1003 * 256 + 7 - 84
    h = _filter(noise=400)
    h.prior_q8[:], h.n[:], h.bias_q8[:] = 1000 * 256, 16, 600 * 256 - 1  # d < 0, C division
    # d = -102401: var / d = -6399.94, towards zero -6399 (floor division would give -6400)
    assert h.applied_q8(np.array([0]))[0] == 153599 + 6399


def test_the_constants_are_the_firmwares(repo_root) -> None:
    import re

    from slipsense.model_export.estimator import selfcal
    from slipsense.model_export.fixedpoint import qselfcal

    header = (repo_root / "firmware" / "core" / "include" / "ss_selfcal.h").read_text()
    mlp = (repo_root / "firmware" / "core" / "include" / "ss_mlp.h").read_text()

    def macro(text: str, name: str) -> int:
        m = re.search(rf"#define {name}\s+(0x[0-9A-Fa-f]+|\d+)u?\b", text)
        assert m, name
        return int(m.group(1), 0)

    assert macro(header, "SS_SELFCAL_MAX_BIAS_US") == qselfcal.SELFCAL_MAX_BIAS_US
    assert macro(header, "SS_SELFCAL_GATE_SIGMAS") == selfcal.GATE_SIGMAS
    assert macro(header, "SS_SELFCAL_REACQUIRE") == selfcal.REACQUIRE
    assert macro(header, "SS_SELFCAL_STD_UNKNOWN") == qselfcal.STD_UNKNOWN
    assert macro(mlp, "SS_MODEL_SELFCAL_MAX_WINDOW") == selfcal.SELFCAL_MAX_WINDOW


def test_the_learn_corner_in_raw_units_and_the_model_id(default_q) -> None:
    """The card's corner (x' 1.1, y 1.2 for the default) in Xdot / Y raw units of the robot's
    leg, part of the model id, and ss_selfcal_learnable's rule: below both bounds only."""
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.fixedpoint.qref import check_model
    from slipsense.model_export.fixedpoint.qselfcal import learnable
    from slipsense.model_export.fixedpoint.quantize import Robot, quantize_loaded

    cx, cy = load_model("default").selfcal.card["learn_corner"]
    assert default_q.selfcal_corner_raw == (round(cx * 9.81**0.5 * 1000), round(cy * 10000))
    short = quantize_loaded(load_model("default"), Robot(leg_length=0.8))
    assert short.selfcal_corner_raw == (round(cx * (9.81 * 0.8) ** 0.5 * 1000),
                                        round(cy * 0.8 * 10000))
    x0, y0 = default_q.selfcal_corner_raw
    est = np.array([[x0, y0], [x0 - 1, y0], [x0, y0 - 1], [x0 - 1, y0 - 1]])
    assert learnable(default_q, est).tolist() == [True, True, True, False]
    off = replace(default_q, selfcal_corner_raw=(0, 0))
    assert learnable(off, est).all()
    assert off.model_id != default_q.model_id
    for bad in ((0, 5), (-1, 5), (32768, 5), (5, 65536)):
        with pytest.raises(ValueError, match="selfcal corner"):
            check_model(replace(default_q, selfcal_corner_raw=bad))


def test_a_stride_in_the_learn_corner_does_not_teach_the_filter(default_q) -> None:
    """The same biased strides teach the filter with the corner off and not with a corner
    over every estimate."""
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.fixedpoint.exporter import selfcal_golden_runs
    from slipsense.model_export.fixedpoint.qselfcal import selfcal_infer
    from slipsense.model_export.fixedpoint.quantize import Robot

    raw, ids = selfcal_golden_runs(load_model("default"), Robot(), n_runs=4, n_strides=40)
    keep = ids < 4
    runs = Runs.from_ids(ids[keep])
    _, _, learned = selfcal_infer(replace(default_q, selfcal_corner_raw=(0, 0)), raw[keep], runs)
    _, _, blocked = selfcal_infer(replace(default_q, selfcal_corner_raw=(32767, 65535)),
                                  raw[keep], runs)
    assert np.abs(learned).max() > 300
    assert not blocked.any()
