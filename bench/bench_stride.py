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

from slipsense.hil_sim.slip import reference
from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.controller import ApexController
from slipsense.hil_sim.slip.model import (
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
from slipsense.hil_sim.slip.rollout import rollout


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

    def batch(workers: int):
        return lambda: stride_batch(params, xd, y, ph, z, workers=workers)

    stride_batch(params, xd[:100], y[:100], ph[:100], z[:100])  # warm-up
    b1 = min((_timed(batch(1)) for _ in range(args.repeats)), key=lambda t: t[0])
    b2 = min((_timed(batch(2)) for _ in range(args.repeats)), key=lambda t: t[0])
    n = args.n_ref
    ref = []
    r = _timed(lambda: ref.extend(
        reference.stride(params, ApexState(xd[i], y[i]), TouchdownCommand(ph[i], z[i]))
        for i in range(n)))

    bb = stride_batch(params, xd[:n], y[:n], ph[:n], z[:n])
    ok = np.flatnonzero([s.ok for s in ref])
    err = max(max(abs(bb.xdot_next[i] - ref[i].next_apex.xdot) for i in ok),
              max(abs(bb.y_next[i] - ref[i].next_apex.y) for i in ok))
    nb = args.n_batch
    print(f"{'path':44} {'wall strides/s':>15} {'cpu strides/s':>14}")
    print(f"{'reference (solve_ivp DOP853, rtol=atol=1e-12)':44} {n / r[0]:15.0f} {n / r[1]:14.0f}")
    print(f"{f'batch, 1 thread (N={nb})':44} {nb / b1[0]:15.0f} {nb / b1[1]:14.0f}")
    print(f"{f'batch, 2 threads (N={nb})':44} {nb / b2[0]:15.0f} {'':>14}")
    print(f"ratio batch/reference: {r[1] / n * nb / b1[1]:.0f}x cpu time (1 thread), "
          f"{r[0] / n * nb / b2[0]:.0f}x wall clock on 2 threads")
    print(f"max |next apex, batch - reference| over the {ok.size} successful of {n} reference "
          f"strides: {err:.1e}")

    if args.runners:
        ctrl = ApexController(params, 1.8, 1.2)
        m = args.runners
        x0, y0 = rng.uniform(*XDOT_RANGE, m), rng.uniform(*Y_RANGE, m)
        t = _timed(lambda: rollout(params, x0, y0, ctrl, 5))
        print(f"rollout {m} runners x 5 strides under the test controller: {t[0]:.2f} s wall "
              f"({5 * m / t[0]:.0f} strides/s)")


def _timed(fn) -> tuple[float, float]:
    """(wall seconds, this process's cpu seconds) of one call."""
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


if __name__ == "__main__":
    main()
