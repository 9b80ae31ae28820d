"""Whether a run's strides run like the model's leg: the x' innovation's median.

Window i-1 predicts apex i's speed (its xdot_next) through stance i-1, with the card's leg
dynamics; window i estimates it from flight i. On strides of the card's own leg the difference
has median 0 to the network's precision, and a switch's jitter or a terrain step moves it either
way. A leg whose damping or stiffness differ from the card's, or a switch whose timing bias is
not removed, shifts every stride's prediction the same way: the median moves off zero, and the
x' estimates are off by up to about as much. The per-stride status cannot see that (each
stride on its own fits the card's SLIP), so the check judges a whole run, or file, at once.

`slipsense estimate` warns with it; the SIL summary prints it for the node's frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# |median| of the x' innovation (non-dimensional) a model of the leg stays within on its own
# strides (`python -m slipsense.model_export.report.plant_error --dynamics`): the committed
# default's, on 60-stride runs on its card's leg, is at most 0.0030 through an ideal switch and
# 0.0073 through 0.15 ms of jitter (99% of the runs within 0.0059); a 10% error in the leg's
# radial damping moves it by 0.010 (median run)
TOLERANCE = 0.006
SIGMAS = 3.0  # the median must also lie this many standard errors from zero
MIN_PAIRS = 20  # fewer consecutive unflagged pairs: no verdict
# the standard error of a sample median is sqrt(pi / 2) sigma / sqrt(n) for Gaussian data;
# sigma from the median absolute deviation, which a few terrain steps do not inflate
MEDIAN_SE = float(np.sqrt(np.pi / 2))
MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class DynamicsCheck:
    """The x' innovation's median over `pairs` consecutive unflagged stride pairs, and the
    bound it is judged against (TOLERANCE or SIGMAS standard errors, whichever is larger);
    non-dimensional."""

    median: float
    bound: float
    pairs: int

    @property
    def decided(self) -> bool:
        return self.pairs >= MIN_PAIRS

    @property
    def mismatch(self) -> bool:
        """The strides do not run like the model's leg."""
        return self.decided and abs(self.median) > self.bound

    def describe(self, speed_unit: float = 1.0, unit: str = "") -> str:
        """One line; `speed_unit` converts non-dimensional x' into `unit` (e.g. sqrt(g L),
        "m/s")."""
        if not self.decided:
            return (f"{self.pairs} consecutive unflagged stride pairs, fewer than {MIN_PAIRS}: "
                    "too few to tell whether the strides run like the model's leg")
        u = f" {unit}" if unit else ""
        text = (f"x' estimate less the previous stride's prediction of it: median "
                f"{self.median * speed_unit:+.4f}{u} over {self.pairs} consecutive unflagged "
                f"pairs (bound {self.bound * speed_unit:.4f}{u})")
        if self.mismatch:
            return (text + ": the strides do not run like the model's leg (its damping or "
                    "stiffness differ from the card's, or the switch's timing bias is not "
                    "removed); x' estimates are likely off by up to about as much")
        return text + ": the strides run like the model's leg"


def dynamics_check(d: np.ndarray, clean: np.ndarray | None = None) -> DynamicsCheck:
    """The check on x' innovations `d` (estimator.innovation.innovation(..., "xdot"); NaN: no
    pair) of the pairs `clean` marks (bool, None: all): pairs whose two strides have status 0."""
    d = np.asarray(d, dtype=np.float64)
    use = np.isfinite(d) if clean is None else np.isfinite(d) & np.asarray(clean, dtype=bool)
    v = d[use]
    if not len(v):
        return DynamicsCheck(0.0, TOLERANCE, 0)
    median = float(np.median(v))
    sigma = MAD_TO_SIGMA * float(np.median(np.abs(v - median)))
    se = MEDIAN_SE * sigma / np.sqrt(len(v))
    return DynamicsCheck(median, max(TOLERANCE, SIGMAS * se), int(len(v)))


def clean_pairs(status: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """bool per row: the row and its previous stride (prev, -1: none) both have status 0."""
    status = np.asarray(status)
    prev = np.asarray(prev)
    return (prev >= 0) & (status == 0) & (status[np.maximum(prev, 0)] == 0)


def run_checks(estimates: np.ndarray, status: np.ndarray, prev: np.ndarray,
               run: np.ndarray) -> list[DynamicsCheck]:
    """The check of each run (the rows of equal `run`, estimator.innovation.run_segments), as
    a robot's session would be judged on its own."""
    from slipsense.model_export.estimator.innovation import innovation, run_segments

    d = innovation(estimates, prev, "xdot")
    clean = clean_pairs(status, prev)
    return [dynamics_check(d[seg], clean[seg]) for seg in run_segments(len(d), run)]
