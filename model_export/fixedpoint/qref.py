"""The integer reference: the firmware's fixed-point MLP (docs/fixedpoint.md) in numpy int64.

It reproduces ``ss_mlp_infer`` bit for bit, rounding, saturation and status bits included, and is
vectorized over rows. The quantized model (``QModel``) mirrors the C descriptor ``ss_model_t``;
``fixedpoint.quantize`` produces it and ``fixedpoint.exporter`` writes it out as C.
"""

from __future__ import annotations

import binascii
from dataclasses import dataclass
from functools import cache

import numpy as np

from slipsense.host.protocol import status_bit
from slipsense.model_export.estimator.selfcal import SELFCAL_MAX_WINDOW

INT16_MIN, INT16_MAX = -32768, 32767
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
MAX_RAW_INPUTS = 8  # an estimator's in_* slots (ss_model_t's arrays hold INPUT_SLOTS)
PAIR_RAW_INPUTS = 11  # a switch-noise network's raw inputs (two windows)
INPUT_SLOTS = 12  # ss_model_t's in_* arrays: SS_MLP_INPUT_SLOTS


def input_slots(n_inputs: int) -> int:
    """The in_* entries of a QModel with n_inputs raw inputs: an estimator's or check's 8 (what
    its model id has always been computed from), a switch-noise network's INPUT_SLOTS."""
    return INPUT_SLOTS if n_inputs > MAX_RAW_INPUTS else MAX_RAW_INPUTS
N_OUTPUTS = 4
SHIFT_MIN, SHIFT_MAX = 1, 62

# APEX_ESTIMATE.Status bits this arithmetic sets (host/protocol/slipsense.dbc, Status comment).
STATUS_OUT_OF_REGION = status_bit("out_of_region")
STATUS_SATURATED = status_bit("saturated")
STATUS_INCONSISTENT = status_bit("inconsistent")

# CAN signals each output lands in, in output order (their raw ranges come from the DBC).
OUTPUT_SIGNALS = (
    ("APEX_ESTIMATE", "Xdot"),
    ("APEX_ESTIMATE", "Y"),
    ("APEX_PREDICTION", "XdotNext"),
    ("APEX_PREDICTION", "YNext"),
)


@cache
def output_raw_ranges() -> tuple[tuple[int, int], ...]:
    """[lo, hi] raw range of each output's CAN signal, from the signal's length and sign."""
    from slipsense.host.protocol import message

    ranges = []
    for frame, signal in OUTPUT_SIGNALS:
        sig = message(frame).get_signal_by_name(signal)
        n = sig.length
        ranges.append((-(2 ** (n - 1)), 2 ** (n - 1) - 1) if sig.is_signed else (0, 2**n - 1))
    return tuple(ranges)


@dataclass(frozen=True)
class QDense:
    """One dense layer, as ``ss_dense_t``:
    y = [relu](sat16(rshift_round((b + W x) * mult, shift)))."""

    weights: np.ndarray  # int16, (n_out, n_in), row-major
    bias: np.ndarray  # int32, (n_out,)
    mult: int  # 1 .. 2^31-1 (an (n_out,) array for a per-channel model the C cannot hold)
    shift: int  # 1 .. 62 (likewise)
    relu: bool

    @property
    def per_channel(self) -> bool:
        return np.ndim(self.mult) > 0

    @property
    def n_in(self) -> int:
        return int(self.weights.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weights.shape[0])


