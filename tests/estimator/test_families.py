"""The controller families the dataset is rolled out under: each does what its name promises
(checked on the commands of real rollouts), and the dataset holds every family in its share."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.rollout import rollout
from slipsense.model_export.estimator.dataset import RANGES, generate
from slipsense.model_export.estimator.families import FAMILIES, deadbeat_map

PARAMS = SlipParams()
BOX = RANGES["command_box"]


def _roll(family: str, m: int = 300, n: int = 6, seed: int = 3):
    rng = np.random.default_rng(seed)
    s = RANGES["state"]
    policy = FAMILIES[family](PARAMS, RANGES, rng)
    return rollout(PARAMS, rng.uniform(*s["xdot"], m), rng.uniform(*s["y"], m), policy, n)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_family_commands_inside_the_box_and_mostly_survives(family):
    ro = _roll(family)
    phi, zeta = ro.phi_td[np.isfinite(ro.phi_td)], ro.zeta_td[np.isfinite(ro.zeta_td)]
    assert phi.size and np.all((phi >= BOX["phi_td"][0]) & (phi <= BOX["phi_td"][1]))
    assert np.all((zeta >= BOX["zeta_td"][0]) & (zeta <= BOX["zeta_td"][1]))
    # the first stride of every runner completes often enough to feed the dataset
    assert np.mean(ro.failure[:, 0] == 0) > 0.2


def test_fixed_holds_one_command_per_runner_and_uniform_does_not():
    held = _roll("fixed")
    ok = held.ok
    assert ok.sum() > 5
    assert np.all(np.ptp(held.phi_td[ok], axis=1) == 0.0)
    uni = _roll("uniform")
    first = uni.failure[:, 1] == 0
    assert np.all(np.abs(np.diff(uni.phi_td[first, :2], axis=1)) > 0)


def test_raibert_uses_no_preload_when_energy_is_to_spare():
    ro = _roll("raibert", m=600)
    zeta = ro.zeta_td[np.isfinite(ro.zeta_td)]
    assert np.mean(zeta == 1.0) > 0.1  # the legal no-preload command the old data never had
    assert np.mean(zeta < 1.0) > 0.1


def test_at_limits_puts_a_quarter_of_each_command_on_a_limit_and_the_rest_inside():
    ro = _roll("at_limits", m=2000, n=2)
    phi, zeta = ro.phi_td[:, 0], ro.zeta_td[:, 0]
    on_phi = np.isin(phi, BOX["phi_td"])
    on_zeta = np.isin(zeta, BOX["zeta_td"])
    # widened by 0.12 rad of 0.73 and 0.05 of 0.30 on each side: 0.248 and 0.25 expected
    assert 0.2 < on_phi.mean() < 0.3 and 0.2 < on_zeta.mean() < 0.3
    assert np.ptp(phi[~on_phi]) > 0.6 and np.ptp(zeta[~on_zeta]) > 0.25


def test_deadbeat_noise_scatters_around_the_deadbeat_command():
    ro = _roll("deadbeat_noise")
    command, _ = deadbeat_map(PARAMS, RANGES)
    phi_db, _ = command(ro.xdot[:, 0], ro.y[:, 0])
    d = ro.phi_td[:, 0] - phi_db
    inside = (phi_db > BOX["phi_td"][0] + 0.15) & (phi_db < BOX["phi_td"][1] - 0.15)
    std = RANGES["command_noise"]["phi_td_std"]
    assert abs(np.std(d[inside]) - std) < 0.3 * std and abs(np.mean(d[inside])) < 0.3 * std


def test_random_walk_steps_are_correlated():
    ro = _roll("random_walk", n=8)
    ok = ro.ok
    steps = np.abs(np.diff(ro.phi_td[ok], axis=1))
    spread = np.ptp(ro.phi_td[ok][:, 0])  # between runners
    assert np.median(steps) < 0.25 * spread


def test_dataset_holds_each_family_in_its_share():
    ranges = {**RANGES, "families": {"er": 1.0, "uniform": 3.0}}
    ds = generate(2000, seed=5, ranges=ranges, chunk_runners=800, progress=False)
    names = ds.meta["family_names"]
    counts = np.bincount(ds.family, minlength=len(names))
    assert counts[names.index("er")] == 500 and counts[names.index("uniform")] == 1500
    with pytest.raises(ValueError, match="families"):
        generate(10, ranges={**RANGES, "families": {"pid": 1.0}}, progress=False)
    assert math.isclose(BOX["phi_td"][0], math.pi / 2)
