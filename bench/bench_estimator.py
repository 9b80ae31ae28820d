"""Estimator speed: dataset generation rate, and the committed MLP against the inversion baseline
(the non-learned estimator) per sample, both measured here in the same run."""

from __future__ import annotations

import time

import numpy as np


def main() -> None:
    import torch

    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.model_export.estimator.baseline import invert_history
    from slipsense.model_export.estimator.card import load_model
    from slipsense.model_export.estimator.dataset import generate
    from slipsense.model_export.estimator.families import deadbeat_grid
    from slipsense.model_export.estimator.features import HISTORY_INPUTS, feature_matrix

    torch.set_num_threads(1)  # as in training: faster than 2 on the shared 2-core VM
    generate(10, seed=1, chunk_runners=10, progress=False)  # solve the cached dead-beat grid once
    t0 = time.perf_counter()
    ds = generate(40_000, seed=1, progress=False)
    t_gen = time.perf_counter() - t0
    print(
        f"dataset: {len(ds)} samples in {t_gen:.1f} s = {len(ds) / t_gen:.0f} samples/s "
        f"(dead-beat grid cached: {deadbeat_grid.cache_info().hits} hits)"
    )

    X = feature_matrix(ds.features(), HISTORY_INPUTS)[:300]
    t0 = time.perf_counter()
    inv = invert_history(SlipParams(**ds.meta["params"]), X)
    t_inv = (time.perf_counter() - t0) / len(X)
    m = load_model("default")
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        est = m.predict(X)
    t_mlp = (time.perf_counter() - t0) / (reps * len(X))
    e_inv = np.nanmean(np.abs(inv.estimate[:, :2] - ds.targets[:300, :2]), axis=0)
    e_mlp = np.mean(np.abs(est[:, :2] - ds.targets[:300, :2]), axis=0)
    print(
        f"history inversion: {t_inv * 1e3:.2f} ms/sample (MAE x' {e_inv[0]:.1e}, y {e_inv[1]:.1e});"
        f" MLP 'default' batch of 300: {t_mlp * 1e6:.2f} us/sample (MAE x' {e_mlp[0]:.1e}, "
        f"y {e_mlp[1]:.1e}); ratio inversion / MLP = {t_inv / t_mlp:.0f}x"
    )


if __name__ == "__main__":
    main()