@dataclass(frozen=True)
class QModel:
    """A quantized model, field for field the C ``ss_model_t`` (8 input slots, 4 outputs; a
    consistency check: 7 inputs, 1 output, the residual in microseconds)."""

    n_inputs: int
    layers: tuple[QDense, ...]
    in_offset: np.ndarray  # int32 (8,)
    in_mult: np.ndarray  # int32 (8,)
    in_shift: np.ndarray  # uint8 (8,)
    in_min: np.ndarray  # int32 (8,)
    in_max: np.ndarray  # int32 (8,)
    out_offset: np.ndarray  # int32 (4,)
    out_mult: np.ndarray  # int32 (4,)
    out_shift: np.ndarray  # uint8 (4,)
    # the apex estimate's trained state range (outputs 0 and 1, raw CAN units, margin included):
    # outside it STATUS_OUT_OF_REGION; state_check False: no such check
    state_check: bool = False
    state_min: tuple[int, int] = (0, 0)
    state_max: tuple[int, int] = (0, 0)
    check: QModel | None = None  # the consistency check, run after the estimate
    check_limit_us: int = 0  # |residual| above this sets STATUS_INCONSISTENT
    # |y_i - previous y_next| above this (y raw units) sets STATUS_INCONSISTENT in the node; 0: none
    innovation_limit_raw: int = 0
    # the learned limit (innovation_track): gain x the learned mean |d|, clamped to
    # [innovation_floor_raw, innovation_limit_raw]; floor 0: the limit stays innovation_limit_raw
    innovation_floor_raw: int = 0
    innovation_gain_q8: int = 0  # Q8, 256 = 1.0
    innovation_rate_shift: int = 0  # the mean moves 1/2^shift of the way to each |d|
    # self-calibration (fixedpoint.qselfcal): the bias network, run after the estimate
    selfcal: QModel | None = None
    selfcal_window: int = 0  # most strides averaged; 0: no self-calibration
    selfcal_clip_us: int = 0  # a larger |innovation| does not update the filter
    selfcal_noise_us: int = 0  # per-stride std of the innovation
    selfcal_deadband_us: int = 0  # the bias network's error at a gait: not applied within it
    # (Xdot, Y) raw: an estimate below both does not teach the filter; (0, 0): every one does
    selfcal_corner_raw: tuple[int, int] = (0, 0)
    # the switch-noise network (11 inputs: two windows, its residual in microseconds): its
    # |residual| x noise_scale_q16 / 2^16 (y raw units) teaches the learned two-window limit
    noise: QModel | None = None
    noise_scale_q16: int = 0

    @property
    def n_outputs(self) -> int:
        return self.layers[-1].n_out

    def descriptor_bytes(self) -> bytes:
        """Every integer of the descriptor, little-endian, in declaration order: what model_id
        is computed from, so a change to any weight or scale gives another id."""
        parts = [np.uint8(self.n_inputs).tobytes(), np.uint8(len(self.layers)).tobytes()]
        for layer in self.layers:
            parts += [
                np.array([layer.n_in, layer.n_out], dtype="<u2").tobytes(),
                np.ascontiguousarray(layer.weights, dtype="<i2").tobytes(),
                np.ascontiguousarray(layer.bias, dtype="<i4").tobytes(),
                np.asarray(layer.mult, dtype="<i4").ravel().tobytes(),
                np.asarray(layer.shift, dtype=np.uint8).ravel().tobytes(),
                np.uint8(layer.relu).tobytes(),
            ]
        for arr, dt in ((self.in_offset, "<i4"), (self.in_mult, "<i4"), (self.in_shift, "u1"),
                        (self.in_min, "<i4"), (self.in_max, "<i4"), (self.out_offset, "<i4"),
                        (self.out_mult, "<i4"), (self.out_shift, "u1")):
            parts.append(np.ascontiguousarray(arr, dtype=dt).tobytes())
        if self.state_check:  # a model without the state check keeps the bytes it always had
            parts += [np.uint8(1).tobytes(),
                      np.array([*self.state_min, *self.state_max], "<i4").tobytes()]
        if self.check is not None:  # a model without a check keeps the bytes it always had
            parts += [self.check.descriptor_bytes(), np.int32(self.check_limit_us).tobytes()]
        if self.innovation_limit_raw > 0:  # likewise a model without the two-window check
            parts.append(np.int32(self.innovation_limit_raw).tobytes())
        if self.innovation_floor_raw > 0:  # likewise a fixed two-window limit
            parts += [np.int32(self.innovation_floor_raw).tobytes(),
                      np.uint16(self.innovation_gain_q8).tobytes(),
                      np.uint8(self.innovation_rate_shift).tobytes()]
        if self.selfcal is not None:  # likewise a model that does not self-calibrate
            parts += [self.selfcal.descriptor_bytes(), np.uint16(self.selfcal_window).tobytes(),
                      np.array([self.selfcal_clip_us, self.selfcal_noise_us], "<i4").tobytes()]
            if self.selfcal_deadband_us > 0:  # likewise a filter without a deadband
                parts.append(np.int32(self.selfcal_deadband_us).tobytes())
            if any(self.selfcal_corner_raw):  # likewise a filter that learns everywhere
                parts.append(np.array(self.selfcal_corner_raw, "<i4").tobytes())
        if self.noise is not None:  # likewise a limit learned from |d|
            parts += [self.noise.descriptor_bytes(), np.uint32(self.noise_scale_q16).tobytes()]
        return b"".join(parts)

    @property
    def model_id(self) -> int:
        """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of ``descriptor_bytes()``."""
        return binascii.crc_hqx(self.descriptor_bytes(), 0xFFFF)


