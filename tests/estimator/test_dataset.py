"""The estimator's dataset: rollouts seen through the switch, checked against physics and the
reference integrator (not against the dataset code itself)."""

from __future__ import annotations

import numpy as np
import pytest

from slipsense.hil_sim.slip.model import ApexState, SlipParams, TouchdownCommand
from slipsense.hil_sim.slip.reference import stride
from slipsense.model_export.estimator.dataset import (
    RANGES,
    Dataset,
    SensorSpec,
    generate,
    load_dataset,
)


@pytest.fixture(scope="module")
def ds() -> Dataset:
    return generate(3000, seed=7, chunk_runners=1500, progress=False)


def test_size_ranges_and_determinism(ds):
    assert len(ds) == 3000
    (x0, x1), (y0, y1) = RANGES["state"]["xdot"], RANGES["state"]["y"]
    assert np.all((ds.targets[:, 0] >= x0) & (ds.targets[:, 0] <= x1))
    assert np.all((ds.targets[:, 1] >= y0) & (ds.targets[:, 1] <= y1))
    assert np.all(np.isfinite(ds.targets)) and np.all(np.isfinite(ds.t_td))
    # Samples cover the state range, not a corner of it.
    assert np.ptp(ds.targets[:, 0]) > 0.8 * (x1 - x0) and np.ptp(ds.targets[:, 1]) > 0.8 * (y1 - y0)
    again = generate(3000, seed=7, chunk_runners=1500, progress=False)
    np.testing.assert_array_equal(again.t_lo, ds.t_lo)
    other = generate(50, seed=8, chunk_runners=100, progress=False)
    assert not np.array_equal(other.targets, ds.targets[:50])


def test_strides_agree_with_reference_integrator(ds):
    # Stride i from the recorded apex i under command i, with scipy's DOP853 reference.
    f = ds.features()
    params = SlipParams(**ds.meta["params"])
    for k in np.random.default_rng(0).choice(len(ds), 8, replace=False):
        r = stride(
            params,
            ApexState(*ds.targets[k, :2]),
            TouchdownCommand(ds.phi_td[k, 1], ds.zeta_td[k, 1]),
        )
        assert r.ok
        assert abs(r.t_stance - f["t_stance"][k]) < 1e-7
        assert abs(r.t_fall - ds.t_fall[k]) < 1e-7
        assert abs(r.next_apex.xdot - ds.targets[k, 2]) < 1e-7
        assert abs(r.next_apex.y - ds.targets[k, 3]) < 1e-7


def test_flight_holds_the_ascent_after_the_previous_stance(ds):
    f = ds.features()
    y = ds.targets[:, 1]
    # T_f,i = ascent (from a liftoff height between 0 and 1, y'' = -1) + fall to touchdown i.
    ascent = f["t_flight"] - ds.t_fall
    assert np.all(ascent >= np.sqrt(2 * (y - 1.0)) - 1e-9)
    assert np.all(ascent <= np.sqrt(2 * y) + 1e-9)
    # The fall itself follows from the apex height and the touchdown geometry.
    drop = y - ds.zeta_td[:, 1] * np.sin(ds.phi_td[:, 1])
    np.testing.assert_allclose(ds.t_fall, np.sqrt(2 * drop), atol=1e-9)


def test_sensor_bias_moves_time_between_phases(ds):
    clean = ds.features()
    biased = ds.features(SensorSpec(bias_td=0.003, bias_lo=-0.002))
    np.testing.assert_allclose(biased["t_stance"] - clean["t_stance"], -0.005, atol=1e-12)
    np.testing.assert_allclose(biased["t_flight"] - clean["t_flight"], 0.005, atol=1e-12)
    np.testing.assert_array_equal(biased["phi_td"], clean["phi_td"])
    noisy = ds.features(SensorSpec(noise_std=0.001), seed=1)
    d = noisy["t_stance"] - clean["t_stance"]
    assert 0.001 < d.std() < 0.002  # two independent edges: sqrt(2) * 0.001


def test_save_load_roundtrip_and_bad_files(ds, tmp_path):
    path = ds.save(tmp_path / "d" / "ds.npz")
    back = load_dataset(path)
    np.testing.assert_array_equal(back.targets, ds.targets)
    assert back.meta["params"] == ds.meta["params"] and len(back.meta["sha256"]) == 64
    (tmp_path / "junk.npz").write_bytes(b"nope")
    with pytest.raises(ValueError, match="not a slipsense dataset"):
        load_dataset(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match=r"missing array\(s\)"):
        load_dataset(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="not found"):
        load_dataset(tmp_path / "absent.npz")


def test_bad_sensor_spec_names_field():
    with pytest.raises(ValueError, match="noise_std"):
        SensorSpec(noise_std=float("nan"))
