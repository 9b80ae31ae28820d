"""The two-window check: stride i's estimate of its apex height against the previous stride's
prediction of it.

Window i-1 predicts apex i (output y_next) from stance i-1; window i estimates it (output y) from
flight i, which ends on the ground under touchdown i. On flat ground the two agree to the
network's precision; a step of the ground between stance i-1 and stance i moves the second and
not the first. Where |y_i - y_next_i-1| exceeds the model's limit (the card's "innovation"
entry), stride i's status carries STATUS_INCONSISTENT, on every backend and in the node.

The limit is learned from the switch: the node starts at the card's limit (a quantile of
|y_i - y_next_i-1| on flat-ground runs of every training family whose edges go through the
robot's switch) and then uses GAIN x the mean |y_i - y_next_i-1| it has seen (each new one
clipped at the limit in force, so a step loosens it for a few strides only), never below the
card's floor (the same quantile through an ideal switch) nor above its limit. A clean switch
tightens the limit within about five strides; a jittery one keeps it where the card put it.
A model with a switch-noise network (estimator.switch_noise) teaches the mean with its scaled
residual instead of |y_i - y_next_i-1|: ground steps move the innovation, not that residual, so
steps at every touchdown do not hold the limit where the card put it.
`python -m slipsense.model_export.estimator.innovation --help`.

Two rows of a CSV are consecutive strides when the later one's *_prev columns equal the earlier
one's columns (and, with a `run` column, the run is the same): the rows the node would have seen
in sequence.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

# (column of stride i, the same quantity of stride i-1 in the next row)
PAIR_COLUMNS = (("t_stance_prev", "t_stance"), ("phi_td_prev", "phi_td"),
                ("zeta_td_prev", "zeta_td"))
QUANTILE = 0.99
RUNNERS = 2000  # flat-ground runners per family the limit is measured on
STRIDES = 8
SEED = 910_007
GAIN = 5.0  # limit = GAIN x mean |d|: above q0.99 of |d| on flat ground through one switch
RATE_SHIFT = 1  # the mean moves half of the way to each new |d|


@dataclass(frozen=True)
class InnovationRule:
    """The card's two-window check in model units: the starting (and largest) limit, the floor
    (None: the limit stays fixed), the gain and the learning rate (1/2^rate_shift)."""

    limit: float
    floor: float | None = None
    gain: float = GAIN
    rate_shift: int = RATE_SHIFT
    # the switch-noise network's scale (None: the mean learns |d| itself)
    noise_scale: float | None = None

    @classmethod
    def from_entry(cls, entry: dict[str, Any] | None,
                   switch_noise: dict[str, Any] | None = None) -> InnovationRule | None:
        """The card's "innovation" entry as a rule (None: no check); `switch_noise` the card's
        "switch_noise" entry, if it has one."""
        if not entry:
            return None
        floor = entry.get("floor")
        scale = None if not switch_noise or floor is None else float(switch_noise["scale"])
        return cls(float(entry["limit"]), None if floor is None else float(floor),
                   float(entry.get("gain", GAIN)), int(entry.get("rate_shift", RATE_SHIFT)),
                   scale)

    def track(self, d: np.ndarray, learn: np.ndarray | None = None,
              noise: np.ndarray | None = None) -> np.ndarray:
        """(R, T) innovations of R runs in stride order (NaN: no pair, neither flagged nor
        learned from) -> (R, T) bool: flagged with the limit each run has learned so far;
        `learn` (R, T) bool (None: all): the pairs that may teach it (both estimates inside the
        trained region); `noise` (R, T): the pairs' switch-noise residuals, which teach in place
        of |d| when the rule has a noise_scale (NaN: teaches nothing)."""
        d = np.atleast_2d(np.asarray(d, dtype=np.float64))
        teach = np.ones(d.shape, dtype=bool) if learn is None else np.atleast_2d(learn)
        taught = np.abs(d)
        if self.noise_scale is not None:
            if noise is None:
                raise ValueError("a rule with a switch-noise scale learns from the pairs' "
                                 "switch-noise residuals: pass them")
            taught = self.noise_scale * np.abs(np.atleast_2d(np.asarray(noise, np.float64)))
        flags = np.zeros(d.shape, dtype=bool)
        mean = np.full(len(d), self.limit / self.gain)
        for t in range(d.shape[1]):
            lim = (np.full(len(d), self.limit) if self.floor is None else
                   np.clip(self.gain * mean, self.floor, self.limit))
            mag = np.abs(d[:, t])
            ok = np.isfinite(mag)
            flags[:, t] = ok & (mag > lim)
            if self.floor is not None:
                u = taught[:, t]
                ok &= teach[:, t] & np.isfinite(u)
                mean = np.where(ok, mean + (np.minimum(np.where(ok, u, 0.0), lim) - mean)
                                / 2 ** self.rate_shift, mean)
        return flags


def previous_rows(X: np.ndarray, inputs: tuple[str, ...] | list[str],
                  run: np.ndarray | None = None) -> np.ndarray:
    """Each row's previous stride's row index, or -1: row k-1 when row k's *_prev inputs equal
    row k-1's inputs (PAIR_COLUMNS) and `run` (if given) is the same. A model without history
    inputs pairs rows only by `run` (consecutive rows of a run)."""
    X = np.asarray(X, dtype=np.float64)
    prev = np.full(len(X), -1, dtype=np.int64)
    if len(X) < 2:
        return prev
    same = np.ones(len(X) - 1, dtype=bool)
    names = list(inputs)
    pairs = [(names.index(a), names.index(b)) for a, b in PAIR_COLUMNS
             if a in names and b in names]
    if not pairs and run is None:
        return prev
    for a, b in pairs:
        same &= X[1:, a] == X[:-1, b]
    if run is not None:
        same &= np.asarray(run)[1:] == np.asarray(run)[:-1]
    k = np.flatnonzero(same) + 1
    prev[k] = k - 1
    return prev


# the apex quantity's column in the estimates (OUTPUTS order): (apex i, apex i+1)
INNOVATION_COLUMNS = {"xdot": (0, 2), "y": (1, 3)}


def innovation(estimates: np.ndarray, prev: np.ndarray, quantity: str = "y") -> np.ndarray:
    """(N,) apex i's `quantity` ("y" or "xdot") less the previous stride's prediction of it
    (its y_next or xdot_next; estimates (N, 4) in OUTPUTS order), NaN where a row has no
    previous stride."""
    now, nxt = INNOVATION_COLUMNS[quantity]
    est = np.asarray(estimates, dtype=np.float64)
    out = np.full(len(est), np.nan)
    k = np.flatnonzero(prev >= 0)
    out[k] = est[k, now] - est[prev[k], nxt]
    return out


def run_segments(n: int, run: np.ndarray | None = None) -> list[slice]:
    """Row slices of equal `run` (one slice of all n rows without one): the stretches along
    which the node's learned limit carries over, as it does on one node from stride to stride."""
    if run is None or n == 0:
        return [slice(0, n)]
    r = np.asarray(run)
    cut = [0, *(np.flatnonzero(r[1:] != r[:-1]) + 1).tolist(), n]
    return [slice(a, b) for a, b in zip(cut[:-1], cut[1:], strict=True)]