def check_model(q: QModel, max_width: int | None = None, n_outputs: int = N_OUTPUTS) -> None:
    """Raise ValueError naming the field if the firmware could not run ``q`` exactly.

    The same conditions as ``ss_model_check()`` (sizes, even n_in, widths, the no-overflow bound,
    the check's shape), plus the ranges this reference relies on to stay inside int64.
    """
    _check_sub_networks(q, max_width)
    if not 0 <= q.innovation_limit_raw <= INT32_MAX:
        raise ValueError(f"innovation_limit_raw must be in 0..2^31-1, got {q.innovation_limit_raw}")
    if q.innovation_limit_raw and n_outputs != N_OUTPUTS:
        raise ValueError("a two-window limit (innovation_limit_raw) needs an estimator's 4 outputs")
    _check_learned_limit(q)
    if q.n_inputs not in ((4, 7) if n_outputs == N_OUTPUTS else (4, 7, PAIR_RAW_INPUTS)):
        raise ValueError(f"n_inputs must be 4 or 7 raw inputs (a switch-noise network: "
                         f"{PAIR_RAW_INPUTS}), got {q.n_inputs}")
    if not q.layers:
        raise ValueError("a model needs at least one layer")
    slots = input_slots(q.n_inputs)
    for name, arr, n in (("in_offset", q.in_offset, slots), ("in_mult", q.in_mult, slots),
                         ("in_shift", q.in_shift, slots), ("in_min", q.in_min, slots),
                         ("in_max", q.in_max, slots), ("out_offset", q.out_offset, 4),
                         ("out_mult", q.out_mult, 4), ("out_shift", q.out_shift, 4)):
        if np.shape(arr) != (n,):
            raise ValueError(f"{name} must have {n} entries, got shape {np.shape(arr)}")
    first = q.layers[0]
    if first.n_in < q.n_inputs or first.n_in > slots:
        raise ValueError(f"layer 0 takes {first.n_in} inputs, not {q.n_inputs}..{slots}")
    width = first.n_in
    for i, layer in enumerate(q.layers):
        _check_layer(layer, f"layer {i}", width, i == len(q.layers) - 1, max_width)
        width = layer.n_out
    if width != n_outputs:
        raise ValueError(f"the last layer has {width} outputs, the format has {n_outputs}")
    _check_io_ranges(q, n_outputs)
    if q.state_check:
        if n_outputs != N_OUTPUTS:
            raise ValueError("a state range check needs an estimator's 4 outputs")
        lo, hi = np.asarray(q.state_min, np.int64), np.asarray(q.state_max, np.int64)
        if lo.shape != (2,) or hi.shape != (2,) or np.any(lo > hi):
            raise ValueError(f"state_min {list(q.state_min)} / state_max {list(q.state_max)}: "
                             "two entries each, min <= max")
        if min(lo.min(), hi.min()) < INT32_MIN or max(lo.max(), hi.max()) > INT32_MAX:
            raise ValueError("state_min / state_max must fit int32")


