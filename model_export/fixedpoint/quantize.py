"""Post-training quantization of the estimator's float MLP into the firmware's integer format.

The scheme (docs/fixedpoint.md): int16 weights with one scale per layer, int32 biases in the
accumulator's scale, int16 activations whose scales are calibrated on inputs that cover the
trained region, multiplier-and-shift requantization, and the accumulator's no-overflow bound
|b| + 32768*sum|W| <= 2^31-1 guaranteed by choosing the weight scale. The affine maps at both ends
fold everything physical into integers: raw bus units (the DBC signal scales) -> SI -> the
non-dimensional features (hil_sim.slip.units, with the robot's leg length L and g) -> the network's
input normalization, and back again for the outputs.

Floats are float64 throughout; only the final integers are the model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from slipsense.hil_sim.slip.units import G_STANDARD
from slipsense.model_export.estimator.card import state_box
from slipsense.model_export.estimator.features import CHECK_OUTPUTS, FEATURES, OUTPUTS
from slipsense.model_export.fixedpoint.qref import (
    INT16_MAX,
    INT32_MAX,
    INT32_MIN,
    N_OUTPUTS,
    OUTPUT_SIGNALS,
    SHIFT_MAX,
    QDense,
    QModel,
    check_model,
    input_slots,
    output_raw_ranges,
)

if TYPE_CHECKING:
    import torch

# The bus signal that carries each raw input, and what kind of quantity it is.
INPUT_SIGNALS: dict[str, tuple[str, str, str]] = {
    "t_flight": ("PHASE_TIMING", "TFlight", "time"),
    "t_stance": ("PHASE_TIMING", "TStance", "time"),
    "phi_td": ("LEG_COMMAND", "PhiTd", "angle"),
    "zeta_td": ("LEG_COMMAND", "LegLengthTd", "length"),
    "t_stance_prev": ("PHASE_TIMING", "TStance", "time"),
    "phi_td_prev": ("LEG_COMMAND", "PhiTd", "angle"),
    "zeta_td_prev": ("LEG_COMMAND", "LegLengthTd", "length"),
    # what a switch-noise network (estimator.switch_noise) adds from the window before
    "t_flight_prev": ("PHASE_TIMING", "TFlight", "time"),
    "t_stance_prev2": ("PHASE_TIMING", "TStance", "time"),
    "phi_td_prev2": ("LEG_COMMAND", "PhiTd", "angle"),
    "zeta_td_prev2": ("LEG_COMMAND", "LegLengthTd", "length"),
}
OUTPUT_KINDS = ("speed", "length", "speed", "length")
# A consistency check's one output: its residual in the raw unit of a duration (microseconds).
CHECK_OUTPUT_SIGNAL = (("PHASE_TIMING", "TStance"), "time")

# Calibration: activations seen on these inputs, times HEADROOM, map to the int16 limit.
HEADROOM = 1.25
CALIB_SAMPLES = 20000
CALIB_SEED = 0
# Fewer significant bits than this in a layer's largest weight means the format cannot hold it.
MIN_WEIGHT_BITS = 8


class RawRangeError(ValueError):
    """A feature value the bus cannot carry; ``row`` is its 0-based row."""

    def __init__(self, row: int, what: str) -> None:
        super().__init__(f"row {row}: {what}")
        self.row, self.what = row, what


class QuantizeError(ValueError):
    """A model the integer format cannot represent; the message names the layer or field."""


@dataclass(frozen=True)
class Robot:
    """The robot the firmware runs on: free leg length L [m] and gravity g [m/s^2]."""

    leg_length: float = 1.0
    gravity: float = G_STANDARD

    def __post_init__(self) -> None:
        for name in ("leg_length", "gravity"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise QuantizeError(f"{name} must be a positive finite number, got {v!r}")


@dataclass(frozen=True)
class FloatLayer:
    weight: np.ndarray  # (n_out, n_in) float64
    bias: np.ndarray  # (n_out,)
    relu: bool


def _signal(frame: str, name: str) -> tuple[float, float]:
    from slipsense.host.protocol import message

    sig = message(frame).get_signal_by_name(name)
    return float(sig.scale), float(sig.offset)


def _nondim_per_si(kind: str, robot: Robot) -> float:
    """Non-dimensional value of one SI unit of this kind of quantity (hil_sim.slip.units)."""
    from slipsense.hil_sim.slip.units import Units

    u = Units(leg_length=robot.leg_length, g=robot.gravity)
    if kind == "time":
        return float(u.time_from_si(1.0))
    if kind == "speed":
        return float(u.speed_from_si(1.0))
    if kind == "length":
        return float(u.length_from_si(1.0))
    if kind == "angle":
        return 1.0
    raise AssertionError(kind)


def input_units(robot: Robot, n_inputs: int) -> tuple[np.ndarray, np.ndarray]:
    """Per raw input (firmware order): (non-dim feature per raw unit, raw signal offset)."""
    scale, offset = [], []
    for name in firmware_order(n_inputs):
        frame, sig, kind = INPUT_SIGNALS[name]
        s, o = _signal(frame, sig)
        scale.append(s * _nondim_per_si(kind, robot))
        offset.append(o * _nondim_per_si(kind, robot))
    return np.array(scale), np.array(offset)


def output_units(robot: Robot, outputs: Sequence[str] = OUTPUTS) -> np.ndarray:
    """Per output: raw units per non-dimensional unit (the DBC output offsets are 0)."""
    units = []
    specs = (zip(OUTPUT_SIGNALS, OUTPUT_KINDS, strict=True) if list(outputs) == list(OUTPUTS)
             else [CHECK_OUTPUT_SIGNAL])
    for (frame, sig), kind in specs:
        s, o = _signal(frame, sig)
        if o != 0.0:
            raise QuantizeError(f"{frame}.{sig} has offset {o}; the output map assumes 0")
        units.append(1.0 / (s * _nondim_per_si(kind, robot)))
    return np.array(units)


def features_to_raw(X: np.ndarray, inputs: Sequence[str], robot: Robot) -> np.ndarray:
    """Physical non-dim features (columns in ``inputs`` order) -> int64 raw inputs in the
    firmware's order, rounded to the nearest raw unit as the bus carries them."""
    n = firmware_input_count(inputs)
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != len(inputs):
        raise ValueError(f"expected (N, {len(inputs)}) features {list(inputs)}, got {X.shape}")
    order = firmware_order(n)
    perm = [list(inputs).index(name) for name in order]
    scale, offset = input_units(robot, n)
    with np.errstate(over="ignore", invalid="ignore"):  # a huge value: refused just below
        raw = np.rint((X[:, perm] - offset) / scale)
    bad = ~np.isfinite(raw) | (raw < INT32_MIN) | (raw > INT32_MAX)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise RawRangeError(int(row), f"{order[col]} = {X[row, perm[col]]} has no int32 raw "
                            "value (the bus cannot carry it)")
    return raw.astype(np.int64)


