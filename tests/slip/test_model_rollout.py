"""Multi-stride rollouts: event-time bookkeeping, failures that stick, ground heights."""

import math

import numpy as np
import pytest

from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.controller import FixedCommand
from slipsense.hil_sim.slip.model import Failure, SlipParams
from slipsense.hil_sim.slip.rollout import rollout

GAIT = (1.93291539, 0.90284158)  # about the dead-beat command at (1.6, 1.3) for the defaults


def test_times_positions_and_chaining():
    p = SlipParams()
    ro = rollout(p, np.array([1.6, 1.7]), np.array([1.3, 1.25]), FixedCommand(*GAIT), 4)
    assert ro.shape == (2, 4) and ro.ok.all()
    np.testing.assert_array_equal(ro.t_apex[:, 0], 0.0)
    np.testing.assert_allclose(ro.t_td, ro.t_apex + ro.t_fall, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ro.t_lo, ro.t_td + ro.t_stance, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ro.t_apex[:, 1:], (ro.t_lo + ro.t_rise)[:, :-1], atol=1e-12)
    np.testing.assert_array_equal(ro.xdot[:, 1:], ro.xdot_next[:, :-1])
    np.testing.assert_array_equal(ro.y[:, 1:], ro.y_next[:, :-1])
    # Each stride equals a single batch stride from the same apex and command.
    b = stride_batch(p, ro.xdot[1, 2], ro.y[1, 2], *GAIT)
    assert ro.t_stance[1, 2] == b.t_stance[0] and ro.y_next[1, 2] == b.y_next[0]
    np.testing.assert_allclose(ro.x_foot[1, 2] - ro.x_apex[1, 2], b.x_foot[0])


def test_policy_sees_each_apex_and_stride_index():
    seen = []

    def policy(i, xdot, y):
        seen.append((i, xdot.copy(), y.copy()))
        return np.full_like(xdot, GAIT[0]), np.full_like(xdot, GAIT[1])

    ro = rollout(SlipParams(), [1.6], [1.3], policy, 3)
    assert [s[0] for s in seen] == [0, 1, 2]
    for i, xd, y in seen:
        assert xd[0] == ro.xdot[0, i] and y[0] == ro.y[0, i]


def test_a_failed_runner_stays_failed():
    # Runner 1 gets a command outside the limits at stride 1; runner 0 runs on.
    def policy(i, xdot, y):
        phi = np.full_like(xdot, GAIT[0])
        if i == 1:
            phi[1] = 3.0
        return phi, np.full_like(xdot, GAIT[1])

    ro = rollout(SlipParams(), [1.6, 1.6], [1.3, 1.3], policy, 4)
    assert list(ro.failed_at) == [-1, 1]
    assert list(ro.failure[1]) == [0, Failure.COMMAND_OUT_OF_LIMITS] * 1 + [5, 5]
    assert ro.runner_failure[1] == Failure.COMMAND_OUT_OF_LIMITS
    assert np.isfinite(ro.y_next[1, 0]) and np.isnan(ro.y_next[1, 1:]).all()
    assert np.isnan(ro.t_td[1, 2:]).all() and np.isnan(ro.xdot[1, 2:]).all()
    assert ro.ok[0] and np.isfinite(ro.y_next[0]).all()


def test_ground_heights_move_touchdown():
    p = SlipParams()
    ground = np.array([[0.0, 0.1, -0.1], [0.0, 0.0, 0.0]])
    ro = rollout(p, [1.6, 1.6], [1.3, 1.3], FixedCommand(*GAIT), 3, ground=ground)
    assert ro.ok.all()
    y_td = ground + GAIT[1] * math.sin(GAIT[0])
    np.testing.assert_allclose(ro.t_fall, np.sqrt(2 * (ro.y - y_td)), atol=1e-13)
    # A step up shortens the fall from the same apex (stride 1 starts from the same apex).
    assert ro.t_fall[0, 1] < ro.t_fall[1, 1]
    np.testing.assert_array_equal(ro.h, ground)


def test_invalid_starts_and_arguments():
    ro = rollout(SlipParams(), [math.nan, 1.6], [1.3, 1.3], FixedCommand(*GAIT), 2)
    assert list(ro.failed_at) == [0, -1]
    assert (ro.failure[0] == Failure.INVALID_INPUT).all()
    with pytest.raises(ValueError, match="^ground: need shape"):
        rollout(SlipParams(), [1.6], [1.3], FixedCommand(*GAIT), 2, ground=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="^n_strides"):
        rollout(SlipParams(), [1.6], [1.3], FixedCommand(*GAIT), 0)
    with pytest.raises(ValueError, match="^xdot0, y0"):
        rollout(SlipParams(), [1.6, 1.5], [1.3], FixedCommand(*GAIT), 1)