def _check_sub_networks(q: QModel, max_width: int | None) -> None:
    """The consistency check and the self-calibration network, and the filter's constants."""
    if q.check is not None:
        if q.check.n_inputs != 7 or q.check.check is not None:
            raise ValueError("the consistency check must take the 7 history inputs, unnested")
        if not 0 <= q.check_limit_us <= INT32_MAX:
            raise ValueError(f"check_limit_us must be in 0..2^31-1, got {q.check_limit_us}")
        try:
            check_model(q.check, max_width, n_outputs=1)
        except ValueError as exc:
            raise ValueError(f"consistency check: {exc}") from None
    if q.noise is not None:
        n = q.noise
        if (n.n_inputs != PAIR_RAW_INPUTS or n.check is not None or n.selfcal is not None
                or n.noise is not None):
            raise ValueError(f"the switch-noise network must take the {PAIR_RAW_INPUTS} inputs "
                             "of two windows, unnested")
        if q.innovation_floor_raw <= 0:
            raise ValueError("a switch-noise network teaches a learned two-window limit: it "
                             "needs innovation_floor_raw > 0")
        if not 1 <= q.noise_scale_q16 <= INT32_MAX:
            raise ValueError(f"noise_scale_q16 must be in 1..2^31-1, got {q.noise_scale_q16}")
        try:
            check_model(n, max_width, n_outputs=1)
        except ValueError as exc:
            raise ValueError(f"switch-noise network: {exc}") from None
    elif q.noise_scale_q16:
        raise ValueError("noise_scale_q16 needs a switch-noise network")
    if q.selfcal is not None:
        s = q.selfcal
        if s.n_inputs != 7 or s.check is not None or s.selfcal is not None:
            raise ValueError("the self-calibration network must take the 7 history inputs, "
                             "unnested")
        try:
            check_model(s, max_width, n_outputs=1)
        except ValueError as exc:
            raise ValueError(f"self-calibration network: {exc}") from None
    if q.selfcal_window:
        if q.selfcal is None or not 0 < q.selfcal_window <= SELFCAL_MAX_WINDOW:
            raise ValueError(f"selfcal_window {q.selfcal_window}: needs a self-calibration "
                             f"network and 1..{SELFCAL_MAX_WINDOW}")
        if not 1 <= q.selfcal_clip_us <= INT16_MAX or not 0 <= q.selfcal_noise_us <= INT16_MAX:
            raise ValueError(f"selfcal clip {q.selfcal_clip_us} us / noise "
                             f"{q.selfcal_noise_us} us outside 1..32767 / 0..32767")
        if not 0 <= q.selfcal_deadband_us <= INT16_MAX:
            raise ValueError(f"selfcal deadband {q.selfcal_deadband_us} us outside 0..32767")
        (_, xdot_max), (_, y_max) = output_raw_ranges()[:2]
        cx, cy = q.selfcal_corner_raw
        if (cx, cy) != (0, 0) and not (1 <= cx <= xdot_max and 1 <= cy <= y_max):
            raise ValueError(f"selfcal corner {q.selfcal_corner_raw} outside (0, 0) or "
                             f"1..{xdot_max} x 1..{y_max}")


def _check_layer(layer: QDense, where: str, width: int, is_last: bool,
                 max_width: int | None) -> None:
    """One dense layer: its shape after the layer before, int16 weights, the accumulator's
    no-overflow bound, the requantization constants, ReLU on hidden layers only."""
    if layer.n_in != width:
        raise ValueError(f"{where}: n_in {layer.n_in} does not match the width {width} before")
    if layer.n_in % 2:
        raise ValueError(f"{where}: n_in {layer.n_in} is odd (the format pads to even)")
    for n, what in ((layer.n_in, "n_in"), (layer.n_out, "n_out")):
        if max_width is not None and n > max_width:
            raise ValueError(f"{where}: {what} {n} exceeds SS_MLP_MAX_WIDTH {max_width}")
    w = np.asarray(layer.weights, dtype=np.int64)
    b = np.asarray(layer.bias, dtype=np.int64)
    if w.min(initial=0) < INT16_MIN or w.max(initial=0) > INT16_MAX:
        raise ValueError(f"{where}: a weight lies outside int16")
    if b.shape != (layer.n_out,):
        raise ValueError(f"{where}: bias has shape {b.shape}, expected ({layer.n_out},)")
    bound = np.abs(b) + 32768 * np.abs(w).sum(axis=1)
    if bound.max() > INT32_MAX:
        row = int(bound.argmax())
        raise ValueError(
            f"{where}: row {row} can overflow the int32 accumulator "
            f"(|b| + 32768*sum|W| = {int(bound[row])} > 2^31-1)"
        )
    mult, shift = np.asarray(layer.mult, np.int64), np.asarray(layer.shift, np.int64)
    if mult.shape not in ((), (layer.n_out,)) or shift.shape != mult.shape:
        raise ValueError(f"{where}: mult/shift must be scalars (or one per output row)")
    if np.any((mult < 1) | (mult > INT32_MAX)):
        raise ValueError(f"{where}: mult {mult.tolist()} outside 1..2^31-1")
    if np.any((shift < SHIFT_MIN) | (shift > SHIFT_MAX)):
        raise ValueError(f"{where}: shift {shift.tolist()} outside 1..62")
    if layer.relu == is_last:
        what = "the last layer has no" if is_last else "hidden layers need"
        raise ValueError(f"{where}: {what} ReLU")