def raw_to_outputs(out_raw: np.ndarray, robot: Robot) -> np.ndarray:
    """Raw CAN outputs (N, 4) -> non-dimensional (xdot, y, xdot_next, y_next)."""
    return np.asarray(out_raw, dtype=np.float64) / output_units(robot)


def firmware_order(n_inputs: int) -> tuple[str, ...]:
    """The firmware's raw input order of a network with n_inputs raw inputs: an estimator's
    (docs/fixedpoint.md) or, for 11, a switch-noise network's pair of windows."""
    from slipsense.model_export.estimator.switch_noise import PAIR_INPUTS

    return PAIR_INPUTS if n_inputs == len(PAIR_INPUTS) else FEATURES[:n_inputs]


def firmware_input_count(inputs: Sequence[str]) -> int:
    """4, 7 or 11: how many raw inputs a network with these features takes (any order of the
    first four features, of all seven, or of a switch-noise network's eleven); anything else
    is a network the firmware cannot run."""
    names = set(inputs)
    for n in (4, 7, 11):
        if names == set(firmware_order(n)) and len(inputs) == n:
            return n
    raise QuantizeError(
        f"inputs {list(inputs)}: the firmware takes either {list(FEATURES[:4])} or all of "
        f"{list(FEATURES)}"
    )