def teaching_pairs(prev: np.ndarray, outside: np.ndarray | None) -> np.ndarray:
    """bool per row: the row and its previous stride (prev, -1: none) are both inside the trained
    region (`outside`: per row, None: all inside), so their pair may teach the learned limit."""
    if outside is None:
        return np.ones(len(prev), dtype=bool)
    out = np.asarray(outside, dtype=bool)
    return ~out & ~out[np.maximum(prev, 0)]


def innovation_status(rule: InnovationRule | None, estimates: np.ndarray, prev: np.ndarray,
                      run: np.ndarray | None = None, outside: np.ndarray | None = None,
                      noise: np.ndarray | None = None) -> np.ndarray:
    """uint8 per row: STATUS_INCONSISTENT where |innovation| exceeds the limit learned along the
    rows before it (of the same `run`; rule None: no check); rows `outside` the trained region
    (bool per row) teach nothing, nor does the pair after them; `noise`: each row's switch-noise
    residual with its previous stride (row_switch_noise), for a rule that learns from it."""
    from slipsense.model_export.estimator.card import STATUS_INCONSISTENT

    status = np.zeros(len(estimates), dtype=np.uint8)
    if rule is None:
        return status
    d = innovation(estimates, prev)
    teach = teaching_pairs(prev, outside)
    for seg in run_segments(len(d), run):
        r = None if noise is None else np.asarray(noise, np.float64)[seg][None, :]
        status[seg][rule.track(d[seg][None, :], teach[seg][None, :], r)[0]] = \
            STATUS_INCONSISTENT
    return status


