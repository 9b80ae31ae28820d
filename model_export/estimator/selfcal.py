"""Self-calibration of the switch's timing bias along a run of strides.

A force-threshold switch sees touchdown late and liftoff early; only the sum b of the two moves
the durations (features.TIMING_BIAS_SIGNS). The history inputs over-determine apex i, so a small
network (the card's "self_calibration" entry, target "timing_bias") can read the bias still left
in a stride's inputs. Along a run, stride by stride:

1. correct the durations by the current correction c (flights shorter by it, stances longer);
2. estimate on the corrected durations (the consistency check judges them too);
3. then learn: the bias network gives the innovation e, the bias the corrected inputs still
   hold, so the stride measures the bias sum as m = c + e; if the stride is usable, inside the
   network's region, its estimate outside the entry's learn_corner (x' and y both below it: the
   corner of the state range where the network misjudges steady gaits by more than twice the
   deadband)
   and |e| <= clip (and, once there is an average, |m - b_hat| <= GATE_SIGMAS *
   noise, unless REACQUIRE such outliers came in a row: then n restarts at 0):
   n = min(n + 1, window), b_hat += (m - b_hat) / n (the running mean of the measurements, an
   exponential average with time constant `window` strides once n reaches it).

The uncertainty of b_hat is s = noise / sqrt(n), where noise is the per-stride spread of e with a
jittering switch (the entry's noise). The correction applied (and reported) is b_hat shrunk
towards the configured bias p by that uncertainty: with d = b_hat - p, c = p where d^2 <= s^2,
else p + d - s^2 / d. The bias network's own error at a settled gait is not a bias either: the
entry's deadband (its 95th percentile on noise-free strides) widens the bound to
sqrt(s^2 + deadband^2), so an ideal switch is left uncorrected at nearly every gait, while a
real bias beyond it is still applied to within s^2 / d.

The firmware (ss_selfcal.c: ss_selfcal_estimate, then ss_selfcal_observe once the estimate frames
are out) runs the same steps in integers;
fixedpoint.qselfcal reproduces it to the bit, and this module is the float version and the run
bookkeeping both share.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from slipsense.model_export.estimator.card import inside_box
from slipsense.model_export.estimator.features import with_timing_bias

# Once the filter holds an estimate, an innovation beyond GATE_SIGMAS per-stride noises is an
# outlier (a jitter burst, a terrain step) and is left out, unless REACQUIRE of them come in a
# row: then the bias itself has moved, and the average starts again from that stride.
GATE_SIGMAS = 4
REACQUIRE = 8
SELFCAL_MAX_WINDOW = 1024  # the longest ss_model_check takes (firmware/core/include/ss_mlp.h)
# A force-threshold switch sees touchdown late and liftoff early: its bias sum is never negative.
# On a leg of the model's stiffness the learned sum of a switch without bias stays within 0.1 ms
# of 0 at L = 1 m; a leg 1% softer than the model's is learned as 1.1 ms less (docs/robot.md).
# Non-dimensional: 0.2 ms at L = 1 m. `slipsense estimate` warns below it, the node's
# TIMING_BIAS.Implausible says it (the exporter writes it into the model header).
LEARNED_BIAS_FLOOR = -0.2e-3 / math.sqrt(1.0 / 9.81)


def outside_corner(est: np.ndarray, corner: Sequence[float] | None) -> np.ndarray:
    """ss_selfcal_learnable per row of estimates (N, 2+) (x', y or their raw units, as the
    corner): not below both of the corner's bounds; every row without a corner."""
    est = np.asarray(est)
    if corner is None:
        return np.ones(len(est), bool)
    return (est[:, 0] >= corner[0]) | (est[:, 1] >= corner[1])


@dataclass(frozen=True)
class SelfCalibration:
    """The filter's constants (a card's consistency.self_calibration; non-dimensional time)."""

    window: int
    clip: float
    noise: float
    # the bias network's own error at a steady gait: a deviation inside sqrt(var + deadband^2)
    # is not applied (0: one standard deviation is the bound)
    deadband: float = 0.0
    # (x', y): an estimate below both does not teach the filter (None: every estimate does)
    corner: tuple[float, float] | None = None

    def learnable(self, est: np.ndarray) -> np.ndarray:
        """Per row of estimates (N, 2+): whether it may teach the filter."""
        return outside_corner(est, self.corner)

    @classmethod
    def from_model(cls, model: Any) -> SelfCalibration:
        """From a LoadedModel; ValueError when it has no self-calibration network."""
        net = getattr(model, "selfcal", None)
        if net is None:
            raise ValueError(
                f"model {model.name!r} cannot self-calibrate: it has no self-calibration "
                "network (`slipsense train-selfcal`)")
        sc = net.card
        corner = sc.get("learn_corner")
        return cls(window=int(sc["window"]), clip=float(sc["clip"]), noise=float(sc["noise"]),
                   deadband=float(sc.get("deadband", 0.0)),
                   corner=None if corner is None else (float(corner[0]), float(corner[1])))


