"""The coverage table of report.leave_one_out: a family whose (apex, command) pairs lie apart
from the others must stand out."""

from __future__ import annotations

import numpy as np

from slipsense.model_export.estimator.dataset import Dataset
from slipsense.model_export.report.leave_one_out import coverage_rows, training_set


def _dataset(n_per_family: int, far: int) -> Dataset:
    """Three families whose samples share one apex/command cloud, except family `far`, whose
    stance-i command sits in a corner the others never reach."""
    rng = np.random.default_rng(3)
    n = 3 * n_per_family
    family = np.repeat(np.arange(3), n_per_family)
    targets = rng.uniform(0.0, 1.0, (n, 4))
    phi = rng.uniform(1.6, 1.9, (n, 2))
    zeta = rng.uniform(0.8, 0.9, (n, 2))
    if far >= 0:
        phi[family == far, 1] = rng.uniform(2.2, 2.3, n_per_family)
    zero = np.zeros((n, 2))
    return Dataset(zero, zero, phi, zeta, np.zeros(n), targets, np.arange(n), family)


def _medians(rows: list[str]) -> dict[str, tuple[float, float]]:
    out = {}
    for row in rows[2:]:
        name, stance, window = (c.strip() for c in row.strip("|").split("|"))
        out[name] = (float(stance.split("/")[0]), float(window.split("/")[0]))
    return out


def test_a_family_apart_from_the_others_is_the_farthest_in_both_spaces():
    med = _medians(coverage_rows(_dataset(2000, far=1), ["a", "b", "c"]))
    assert set(med) == {"a", "b", "c"}
    for space in (0, 1):
        assert med["b"][space] > 2 * max(med["a"][space], med["c"][space]), med


def test_families_from_one_distribution_are_equally_covered():
    med = _medians(coverage_rows(_dataset(2000, far=-1), ["a", "b", "c"]))
    stance = [m[0] for m in med.values()]
    assert max(stance) < 1.5 * min(stance), med


def test_left_out_means_none_of_its_samples_and_alone_only_its_own():
    ds = _dataset(50, far=-1)
    names = ["a", "b", "c"]
    out = training_set(ds, names, "b", alone=False)
    alone = training_set(ds, names, "b", alone=True)
    assert len(out) == 100 and not np.any(out.family == 1)
    assert len(alone) == 50 and np.all(alone.family == 1)
    np.testing.assert_array_equal(alone.targets, ds.targets[ds.family == 1])