def row_switch_noise(model, X: np.ndarray, prev: np.ndarray,
                     correction: np.ndarray | None = None) -> np.ndarray | None:
    """(N,) the float model's switch-noise residual of each row with its previous stride's row
    (prev, -1: none; NaN there or where a row is not finite), both windows' durations corrected
    by the row's `correction` (the timing-bias sum in force for its estimate, as the node takes
    it out; None: none); None for a model without the network."""
    from slipsense.model_export.estimator.features import with_timing_bias

    if model.switch_noise is None:
        return None
    X = np.asarray(X, dtype=np.float64)
    out = np.full(len(X), np.nan)
    k = np.flatnonzero(prev >= 0)
    if len(k):
        A, B = X[prev[k]], X[k]
        if correction is not None:
            b = -np.asarray(correction, dtype=np.float64)[k]
            A, B = with_timing_bias(A, model.inputs, b), with_timing_bias(B, model.inputs, b)
        out[k] = model.pair_noise(A, B)
    return out


def correction_in_force(bias_after: np.ndarray, run: np.ndarray) -> np.ndarray:
    """(N,) the timing-bias correction each row's estimate used: the previous row's learned
    sum (`bias_after`, what the filter holds after each row) in the same run, 0 at a run's
    first row."""
    bias_after = np.asarray(bias_after, dtype=np.float64)
    run = np.asarray(run)
    out = np.zeros(len(bias_after))
    if len(out) > 1:
        same = run[1:] == run[:-1]
        out[1:] = np.where(same, bias_after[:-1], 0.0)
    return out


def track_pairs(rule: InnovationRule | None, d: np.ndarray, runner: np.ndarray,
                stride: np.ndarray, learn: np.ndarray | None = None,
                noise: np.ndarray | None = None) -> np.ndarray:
    """bool per pair: flagged by the limit each runner learns along its strides in order
    (pairs of WindowPairs, in any order; `learn`: the pairs that may teach, None: all; `noise`:
    the pairs' switch-noise residuals, for a rule that learns from them; rule None: nothing)."""
    flags = np.zeros(len(d), dtype=bool)
    if rule is None or not len(d):
        return flags
    runs, r = np.unique(runner, return_inverse=True)
    s = np.asarray(stride) - np.min(stride)
    grid = np.full((len(runs), int(s.max()) + 1), np.nan)
    grid[r, s] = d
    teach = np.ones(grid.shape, dtype=bool)
    if learn is not None:
        teach[r, s] = learn
    noise_grid = None
    if noise is not None:
        noise_grid = np.full(grid.shape, np.nan)
        noise_grid[r, s] = noise
    return rule.track(grid, teach, noise_grid)[r, s]


@dataclass(frozen=True)
class WindowPairs:
    """Consecutive windows (i-1, i) of runners: inputs of window i-1 (`prev`) and i (`cur`),
    each pair's runner and stride i."""

    prev: np.ndarray
    cur: np.ndarray
    runner: np.ndarray
    stride: np.ndarray

    def __iter__(self):  # X_prev, X = pairs
        return iter((self.prev, self.cur))

    def keep(self, mask: np.ndarray) -> WindowPairs:
        return WindowPairs(self.prev[mask], self.cur[mask], self.runner[mask], self.stride[mask])


