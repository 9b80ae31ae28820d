"""The non-learned baseline: invert the forward stride map numerically (hil_sim.slip.batch).

Two inversions, both vectorized Levenberg-Marquardt on stride_batch with finite-difference
Jacobians:

- ``invert_history`` (7 inputs): unknown apex i-1. Stride i-1 under its command must give the
  measured T_s,i-1; its ascent plus stride i's fall must give T_f,i; stride i must give T_s,i.
  Three equations, two unknowns: exact for noise-free data, least squares with noise.
- ``invert_steady`` (4 inputs): unknown apex i. Without stride i-1 the ascent inside T_f,i is not
  known; the baseline assumes the gait is steady (stride i-1 = stride i), so
  T_f,i = t_rise(apex i) + t_fall(apex i). Exact only on the dead-beat manifold.

Besides the estimate, each inversion returns the local sensitivity of the apex to timing errors
(the largest singular value of d(apex)/d(durations)): large values mark the "hard" regions where
any estimator amplifies sensor noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from slipsense.model_export.estimator.features import FOUR_INPUTS, HISTORY_INPUTS

Residual = Callable[[np.ndarray], np.ndarray]

_FD_STEP = 1e-6
_MAX_IT = 40
_TOL = 1e-11  # residual norm (non-dimensional time) counted as converged


@dataclass
class Inversion:
    estimate: np.ndarray  # (N, 4) xdot, y, xdot_next, y_next (NaN where no stride solved)
    residual: np.ndarray  # (N,) final residual norm (non-dimensional time)
    converged: np.ndarray  # (N,) residual < 1e-8: an exact fit (noisy durations fit inexactly)
    sensitivity: np.ndarray  # (N,) largest singular value of d(apex)/d(measured durations)
    iterations: int
    # (N,) history only: the measured durations' offset from the flat-ground strides, along the
    # one direction no apex i-1 explains, in units of edge time (history_inconsistency)
    inconsistency: np.ndarray | None = None


def _jacobian(F: Residual, u: np.ndarray, r: np.ndarray) -> np.ndarray:
    cols = []
    for k in range(u.shape[1]):
        du = np.zeros_like(u)
        du[:, k] = _FD_STEP
        cols.append((F(u + du) - r) / _FD_STEP)
    return np.stack(cols, axis=2)  # (N, n_res, n_unknown)


def levenberg_marquardt(F: Residual, u0: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Minimize |F(u)|^2 per row; F maps (N, 2) -> (N, m) with NaN where a stride failed.

    Returns (u, residual norm, iterations). Each row keeps its own damping.
    """
    u = u0.astype(np.float64).copy()
    r = F(u)
    cost = np.sum(r * r, axis=1)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    lam = np.full(len(u), 1e-3)
    it = 0
    while it < _MAX_IT:
        active = cost > _TOL**2
        if not active.any():
            break
        it += 1
        J = _jacobian(F, u, r)
        JtJ = np.einsum("nmi,nmj->nij", J, J)
        g = np.einsum("nmi,nm->ni", J, r)
        A = JtJ + lam[:, None, None] * (
            np.eye(2) * np.diagonal(JtJ, axis1=1, axis2=2)[:, None, :] + 1e-12 * np.eye(2)
        )
        ok = active & np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(g), axis=1)
        step = np.zeros_like(u)
        step[ok] = -np.linalg.solve(A[ok], g[ok][..., None])[..., 0]
        trial = u + step
        r_t = F(trial)
        c_t = np.sum(r_t * r_t, axis=1)
        better = ok & np.isfinite(c_t) & (c_t < cost)
        u[better], r[better], cost[better] = trial[better], r_t[better], c_t[better]
        lam = np.where(better, np.maximum(lam / 3, 1e-9), np.minimum(lam * 4, 1e8))
    return u, np.sqrt(cost), it


def _batch(params, xdot, y, phi, zeta):
    from slipsense.hil_sim.slip.batch import stride_batch

    return stride_batch(params, xdot, y, phi, zeta)


def _sensitivity(J: np.ndarray, u: np.ndarray, apex: Residual | None = None) -> np.ndarray:
    """Largest singular value of d(apex i)/d(durations) = d(apex i)/du * pinv(d(durations)/du).

    J is d(durations)/du at u (N, n_durations, 2); apex maps the unknowns u to apex i (None: u
    is apex i)."""
    if apex is not None:
        J_a = _jacobian(apex, u, apex(u))
    else:
        J_a = np.broadcast_to(np.eye(u.shape[1]), (len(u), u.shape[1], u.shape[1]))
    ok = np.all(np.isfinite(J), axis=(1, 2)) & np.all(np.isfinite(J_a), axis=(1, 2))
    out = np.full(len(u), np.nan)
    if ok.any():
        M = J_a[ok] @ np.linalg.pinv(J[ok])
        out[ok] = np.linalg.svd(M, compute_uv=False)[:, 0]
    return out