def float_layers(net: torch.nn.Module) -> list[FloatLayer]:
    """The Linear/ReLU stack of an nn.Sequential as float64 arrays; refuses any other layer."""
    import torch

    if not isinstance(net, torch.nn.Sequential):
        raise QuantizeError(f"the network must be an nn.Sequential, got {type(net).__name__}")
    mods = list(net)
    out: list[FloatLayer] = []
    i = 0
    while i < len(mods):
        m = mods[i]
        if not isinstance(m, torch.nn.Linear):
            raise QuantizeError(
                f"layer {i} is {type(m).__name__}; the firmware runs only Linear layers, each "
                "followed by ReLU except the last"
            )
        relu = i + 1 < len(mods) and isinstance(mods[i + 1], torch.nn.ReLU)
        w = m.weight.detach().double().numpy().copy()
        b = (m.bias.detach().double().numpy().copy() if m.bias is not None
             else np.zeros(w.shape[0]))
        out.append(FloatLayer(w, b, relu))
        i += 2 if relu else 1
    if not out:
        raise QuantizeError("the network has no layers")
    for j, layer in enumerate(out):
        if layer.relu == (j == len(out) - 1):
            raise QuantizeError(
                f"Linear layer {j}: hidden layers must be followed by ReLU and the last must not"
            )
    return out


def to_mult_shift(r: float, bits: int, what: str) -> tuple[int, int]:
    """mult, shift with mult / 2^shift ~= r > 0, mult in [2^(bits-1), 2^bits) where the shift
    range allows, for the most precision."""
    if not (math.isfinite(r) and r > 0):
        raise QuantizeError(f"{what}: scale {r!r} is not a positive finite number")
    m, e = math.frexp(r)  # r = m * 2^e, 0.5 <= m < 1
    shift = bits - e
    if shift > SHIFT_MAX:
        shift = SHIFT_MAX
    if shift < 1:
        raise QuantizeError(f"{what}: scale {r:.6g} is too large for the format (weights overflow)")
    mult = round(r * 2.0**shift)
    if mult >= 2**bits:  # m rounded up to 1.0
        mult, shift = (mult + 1) >> 1, shift - 1
    if mult < 2 ** (bits - 1 - 16):  # under 15 significant bits left
        raise QuantizeError(f"{what}: scale {r:.6g} is too small for the format")
    return int(mult), int(shift)


def _calibration_inputs(lo: np.ndarray, hi: np.ndarray, samples: int, seed: int) -> np.ndarray:
    """Uniform samples of the trained region's box plus its corners (features, card order)."""
    rng = np.random.default_rng(seed)
    X = lo + (hi - lo) * rng.random((samples, lo.size))
    corners = np.array(np.meshgrid(*[[0.0, 1.0]] * lo.size, indexing="ij")).reshape(lo.size, -1).T
    return np.vstack([X, lo + (hi - lo) * corners])


def _preactivations(layers: Sequence[FloatLayer], z: np.ndarray) -> list[np.ndarray]:
    """Each layer's output before its ReLU (where the firmware saturates)."""
    pre = []
    for layer in layers:
        a = z @ layer.weight.T + layer.bias
        pre.append(a)
        z = np.maximum(a, 0.0) if layer.relu else a
    return pre


def _vector(card: Mapping[str, Any], key: str, perm: Sequence[int] | None = None) -> np.ndarray:
    v = np.asarray(card[key], dtype=np.float64)
    return v[list(perm)] if perm is not None else v


