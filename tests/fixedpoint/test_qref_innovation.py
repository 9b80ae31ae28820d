"""The two-window check in the integer format: qref.innovation_track (the mirror of the node's
ss_innovation_step: a fixed limit, or one learned from the switch), the descriptor bytes and
model id, check_model's refusals, the quantizer's rounding of the card's "innovation" entry, and
the exporter's C."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest
from quantize_support import REPO, build_ss_infer, random_model

from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.fixedpoint.exporter import export_model, render_c, render_h
from slipsense.model_export.fixedpoint.qref import (
    INT32_MAX,
    STATUS_INCONSISTENT,
    QDense,
    QModel,
    check_model,
    innovation_limit_now,
    innovation_start,
    innovation_step,
    innovation_track,
)
from slipsense.model_export.fixedpoint.quantize import QuantizeError, Robot, quantize_loaded

I32 = np.int32


def _net(n_inputs: int, n_outputs: int, **fields) -> QModel:
    """A one-layer network: 8 inputs in, n_outputs out, zero weights."""
    layer = QDense(np.zeros((n_outputs, 8), np.int16), np.zeros(n_outputs, np.int32), 1, 1, False)
    return QModel(
        n_inputs=n_inputs, layers=(layer,),
        in_offset=np.zeros(8, I32), in_mult=np.ones(8, I32), in_shift=np.ones(8, np.uint8),
        in_min=np.full(8, -(2**31), I32), in_max=np.full(8, 2**31 - 1, I32),
        out_offset=np.zeros(4, I32), out_mult=np.ones(4, I32), out_shift=np.ones(4, np.uint8),
        **fields,
    )


def _fixed(q: QModel, prev: np.ndarray, y: np.ndarray) -> np.ndarray:
    return innovation_track(q, prev, y)[0]


def test_a_fixed_limit_by_hand():
    prev = np.full(7, 10000, dtype=np.int64)
    y = np.array([10000, 10050, 9950, 10051, 9949, 65535, 0], dtype=np.int64)
    off = _net(4, 4)
    assert off.innovation_limit_raw == 0
    st = _fixed(off, prev, y)
    assert st.dtype == np.uint8 and st.shape == (7,) and not st.any()  # 0: no check
    st = _fixed(replace(off, innovation_limit_raw=50), prev, y)
    i = STATUS_INCONSISTENT
    assert st.tolist() == [0, 0, 0, i, i, i, i]  # above the limit, not at it, both signs
    wide = replace(off, innovation_limit_raw=INT32_MAX)  # int64: no wrap at the int32 edges
    a = np.array([0, -1, INT32_MAX], dtype=np.int64)
    b = np.array([INT32_MAX, INT32_MAX, -1], dtype=np.int64)
    assert _fixed(wide, a, b).tolist() == [0, i, i]
    assert innovation_track(replace(off, innovation_limit_raw=50), prev, y)[1] == 0  # no state
    with pytest.raises(ValueError, match="shape"):
        innovation_track(off, prev, y[:3])


LEARN = {"innovation_limit_raw": 778, "innovation_floor_raw": 61, "innovation_gain_q8": 1024,
         "innovation_rate_shift": 2}


def test_the_learned_limit_by_hand():
    q = _net(7, 4, **LEARN)
    assert innovation_start(q) == 3112  # 778 * 16 * 256 / 1024: the limit over the gain, Q4
    assert innovation_limit_now(q, 3112) == 778
    # |d| = 10 each stride: u << 4 = 160; the mean moves a quarter of the way, toward zero
    mean, limits = 3112, []
    for want_mean in (2374, 1821, 1406):  # 3112 - 2952 // 4, 2374 - 2214 // 4, 1821 - 1661 // 4
        status, mean = innovation_step(q, mean, 0, 10)
        assert status == 0 and mean == want_mean
        limits.append(innovation_limit_now(q, mean))
    assert limits == [593, 455, 351]  # mean * 1024 >> 12
    st, mean = innovation_track(q, np.zeros(40, np.int64), np.full(40, 10, np.int64))
    assert not st.any() and 160 <= mean < 164 and innovation_limit_now(q, mean) == 61  # floor
    # the flag is decided with the limit before the update
    assert innovation_step(q, mean, 0, 62) == (STATUS_INCONSISTENT, mean + (61 * 16 - mean) // 4)
    assert innovation_step(q, mean, 0, 61)[0] == 0  # at the limit: not flagged
    # a huge |d| is flagged and learned only up to the limit in force
    status, after = innovation_step(q, 3112, 0, 100000)
    assert status == STATUS_INCONSISTENT and after == 3112 + (778 * 16 - 3112) // 4
    assert innovation_limit_now(q, after) == 778  # clamped to the card's limit
    # truncation toward zero: delta -5 moves the mean by -1 (a floor division would take -2)
    assert innovation_step(q, 165, 0, 10) == (0, 164)
    # a pair outside the trained region is judged and teaches nothing (ss_innovation_step's learn)
    assert innovation_step(q, 3112, 0, 10, learn=False) == (0, 3112)
    assert innovation_step(q, 3112, 0, 779, learn=False) == (STATUS_INCONSISTENT, 3112)
    st, mean = innovation_track(q, np.zeros(3, np.int64), np.full(3, 10, np.int64),
                                learn=np.array([False, True, False]))
    assert not st.any() and mean == 2374  # one update: 3112 - 2952 // 4
    with pytest.raises(ValueError, match="learn"):
        innovation_track(q, np.zeros(3, np.int64), np.zeros(3, np.int64), learn=np.ones(2, bool))


def test_the_learned_limit_flags_a_step_the_fixed_one_passes():
    fixed = _net(7, 4, innovation_limit_raw=778)
    learned = _net(7, 4, **LEARN)
    y = np.array([5, -7, 3, 6, -4, 8, 2, -3, 5, 4, 300, 6, -5], dtype=np.int64)  # a 3 cm jump
    assert not _fixed(fixed, np.zeros_like(y), y).any()
    st = innovation_track(learned, np.zeros_like(y), y)[0]
    assert st.tolist() == [0] * 10 + [STATUS_INCONSISTENT, 0, 0]


def test_the_learned_fields_enter_the_model_id_only_when_set():
    base = _net(4, 4, innovation_limit_raw=778)
    learned = replace(base, **LEARN)
    assert learned.descriptor_bytes() == (base.descriptor_bytes() + (61).to_bytes(4, "little")
                                          + (1024).to_bytes(2, "little") + bytes([2]))
    for field, value in (("innovation_floor_raw", 60), ("innovation_gain_q8", 1025),
                         ("innovation_rate_shift", 3)):
        assert replace(learned, **{field: value}).model_id != learned.model_id


@pytest.mark.parametrize("fields", [
    {"innovation_limit_raw": 778, "innovation_gain_q8": 1024},  # gain without a floor
    {"innovation_limit_raw": 778, "innovation_rate_shift": 2},
    {**LEARN, "innovation_floor_raw": 779},  # floor above the limit
    {**LEARN, "innovation_limit_raw": (1 << 19) + 1, "innovation_floor_raw": 61},
    {**LEARN, "innovation_gain_q8": 255}, {**LEARN, "innovation_gain_q8": 4097},
    {**LEARN, "innovation_rate_shift": 0}, {**LEARN, "innovation_rate_shift": 9},
])
def test_check_model_refuses_learned_fields_that_cannot_hold(fields):
    with pytest.raises(ValueError, match="innovation_"):
        check_model(_net(7, 4, **fields))


def test_check_model_takes_learned_fields_at_their_edges():
    for fields in ({**LEARN, "innovation_floor_raw": 778}, {**LEARN, "innovation_gain_q8": 256},
                   {**LEARN, "innovation_gain_q8": 4096, "innovation_rate_shift": 8},
                   {**LEARN, "innovation_limit_raw": 1 << 19}):
        check_model(_net(7, 4, **fields))


def test_the_limit_enters_the_model_id_only_when_set():
    base = _net(4, 4)
    assert replace(base, innovation_limit_raw=0).descriptor_bytes() == base.descriptor_bytes()
    with_limit = replace(base, innovation_limit_raw=778)
    assert with_limit.descriptor_bytes() == base.descriptor_bytes() + (778).to_bytes(4, "little")
    assert with_limit.model_id != base.model_id
    assert replace(base, innovation_limit_raw=779).model_id != with_limit.model_id


def test_committed_default_carries_the_cards_limit_in_the_firmware():
    """The committed firmware model holds the card's limit and floor rounded down to the Y raw
    unit; the same card without them quantizes to no check and another id."""
    header = (REPO / "firmware" / "models" / "model_default.h").read_text()
    raw = int(re.search(r"SS_MODEL_DEFAULT_INNOVATION_LIMIT_RAW (\d+)", header).group(1))
    floor = int(re.search(r"SS_MODEL_DEFAULT_INNOVATION_FLOOR_RAW (\d+)", header).group(1))
    m = load_model("default")
    assert raw == math.floor(m.card["innovation"]["limit"] * 1.0 / 1e-4)
    assert floor == math.floor(m.card["innovation"]["floor"] * 1.0 / 1e-4) < raw
    q = quantize_loaded(m, Robot())
    bare = quantize_loaded(replace(m, card={k: v for k, v in m.card.items()
                                            if k not in ("innovation", "switch_noise")},
                                   switch_noise=None), Robot())
    assert (q.innovation_limit_raw, bare.innovation_limit_raw) == (raw, 0)
    assert q.model_id != bare.model_id


def test_check_model_refuses_a_limit_that_cannot_hold():
    check_model(_net(4, 4, innovation_limit_raw=0))
    check_model(_net(4, 4, innovation_limit_raw=1))
    check_model(_net(4, 4, innovation_limit_raw=INT32_MAX))
    for bad in (-1, -(2**31), INT32_MAX + 1):
        with pytest.raises(ValueError, match="innovation_limit_raw"):
            check_model(_net(4, 4, innovation_limit_raw=bad))
    # only an estimator: not on its consistency check, not on its self-calibration network
    sub = _net(7, 1, innovation_limit_raw=5)
    with pytest.raises(ValueError, match="consistency check: .*4 outputs"):
        check_model(_net(7, 4, check=sub, check_limit_us=100, innovation_limit_raw=5))
    with pytest.raises(ValueError, match="self-calibration network: .*4 outputs"):
        check_model(_net(7, 4, selfcal=sub))
    check_model(_net(7, 4, check=replace(sub, innovation_limit_raw=0), check_limit_us=100,
                     innovation_limit_raw=5))


@pytest.mark.parametrize("limit,leg_length", [(0.01234, 1.0), (0.07786288438530287, 1.0),
                                              (0.02015, 0.37), (0.0123456, 1.7)])
def test_quantize_rounds_the_card_limit_down(tmp_path, limit, leg_length):
    m = load_model(random_model(tmp_path, 7, (8,)))
    robot = Robot(leg_length=leg_length)
    assert quantize_loaded(m, robot).innovation_limit_raw == 0  # no entry: no check
    m.card["innovation"] = {"limit": limit}
    q = quantize_loaded(m, robot)
    want = math.floor(limit * leg_length / 1e-4)  # Y: 0.0001 m per raw unit; none near an integer
    assert q.innovation_limit_raw == want
    assert q.innovation_limit_raw * 1e-4 / leg_length <= limit  # rounded down: never looser
    assert q.innovation_floor_raw == 0  # no floor: a fixed limit
    m.card["innovation"] = {"limit": limit, "floor": limit / 3, "gain": 4.0, "rate_shift": 2}
    q = quantize_loaded(m, robot)
    assert q.innovation_floor_raw == math.floor(limit / 3 * leg_length / 1e-4)
    assert (q.innovation_gain_q8, q.innovation_rate_shift) == (1024, 2)


@pytest.mark.parametrize("entry,match", [
    ({"limit": -0.01}, "does not fit"), ({"limit": 1e6}, "does not fit"),
    ({"limit": float("nan")}, "does not fit"), ({"limit": 1e-6}, "below one raw unit"),
    ({}, "no numeric"), ({"limit": "x"}, "no numeric"),
    ({"limit": 0.05, "floor": 1e-6, "gain": 4.0, "rate_shift": 2}, "floor .* below one raw"),
    ({"limit": 0.05, "floor": 0.01}, "without a numeric 'gain'"),
])
def test_quantize_refuses_a_limit_the_format_cannot_hold(tmp_path, entry, match):
    m = load_model(random_model(tmp_path, 4, (8,)))
    m.card["innovation"] = entry
    with pytest.raises(QuantizeError, match=match):
        quantize_loaded(m, Robot())


def test_exporter_writes_the_limit_only_when_set(tmp_path):
    m = load_model(random_model(tmp_path / "m", 7, (8,)))
    q0 = quantize_loaded(m, Robot())
    c0, h0 = render_c(q0, "x", m.card, Robot(), "cmd"), render_h(q0, "x", m.card, Robot())
    assert "innovation_limit_raw" not in c0 and "INNOVATION" not in h0
    m.card["innovation"] = {"limit": 0.0312}
    out = tmp_path / "out"
    export_model(m, out, "x", Robot())
    c, h = (out / "model_x.c").read_text(), (out / "model_x.h").read_text()
    q = quantize_loaded(m, Robot())
    assert q.innovation_limit_raw == 312
    assert c.count("    .innovation_limit_raw = 312,") == 1
    assert "#define SS_MODEL_X_INNOVATION_LIMIT_RAW 312 " in h
    assert f".model_id = 0x{q.model_id:04X}u" in c and q.model_id != q0.model_id
    # the field lands in the model's own descriptor, after the check's limit when there is one
    top = c[c.index("const ss_model_t ss_model_x = {"):]
    assert ".innovation_limit_raw = 312," in top
    assert "innovation_floor_raw" not in c and "FLOOR" not in h  # a fixed limit
    m.card["innovation"] = {"limit": 0.0312, "floor": 0.0061, "gain": 4.0, "rate_shift": 2}
    export_model(m, out, "x", Robot())
    c, h = (out / "model_x.c").read_text(), (out / "model_x.h").read_text()
    for line in (".innovation_floor_raw = 61,", ".innovation_gain_q8 = 1024u,",
                 ".innovation_rate_shift = 2u,"):
        assert c.count(f"    {line}") == 1
    assert "#define SS_MODEL_X_INNOVATION_FLOOR_RAW 61 " in h
    build_ss_infer(out / "model_x.c", tmp_path / "build")  # the C compiles (-Werror)


def test_a_switch_noise_network_teaches_the_learned_mean_in_its_place():
    """noise_taught is |residual| x noise_scale_q16 >> 16; with a noise network the mean moves
    toward it, not toward |d|, and a pair without its residual is refused."""
    from slipsense.model_export.fixedpoint.qref import noise_taught

    q = replace(_net(7, 4), innovation_limit_raw=800, innovation_floor_raw=60,
                innovation_gain_q8=1280, innovation_rate_shift=1)
    qn = replace(q, noise=_net(11, 1), noise_scale_q16=3 * 65536 // 2)
    assert noise_taught(qn, 100) == 150 and noise_taught(qn, -101) == 151
    mean0 = innovation_start(q)
    _, mean_d = innovation_step(q, mean0, 10000, 10500)  # |d| 500 teaches
    st, mean_n = innovation_step(qn, mean0, 10000, 10500, noise_us=20)  # 30 teaches
    assert st == 0
    assert mean_d == mean0 + ((500 << 4) - mean0) // 2
    assert mean_n == mean0 - ((mean0 - (30 << 4)) >> 1)
    status, _ = innovation_track(qn, np.full(8, 10000), np.full(8, 10500),
                                 noise_us=np.full(8, 20))
    assert status[-1] == STATUS_INCONSISTENT  # the limit fell to 5 x 30: |d| 500 is flagged
    with pytest.raises(ValueError, match="switch-noise"):
        innovation_step(qn, mean0, 10000, 10500)
