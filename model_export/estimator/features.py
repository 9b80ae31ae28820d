"""The estimator's inputs and outputs: names, definitions and how they come from switch edges.

One place for these facts: the dataset, training, the model card, the estimate CLI and the
exporter all use the names and order defined here (the firmware's raw input order in
docs/fixedpoint.md is the same order).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

# Inputs, in the firmware's order. A four-input model uses the first four, a history model all.
FEATURES: tuple[str, ...] = (
    "t_flight",
    "t_stance",
    "phi_td",
    "zeta_td",
    "t_stance_prev",
    "phi_td_prev",
    "zeta_td_prev",
)
FOUR_INPUTS: tuple[str, ...] = FEATURES[:4]
HISTORY_INPUTS: tuple[str, ...] = FEATURES

FEATURE_DEFINITIONS: dict[str, str] = {
    "t_flight": "T_f,i = t_td,i - t_lo,i-1: measured flight that holds apex i (ascent after "
    "stance i-1 plus descent), non-dimensional time (t * sqrt(g/L))",
    "t_stance": "T_s,i = t_lo,i - t_td,i: measured stance i, non-dimensional time",
    "phi_td": "phi_i: commanded leg angle at touchdown i, rad, from the ground's +x axis, CCW",
    "zeta_td": "zeta_i: commanded (preloaded) leg length at touchdown i, leg length / L",
    "t_stance_prev": "T_s,i-1 = t_lo,i-1 - t_td,i-1: measured stance i-1, non-dimensional time",
    "phi_td_prev": "phi_i-1: commanded leg angle at touchdown i-1, rad",
    "zeta_td_prev": "zeta_i-1: commanded leg length at touchdown i-1, leg length / L",
}

OUTPUTS: tuple[str, ...] = ("xdot", "y", "xdot_next", "y_next")
OUTPUT_DEFINITIONS: dict[str, str] = {
    "xdot": "x'_i: horizontal speed at apex i (before touchdown i), speed / sqrt(g*L)",
    "y": "y_i: height of apex i above the ground datum, length / L",
    "xdot_next": "x'_i+1: horizontal speed at apex i+1 (after liftoff i), speed / sqrt(g*L)",
    "y_next": "y_i+1: height of apex i+1, length / L",
}


# A switch's timing bias: touchdown seen b_td late and liftoff b_lo early. Only the sum
# b = b_td + b_lo moves the durations: every measured flight is b longer, every measured stance b
# shorter. TIMING_BIAS_SIGNS[name] * b is what the bias adds to that input.
TIMING_BIAS_SIGNS: dict[str, float] = {"t_flight": 1.0, "t_stance": -1.0, "t_stance_prev": -1.0}

# The consistency check: the history inputs over-determine apex i (three durations for two
# unknowns), so the inputs hold one residual. The check's one output measures it along its target:
# "timing_bias", the bias sum b the durations hold (then it also drives the self-calibration,
# estimator.selfcal), or one input's measured value minus the value the other six imply.
CHECK_TARGETS: tuple[str, ...] = ("timing_bias", "t_stance_prev", "t_flight", "t_stance")
CHECK_OUTPUTS: tuple[str, ...] = ("residual",)
CHECK_OUTPUT_DEFINITIONS: dict[str, str] = {
    "timing_bias": "residual: the timing-bias sum the history inputs hold (measured flights "
    "minus true ones, true stances minus measured ones) on a flat-ground damped SLIP, "
    "non-dimensional time",
    "input": "residual: the check target's measured value minus the value the other six history "
    "inputs imply on a flat-ground damped SLIP, non-dimensional time",
}


def check_output_definition(target: str) -> str:
    """What a check's residual means, for its card."""
    return CHECK_OUTPUT_DEFINITIONS["timing_bias" if target == "timing_bias" else "input"]


def check_direction(target: str, names: Sequence[str]) -> np.ndarray:
    """How a check target moves each input: the timing bias moves the three durations, an input
    target only itself. (len(names),) array of signs."""
    if target == "timing_bias":
        return np.array([TIMING_BIAS_SIGNS.get(n, 0.0) for n in names])
    return np.array([1.0 if n == target else 0.0 for n in names])


def with_timing_bias(X: np.ndarray, names: Sequence[str], bias: np.ndarray | float) -> np.ndarray:
    """X (N, len(names)) as a switch with timing-bias sum `bias` (per row or one value) would
    measure it; a negative bias removes one."""
    X = np.array(X, dtype=np.float64, copy=True)
    X += np.multiply.outer(np.broadcast_to(np.asarray(bias, dtype=np.float64), X.shape[:1]),
                           check_direction("timing_bias", names))
    return X


def check_inputs(names: Sequence[str]) -> tuple[str, ...]:
    """Validate an ordered input list: known feature names, no repeats."""
    names = tuple(names)
    if not names:
        raise ValueError("a model needs at least one input")
    unknown = [n for n in names if n not in FEATURES]
    if unknown:
        raise ValueError(f"unknown input feature(s) {unknown}; known: {list(FEATURES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"repeated input feature in {list(names)}")
    return names


def window_features(
    t_td: np.ndarray,
    t_lo: np.ndarray,
    phi_td: np.ndarray,
    zeta_td: np.ndarray,
) -> dict[str, np.ndarray]:
    """All features of stride i from a two-stride window of (measured) edges and commands.

    Each argument has shape (N, 2): column 0 is stride i-1, column 1 stride i. Edge times are
    the switch's touchdown/liftoff times (already passed through the sensor model); the
    durations come from slipsense.hil_sim.slip.sensor.phase_durations (docs/architecture.md).
    """
    t_td, t_lo, phi_td, zeta_td = (
        np.asarray(a, dtype=np.float64) for a in (t_td, t_lo, phi_td, zeta_td)
    )
    for name, a in (("t_td", t_td), ("t_lo", t_lo), ("phi_td", phi_td), ("zeta_td", zeta_td)):
        if a.ndim != 2 or a.shape[1] != 2:
            raise ValueError(f"{name}: expected shape (N, 2), got {a.shape}")
    from slipsense.hil_sim.slip.sensor import phase_durations  # the one definition of T_f and T_s

    t_f, t_s = phase_durations(t_td, t_lo)
    return {
        "t_flight": t_f[:, 1],
        "t_stance": t_s[:, 1],
        "phi_td": phi_td[:, 1],
        "zeta_td": zeta_td[:, 1],
        "t_stance_prev": t_s[:, 0],
        "phi_td_prev": phi_td[:, 0],
        "zeta_td_prev": zeta_td[:, 0],
    }


def feature_matrix(columns: Mapping[str, np.ndarray], names: Sequence[str]) -> np.ndarray:
    """Stack the named columns into an (N, len(names)) float64 matrix, in that order."""
    names = check_inputs(names)
    missing = [n for n in names if n not in columns]
    if missing:
        raise KeyError(f"missing feature column(s) {missing}")
    return np.column_stack([np.asarray(columns[n], dtype=np.float64) for n in names])