def quantize(
    card: Mapping[str, Any],
    layers: Sequence[FloatLayer],
    robot: Robot,
    *,
    per_channel: bool = False,
    calib: np.ndarray | None = None,
    weight_bits: int = 16,
) -> QModel:
    """Quantize a float network with its card's normalization into a ``QModel``.

    ``calib``: extra calibration features (card order), e.g. the training set; the trained
    region's box is always used. ``per_channel`` gives each output row its own weight scale and
    multiplier: the reference can run it, the C descriptor cannot (one mult per layer).
    ``weight_bits`` < 16 keeps only that many bits per weight (int16 storage), to measure what
    int8 weights would cost.
    """
    if not 8 <= weight_bits <= 16:
        raise QuantizeError(f"weight_bits must be 8..16, got {weight_bits}")
    inputs, outputs = list(card["inputs"]), list(card["outputs"])
    n = firmware_input_count(inputs)
    if outputs not in (list(OUTPUTS), list(CHECK_OUTPUTS)):
        raise QuantizeError(f"outputs {card['outputs']}: the firmware sends {list(OUTPUTS)}")
    layers = _checked_copy(card, layers)

    order = firmware_order(n)
    perm = [inputs.index(name) for name in order]  # firmware slot k <- card column perm[k]
    mean, std = _vector(card, "input_mean", perm), _vector(card, "input_std", perm)
    fmin, fmax = _vector(card, "input_min", perm), _vector(card, "input_max", perm)
    omean, ostd = _vector(card, "output_mean"), _vector(card, "output_std")
    layers[0] = FloatLayer(layers[0].weight[:, perm], layers[0].bias, layers[0].relu)
    scale, sig_offset = input_units(robot, n)
    in_offset = _fold_input_offset(layers, mean, std, scale, sig_offset)
    U = output_units(robot, outputs)
    out_offset = _fold_output_offset(layers, omean, ostd, U)

    # Calibration: activation ranges on the region box (and the caller's data).
    X = _calibration_inputs(fmin, fmax, CALIB_SAMPLES, CALIB_SEED)
    if calib is not None:
        X = np.vstack([X, np.asarray(calib, dtype=np.float64)[:, perm]])
    z = (X - mean) / std
    s_in = INT16_MAX / (max(np.abs(z).max(), 1e-12) * HEADROOM)
    slots = input_slots(n)
    in_mult = np.zeros(slots, dtype=np.int64)
    in_shift = np.zeros(slots, dtype=np.int64)
    for k in range(n):
        in_mult[k], in_shift[k] = to_mult_shift(scale[k] * s_in / std[k], 31,
                                                f"input {order[k]}")
    qlayers, s_last = _quantize_layers(layers, _preactivations(layers, z), s_in, n, per_channel,
                                       weight_bits)
    out_mult = np.zeros(N_OUTPUTS, dtype=np.int64)
    out_shift = np.zeros(N_OUTPUTS, dtype=np.int64)
    for k, name in enumerate(outputs):
        out_mult[k], out_shift[k] = to_mult_shift(ostd[k] * U[k] / s_last, 31, f"output {name}")

    def slotted(values: np.ndarray) -> np.ndarray:  # n firmware inputs, padded to the slots
        out = np.zeros(slots, dtype=np.int64)
        out[:n] = values
        return out.astype(np.int32)

    qm = QModel(
        n_inputs=n,
        layers=tuple(qlayers),
        in_offset=slotted(in_offset),
        in_mult=in_mult.astype(np.int32),
        in_shift=in_shift.astype(np.uint8),
        in_min=slotted(np.clip(np.floor((fmin - sig_offset) / scale), INT32_MIN, INT32_MAX)),
        in_max=slotted(np.clip(np.ceil((fmax - sig_offset) / scale), INT32_MIN, INT32_MAX)),
        out_offset=np.pad(out_offset, (0, N_OUTPUTS - len(outputs))).astype(np.int32),
        out_mult=out_mult.astype(np.int32),
        out_shift=out_shift.astype(np.uint8),
    )
    box = state_box(dict(card))
    if box is not None:  # the apex estimate's raw range: outward rounding, as for the inputs
        lo, hi = np.floor(box[0] * U[:2]), np.ceil(box[1] * U[:2])
        qm = replace(qm, state_check=True, state_min=(int(lo[0]), int(lo[1])),
                     state_max=(int(hi[0]), int(hi[1])))
    check_model(qm, n_outputs=len(outputs))
    return qm


def _checked_copy(card: Mapping[str, Any], layers: Sequence[FloatLayer]) -> list[FloatLayer]:
    """A copy of the layers (the folds below change biases), checked against the card."""
    layers = [FloatLayer(ly.weight.copy(), ly.bias.copy(), ly.relu) for ly in layers]
    _check_shapes(card, layers)
    for i, ly in enumerate(layers):
        if not (np.all(np.isfinite(ly.weight)) and np.all(np.isfinite(ly.bias))):
            raise QuantizeError(f"layer {i}: weights or biases are not finite")
    return layers