def window_pairs(params, ranges: dict[str, Any], inputs: tuple[str, ...], m: int, seed: int,
                 step: float = 0.0, switch=None, n_strides: int = STRIDES, step_every: int = 1
                 ) -> WindowPairs:
    """Window pairs (i-1, i) for strides i >= 2 of m runners per training family
    (estimator.families), apex i-1 and i inside ranges["state"]; every `step_every`-th
    touchdown lands `step` above or below the one before, the others on the same ground (step
    0: flat ground); every rollout's edges measured once through `switch`
    (hil_sim.slip.sensor.SensorModel; None: ideal), so the two windows share edges as they do
    on the node."""
    from slipsense.hil_sim.slip.rollout import rollout
    from slipsense.model_export.estimator.families import FAMILIES
    from slipsense.model_export.estimator.features import feature_matrix, window_features

    rng = np.random.default_rng(seed)
    s = ranges["state"]
    prev, cur, runner, stride = [], [], [], []
    for f, family in enumerate(FAMILIES):
        ground = None
        if step:
            rise = rng.choice([-step, step], (m, n_strides))
            rise[:, np.arange(n_strides) % step_every != 0] = 0.0
            ground = np.cumsum(rise, axis=1)
            ground -= ground[:, :1]
        policy = FAMILIES[family](params, ranges, rng)
        ro = rollout(params, rng.uniform(*s["xdot"], m), rng.uniform(*s["y"], m), policy,
                     n_strides, ground=ground)
        edges = (ro.t_td, ro.t_lo) if switch is None else switch.edge_times(ro)
        cols = (*edges, ro.phi_td, ro.zeta_td)
        for i in range(2, n_strides):
            k = inside_rows(ro, i, s)
            for out, j in ((prev, i - 1), (cur, i)):
                w = slice(j - 1, j + 1)
                out.append(feature_matrix(window_features(*(c[k, w] for c in cols)), inputs))
            runner.append(f * m + k)
            stride.append(np.full(len(k), i))
    return WindowPairs(np.concatenate(prev), np.concatenate(cur), np.concatenate(runner),
                       np.concatenate(stride))


def inside_rows(ro, i: int, state: dict) -> np.ndarray:
    """Runners that completed stride i with apex i-1 and i inside the state range: a runner
    whose gait has left the trained range is flagged for that, whatever else happened."""
    ok = (ro.failure[:, i] == 0) & np.isfinite(ro.t_lo[:, i])
    for j in (i - 1, i):
        for k, v in (("xdot", ro.xdot[:, j]), ("y", ro.y[:, j])):
            ok &= (v >= state[k][0]) & (v <= state[k][1])
    return np.flatnonzero(ok)


