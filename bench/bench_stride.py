"""Strides per second: the batch path against the scipy reference, same strides, same run.

Random strides over the documented state and command ranges (the agreement test's distribution);
the reference runs a subset (it is slow), and the batch accuracy against it is printed too, so the
ratio is at a stated accuracy. Also times the estimator's workload: a 50,000-runner x 5-stride
rollout.  Run: .venv/bin/python -m bench.bench_stride
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hil_sim import reference
from hil_sim.batch import stride_batch
from hil_sim.controller import ApexController
from hil_sim.model import (
    PHI_TD_MAX,
    PHI_TD_MIN,
    XDOT_RANGE,
    Y_RANGE,
    ZETA_TD_MAX,
    ZETA_TD_MIN,
    ApexState,
    SlipParams,
    TouchdownCommand,
)
from hil_sim.rollout import rollout


def _sample(rng, n):
    return (rng.uniform(*XDOT_RANGE, n), rng.uniform(*Y_RANGE, n),
            rng.uniform(PHI_TD_MIN, PHI_TD_MAX, n), rng.uniform(ZETA_TD_MIN, ZETA_TD_MAX, n))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-batch", type=int, default=20_000, help="strides for the batch timing")
    ap.add_argument("--n-ref", type=int, default=300, help="strides for the reference timing")
    ap.add_argument("--repeats", type=int, default=3, help="best-of repeats (batch)")
    ap.add_argument("--runners", type=int, default=50_000, help="rollout runners (0: skip)")
    args = ap.parse_args(argv)
    params = SlipParams()
    rng = np.random.default_rng(1)
    xd, y, ph, z = _sample(rng, args.n_batch)

    stride_batch(params, xd[:100], y[:100], ph[:100], z[:100])  # warm-up
    t_batch = min(_timed(lambda: stride_batch(params, xd, y, ph, z)) for _ in range(args.repeats))
    n = args.n_ref
    t0 = time.process_time()
    ref = [reference.stride(params, ApexState(xd[i], y[i]), TouchdownCommand(ph[i], z[i]))
           for i in range(n)]
    t_ref = time.process_time() - t0

    b = stride_batch(params, xd[:n], y[:n], ph[:n], z[:n])
    ok = np.array([r.ok for r in ref])
    err = max(np.max(np.abs(b.xdot_next[ok] - [r.next_apex.xdot for r in np.array(ref)[ok]])),
              np.max(np.abs(b.y_next[ok] - [r.next_apex.y for r in np.array(ref)[ok]])))
    rate_b, rate_r = args.n_batch / t_batch, n / t_ref
    print(f"reference (solve_ivp DOP853, rtol=atol=1e-12): {rate_r:10.1f} strides/s ({n} strides)")
    print(f"batch (N={args.n_batch}):                         {rate_b:10.1f} strides/s")
    print(f"ratio batch/reference: {rate_b / rate_r:.0f}x   (max |apex diff| on the {ok.sum()} "
          f"successful reference strides: {err:.1e})")

    if args.runners:
        ctrl = ApexController(params, 1.8, 1.2)
        m = args.runners
        x0, y0 = rng.uniform(*XDOT_RANGE, m), rng.uniform(*Y_RANGE, m)
        t = _timed(lambda: rollout(params, x0, y0, ctrl, 5))
        print(f"rollout {m} runners x 5 strides under the test controller: {t:.2f} s "
              f"({5 * m / t:.0f} strides/s)")


def _timed(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


if __name__ == "__main__":
    main()