def _check_io_ranges(q: QModel, n_outputs: int) -> None:
    """The input and output conversions' constants fit the firmware's integer types."""
    k = np.arange(input_slots(q.n_inputs)) < q.n_inputs
    for name, arr in (("in_offset", q.in_offset), ("in_mult", q.in_mult), ("in_min", q.in_min),
                      ("in_max", q.in_max), ("out_offset", q.out_offset), ("out_mult", q.out_mult)):
        a = np.asarray(arr, dtype=np.int64)
        if a.min() < INT32_MIN or a.max() > INT32_MAX:
            raise ValueError(f"{name} must fit int32, got {a.tolist()}")
    for name, s in (("in_shift", q.in_shift[k]), ("out_shift", q.out_shift[:n_outputs])):
        if np.any((s < SHIFT_MIN) | (s > SHIFT_MAX)):
            raise ValueError(f"{name} outside {SHIFT_MIN}..{SHIFT_MAX}: {np.asarray(s).tolist()}")
    if np.any(q.in_min[k] > q.in_max[k]):
        raise ValueError("in_min > in_max for some input")


def rshift_round(v: np.ndarray, s: np.ndarray | int) -> np.ndarray:
    """(v + 2^(s-1)) >> s with an arithmetic shift: round half up of v / 2^s (int64)."""
    s = np.asarray(s, dtype=np.int64)
    return (v + (np.int64(1) << (s - 1))) >> s


def rshift_round_wide(v: np.ndarray, s: np.ndarray | int) -> np.ndarray:
    """The same value as rshift_round for every int64 v, with no rounding add to overflow:
    floor(v / 2^s) plus the bit just below the cut (the firmware's input conversion)."""
    s = np.asarray(s, dtype=np.int64)
    return (v >> s) + ((v >> (s - 1)) & 1)