def pair_innovation(model, X_prev: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The float model's innovation of window pairs (window_pairs); NaN where a window has a
    non-finite input."""
    out = np.full(len(X), np.nan)
    ok = np.isfinite(X).all(axis=1) & np.isfinite(X_prev).all(axis=1)
    if ok.any():
        out[ok] = model.predict(X[ok])[:, 1] - model.predict(X_prev[ok])[:, 3]
    return out


def flat_ground_innovation(model, params, ranges: dict[str, Any], switch, runners: int,
                           seed: int) -> np.ndarray:
    """|innovation| of the float model on flat-ground window pairs (window_pairs) of every
    training family measured through `switch`; inf where a window has a non-finite input, so a
    limit taken from it is never looser for the strides it cannot judge."""
    d = np.abs(pair_innovation(model, *window_pairs(params, ranges, model.inputs, runners, seed,
                                                    0.0, switch)))
    return np.where(np.isfinite(d), d, np.inf)


def measure_limit(model, switch, quantile: float = QUANTILE, runners: int = RUNNERS,
                  seed: int = SEED) -> dict[str, Any]:
    """The card's "innovation" entry for `switch` (SensorModel, None: ideal): the limit the node
    starts at (the quantile of |innovation| on flat-ground window pairs of every training
    family through `switch`), the floor it may learn down to (the same through an ideal switch:
    the network's own spread), GAIN and RATE_SHIFT."""
    from slipsense.hil_sim.slip.model import SlipParams

    card = model.card
    params = SlipParams(**card["params"])
    d = flat_ground_innovation(model, params, card["ranges"], switch, runners, seed)
    limit = float(np.quantile(d, quantile))
    floor = limit
    if switch is not None:
        clean = flat_ground_innovation(model, params, card["ranges"], None, runners, seed)
        floor = min(float(np.quantile(clean, quantile)), limit)
    return {"limit": limit, "floor": floor, "gain": GAIN, "rate_shift": RATE_SHIFT,
            "quantile": quantile,
            "rule": f"limit: quantile {quantile} of |y - previous y_next| on flat ground through "
                    f"the switch, floor: the same through an ideal switch, {runners} runners x "
                    f"{STRIDES} strides per training family; the node learns gain x mean "
                    f"|y - previous y_next| between them, 1/2^rate_shift per stride",
            "switch": switch_entry(switch), "pairs": int(len(d))}


def attach_innovation(model, switch, quantile: float = QUANTILE, runners: int = RUNNERS
                      ) -> dict[str, Any]:
    """measure_limit, stored as the card's "innovation" entry (the card replaced atomically)."""
    from slipsense.model_export.estimator.card import update_card

    entry = measure_limit(model, switch, quantile, runners)
    update_card(model.card_path, lambda card: card.update(innovation=entry))
    return entry


def switch_entry(switch) -> dict[str, float]:
    """A SensorModel as the card records it (model time units)."""
    if switch is None:
        return {"noise_std": 0.0, "bias_td": 0.0, "bias_lo": 0.0, "quantum": 0.0}
    return {k: float(getattr(switch, k)) for k in ("noise_std", "bias_td", "bias_lo", "quantum")}


SWITCHES = {
    "robot": "the switch of the model's robot (its card), bias and jitter",
    "jitter": "that switch with its bias removed, as the self-calibration leaves it",
    "ideal": "no timing error",
}


def switch_of(card: dict[str, Any], name: str, seed: int = 0):
    """SWITCHES[name] as a hil_sim.slip.sensor.SensorModel in the model's time (None: ideal)."""
    from slipsense.hil_sim.slip.sensor import SensorModel
    from slipsense.model_export.estimator.robot import robot_of, typical_of

    if name not in SWITCHES:
        raise ValueError(f"switch: one of {', '.join(SWITCHES)}, got {name!r}")
    if name == "ideal":
        return None
    t = typical_of(robot_of(card))
    bias = (0.0, 0.0) if name == "jitter" else (t.bias_td, t.bias_lo)
    return SensorModel(t.noise_std, *bias, t.quantum, seed=seed)


def main(argv: list[str] | None = None) -> int:
    """`python -m slipsense.model_export.estimator.innovation`: measure the two-window check's
    limit of a model for a switch (the quantile of |y_i - previous y_next| on flat-ground runs
    of every training family measured through that switch) and, with --write, store it in the
    model's card as its "innovation" entry. Export the model again for the firmware to take it."""
    import argparse

    from slipsense.model_export.estimator.card import ModelError, load_model

    ap = argparse.ArgumentParser(prog="python -m slipsense.model_export.estimator.innovation",
                                 description=main.__doc__)
    ap.add_argument("--model", default="default", help="a model name or card (default 'default')")
    ap.add_argument("--switch", choices=tuple(SWITCHES), default="robot",
                    help="; ".join(f"{k}: {v}" for k, v in SWITCHES.items()) + " (default robot)")
    ap.add_argument("--quantile", type=float, default=QUANTILE,
                    help=f"share of flat-ground strides the limit passes (default {QUANTILE})")
    ap.add_argument("--runners", type=int, default=RUNNERS,
                    help=f"flat-ground runners per family (default {RUNNERS}, a few seconds)")
    ap.add_argument("--write", action="store_true", help="store the limit in the model's card")
    args = ap.parse_args(argv)
    if not 0.5 <= args.quantile < 1.0:
        ap.error(f"--quantile must lie in [0.5, 1), got {args.quantile}")
    if args.runners < 10:
        ap.error(f"--runners must be at least 10, got {args.runners}")
    try:
        model = load_model(args.model)
    except ModelError as exc:
        ap.exit(2, f"error: {exc}\n")
    switch = switch_of(model.card, args.switch)
    measure = attach_innovation if args.write else measure_limit
    entry = measure(model, switch, args.quantile, args.runners)
    print(f"{model.name}: |y - previous y_next| limit {entry['limit']:.5f}, floor "
          f"{entry['floor']:.5f} (q{args.quantile:g} of {entry['pairs']} flat-ground strides, "
          f"{args.switch} and ideal switch)")
    if args.write:
        print(f"wrote {model.card_path}: export the model again for the firmware "
              "(`slipsense export`)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