@dataclass(frozen=True)
class Runs:
    """Rows grouped into runs: each row's run (0..n_runs-1) and its place in that run."""

    run: np.ndarray
    position: np.ndarray
    n_runs: int

    @classmethod
    def from_ids(cls, ids: np.ndarray, where: Callable[[int], str] = str) -> Runs:
        """Runs from a per-row run id; a run's rows must be consecutive. `where(row)` names a
        row in the error a run that resumes after another run gets."""
        ids = np.asarray(ids)
        if ids.ndim != 1:
            raise ValueError(f"run ids must be one per row, got shape {ids.shape}")
        if ids.size == 0:
            return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), 0)
        new = np.r_[True, ids[1:] != ids[:-1]]
        starts = np.flatnonzero(new)
        first_ids = ids[starts]
        order = np.argsort(first_ids, kind="stable")
        repeated = np.flatnonzero(first_ids[order][1:] == first_ids[order][:-1])
        if repeated.size:
            row = int(starts[order[repeated[0] + 1]])
            raise ValueError(f"{where(row)}: run {ids[row]} continues here after other runs' "
                             "rows: keep each run's strides together, in order")
        run = np.cumsum(new) - 1
        return cls(run, np.arange(ids.size) - starts[run], int(starts.size))

    def steps(self) -> list[np.ndarray]:
        """Row indices of each step: step k holds stride k of every run long enough."""
        if self.position.size == 0:
            return []
        order = np.argsort(self.position, kind="stable")
        bounds = np.searchsorted(self.position[order], np.arange(self.position.max() + 2))
        return [order[bounds[k]:bounds[k + 1]] for k in range(len(bounds) - 1)]


def admit(n: np.ndarray, outliers: np.ndarray, runs: np.ndarray, dev: np.ndarray,
          usable: np.ndarray, noise: float) -> np.ndarray:
    """Which of the runs' measurements the filter takes (bool per row; runs distinct): usable
    (the caller's clip included), and once a run holds an average (n > 0) within GATE_SIGMAS
    noises of it (dev: the measurement less the average, in noise's units), unless it is the
    REACQUIRE-th outlier in a row (that run's n then restarts at 0). Keeps each run's outlier
    count in `outliers` and the restarts in `n`, in place: one rule for the float and the
    integer filter."""
    take = usable.copy()
    outlier = take & (n[runs] > 0) & (noise > 0) & (np.abs(dev) > GATE_SIGMAS * noise)
    ro = runs[outlier]
    outliers[ro] += 1
    restart = np.zeros(len(runs), bool)
    restart[outlier] = outliers[ro] >= REACQUIRE
    take &= ~outlier | restart
    n[runs[restart]] = 0
    outliers[runs[take]] = 0
    return take


@dataclass
class FloatFilter:
    """The float filter, one state per run: the average b_hat (`bias`), the configured bias it
    shrinks to (`prior`), the strides averaged and the outlier runs."""

    cal: SelfCalibration
    bias: np.ndarray
    prior: np.ndarray
    n: np.ndarray
    outliers: np.ndarray

    @classmethod
    def start(cls, cal: SelfCalibration, n_runs: int, initial: float = 0.0) -> FloatFilter:
        return cls(cal, np.full(n_runs, float(initial)), np.full(n_runs, float(initial)),
                   np.zeros(n_runs, np.int64), np.zeros(n_runs, np.int64))

    def applied(self, runs: np.ndarray) -> np.ndarray:
        """The correction: the average shrunk towards the prior by its own variance, not
        applied inside the deadband."""
        return (shrink(self.bias[runs] - self.prior[runs], self.variance(runs),
                       self.cal.deadband**2) + self.prior[runs])

    def update(self, runs: np.ndarray, e: np.ndarray, usable: np.ndarray) -> None:
        dev = self.applied(runs) + e - self.bias[runs]
        take = admit(self.n, self.outliers, runs, dev, usable & (np.abs(e) <= self.cal.clip),
                     self.cal.noise)
        r = runs[take]
        self.n[r] = np.minimum(self.n[r] + 1, self.cal.window)
        self.bias[r] += dev[take] / self.n[r]

    def variance(self, runs: np.ndarray) -> np.ndarray:
        n = self.n[runs]
        return np.where(n > 0, self.cal.noise**2 / np.maximum(n, 1), np.inf)

    def std(self, runs: np.ndarray) -> np.ndarray:
        return np.sqrt(self.variance(runs))


def shrink(d: np.ndarray, var: np.ndarray, dead: float = 0.0) -> np.ndarray:
    """A deviation d with variance var, applied beyond its standard deviation widened by a
    deadband (dead, its square): 0 where d^2 <= var + dead, else d - var / d."""
    d = np.asarray(d, dtype=np.float64)
    beyond = d * d > var + dead
    return np.where(beyond, d - np.where(beyond, var, 0.0) / np.where(beyond, d, 1.0), 0.0)


def selfcal_predict(model: Any, X: np.ndarray, runs: Runs,
                    initial: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The float estimator along runs: ((N, 4) estimates, (N,) status, (N,) bias correction
    after each row's update, non-dimensional). X: (N, 7) history features in the model's input
    order."""
    cal = SelfCalibration.from_model(model)
    X = np.asarray(X, dtype=np.float64)
    names = model.inputs
    filt = FloatFilter.start(cal, runs.n_runs, initial)
    est = np.zeros((len(X), 4))
    status = np.zeros(len(X), np.uint8)
    bias = np.zeros(len(X))
    lo = np.asarray(model.selfcal.card["input_min"])
    hi = np.asarray(model.selfcal.card["input_max"])
    cols = [list(names).index(n) for n in model.selfcal.inputs]
    for rows in runs.steps():
        r = runs.run[rows]
        corrected = with_timing_bias(X[rows], names, -filt.applied(r))
        est[rows] = model.predict(corrected)
        status[rows] = model.status(corrected, est[rows])
        e = model.bias_innovation(corrected)
        inside = inside_box(corrected[:, cols], lo, hi)
        filt.update(r, e, inside & cal.learnable(est[rows]))
        bias[rows] = filt.applied(r)
    return est, status, bias
