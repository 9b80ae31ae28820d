"""The foot contact switch: true event times -> the edge times the firmware captures -> T_f, T_s.

All times non-dimensional (t * sqrt(g/L); convert with hil_sim.slip.units). Per edge, in this order:

1. threshold bias: a constant offset per edge type. A switch that needs some force to close closes
   late and opens early: bias_td > 0 and bias_lo < 0, which shortens stance by bias_td - bias_lo
   and lengthens the flights by the same amount;
2. Gaussian jitter, independent per edge, standard deviation noise_std;
3. timer quantization: the capture register holds the tick count, floor(t / quantum) * quantum
   (quantum = 0 leaves times continuous).

Optional bounce: after a true edge, with probability bounce_prob, the contact chatters once (an
extra pair of opposite edges) inside bounce_duration; `bouncing_edges` returns the full edge list
the firmware's debounce sees. phase_durations uses docs/architecture.md's definitions exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slipsense.hil_sim.slip.model import check_finite


@dataclass(frozen=True)
class EdgeList:
    """Every switch edge, sorted by (runner, time): closed is True for a closing (contact) edge."""

    time: np.ndarray
    closed: np.ndarray
    runner: np.ndarray


def phase_durations(t_td: np.ndarray, t_lo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T_f, T_s) from edge times of shape (..., n_strides), strides along the last axis.

    T_s[i] = t_lo[i] - t_td[i]; T_f[i] = t_td[i] - t_lo[i-1], the whole flight that holds apex i.
    T_f[..., 0] is NaN: the flight before the first touchdown has no liftoff edge in the record.
    """
    t_td = np.asarray(t_td, dtype=float)
    t_lo = np.asarray(t_lo, dtype=float)
    if t_td.shape != t_lo.shape:
        raise ValueError(f"t_td, t_lo: shapes differ: {t_td.shape} vs {t_lo.shape}")
    t_s = t_lo - t_td
    t_f = np.full_like(t_td, np.nan)
    t_f[..., 1:] = t_td[..., 1:] - t_lo[..., :-1]
    return t_f, t_s


class SensorModel:
    """Contact switch with bias, jitter, timer quantization and optional bounce (see module doc)."""

    def __init__(
        self,
        noise_std: float = 0.0,
        bias_td: float = 0.0,
        bias_lo: float = 0.0,
        quantum: float = 0.0,
        bounce_prob: float = 0.0,
        bounce_duration: float = 0.01,
        seed: int | None = None,
    ) -> None:
        self.noise_std = check_finite("noise_std", noise_std)
        self.bias_td = check_finite("bias_td", bias_td)
        self.bias_lo = check_finite("bias_lo", bias_lo)
        self.quantum = check_finite("quantum", quantum)
        self.bounce_prob = check_finite("bounce_prob", bounce_prob)
        self.bounce_duration = check_finite("bounce_duration", bounce_duration)
        for name in ("noise_std", "quantum", "bounce_duration"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.bounce_prob <= 1.0:
            raise ValueError(f"bounce_prob: must lie in [0, 1], got {self.bounce_prob}")
        self.rng = np.random.default_rng(seed)

    def _quantize(self, t: np.ndarray) -> np.ndarray:
        if self.quantum == 0:
            return t
        return np.floor(t / self.quantum) * self.quantum

    def edge_times(self, events, t_lo=None) -> tuple[np.ndarray, np.ndarray]:
        """Measured (t_td, t_lo) from a Rollout, or from true t_td and t_lo arrays of one shape.

        NaN event times (strides a runner never reached) stay NaN.
        """
        if t_lo is None:
            t_td, t_lo = events.t_td, events.t_lo
        else:
            t_td = events
        t_td = np.asarray(t_td, dtype=float)
        t_lo = np.asarray(t_lo, dtype=float)
        if t_td.shape != t_lo.shape:
            raise ValueError(f"t_td, t_lo: shapes differ: {t_td.shape} vs {t_lo.shape}")
        m_td = t_td + self.bias_td
        m_lo = t_lo + self.bias_lo
        if self.noise_std > 0:
            m_td = m_td + self.rng.normal(0.0, self.noise_std, t_td.shape)
            m_lo = m_lo + self.rng.normal(0.0, self.noise_std, t_lo.shape)
        return self._quantize(m_td), self._quantize(m_lo)

    def phase_durations(self, t_td_meas, t_lo_meas) -> tuple[np.ndarray, np.ndarray]:
        """(T_f, T_s) from measured edge times; see the module-level phase_durations."""
        return phase_durations(t_td_meas, t_lo_meas)

    def bouncing_edges(self, t_td_meas, t_lo_meas) -> EdgeList:
        """The full edge list, with chatter: arrays (M, n) or (n,) of measured edge times.

        Each true edge is followed, with probability bounce_prob, by one opposite edge and a
        repeat of the true edge, both within bounce_duration of it (and before the next true
        edge). NaN edges (strides never reached) are left out.
        """
        t_td = np.atleast_2d(np.asarray(t_td_meas, dtype=float))
        t_lo = np.atleast_2d(np.asarray(t_lo_meas, dtype=float))
        if t_td.shape != t_lo.shape:
            raise ValueError(f"t_td, t_lo: shapes differ: {t_td.shape} vs {t_lo.shape}")
        m, n = t_td.shape
        # True edges interleaved per runner: td0, lo0, td1, lo1, ...
        true_t = np.stack((t_td, t_lo), axis=-1).reshape(m, 2 * n)
        true_closed = np.tile(np.array([True, False]), n)[None, :].repeat(m, axis=0)
        runner = np.arange(m)[:, None].repeat(2 * n, axis=1)
        # Room before the next true edge, so a bounce never reorders the true sequence.
        gap = np.full((m, 2 * n), np.inf)
        gap[:, :-1] = np.diff(true_t, axis=1)
        span = np.minimum(self.bounce_duration, 0.5 * gap)
        bounce = (self.rng.random((m, 2 * n)) < self.bounce_prob) & np.isfinite(true_t) & (span > 0)
        u = np.sort(self.rng.random((2, m, 2 * n)), axis=0)
        # Not before the true edge: re-flooring an already quantized time can lose a tick
        # (floor(k*q / q) = k - 1 in float64), which would put the chatter first.
        b1 = np.maximum(self._quantize(true_t + u[0] * span), true_t)
        b2 = np.maximum(self._quantize(true_t + u[1] * span), true_t)
        times = [true_t[np.isfinite(true_t)], b1[bounce], b2[bounce]]
        closed = [true_closed[np.isfinite(true_t)], ~true_closed[bounce], true_closed[bounce]]
        runners = [runner[np.isfinite(true_t)], runner[bounce], runner[bounce]]
        t_all = np.concatenate(times)
        c_all = np.concatenate(closed)
        r_all = np.concatenate(runners)
        # Stable sort by time then runner; ties (quantized bounces) keep true-edge-first order.
        order = np.lexsort((t_all, r_all), axis=0) if t_all.size else np.zeros(0, int)
        return EdgeList(t_all[order], c_all[order], r_all[order])
