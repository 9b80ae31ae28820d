"""The integer reference of the firmware's self-calibration (firmware/core/src/ss_selfcal.c).

The same steps as estimator.selfcal, in the firmware's integers and in its order (the apex
estimate with the correction from before the stride, then the bias network and the update), to
the bit: the average is held in 1/256 us; the correction is the average shrunk towards the prior
(ss_selfcal_applied_q8), rounded half up to whole microseconds when it corrects the raw
durations; each update adds round_half_away(dev / n), dev the stride's measurement (correction +
e) less the average in 1/256 us; the average stays within +-SELFCAL_MAX_BIAS_US; a measurement
far from the average is an outlier (estimator.selfcal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# the outlier gate is estimator.selfcal's GATE_SIGMAS and REACQUIRE, the firmware's
# SS_SELFCAL_GATE_SIGMAS and SS_SELFCAL_REACQUIRE
from slipsense.model_export.estimator.selfcal import Runs, admit, outside_corner
from slipsense.model_export.fixedpoint.qref import (
    INT32_MAX,
    INT32_MIN,
    STATUS_OUT_OF_REGION,
    QModel,
    infer,
    infer_network,
)

SELFCAL_MAX_BIAS_US = 20000  # SS_SELFCAL_MAX_BIAS_US
Q = 256  # the estimate's fraction: 1/256 us
STD_UNKNOWN = 0xFFFF  # TIMING_BIAS.BiasStd before the first stride
STD_MAX = 0xFFFE
# raw input slots the bias moves, and how: t_flight, t_stance, t_stance_prev
BIAS_SLOTS = ((0, -1), (1, 1), (4, 1))


def correct(raw: np.ndarray, bias_us: np.ndarray) -> np.ndarray:
    """Raw inputs (N, 4 or 7) with the bias removed: flights shorter, stances longer by it,
    saturated to int32 (ss_selfcal_correct)."""
    out = np.asarray(raw, dtype=np.int64).copy()
    for slot, sign in BIAS_SLOTS:
        if slot < out.shape[1]:
            out[:, slot] = np.clip(out[:, slot] + sign * bias_us, INT32_MIN, INT32_MAX)
    return out


@dataclass
class IntFilter:
    """ss_selfcal_t for each run: the estimate in 1/256 us and the strides averaged."""

    window: int
    clip_us: int
    noise_us: int
    deadband_us: int
    bias_q8: np.ndarray
    prior_q8: np.ndarray
    n: np.ndarray
    outliers: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __post_init__(self) -> None:
        if len(self.outliers) != len(self.n):
            self.outliers = np.zeros(len(self.n), np.int64)

    @classmethod
    def start(cls, q: QModel, n_runs: int, initial_us: int = 0) -> IntFilter:
        b = int(np.clip(initial_us, -SELFCAL_MAX_BIAS_US, SELFCAL_MAX_BIAS_US)) * Q
        return cls(q.selfcal_window, q.selfcal_clip_us, q.selfcal_noise_us, q.selfcal_deadband_us,
                   np.full(n_runs, b, np.int64), np.full(n_runs, b, np.int64),
                   np.zeros(n_runs, np.int64))

    def applied_q8(self, runs: np.ndarray) -> np.ndarray:
        """ss_selfcal_applied_q8: the average shrunk towards the prior by noise^2 / n, not
        applied within sqrt(noise^2 / n + deadband^2)."""
        prior, n = self.prior_q8[runs], self.n[runs]
        d = self.bias_q8[runs] - prior
        var = self.noise_us**2 // np.maximum(n, 1)  # us^2
        beyond = (n > 0) & (d * d > (var + self.deadband_us**2) * 65536)
        mag = (var * 65536) // np.where(beyond, np.abs(d), 1)  # floor, on |d|
        return np.where(beyond, prior + d - np.sign(d) * mag, prior)

    def bias_us(self, runs: np.ndarray) -> np.ndarray:
        return (self.applied_q8(runs) + Q // 2) >> 8

    def update(self, runs: np.ndarray, e: np.ndarray, usable: np.ndarray) -> None:
        if self.window == 0:
            return
        e = np.asarray(e, dtype=np.int64)
        dev = (self.bias_us(runs) + e) * Q - self.bias_q8[runs]
        take = admit(self.n, self.outliers, runs, dev, usable & (np.abs(e) <= self.clip_us),
                     self.noise_us * Q)
        r, v = runs[take], dev[take]
        n = np.minimum(self.n[r] + 1, self.window)
        half = n // 2
        step = np.where(v >= 0, (v + half) // n, -((-v + half) // n))  # C division, rounded
        lim = SELFCAL_MAX_BIAS_US * Q
        self.n[r] = n
        self.bias_q8[r] = np.clip(self.bias_q8[r] + step, -lim, lim)

    def std_us(self, runs: np.ndarray) -> np.ndarray:
        n = self.n[runs]
        return np.array([STD_UNKNOWN if k == 0 else min(math.isqrt(self.noise_us**2 // int(k)),
                                                         STD_MAX) for k in n], dtype=np.int64)


def learnable(q: QModel, out: np.ndarray) -> np.ndarray:
    """ss_selfcal_learnable per row of raw estimates (N, 2+): not below both of the model's
    corner (Xdot, Y raw); every row when it has none."""
    corner = q.selfcal_corner_raw
    return outside_corner(out, None if corner == (0, 0) else corner)


def selfcal_infer(q: QModel, raw: np.ndarray, runs: Runs, initial_us: int = 0,
                  usable: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ss_selfcal_estimate then ss_selfcal_observe along runs: ((N, 4) raw outputs, (N,) status,
    (N,) bias correction in us after each row's update). `usable` (default all True): rows allowed
    to teach the filter. A model without self-calibration only applies initial_us."""
    raw = np.asarray(raw, dtype=np.int64)
    usable = np.ones(len(raw), bool) if usable is None else np.asarray(usable, bool)
    filt = IntFilter.start(q, runs.n_runs, initial_us)
    out = np.zeros((len(raw), 4), np.int64)
    status = np.zeros(len(raw), np.uint8)
    bias = np.zeros(len(raw), np.int64)
    for rows in runs.steps():
        r = runs.run[rows]
        corrected = correct(raw[rows], filt.bias_us(r))
        out[rows], status[rows] = infer(q, corrected)  # the estimator and its check
        if q.selfcal is not None and filt.window:
            e, est = infer_network(q.selfcal, corrected)
            teach = usable[rows] & learnable(q, out[rows]) & ((est & STATUS_OUT_OF_REGION) == 0)
            filt.update(r, e[:, 0], teach)
        bias[rows] = filt.bias_us(r)
    return out, status, bias