def _initial_guess(params, X: np.ndarray, n_grid: int = 13) -> np.ndarray:
    """Apex i guess: height from a symmetric flight, speed from a 1-D search on T_s."""
    t_f, t_s, phi, zeta = X[:, 0], X[:, 1], X[:, 2], X[:, 3]
    y0 = zeta * np.sin(phi) + t_f**2 / 8.0
    cand = np.linspace(0.6, 3.0, n_grid)
    n = len(X)
    b = _batch(
        params,
        np.repeat(cand[None], n, 0).ravel(),
        np.repeat(y0, n_grid),
        np.repeat(phi, n_grid),
        np.repeat(zeta, n_grid),
    )
    err = np.abs(b.t_stance.reshape(n, n_grid) - t_s[:, None])
    err = np.where(np.isfinite(err), err, np.inf)
    return np.column_stack([cand[np.argmin(err, axis=1)], y0])


# Restart grid (apex states) for rows whose first solve does not converge; LM restarts from the
# _N_RESTARTS best grid points of each such row, and the row keeps its best solve. One start is
# not enough on stiff or soft legs, where the cost has several basins inside the state range.
_RETRY_GRID = (np.linspace(0.3, 3.4, 16), np.linspace(0.9, 4.0, 14))  # beyond dataset.RANGES
_N_RESTARTS = 6


def _solve(
    make_durations: Callable[[np.ndarray], Residual],
    X: np.ndarray,
    meas: np.ndarray,
    u0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int]:
    """LM from u0; rows that do not converge restart from the best points of _RETRY_GRID.

    make_durations(X_rows) returns the forward map u -> predicted durations for those rows."""
    u, res, it = levenberg_marquardt(lambda v: make_durations(X)(v) - meas, u0)
    bad = np.flatnonzero(res >= 1e-8)
    if len(bad):
        gx, gy = np.meshgrid(*_RETRY_GRID, indexing="ij")
        cand = np.column_stack([gx.ravel(), gy.ravel()])
        k = len(cand)
        rep = np.repeat(bad, k)
        r = make_durations(X[rep])(np.tile(cand, (len(bad), 1))) - meas[rep]
        cost = np.sum(r * r, axis=1).reshape(len(bad), k)
        best = np.argsort(np.where(np.isfinite(cost), cost, np.inf), axis=1)[:, :_N_RESTARTS]
        starts = cand[best].reshape(-1, 2)  # (len(bad) * n, 2), row-major per bad row
        n = best.shape[1]
        rows = np.repeat(bad, n)
        F_bad = make_durations(X[rows])
        u2, res2, it2 = levenberg_marquardt(lambda v: F_bad(v) - meas[rows], starts)
        res2 = np.where(np.isfinite(res2), res2, np.inf).reshape(len(bad), n)
        pick = np.argmin(res2, axis=1)
        u2 = u2.reshape(len(bad), n, 2)[np.arange(len(bad)), pick]
        res2 = res2[np.arange(len(bad)), pick]
        better = res2 < res[bad]
        u[bad[better]], res[bad[better]] = u2[better], res2[better]
        it += it2
    return u, res, it