def _sat16(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Saturate to int16; also say which entries were clipped."""
    clipped = (v < INT16_MIN) | (v > INT16_MAX)
    return np.clip(v, INT16_MIN, INT16_MAX), clipped


def infer(q: QModel, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Run the integer model on raw inputs: (N, n_inputs) int -> ((N, 4) int64 raw CAN outputs,
    (N,) uint8 status). A model with a consistency check runs it too (STATUS_INCONSISTENT).

    Raw inputs are in the firmware's units and order (docs/fixedpoint.md): microseconds, 1e-4 rad,
    1e-4 m. Values must fit int32, as they do on the bus.
    """
    out, status = infer_network(q, raw)
    if q.check is not None:
        residual, _ = infer_network(q.check, raw)
        flagged = np.abs(residual[:, 0]) > q.check_limit_us
        status = status | np.where(flagged, STATUS_INCONSISTENT, 0).astype(np.uint8)
    return out, status


# SS_MODEL_INNOVATION_LEARN_MAX_RAW: (limit << 12) + gain fits 32 bits
INNOVATION_LEARN_MAX_RAW = 1 << 19


def _check_learned_limit(q: QModel) -> None:
    floor, gain, shift = q.innovation_floor_raw, q.innovation_gain_q8, q.innovation_rate_shift
    if floor == 0:
        if gain or shift:
            raise ValueError("innovation_gain_q8 and innovation_rate_shift need "
                             "innovation_floor_raw > 0")
        return
    if not 0 < floor <= q.innovation_limit_raw <= INNOVATION_LEARN_MAX_RAW:
        raise ValueError(f"innovation_floor_raw must be in 1..innovation_limit_raw and the limit "
                         f"at most {INNOVATION_LEARN_MAX_RAW}, got floor {floor}, limit "
                         f"{q.innovation_limit_raw}")
    if not 256 <= gain <= 4096 or not 1 <= shift <= 8:
        raise ValueError(f"innovation_gain_q8 must be in 256..4096 and innovation_rate_shift in "
                         f"1..8, got {gain} and {shift}")


def innovation_start(q: QModel) -> int:
    """The learned mean |d| (x 16, raw units) before any stride (``ss_innovation_init``): the
    card's limit over the gain, so the node starts at the card's switch."""
    if q.innovation_limit_raw <= 0 or q.innovation_floor_raw <= 0:
        return 0
    return -(-(q.innovation_limit_raw << 12) // q.innovation_gain_q8)  # rounded up: the limit


def innovation_limit_now(q: QModel, mean_q4: int) -> int:
    """The limit for the next stride (``ss_innovation_limit``)."""
    if q.innovation_limit_raw <= 0:
        return 0
    if q.innovation_floor_raw <= 0:
        return q.innovation_limit_raw
    return min(max((mean_q4 * q.innovation_gain_q8) >> 12, q.innovation_floor_raw),
               q.innovation_limit_raw)


def noise_taught(q: QModel, noise_us: int) -> int:
    """What a switch-noise residual (microseconds) teaches the learned mean, y raw units
    (``ss_innovation_noise_taught``): |residual| x noise_scale_q16 / 2^16, rounded down."""
    return (abs(int(noise_us)) * q.noise_scale_q16) >> 16


def innovation_step(q: QModel, mean_q4: int, y_prev_next: int, y: int,
                    learn: bool = True, noise_us: int | None = None) -> tuple[int, int]:
    """(status, new mean) of one consecutive stride (``ss_innovation_step``): STATUS_INCONSISTENT
    where |y - y_prev_next| exceeds the limit before the update; then, if the pair may teach
    (`learn`: both estimates inside the trained region), the mean moves 1/2^shift of the way to
    what it teaches, clipped at that limit, truncated toward zero: |d|, or for a model with a
    switch-noise network noise_taught(noise_us), the pair's switch-noise residual."""
    lim = innovation_limit_now(q, mean_q4)
    if lim <= 0:
        return 0, mean_q4
    mag = abs(int(y) - int(y_prev_next))
    status = STATUS_INCONSISTENT if mag > lim else 0
    if learn and q.innovation_floor_raw > 0:
        taught = mag
        if q.noise is not None:
            if noise_us is None:
                raise ValueError("the model learns from its switch-noise network: pass the "
                                 "pair's residual")
            taught = noise_taught(q, noise_us)
        delta = (min(taught, lim) << 4) - mean_q4
        s = q.innovation_rate_shift
        mean_q4 += delta >> s if delta >= 0 else -((-delta) >> s)
    return status, mean_q4


def innovation_track(q: QModel, y_prev_next: np.ndarray, y: np.ndarray,
                     mean_q4: int | None = None, learn: np.ndarray | None = None,
                     noise_us: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """The node's two-window check along one run of consecutive strides, in order: uint8
    status per stride and the learned mean after the last. ``y`` is stride k's output 1,
    ``y_prev_next`` the previous consecutive stride's output 3, both raw CAN units (one
    shape); ``learn`` (bool, the same shape; None: all) the pairs that may teach;
    ``noise_us`` the pairs' switch-noise residuals (noise_residual), for a model with that
    network; the node starts at innovation_start (or ``mean_q4``)."""
    y_prev_next = np.asarray(y_prev_next, dtype=np.int64)
    y = np.asarray(y, dtype=np.int64)
    if y.shape != y_prev_next.shape or y.ndim != 1:
        raise ValueError(f"y {y.shape} and y_prev_next {y_prev_next.shape}: one run, one shape")
    mean = innovation_start(q) if mean_q4 is None else mean_q4
    teach = np.ones(y.shape, dtype=bool) if learn is None else np.asarray(learn, dtype=bool)
    if teach.shape != y.shape:
        raise ValueError(f"learn {teach.shape} and y {y.shape} differ in shape")
    noise = None if noise_us is None else np.asarray(noise_us, dtype=np.int64)
    if noise is not None and noise.shape != y.shape:
        raise ValueError(f"noise_us {noise.shape} and y {y.shape} differ in shape")
    status = np.zeros(y.shape, dtype=np.uint8)
    for k in range(len(y)):
        status[k], mean = innovation_step(q, mean, int(y_prev_next[k]), int(y[k]),
                                          bool(teach[k]),
                                          None if noise is None else int(noise[k]))
    return status, mean


def pair_raw(prev_raw: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """(N, 11) raw pair inputs of consecutive windows (N, 7 each, firmware order): window i's
    seven, then window i-1's t_flight and stance i-2 with its command, as
    ss_innovation_pair_noise assembles them."""
    from slipsense.model_export.estimator.switch_noise import PREVIOUS_SLOTS

    return np.column_stack([np.asarray(raw, np.int64),
                            np.asarray(prev_raw, np.int64)[:, list(PREVIOUS_SLOTS)]])


def noise_residual(q: QModel, raw: np.ndarray) -> np.ndarray:
    """(N,) int64 switch-noise residuals in microseconds of (N, 11) raw pair inputs
    (ValueError without the network)."""
    if q.noise is None:
        raise ValueError("the model has no switch-noise network")
    return infer_network(q.noise, raw)[0][:, 0]


def check_residual(q: QModel, raw: np.ndarray) -> np.ndarray:
    """(N,) int64 residuals of q's consistency check in microseconds (ValueError without one)."""
    if q.check is None:
        raise ValueError("the model has no consistency check")
    return infer_network(q.check, raw)[0][:, 0]


def infer_network(q: QModel, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One network without its check: ((N, n_outputs) int64 raw outputs, (N,) uint8 status)."""
    raw = np.asarray(raw)
    if raw.ndim != 2 or raw.shape[1] != q.n_inputs:
        raise ValueError(f"raw inputs must have shape (N, {q.n_inputs}), got {raw.shape}")
    if raw.dtype.kind not in "iu":
        raise ValueError(f"raw inputs must be integers, got dtype {raw.dtype}")
    raw = raw.astype(np.int64)
    if raw.size and (raw.min() < INT32_MIN or raw.max() > INT32_MAX):
        raise ValueError("raw inputs must fit int32")
    n = q.n_inputs
    off = q.in_offset[:n].astype(np.int64)
    lo, hi = q.in_min[:n].astype(np.int64), q.in_max[:n].astype(np.int64)
    status = np.where(np.any((raw < lo) | (raw > hi), axis=1), STATUS_OUT_OF_REGION, 0)
    status = status.astype(np.uint8)
    saturated = np.zeros(raw.shape[0], dtype=bool)

    v = (raw - off) * q.in_mult[:n].astype(np.int64)
    xq, clipped = _sat16(rshift_round_wide(v, q.in_shift[:n].astype(np.int64)))
    saturated |= clipped.any(axis=1)
    x = np.zeros((raw.shape[0], q.layers[0].n_in), dtype=np.int64)
    x[:, :n] = xq
    for layer in q.layers:
        acc = x @ layer.weights.astype(np.int64).T + layer.bias.astype(np.int64)
        mult = np.asarray(layer.mult, dtype=np.int64)
        x, clipped = _sat16(rshift_round(acc * mult, np.asarray(layer.shift, dtype=np.int64)))
        if layer.relu:  # after the saturation, which counts even where the ReLU zeroes it
            x = np.maximum(x, 0)
        saturated |= clipped.any(axis=1)

    m = q.n_outputs
    out = rshift_round(x * q.out_mult[:m].astype(np.int64), q.out_shift[:m].astype(np.int64))
    out = out + q.out_offset[:m].astype(np.int64)
    ranges = np.array(output_raw_ranges(), dtype=np.int64)[: q.n_outputs]
    clamped = np.clip(out, ranges[:, 0], ranges[:, 1])
    saturated |= np.any(clamped != out, axis=1)
    status |= np.where(saturated, STATUS_SATURATED, 0).astype(np.uint8)
    if q.state_check:
        lo, hi = np.asarray(q.state_min, np.int64), np.asarray(q.state_max, np.int64)
        outside = np.any((clamped[:, :2] < lo) | (clamped[:, :2] > hi), axis=1)
        status |= np.where(outside, STATUS_OUT_OF_REGION, 0).astype(np.uint8)
    return clamped, status