def _fold_input_offset(layers: list[FloatLayer], mean: np.ndarray, std: np.ndarray,
                       scale: np.ndarray, sig_offset: np.ndarray) -> np.ndarray:
    """Input map raw -> z = (feature - mean) / std with an integer offset in raw units; the
    rounding of that offset is folded into the first layer's bias. Returns the offsets."""
    offset_real = (mean - sig_offset) / scale
    in_offset = np.rint(offset_real)
    if np.any(np.abs(in_offset) > INT32_MAX):
        raise QuantizeError(f"input_mean {mean.tolist()}: raw offsets do not fit int32")
    dz = (offset_real - in_offset) * scale / std  # z = (raw - in_offset) * scale/std - dz
    first = layers[0]
    layers[0] = FloatLayer(first.weight, first.bias - first.weight @ dz, first.relu)
    return in_offset


def _fold_output_offset(layers: list[FloatLayer], omean: np.ndarray, ostd: np.ndarray,
                        U: np.ndarray) -> np.ndarray:
    """Output map raw = (o * ostd + omean) * U with an integer offset; its rounding is folded
    into the last layer's bias. Returns the offsets."""
    out_offset = np.rint(omean * U)
    last = layers[-1]
    layers[-1] = FloatLayer(last.weight, last.bias + (omean * U - out_offset) / (ostd * U), False)
    return out_offset


def _quantize_layers(layers: list[FloatLayer], acts: Sequence[np.ndarray], s_in: float, n: int,
                     per_channel: bool, weight_bits: int) -> tuple[list[QDense], float]:
    """Each dense layer at the scale its calibrated pre-activations need; (layers, last scale).
    The first layer's inputs are padded to an even count (the firmware reads pairs)."""
    qlayers = []
    s_prev = s_in
    n_in_padded = n + (n % 2)
    for i, (ly, a) in enumerate(zip(layers, acts, strict=True)):
        w, b = ly.weight, ly.bias
        if i == 0 and n_in_padded != n:
            w = np.hstack([w, np.zeros((w.shape[0], n_in_padded - n))])
        # Both signs even under a ReLU: the firmware flags any sat16 clip as SATURATED.
        amax = float(np.abs(a).max())
        s_out = INT16_MAX / (max(amax, 1e-12) * HEADROOM)
        qlayers.append(_quantize_dense(w, b, s_prev, s_out, ly.relu, per_channel, f"layer {i}",
                                       2 ** (weight_bits - 1) - 1))
        s_prev = s_out
    return qlayers, s_prev


def _check_shapes(card: Mapping[str, Any], layers: Sequence[FloatLayer]) -> None:
    widths = [len(card["inputs"]), *[int(h) for h in card["hidden"]], len(card["outputs"])]
    if len(layers) != len(widths) - 1:
        raise QuantizeError(
            f"the network has {len(layers)} Linear layers, the card (hidden {card['hidden']}) "
            f"says {len(widths) - 1}"
        )
    for i, ly in enumerate(layers):
        want = (widths[i + 1], widths[i])
        if ly.weight.shape != want or ly.bias.shape != (want[0],):
            raise QuantizeError(
                f"layer {i}: weight {ly.weight.shape} / bias {ly.bias.shape}, the card needs "
                f"weight {want} / bias ({want[0]},)"
            )


