"""The controller in closed loop with the true state or with the estimator.

ClosedLoopPolicy is a hil_sim.slip.rollout policy. Strides 0 .. warmup-1 run each runner's start
command (its dead-beat gait, so the estimator has the measurements of a steady gait at the start
state); from then on the test controller commands touchdown i from the true apex i, or from the
estimator's prediction of apex i made at liftoff i-1 from the switch edges of strides i-2 and i-1
(docs/architecture.md: what the firmware has at that moment). The policy only sees apex states, so
it reruns the stride just done with slip.batch.stride_batch to learn its event times (the same
deterministic stride map rollout used; checked against the apex rollout hands over).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from slipsense.model_export.estimator.features import window_features
from slipsense.model_export.report.common import Estimator, predict

WARMUP = 2  # T_f,1 = t_td,1 - t_lo,0 and T_s,0 are the first complete history inputs


class ClosedLoopPolicy:
    """policy(i, xdot, y) for M runners; estimator None means full state feedback.

    controller: policy-like callable (i, xdot, y) -> (phi, zeta) (slip.controller.ApexController)
    start_phi, start_zeta: (M,) commands of the warm-up strides; ground: (M, n) heights or None;
    sensor: slipsense.hil_sim.slip.sensor.SensorModel for the switch edges (None: ideal);
    terrain: a terrain model (estimator.terrain): the estimate is then its apex on the ground
    datum, the ground under the last stance tracked from its steps (the warm-up's ground is 0).
    """

    def __init__(
        self,
        params,
        controller: Callable,
        start_phi: np.ndarray,
        start_zeta: np.ndarray,
        estimator: Estimator | None = None,
        sensor=None,
        ground: np.ndarray | None = None,
        warmup: int = WARMUP,
        terrain=None,
    ) -> None:
        self.params = params
        self.controller = controller
        self.start = (np.asarray(start_phi, float), np.asarray(start_zeta, float))
        self.estimator = estimator
        self.sensor = sensor
        self.ground = ground
        self.warmup = warmup
        m = len(self.start[0])
        self.t_apex = np.zeros(m)
        self.prev: tuple[np.ndarray, ...] | None = None  # apex and command of the last stride
        self.edges: list[tuple[np.ndarray, np.ndarray]] = []  # measured (t_td, t_lo) per stride
        self.commands: list[tuple[np.ndarray, np.ndarray]] = []
        self.estimates: list[np.ndarray] = []  # (M, 2) estimate of apex i used at touchdown i
        self.terrain = terrain
        self.tracker = None
        if terrain is not None:
            from slipsense.model_export.estimator.terrain import GroundTracker

            self.tracker = GroundTracker(np.zeros(m))

    def _record_last_stride(self, i: int, xdot: np.ndarray, y: np.ndarray) -> None:
        from slipsense.hil_sim.slip.batch import stride_batch

        px, py, pphi, pzeta = self.prev
        h = 0.0 if self.ground is None else self.ground[:, i - 1]
        b = stride_batch(self.params, px, py, pphi, pzeta, h)
        alive = np.isfinite(xdot)
        if not np.allclose(b.xdot_next[alive], xdot[alive], rtol=0, atol=1e-9):
            raise RuntimeError("closed loop: rerun stride disagrees with the rollout's apex")
        t_td = self.t_apex + b.t_fall
        t_lo = t_td + b.t_stance
        self.t_apex = t_lo + b.t_rise
        meas = (t_td, t_lo) if self.sensor is None else self.sensor.edge_times(t_td, t_lo)
        self.edges.append(meas)

    def _estimate(self, i: int) -> np.ndarray:
        (td0, lo0), (td1, lo1) = self.edges[i - 2], self.edges[i - 1]
        (p0, z0), (p1, z1) = self.commands[i - 2], self.commands[i - 1]
        cols = window_features(
            np.column_stack([td0, td1]), np.column_stack([lo0, lo1]),
            np.column_stack([p0, p1]), np.column_stack([z0, z1]),
        )
        if self.tracker is not None:
            from slipsense.model_export.estimator.features import HISTORY_INPUTS, feature_matrix

            return self.tracker.step(self.terrain, self.estimator,
                                     feature_matrix(cols, HISTORY_INPUTS))
        return predict(self.estimator, cols)[:, 2:4]  # apex i, predicted at liftoff i-1

    def __call__(self, i: int, xdot: np.ndarray, y: np.ndarray):
        if i >= 1:
            self._record_last_stride(i, xdot, y)
        if i < self.warmup:
            phi, zeta = self.start
            est = np.column_stack([xdot, y])
        else:
            est = np.column_stack([xdot, y]) if self.estimator is None else self._estimate(i)
            phi, zeta = self.controller(i, est[:, 0], est[:, 1])
        phi = np.where(np.isfinite(xdot), phi, np.nan)
        zeta = np.where(np.isfinite(xdot), zeta, np.nan)
        self.estimates.append(est)
        self.commands.append((phi, zeta))
        # rollout updates its state arrays in place after the call: keep copies.
        self.prev = (xdot.copy(), y.copy(), phi, zeta)
        return phi, zeta


@dataclass
class LoopRun:
    """A closed-loop rollout and what the policy saw."""

    rollout: object  # slipsense.hil_sim.slip.rollout.Rollout
    estimates: np.ndarray  # (M, n) x 2: estimate of apex i used at touchdown i
    start_ok: np.ndarray  # (M,) the start state has a dead-beat gait


def run_loop(
    params,
    controller,
    xdot0,
    y0,
    n_strides: int,
    estimator: Estimator | None = None,
    sensor=None,
    ground: np.ndarray | None = None,
    start=None,
    terrain=None,
) -> LoopRun:
    """Closed loop from steady gaits at (xdot0, y0): WARMUP dead-beat strides, then control.

    Start states without a dead-beat gait are not run (they fail at stride 0, INVALID_INPUT).
    start: a hil_sim.slip.deadbeat.DeadbeatResult for (xdot0, y0) already solved (else solved here).
    """
    from slipsense.hil_sim.slip.deadbeat import deadbeat
    from slipsense.hil_sim.slip.rollout import rollout

    xdot0 = np.atleast_1d(np.asarray(xdot0, float))
    y0 = np.atleast_1d(np.asarray(y0, float))
    db = deadbeat(params, xdot0, y0) if start is None else start
    ok = np.asarray(db.ok)
    pol = ClosedLoopPolicy(params, controller, db.phi_td, db.zeta_td, estimator, sensor, ground,
                           terrain=terrain)
    ro = rollout(params, np.where(ok, xdot0, np.nan), np.where(ok, y0, np.nan), pol,
                 n_strides + WARMUP, ground)
    return LoopRun(ro, np.stack(pol.estimates, axis=1), ok)