def invert_steady(params, X: np.ndarray) -> Inversion:
    """4-input inversion (columns FOUR_INPUTS) under the steady-gait assumption."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != len(FOUR_INPUTS):
        raise ValueError(f"expected (N, 4) columns {list(FOUR_INPUTS)}, got {X.shape}")

    def make_durations(Xr: np.ndarray) -> Residual:
        def durations(u: np.ndarray) -> np.ndarray:
            b = _batch(params, u[:, 0], u[:, 1], Xr[:, 2], Xr[:, 3])
            return np.column_stack([b.t_rise + b.t_fall, b.t_stance])

        return durations

    u, res, it = _solve(make_durations, X, X[:, :2], _initial_guess(params, X))
    b = _batch(params, u[:, 0], u[:, 1], X[:, 2], X[:, 3])
    est = np.column_stack([u, b.xdot_next, b.y_next])
    conv = res < 1e-8
    est[~np.isfinite(res)] = np.nan  # with noisy durations the least-squares residual is > 0
    F = make_durations(X)
    return Inversion(est, res, conv, _sensitivity(_jacobian(F, u, F(u)), u), it)


def invert_history(params, X: np.ndarray) -> Inversion:
    """7-input inversion (columns HISTORY_INPUTS): solve for apex i-1, then run strides forward."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != len(HISTORY_INPUTS):
        raise ValueError(f"expected (N, 7) columns {list(HISTORY_INPUTS)}, got {X.shape}")

    def forward(Xr: np.ndarray, u: np.ndarray):
        b0 = _batch(params, u[:, 0], u[:, 1], Xr[:, 5], Xr[:, 6])
        b1 = _batch(params, b0.xdot_next, b0.y_next, Xr[:, 2], Xr[:, 3])
        return b0, b1

    def make_durations(Xr: np.ndarray) -> Residual:
        def durations(u: np.ndarray) -> np.ndarray:
            b0, b1 = forward(Xr, u)
            return np.column_stack([b0.t_stance, b0.t_rise + b1.t_fall, b1.t_stance])

        return durations

    def apex_i(u: np.ndarray) -> np.ndarray:
        b = forward(X, u)[0]
        return np.column_stack([b.xdot_next, b.y_next])

    meas = X[:, [4, 0, 1]]  # T_s,i-1, T_f,i, T_s,i
    # Apex i-1 is near apex i for gaits near dead-beat: start from the steady 4-input guess.
    u, res, it = _solve(make_durations, X, meas, _initial_guess(params, X[:, :4]))
    b0, b1 = forward(X, u)
    est = np.column_stack([b0.xdot_next, b0.y_next, b1.xdot_next, b1.y_next])
    conv = res < 1e-8
    est[~np.isfinite(res)] = np.nan  # with noisy durations the least-squares residual is > 0
    F = make_durations(X)
    f = F(u)
    J = _jacobian(F, u, f)  # one Jacobian at the solution serves both
    return Inversion(est, res, conv, _sensitivity(J, u, apex_i), it,
                     history_inconsistency(J, f, meas))


# The history durations (T_s,i-1, T_f,i, T_s,i) are differences of four switch edges
# (td i-1, lo i-1, td i, lo i): durations = _EDGES_TO_DURATIONS @ edges, so independent edge
# jitter of std s gives them the covariance s^2 * _EDGES_TO_DURATIONS @ _EDGES_TO_DURATIONS.T.
_EDGES_TO_DURATIONS = np.array([[-1.0, 1.0, 0.0, 0.0], [0.0, -1.0, 1.0, 0.0],
                                [0.0, 0.0, -1.0, 1.0]])
_DURATION_COV = _EDGES_TO_DURATIONS @ _EDGES_TO_DURATIONS.T


def history_inconsistency(J: np.ndarray, f: np.ndarray, meas: np.ndarray) -> np.ndarray:
    """Signed distance of the measured history durations from the flat-ground strides, along
    the normal n of the two-dimensional surface of consistent durations at the solved apex i-1,
    scaled by the edge jitter that direction carries: n.(meas - f) / sqrt(n' C n), with f the
    durations the solution gives and J (N, 3, 2) their derivative there.

    With independent Gaussian edge jitter of std s it is N(0, s^2) on flat ground (to first
    order), whatever the stride, so one limit in edge time serves every stride. It is the
    likelihood-ratio statistic of "one flat-ground stride" against any other durations: the
    reference a learned consistency check is measured against. NaN where no stride solved.
    """
    n = np.cross(J[:, :, 0], J[:, :, 1])
    scale = np.sqrt(np.einsum("ni,ij,nj->n", n, _DURATION_COV, n))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.einsum("ni,ni->n", n, meas - f) / scale


def _mae_p95(est: np.ndarray, truth: np.ndarray) -> str:
    err = np.abs(est[:, :2] - truth[:, :2])
    ok = np.all(np.isfinite(err), axis=1)
    e = err[ok]
    return " | ".join(f"{np.mean(e[:, k]):.4f} / {np.percentile(e[:, k], 95):.4f}" for k in (0, 1))


def _span(a: np.ndarray) -> str:
    return f"{np.percentile(a, 10):.2f}...{np.percentile(a, 90):.2f}"