def _quantize_dense(
    w: np.ndarray, b: np.ndarray, s_in: float, s_out: float, relu: bool, per_channel: bool,
    what: str, w_limit: int = INT16_MAX,
) -> QDense:
    """One layer: weight scale as large as int16 and the accumulator bound allow."""
    n_out, n_in = w.shape
    # Rounding can add 0.5 to each |W| and to |b|: keep that slack below the bound.
    limit = INT32_MAX - 16384 * n_in - 1
    need = np.abs(b) * s_in + 32768 * np.abs(w).sum(axis=1)  # per row, per unit weight scale
    wmax = np.abs(w).max(axis=1) if per_channel else np.full(n_out, np.abs(w).max())
    with np.errstate(divide="ignore"):
        s_w = np.minimum(np.where(wmax > 0, w_limit / wmax, np.inf),
                         np.where(need > 0, limit / need, np.inf))
    if not per_channel:
        s_w = np.full(n_out, s_w.min())
    s_w = np.where(np.isfinite(s_w), s_w, 1.0)
    wq = np.rint(w * s_w[:, None])
    bq = np.rint(b * s_w * s_in)
    if np.any(np.abs(bq) > INT32_MAX):
        raise QuantizeError(f"{what}: biases overflow int32 (weights overflow the format)")
    # The largest weight of the layer (of each row, per channel) must keep its bits: only the
    # accumulator bound, i.e. a bias too large for its weights, can squeeze it.
    big = np.abs(wq).max(axis=1) if per_channel else np.full(n_out, np.abs(wq).max())
    thin = (wmax > 0) & (big < min(2 ** (MIN_WEIGHT_BITS - 1), (w_limit + 1) // 2))
    if thin.any():
        row = int(np.argmax(thin))
        raise QuantizeError(
            f"{what}: the largest weight keeps only {int(big[row]).bit_length()} bits under the "
            "no-overflow bound (a bias too large for the weights: weights overflow the format)"
        )
    mults = [to_mult_shift(s_out / (s_w[o] * s_in), 31, f"{what} requantization")
             for o in (range(n_out) if per_channel else [0])]
    mult: Any
    if per_channel:
        mult = np.array([m for m, _ in mults], dtype=np.int64)
        shifts = np.array([s for _, s in mults], dtype=np.int64)
        shift: Any = shifts
    else:
        mult, shift = mults[0]
    return QDense(weights=wq.astype(np.int16), bias=bq.astype(np.int32), mult=mult, shift=shift,
                  relu=relu)


def loaded_layers(model: Any) -> list[FloatLayer]:
    """A LoadedModel's Linear/ReLU stack from its stored weights (no torch needed)."""
    pairs = model.layers()
    return [FloatLayer(w, b, i + 1 < len(pairs)) for i, (w, b) in enumerate(pairs)]


def quantize_loaded(model: Any, robot: Robot, **kwargs: Any) -> QModel:
    """Quantize a ``slipsense.model_export.estimator.card.LoadedModel``, with its consistency
    check (the limit in microseconds, rounded down: never looser), its self-calibration network
    and its two-window limit (the card's "innovation" entry, in y raw units, rounded down) when
    it has them."""
    q = quantize(model.card, loaded_layers(model), robot, **kwargs)
    kwargs.pop("calib", None)  # the main model's calibration inputs are not the others'
    per_us = input_units(robot, 2)[0][1]  # non-dimensional time per raw microsecond
    check = getattr(model, "check", None)
    if check is not None:
        qc = quantize(check.card, loaded_layers(check), robot, **kwargs)
        limit_us = int(math.floor(float(check.card["limit"]) / per_us))
        if not 0 <= limit_us <= INT32_MAX:
            raise QuantizeError(f"consistency limit {check.card['limit']} does not fit the "
                                "format")
        q = replace(q, check=qc, check_limit_us=limit_us)
    selfcal = getattr(model, "selfcal", None)
    if selfcal is not None:
        qs = quantize(selfcal.card, loaded_layers(selfcal), robot, **kwargs)
        q = replace(q, selfcal=qs, **_selfcal_fields(selfcal.card, per_us),
                    selfcal_corner_raw=_selfcal_corner(selfcal.card, robot))
    innovation = model.card.get("innovation")
    if innovation is not None:
        q = replace(q, **innovation_fields(innovation, robot))
    noise = getattr(model, "switch_noise", None)
    if noise is not None:
        qn = quantize(noise.card, loaded_layers(noise), robot, **kwargs)
        q = replace(q, noise=qn, noise_scale_q16=noise_scale_q16(noise.card, robot))
    check_model(q)
    return q


def noise_scale_q16(entry: Mapping[str, Any], robot: Robot) -> int:
    """The switch-noise scale (innovation per residual, non-dimensional) from microseconds of
    residual to y raw units, Q16: what the node multiplies |residual| by."""
    per_us = input_units(robot, 2)[0][1]
    v = float(entry["scale"]) * per_us * float(output_units(robot)[1]) * 65536
    if not (math.isfinite(v) and 1 <= round(v) <= INT32_MAX):
        raise QuantizeError(f"switch-noise scale {entry['scale']!r} is {v:.3g} in Q16 y raw "
                            "units per microsecond: outside 1..2^31-1 (check the leg length)")
    return round(v)


def innovation_fields(entry: Mapping[str, Any], robot: Robot) -> dict[str, int]:
    """The card's two-window check (non-dimensional y = y / L) in the raw unit of the Y signals
    (APEX_ESTIMATE.Y, APEX_PREDICTION.YNext: 0.0001 m): the limit and the floor rounded down
    (never looser), the gain in Q8 and the rate shift."""
    fields = {"innovation_limit_raw": _raw_y(entry.get("limit"), "limit", robot)}
    if entry.get("floor") is not None:
        fields["innovation_floor_raw"] = _raw_y(entry["floor"], "floor", robot)
        try:
            fields["innovation_gain_q8"] = round(float(entry["gain"]) * 256)
            fields["innovation_rate_shift"] = int(entry["rate_shift"])
        except (KeyError, TypeError, ValueError):
            raise QuantizeError(f"the two-window check ('innovation') has a floor without a "
                                f"numeric 'gain' and 'rate_shift': {entry!r}") from None
    return fields


def _raw_y(value: Any, what: str, robot: Robot) -> int:
    try:
        limit = float(value)
    except (TypeError, ValueError):
        raise QuantizeError(f"the two-window check ('innovation') has no numeric '{what}': "
                            f"{value!r}") from None
    v = limit * float(output_units(robot)[1])  # output 1's raw units per non-dimensional y
    if not (math.isfinite(v) and 0 <= v < INT32_MAX + 1):
        raise QuantizeError(f"two-window {what} {limit!r} does not fit the format (0..2^31-1 "
                            "raw units of 0.0001 m)")
    if v < 1:  # 0 would switch the check off
        raise QuantizeError(f"two-window {what} {limit!r} is below one raw unit (0.0001 m) at "
                            f"L = {robot.leg_length!r} m: the node cannot hold it")
    return math.floor(v)


def _selfcal_corner(sc: Mapping[str, Any], robot: Robot) -> tuple[int, int]:
    """The card's learn_corner (x', y; non-dimensional) in Xdot and Y raw units, (0, 0) without
    one."""
    corner = sc.get("learn_corner")
    if corner is None:
        return (0, 0)
    raw = [int(round(float(v) * float(u))) for v, u in zip(corner, output_units(robot)[:2],
                                                            strict=True)]
    (_, xdot_max), (_, y_max) = output_raw_ranges()[:2]
    if not (1 <= raw[0] <= xdot_max and 1 <= raw[1] <= y_max):
        raise QuantizeError(f"self-calibration learn_corner {list(corner)} is {raw} raw: "
                            f"outside 1..{xdot_max} (Xdot) / 1..{y_max} (Y)")
    return (raw[0], raw[1])


def _selfcal_fields(sc: Mapping[str, Any], per_us: float) -> dict[str, int]:
    """The QModel's self-calibration constants in microseconds: the clip rounded down, never
    looser."""
    clip_us = int(math.floor(float(sc["clip"]) / per_us))
    noise_us = int(round(float(sc["noise"]) / per_us))
    deadband_us = int(round(float(sc.get("deadband", 0.0)) / per_us))
    if (not 1 <= clip_us <= INT16_MAX or not 0 <= noise_us <= INT16_MAX
            or not 0 <= deadband_us <= INT16_MAX):
        raise QuantizeError(f"self-calibration clip {clip_us} us, noise {noise_us} us or "
                            f"deadband {deadband_us} us does not fit the format (1..32767 / "
                            "0..32767 / 0..32767 us): check the leg length")
    return {"selfcal_window": int(sc["window"]), "selfcal_clip_us": clip_us,
            "selfcal_noise_us": noise_us, "selfcal_deadband_us": deadband_us}
