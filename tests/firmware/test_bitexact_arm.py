"""The ARM build under QEMU against the Python integer reference, on >= 10,000 vectors.

test_bitexact.py checks the host-built C against fixedpoint.qref on the committed models, and
test_qemu_golden.py the host build against the ARM build; this closes the triangle directly: the
flash-ready core (SMLAD kernel, arm-none-eabi-gcc) running the committed default model on an
emulated STM32F405 gives exactly qref's outputs and status bits, saturation cases included.
"""

from __future__ import annotations

import numpy as np

from slipsense import qemu
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.dataset import generate
from slipsense.model_export.estimator.features import feature_matrix
from slipsense.model_export.fixedpoint.exporter import golden_inputs
from slipsense.model_export.fixedpoint.qref import (
    STATUS_INCONSISTENT,
    STATUS_OUT_OF_REGION,
    STATUS_SATURATED,
    infer,
)
from slipsense.model_export.fixedpoint.quantize import Robot, features_to_raw, quantize_loaded

N_VECTORS = 12_000


def test_arm_build_matches_qref_on_the_committed_default_model() -> None:
    m = load_model("default")
    q = quantize_loaded(m, Robot())
    # int32 edges and the box, plus strides a SLIP runs (the consistency check's clean side)
    strides = generate(2000, SlipParams(**m.card["params"]), seed=32, progress=False)
    real = features_to_raw(feature_matrix(strides.features(), m.inputs), m.inputs, Robot())
    raw = np.vstack([golden_inputs(q, N_VECTORS - len(real), seed=7), real])
    assert raw.shape == (N_VECTORS, 7)
    records = "I\n" + "".join("M " + " ".join(str(int(v)) for v in row) + "\n" for row in raw)
    out = qemu.run_golden_arm(records, timeout=600).splitlines()

    info = [ln.split() for ln in out if ln.startswith("I ")]
    assert info and int(info[0][1], 0) == q.model_id, f"ARM image links another model: {info}"
    rows = [ln.split()[1:] for ln in out if ln.startswith("M ")]
    assert len(rows) == N_VECTORS, f"{len(rows)} results for {N_VECTORS} vectors"
    got = np.array(rows, dtype=np.int64)

    want_out, want_status = infer(q, raw)
    bad = np.flatnonzero(np.any(got[:, :4] != want_out, axis=1) | (got[:, 4] != want_status))
    assert bad.size == 0, (
        f"{bad.size} of {N_VECTORS} differ; first raw {raw[bad[0]].tolist()}: "
        f"ARM {got[bad[0]].tolist()} qref {want_out[bad[0]].tolist()}/{want_status[bad[0]]}"
    )
    # every path exercised: clean, out of the trained region, saturated
    assert (want_status == 0).sum() > 1000
    assert ((want_status & STATUS_OUT_OF_REGION) != 0).sum() > 1000
    assert ((want_status & STATUS_SATURATED) != 0).sum() > 1000
    assert ((want_status & STATUS_INCONSISTENT) != 0).sum() > 1000


def test_arm_self_calibration_matches_the_reference() -> None:
    from slipsense.model_export.estimator.selfcal import Runs
    from slipsense.model_export.fixedpoint.exporter import selfcal_golden_runs
    from slipsense.model_export.fixedpoint.qselfcal import selfcal_infer

    m = load_model("default")
    q = quantize_loaded(m, Robot())
    raw, ids = selfcal_golden_runs(m, Robot())
    assert len(raw) >= 10_000
    records = "".join(f"B {i} " + " ".join(str(int(v)) for v in row) + "\n"
                      for i, row in zip(ids, raw, strict=True))
    rows = [ln.split()[1:] for ln in qemu.run_golden_arm(records, timeout=600).splitlines()
            if ln.startswith("B ")]
    assert len(rows) == len(raw), f"{len(rows)} results for {len(raw)} strides"
    got = np.array(rows, dtype=np.int64)
    want_out, want_status, want_bias = selfcal_infer(q, raw, Runs.from_ids(ids))
    want = np.column_stack([want_out, want_status, want_bias])
    bad = np.flatnonzero(np.any(got != want, axis=1))
    assert bad.size == 0, (f"{bad.size} of {len(raw)} differ; first row {bad[0]}: ARM "
                           f"{got[bad[0]].tolist()} reference {want[bad[0]].tolist()}")
    assert np.abs(want_bias).max() > 300  # the filter moved


def _noise_vectors(m, q) -> np.ndarray:
    """Raw pair inputs for the switch-noise network: int32 edges and its box, and window pairs
    a SLIP runs over stepped ground (its clean side)."""
    from slipsense.model_export.estimator.innovation import window_pairs
    from slipsense.model_export.estimator.switch_noise import PAIR_INPUTS, pair_inputs

    pairs = window_pairs(SlipParams(**m.card["params"]), m.card["ranges"], m.inputs, 100, 41,
                         0.05)
    P = pair_inputs(pairs.prev, pairs.cur, m.inputs)
    real = features_to_raw(P[np.isfinite(P).all(axis=1)][:2000], PAIR_INPUTS, Robot())
    return np.vstack([golden_inputs(q.noise, N_VECTORS - len(real), seed=8), real])


def test_host_and_arm_switch_noise_network_match_the_reference() -> None:
    """The committed default's switch-noise network (ss_innovation_pair_noise's network, the
    golden N record) on the host build and on the ARM build under QEMU against qref, >= 10,000
    vectors, saturating ones included."""
    from slipsense.model_export.fixedpoint.qref import infer_network

    m = load_model("default")
    q = quantize_loaded(m, Robot())
    assert q.noise is not None, "the committed default has no switch-noise network"
    raw = _noise_vectors(m, q)
    assert raw.shape == (N_VECTORS, 11)
    records = "".join("N " + " ".join(str(int(v)) for v in row) + "\n" for row in raw)
    want_out, want_status = infer_network(q.noise, raw)
    want = np.column_stack([want_out[:, 0], want_status])
    for name, out in (("host", qemu.run_golden_host(records)),
                      ("ARM", qemu.run_golden_arm(records, timeout=600))):
        rows = [ln.split()[1:] for ln in out.splitlines() if ln.startswith("N ")]
        assert len(rows) == N_VECTORS, f"{name}: {len(rows)} results for {N_VECTORS} vectors"
        got = np.array(rows, dtype=np.int64)
        bad = np.flatnonzero(np.any(got != want, axis=1))
        assert bad.size == 0, (f"{name}: {bad.size} of {N_VECTORS} differ; first raw "
                               f"{raw[bad[0]].tolist()}: {got[bad[0]].tolist()} qref "
                               f"{want[bad[0]].tolist()}")
    assert (want_status == 0).sum() > 1000
    assert ((want_status & STATUS_SATURATED) != 0).sum() > 1000
    assert ((want_status & STATUS_OUT_OF_REGION) != 0).sum() > 1000