def compare(dataset: Path, models: list[str], n: int) -> str:
    """Markdown table: the inversion baselines and the models on n held-out test samples, noise
    free and with the typical sensor errors, plus the hard-region split by sensitivity."""
    import time

    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.estimator.dataset import TYPICAL_SENSOR, load_dataset
    from slipsense.model_export.estimator.features import feature_matrix
    from slipsense.model_export.estimator.train import split_runners

    ds = load_dataset(dataset)
    loaded = [load_model(m) for m in models]
    seed = int(loaded[0].card.get("seed", 0)) if loaded else 0
    te = np.flatnonzero(split_runners(ds.runner, seed)[2])[:n]
    sub = ds.subset(te)
    params = SlipParams(**ds.meta["params"])
    views = {"noise-free": sub.features(), "typical": sub.features(TYPICAL_SENSOR, seed=seed + 2)}
    rows, sens = [], None
    for label, inv_fn, cols in (
        ("inversion, steady gait", invert_steady, FOUR_INPUTS),
        ("inversion, history", invert_history, HISTORY_INPUTS),
    ):
        cells = []
        for view, feats in views.items():
            t0 = time.perf_counter()
            inv = inv_fn(params, feature_matrix(feats, cols))
            dt = (time.perf_counter() - t0) / len(te) * 1e3
            cells.append(_mae_p95(inv.estimate, sub.targets))
            if view == "noise-free":
                t_clean = dt  # noisy durations never fit exactly: LM runs to its limit
                if cols is HISTORY_INPUTS:
                    sens = inv.sensitivity
        rows.append(
            f"| {label} | {len(cols)} | {cells[0]} | {cells[1]} | {t_clean:.2f} ms "
            f"(noisy {dt:.2f} ms) |"
        )
    for m in loaded:
        cells = []
        for feats in views.values():
            t0 = time.perf_counter()
            est = m.predict(feature_matrix(feats, m.inputs))
            dt = (time.perf_counter() - t0) / len(te) * 1e3
            cells.append(_mae_p95(est, sub.targets))
        rows.append(
            f"| MLP `{m.name}` {m.card['hidden']} | {len(m.inputs)} | {cells[0]} | "
            f"{cells[1]} | {dt * 1e3:.2f} us |"
        )
    head = (
        "| estimator | inputs | noise-free x' MAE / p95 | noise-free y MAE / p95 | typical x' "
        "MAE / p95 | typical y MAE / p95 | time per sample |\n|---|---|---|---|---|---|---|"
    )
    out = [head, *rows]
    # Which part of the typical sensor error costs what: jitter (+ timer) alone, bias alone.
    parts = {
        "jitter only": replace(TYPICAL_SENSOR, bias_td=0.0, bias_lo=0.0),
        "bias only": replace(TYPICAL_SENSOR, noise_std=0.0, quantum=0.0),
    }
    out += ["", "| model | sensor | x' MAE / p95 | y MAE / p95 |", "|---|---|---|---|"]
    for m in loaded:
        for label, spec in parts.items():
            feats = sub.features(spec, seed=seed + 2)
            cells = _mae_p95(m.predict(feature_matrix(feats, m.inputs)), sub.targets)
            out.append(f"| `{m.name}` | {label} | {cells} |")
    if sens is not None and loaded:
        hard = sens >= np.nanpercentile(sens, 90)
        out += [
            "",
            f"Hard region: the 10% of test samples with the largest timing sensitivity "
            f"|d apex / d durations| >= {np.nanpercentile(sens, 90):.1f} (median "
            f"{np.nanmedian(sens):.1f}); MAE x' / y there vs elsewhere:",
            "",
        ]
        for m in loaded:
            for view, feats in views.items():
                err = np.abs(m.predict(feature_matrix(feats, m.inputs))[:, :2] - sub.targets[:, :2])
                out.append(
                    f"- `{m.name}`, {view}: hard {err[hard, 0].mean():.4f} / "
                    f"{err[hard, 1].mean():.4f}, elsewhere {err[~hard, 0].mean():.4f} / "
                    f"{err[~hard, 1].mean():.4f}"
                )
        xy, allxy = sub.targets[hard, :2], sub.targets[:, :2]
        out.append(
            f"- hard samples (10th-90th percentile): x' {_span(xy[:, 0])}, y {_span(xy[:, 1])}; "
            f"all samples: x' {_span(allxy[:, 0])}, y {_span(allxy[:, 1])}"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m slipsense.model_export.estimator.baseline",
        description="Compare the inversion baselines with trained models on held-out test "
        "samples of a dataset (noise-free and with the typical sensor errors); prints Markdown.",
    )
    p.add_argument(
        "--dataset",
        type=Path,
        default=Path("build/dataset/dataset.npz"),
        help="dataset .npz from `slipsense dataset` (default build/dataset/dataset.npz)",
    )
    p.add_argument(
        "--models",
        nargs="*",
        default=["default", "four_input"],
        help="model names or card paths (default: default four_input)",
    )
    p.add_argument("--n", type=int, default=1000, help="test samples to use (default 1000)")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)  # as in training: 2 threads are slower on a shared 2-core VM
    print(compare(args.dataset, args.models, args.n))


if __name__ == "__main__":
    main()
