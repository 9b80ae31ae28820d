"""The C exporter: a quantized model -> model_<name>.c/.h for the firmware, plus golden vectors.

Same model in, same bytes out: the files hold no timestamps or paths, only the card's fields and
the integers. Everything is rendered and checked in memory first; a model the firmware cannot run
raises ExportError and nothing is written.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from slipsense.binaries import checkout_root
from slipsense.model_export.estimator.features import (
    FEATURE_DEFINITIONS,
    FEATURES,
    OUTPUT_DEFINITIONS,
    OUTPUTS,
)
from slipsense.model_export.estimator.robot import robot_of
from slipsense.model_export.estimator.selfcal import LEARNED_BIAS_FLOOR
from slipsense.model_export.fixedpoint.qref import (
    INT32_MAX,
    INT32_MIN,
    QModel,
    check_model,
    infer,
)
from slipsense.model_export.fixedpoint.quantize import (
    QuantizeError,
    Robot,
    features_to_raw,
    firmware_order,
    quantize_loaded,
)

# The engine limits come from the firmware source: exporting needs the checkout.
MLP_HEADER = (checkout_root() or Path("firmware/..")) / "firmware" / "core" / "include" / "ss_mlp.h"
GOLDEN_COUNT = 1000
GOLDEN_SEED = 20261214
NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")


class ExportError(ValueError):
    """A model the firmware cannot run, or bad export options; nothing was written."""


@dataclass(frozen=True)
class ExportFiles:
    """The rendered files, by file name."""

    files: dict[str, bytes]

    def write(self, out_dir: Path) -> list[Path]:
        """Write the files as one set (slipsense.outputs.output_set: every file complete on
        disk before any replaces the old one) and return the paths."""
        from slipsense.outputs import output_set

        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        return output_set({out_dir / name: data for name, data in self.files.items()})


def header_limits(header: Path = MLP_HEADER) -> dict[str, int]:
    """SS_MLP_MAX_WIDTH / _MAX_LAYERS / _MAX_INPUTS / _INPUT_SLOTS from ss_mlp.h (the engine's
    own limits)."""
    try:
        text = header.read_text(encoding="utf-8")
    except OSError as exc:
        raise ExportError(f"{header}: cannot read the engine header ({exc.strerror})") from None
    limits = {}
    for key in ("SS_MLP_MAX_WIDTH", "SS_MLP_MAX_LAYERS", "SS_MLP_MAX_INPUTS", "SS_MLP_INPUT_SLOTS"):
        m = re.search(rf"^\s*#define\s+{key}\s+\(?(\d+)[uU]?\)?", text, re.MULTILINE)
        if not m:
            raise ExportError(f"{header}: no #define {key}")
        limits[key] = int(m.group(1))
    return limits


def check_runnable(q: QModel, limits: Mapping[str, int]) -> None:
    """Refuse what the firmware's engine cannot run (its header's limits, one mult per layer)."""
    if q.noise is not None and q.noise.n_inputs > limits["SS_MLP_INPUT_SLOTS"]:
        raise ExportError(f"switch-noise network: {q.noise.n_inputs} inputs; the engine's "
                          f"descriptors hold {limits['SS_MLP_INPUT_SLOTS']}")
    if q.n_inputs > limits["SS_MLP_MAX_INPUTS"]:
        raise ExportError(
            f"{q.n_inputs} inputs; the engine takes at most {limits['SS_MLP_MAX_INPUTS']}"
        )
    if len(q.layers) > limits["SS_MLP_MAX_LAYERS"]:
        raise ExportError(
            f"{len(q.layers)} layers; the engine runs at most {limits['SS_MLP_MAX_LAYERS']}"
        )
    for i, layer in enumerate(q.layers):
        if layer.per_channel:
            raise ExportError(f"layer {i}: per-channel requantization; ss_dense_t has one mult")
    try:
        check_model(q, max_width=limits["SS_MLP_MAX_WIDTH"])
    except ValueError as exc:
        raise ExportError(str(exc)) from None


def golden_inputs(q: QModel, count: int = GOLDEN_COUNT, seed: int = GOLDEN_SEED) -> np.ndarray:
    """Raw input vectors that exercise the whole arithmetic: the region's edges and just past
    them, the int32 extremes, values inside the region, around it (out of region, saturating)
    and anywhere in int32. Deterministic for a seed."""
    n = q.n_inputs
    rng = np.random.default_rng(seed)
    lo, hi = q.in_min[:n].astype(np.int64), q.in_max[:n].astype(np.int64)
    edges = np.array([INT32_MIN, -1, 0, 1, INT32_MAX], dtype=np.int64)
    special = [np.full(n, v) for v in edges]
    special += [lo, hi, np.maximum(lo - 1, INT32_MIN), np.minimum(hi + 1, INT32_MAX)]
    for k in range(n):  # one input at an extreme, the others mid-region
        for v in (INT32_MIN, INT32_MAX, lo[k] - 1, hi[k] + 1):
            row = (lo + hi) // 2
            row[k] = np.clip(v, INT32_MIN, INT32_MAX)
            special.append(row)
    special_arr = np.array(special, dtype=np.int64)
    rest = max(count - len(special_arr), 0)
    parts = [special_arr[:count]]
    span = np.maximum(hi - lo, 1)
    n_in, n_wide = rest // 2, rest // 4
    n_any = rest - n_in - n_wide
    parts.append(lo + (rng.random((n_in, n)) * (span + 1)).astype(np.int64).clip(0, span))
    wide_lo, wide_hi = lo - 4 * span, hi + 4 * span
    parts.append(rng.integers(np.maximum(wide_lo, INT32_MIN), np.minimum(wide_hi, INT32_MAX),
                              size=(n_wide, n), endpoint=True))
    parts.append(rng.integers(INT32_MIN, INT32_MAX, size=(n_any, n), endpoint=True))
    return np.vstack(parts).astype(np.int64)


CORNER_STRIDES = 20  # strides of each learn-corner gait in selfcal_golden_runs


def selfcal_golden_runs(model: Any, robot: Robot, n_runs: int = 120, n_strides: int = 60,
                        seed: int = GOLDEN_SEED) -> tuple[np.ndarray, np.ndarray]:
    """Raw strides for the self-calibration's bit-exact checks: (raw (N, 7), run id (N,)).

    Long runs of three controller families through switches with their own bias (so the filter
    moves), steady gaits in the card's learn corner through a biased switch (which must not teach
    the filter), then as many hostile runs made from the first family's strides: bias jumps of
    every size (beyond the clip too), int32 extremes and values far outside the trained region."""
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.hil_sim.slip.units import Units
    from slipsense.model_export.estimator.features import with_timing_bias
    from slipsense.model_export.estimator.selfcal import outside_corner
    from slipsense.model_export.estimator.selfcal_deadband import model_gait_windows
    from slipsense.model_export.report.selfcal import biased_runs

    params = SlipParams(**model.card["params"])
    raws, ids, next_id = [], [], 0
    for k, fam in enumerate(("er", "raibert", "deadbeat_noise")):
        runs = biased_runs(params, fam, n_runs, n_strides, seed=seed + k)
        raws.append(features_to_raw(runs.X, model.inputs, robot))
        ids.append(runs.runs.run + next_id)
        next_id += runs.runs.n_runs
    selfcal = getattr(model, "selfcal", None)
    corner = None if selfcal is None else selfcal.card.get("learn_corner")
    if corner is not None:  # 20 strides of each corner gait, 0.6 ms of bias
        apexes, X = model_gait_windows(model, grid=(22, 21))
        X = np.repeat(X[~outside_corner(apexes, corner)], CORNER_STRIDES, axis=0)
        bias = float(Units(leg_length=robot.leg_length, g=robot.gravity).time_from_si(600e-6))
        raws.append(features_to_raw(with_timing_bias(X, model.inputs, bias), model.inputs, robot))
        ids.append(next_id + np.arange(len(X)) // CORNER_STRIDES)
        next_id += len(X) // CORNER_STRIDES
    rng = np.random.default_rng(seed)
    hostile = raws[0].copy()
    jump = rng.integers(-6000, 6000, len(hostile))
    hostile[:, 0] += jump
    hostile[:, [1, 4]] -= jump[:, None]
    wild = rng.random(len(hostile)) < 0.1
    hostile[wild, 0] = rng.integers(INT32_MIN, INT32_MAX, wild.sum())
    hostile[rng.random(len(hostile)) < 0.02, 1] = INT32_MAX
    hostile[rng.random(len(hostile)) < 0.02, 4] = INT32_MIN
    raws.append(hostile)
    ids.append(next_id + np.arange(len(hostile)) // 50)
    return np.vstack(raws).astype(np.int64), np.concatenate(ids).astype(np.int64)


def golden_csv(q: QModel, raw: np.ndarray) -> bytes:
    out, status = infer(q, raw)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*FEATURES[: q.n_inputs], *(f"{o}_raw" for o in OUTPUTS), "status"])
    for r, o, s in zip(raw.tolist(), out.tolist(), status.tolist(), strict=True):
        w.writerow([*r, *o, s])
    return buf.getvalue().encode()


def _comment_safe(text: str) -> str:
    """Text that cannot end (or nest) a C comment, on one line: what a card says goes into the
    generated C only through here."""
    return " ".join(str(text).replace("*/", "* /").replace("/*", "/ *").split())


def _wrap(text: str) -> list[str]:
    """A comment item wrapped to 100 columns."""
    return textwrap.wrap(_comment_safe(text), 96, initial_indent=" *   ",
                         subsequent_indent=" *       ", break_on_hyphens=False)


def _c_array(ctype: str, name: str, values: np.ndarray, per_line: int, align: str = "") -> str:
    flat = [int(v) for v in np.asarray(values).ravel()]
    lines = []
    for i in range(0, len(flat), per_line):
        lines.append("    " + ", ".join(f"{v:d}" for v in flat[i : i + per_line]) + ",")
    dims = " * ".join(str(d) for d in np.shape(values))
    return f"static const {align}{ctype} {name}[{dims}] = {{\n" + "\n".join(lines) + "\n};\n"


def _init(values: np.ndarray) -> str:
    return "{" + ", ".join(str(int(v)) for v in values) + "}"


def _network_c(q: QModel, sym: str, robot: Robot, static: bool,
               check: tuple[str, int] | None = None, selfcal: str | None = None,
               noise: str | None = None) -> list[str]:
    """The arrays and the ss_model_t of one network; `check`: (symbol, limit_us) of its check,
    `selfcal`, `noise`: the symbols of its self-calibration and switch-noise networks."""
    body = []
    layer_inits = []
    for i, layer in enumerate(q.layers):
        wname, bname = f"{sym}_l{i}_weights", f"{sym}_l{i}_bias"
        body.append(
            f"/* layer {i}: {layer.n_in} -> {layer.n_out}{', ReLU' if layer.relu else ''}; "
            f"requantization {int(layer.mult)} / 2^{int(layer.shift)} */"
        )
        # Word-aligned weights take the M4 kernel's LDRD path (ss_mlp.h).
        body.append(_c_array("int16_t", wname, layer.weights, min(layer.n_in, 8), "_Alignas(4) "))
        body.append(_c_array("int32_t", bname, layer.bias, 8))
        layer_inits.append(
            f"    {{{layer.n_in}u, {layer.n_out}u, {wname}, {bname}, {int(layer.mult)}, "
            f"{int(layer.shift)}u, {int(layer.relu)}u}},"
        )
    body.append(f"static const ss_dense_t {sym}_layers[{len(q.layers)}] = {{")
    body += layer_inits
    body.append("};\n")
    n = q.n_inputs
    body += [
        f"/* Raw inputs {', '.join(firmware_order(n))}",
        f" * (us, 1e-4 rad, 1e-4 m); L = {robot.leg_length!r} m, g = {robot.gravity!r} m/s^2 "
        "folded into in_mult/in_shift. */",
        f"{'static ' if static else ''}const ss_model_t {sym} = {{",
        f"    .model_id = 0x{q.model_id:04X}u,",
        f"    .n_inputs = {n}u,",
        f"    .n_layers = {len(q.layers)}u,",
        f"    .layers = {sym}_layers,",
        f"    .in_offset = {_init(q.in_offset)},",
        f"    .in_mult = {_init(q.in_mult)},",
        f"    .in_shift = {_init(q.in_shift)},",
        f"    .in_min = {_init(q.in_min)},",
        f"    .in_max = {_init(q.in_max)},",
        f"    .out_offset = {_init(q.out_offset)},",
        f"    .out_mult = {_init(q.out_mult)},",
        f"    .out_shift = {_init(q.out_shift)},",
    ]
    if q.state_check:
        body += ["    /* the apex estimate's trained state range (Xdot 0.001 m/s, Y 0.0001 m) */",
                 "    .state_check = 1u,",
                 f"    .state_min = {_init(np.asarray(q.state_min))},",
                 f"    .state_max = {_init(np.asarray(q.state_max))},"]
    if check is not None:
        body += [f"    .check = &{check[0]},", f"    .check_limit_us = {check[1]},"]
    if q.innovation_limit_raw > 0:
        body += ["    /* two-window check: |y - previous y_next| above this (Y 0.0001 m) sets "
                 "INCONSISTENT */",
                 f"    .innovation_limit_raw = {q.innovation_limit_raw},"]
    if q.innovation_floor_raw > 0:
        body += ["    /* learned from the switch: gain x mean |d|, no lower than the floor */",
                 f"    .innovation_floor_raw = {q.innovation_floor_raw},",
                 f"    .innovation_gain_q8 = {q.innovation_gain_q8}u,",
                 f"    .innovation_rate_shift = {q.innovation_rate_shift}u,"]
    if selfcal is not None:
        body += [f"    .selfcal_net = &{selfcal},",
                 f"    .selfcal_window = {q.selfcal_window}u,",
                 f"    .selfcal_clip_us = {q.selfcal_clip_us},",
                 f"    .selfcal_noise_us = {q.selfcal_noise_us},"]
        if q.selfcal_deadband_us > 0:
            body.append(f"    .selfcal_deadband_us = {q.selfcal_deadband_us},")
        if any(q.selfcal_corner_raw):
            body += ["    /* an estimate below both (Xdot, Y raw) does not teach the filter */",
                     f"    .selfcal_corner_raw = {{{q.selfcal_corner_raw[0]}, "
                     f"{q.selfcal_corner_raw[1]}}},"]
    if noise is not None:
        body += ["    /* switch-noise network: |residual| x this / 2^16 teaches the learned "
                 "two-window limit */",
                 f"    .noise_net = &{noise},",
                 f"    .noise_scale_q16 = {q.noise_scale_q16}u,"]
    body.append("};")
    return body


def render_c(q: QModel, name: str, card: Mapping[str, Any], robot: Robot, command: str) -> str:
    sym = f"ss_model_{name}"
    head = [
        f"/* model_{name}.c: the fixed-point network \"{_comment_safe(card['name'])}\" for the",
        " * slipsense firmware (docs/fixedpoint.md). Generated, do not edit; regenerate with",
        f" *   {_comment_safe(command)}",
        f" * Card version {_comment_safe(card.get('version', '?'))}, code "
        f"{_comment_safe(card.get('code_version', '?'))}, weights sha256",
        f" * {card.get('weights_sha256', '?')}. */",
        f'#include "model_{name}.h"',
        "",
    ]
    body: list[str] = []
    check = None
    if q.check is not None:
        target = _comment_safe(card.get("consistency", {}).get("target", "?"))
        body.append(f"/* The consistency check: the residual of {target} in microseconds; "
                    f"|residual| > {q.check_limit_us} us sets INCONSISTENT. */")
        body += _network_c(q.check, f"{sym}_check", robot, static=True)
        body.append("")
        check = (f"{sym}_check", q.check_limit_us)
    subs: dict[str, str | None] = {}
    for key, net, what in (
        ("selfcal", q.selfcal, "The self-calibration network: the timing-bias sum left in its "
         "inputs, in microseconds (ss_selfcal.h)."),
        ("noise", q.noise, "The switch-noise network: the residual of two consecutive windows "
         "that no ground step moves, in microseconds (ss_innovation.h)."),
    ):
        subs[key] = None
        if net is not None:
            body.append(f"/* {what} */")
            body += _network_c(net, f"{sym}_{key}", robot, static=True)
            body.append("")
            subs[key] = f"{sym}_{key}"
    body += _network_c(q, sym, robot, static=False, check=check, selfcal=subs["selfcal"],
                       noise=subs["noise"])
    return "\n".join(head + body) + "\n"


def bias_floor_us(robot: Robot) -> int:
    """The learned timing-bias sum below which no contact switch lies, in this robot's
    microseconds (LEARNED_BIAS_FLOOR, non-dimensional, times sqrt(L/g)), to the nearest us:
    -200 at L = 1 m, g = 9.81. The node's config takes it (ss_app_config_t.timing_bias_floor_us)
    and sets TIMING_BIAS.Implausible below it."""
    return round(LEARNED_BIAS_FLOOR * math.sqrt(robot.leg_length / robot.gravity) * 1e6)


def render_h(q: QModel, name: str, card: Mapping[str, Any], robot: Robot) -> str:
    up = f"SS_MODEL_{name.upper()}"
    guard = f"MODEL_{name.upper()}_H"
    params = card.get("params", {}) or {}
    made_for = replace(robot_of(card).robot, leg_length_m=float(robot.leg_length),
                       gravity=float(robot.gravity))
    lines = [
        f"/* model_{name}.h: the exported network \"{_comment_safe(card['name'])}\" and its",
        " * model card constants.",
        " * Generated by `slipsense export`, do not edit. Non-dimensional quantities: lengths / L,",
        " * time * sqrt(g/L), speeds / sqrt(g*L). */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        '#include "ss_mlp.h"',
        "",
        f"#define {up}_ID 0x{q.model_id:04X}u",
        f"#define {up}_N_INPUTS {q.n_inputs}u",
        f"#define {up}_LEG_LENGTH_M {float(robot.leg_length)!r} /* robot leg length L */",
        f"#define {up}_GRAVITY_MPS2 {float(robot.gravity)!r}",
        f"#define {up}_ROBOT_HASH 0x{made_for.robot_hash():04X}u /* NODE_IDENTITY.RobotHash: "
        f"{_comment_safe(made_for.describe())} */",
    ]
    if q.check is not None:
        target = card.get("consistency", {}).get("target", "?")
        lines.append(f"#define {up}_CHECK_LIMIT_US {q.check_limit_us} /* consistency check on "
                     f"{_comment_safe(target)} */")
    if q.selfcal is not None and q.selfcal_window > 0:
        lines.append(f"#define {up}_BIAS_FLOOR_US {bias_floor_us(robot)} /* us, TIMING_BIAS."
                     "Implausible: a learned bias sum below this is no switch's (-0.2 ms at "
                     "L = 1 m, scaled with sqrt(L/g)) */")
    if q.innovation_limit_raw > 0:
        lines.append(f"#define {up}_INNOVATION_LIMIT_RAW {q.innovation_limit_raw} /* two-window "
                     "check: |y - previous y_next|, Y raw units (0.0001 m) */")
    if q.innovation_floor_raw > 0:
        lines.append(f"#define {up}_INNOVATION_FLOOR_RAW {q.innovation_floor_raw} /* the lowest "
                     "limit the node learns */")
    for key in sorted(params):
        value = params[key]
        if isinstance(value, int | float) and not isinstance(value, bool):
            macro = re.sub(r"[^A-Z0-9_]", "_", str(key).upper())
            lines.append(f"#define {up}_{macro} {float(value)!r} /* SLIP params."
                         f"{_comment_safe(key)} */")
    lines.append("")
    lines.append("/* Inputs (card order):")
    for k, feat in enumerate(card["inputs"]):
        lo, hi = card["input_min"][k], card["input_max"][k]
        lines += _wrap(f"{feat} in [{lo!r}, {hi!r}]: {FEATURE_DEFINITIONS[feat]}")
    lines.append(" * Outputs (CAN raw: Xdot 0.001 m/s, Y 0.0001 m):")
    for out in OUTPUTS:
        lines += _wrap(f"{out}: {OUTPUT_DEFINITIONS[out]}")
    ranges = card.get("ranges")
    if ranges:
        lines.append(" * Training ranges:")
        items = ranges.items() if isinstance(ranges, Mapping) else [("ranges", ranges)]
        for key, value in sorted(items):
            lines += _wrap(f"{key} = {json.dumps(value, sort_keys=True)}")
    lines += [" */", "", f"extern const ss_model_t ss_model_{name};", "", f"#endif /* {guard} */"]
    return "\n".join(lines) + "\n"


def export_command(model_name: str, name: str, robot: Robot) -> str:
    """The regenerate line written into the C file: no paths, so the bytes depend on the model
    and the options only."""
    cmd = f"slipsense export --model {model_name} --out <this directory> --name {name}"
    if robot != Robot():
        cmd += f" --leg-length {robot.leg_length!r} --gravity {robot.gravity!r}"
    return cmd


def render(
    q: QModel,
    name: str,
    card: Mapping[str, Any],
    robot: Robot,
    command: str,
    golden_count: int = GOLDEN_COUNT,
    limits: Mapping[str, int] | None = None,
) -> ExportFiles:
    """All files of one export, checked; raises ExportError before anything exists on disk."""
    if not NAME_RE.match(name):
        raise ExportError(f"--name {name!r}: use a C identifier in lower case (a-z, 0-9, _)")
    if golden_count < 1:
        raise ExportError(f"--golden {golden_count}: need at least one vector")
    check_runnable(q, limits if limits is not None else header_limits())
    raw = golden_inputs(q, golden_count)
    return ExportFiles({
        f"model_{name}.c": render_c(q, name, card, robot, command).encode(),
        f"model_{name}.h": render_h(q, name, card, robot).encode(),
        f"golden_{name}.csv": golden_csv(q, raw),
    })


def export_model(
    model: Any,
    out_dir: Path,
    name: str | None = None,
    robot: Robot | None = None,
    *,
    golden_count: int = GOLDEN_COUNT,
) -> list[Path]:
    """Quantize a LoadedModel and write model_<name>.c/.h and golden_<name>.csv into out_dir."""
    robot = robot or Robot()
    name = name or str(model.card["name"])
    try:
        q = quantize_loaded(model, robot)
    except QuantizeError as exc:
        raise ExportError(str(exc)) from None
    command = export_command(str(model.card["name"]), name, robot)
    files = render(q, name, model.card, robot, command, golden_count)
    return files.write(out_dir)
