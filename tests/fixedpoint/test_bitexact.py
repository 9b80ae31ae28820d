"""Bit-exact: the Python integer reference (qref) against the firmware core compiled for the host
(firmware/core ss_mlp.c through ss_infer, under ASan+UBSan) on >= 10,000 random and edge-case raw
vectors each, saturating ones included; and the estimate backends built on them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from quantize_support import (
    REPO,
    attach_random_check,
    build_ss_infer,
    random_model,
    region_samples,
)

from slipsense.hil_sim.slip.model import SlipParams
from slipsense.host.cli import main
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.dataset import generate
from slipsense.model_export.estimator.features import feature_matrix
from slipsense.model_export.fixedpoint.backends import (
    BackendError,
    FirmwareBackend,
    ReferenceBackend,
    run_ss_infer,
    ss_infer_model_id,
)
from slipsense.model_export.fixedpoint.exporter import golden_inputs, render
from slipsense.model_export.fixedpoint.qref import (
    STATUS_INCONSISTENT,
    STATUS_OUT_OF_REGION,
    STATUS_SATURATED,
    QModel,
    check_residual,
    infer,
)
from slipsense.model_export.fixedpoint.quantize import Robot, quantize_loaded

N_VECTORS = 12000


def _compile(q: QModel, card: dict, tmp_path) -> object:
    """Export q as ss_model_default into tmp_path and build ss_infer around it."""
    files = render(q, "default", card, Robot(), "test", golden_count=1)
    files.write(tmp_path)
    return build_ss_infer(tmp_path / "model_default.c", tmp_path)


def _assert_bitexact(q: QModel, exe, raw: np.ndarray) -> np.ndarray:
    want_out, want_status = infer(q, raw)
    got_out, got_status = run_ss_infer(exe, raw)
    bad = np.flatnonzero(np.any(got_out != want_out, axis=1) | (got_status != want_status))
    assert bad.size == 0, (
        f"{bad.size} of {len(raw)} vectors differ; first: raw {raw[bad[0]].tolist()} "
        f"C {got_out[bad[0]].tolist()}/{got_status[bad[0]]} "
        f"qref {want_out[bad[0]].tolist()}/{want_status[bad[0]]}"
    )
    return want_status


def _coverage(status: np.ndarray) -> None:
    # The vectors must exercise every path: clean, out of region, saturated.
    assert (status == 0).sum() > 1000
    assert ((status & STATUS_OUT_OF_REGION) != 0).sum() > 1000
    assert ((status & STATUS_SATURATED) != 0).sum() > 1000


@pytest.mark.parametrize("name", ["default", "four_input"])
def test_committed_models_are_bitexact_with_the_firmware(tmp_path, name):
    """The firmware's own model_<name>.c (as committed) against qref of the committed model."""
    m = load_model(name)
    q = quantize_loaded(m, Robot())
    exe = build_ss_infer(REPO / "firmware" / "models" / f"model_{name}.c", tmp_path,
                         f"ss_model_{name}")
    assert ss_infer_model_id(exe) == q.model_id
    # strides a SLIP can run (unflagged by the consistency check) besides the box and int32 edges
    strides = generate(2000, SlipParams(**m.card["params"]), seed=31, progress=False)
    real = feature_matrix(strides.features(), m.inputs)
    backend = FirmwareBackend(m, Robot(), exe)
    raw = np.vstack([golden_inputs(q, N_VECTORS, seed=1),
                     backend.to_raw(region_samples(m.card, 2000)), backend.to_raw(real)])
    status = _assert_bitexact(q, exe, raw)
    _coverage(status)
    if q.check is not None:  # both sides of the check's limit are exercised
        assert ((status & STATUS_INCONSISTENT) != 0).sum() > 1000
        assert (status[-len(real):] == 0).mean() > 0.9


@pytest.mark.parametrize("n_inputs,hidden,seed", [(7, (32, 32), 11), (4, (24, 16, 8), 12)])
def test_exported_random_models_are_bitexact(tmp_path, n_inputs, hidden, seed):
    m = load_model(random_model(tmp_path / "m", n_inputs, hidden, seed=seed))
    q = quantize_loaded(m, Robot(leg_length=0.7, gravity=9.79))
    exe = _compile(q, m.card, tmp_path)
    _coverage(_assert_bitexact(q, exe, golden_inputs(q, N_VECTORS, seed=seed)))


def test_model_with_a_consistency_check_is_bitexact(tmp_path):
    """The check runs after the estimate on the same inputs; its flag is bit-exact too, and the
    vectors hold flagged and unflagged rows (the limit is the median |residual| of the region)."""
    card = random_model(tmp_path / "m", 7, (32, 32), seed=21)
    m = load_model(attach_random_check(card, seed=22))
    q0 = quantize_loaded(m, Robot())
    assert q0.check is not None and q0.model_id != quantize_loaded(
        replace(m, check=None), Robot()).model_id  # the check is part of the model's id
    raw = np.vstack([golden_inputs(q0, N_VECTORS, seed=4),
                     ReferenceBackend(m, Robot(), q0).to_raw(region_samples(m.card, 4000, seed=6))])
    limit = int(np.median(np.abs(check_residual(q0, raw[-4000:]))))
    q = replace(q0, check_limit_us=limit)
    exe = _compile(q, m.card, tmp_path)
    status = _assert_bitexact(q, exe, raw)
    flagged = (status & STATUS_INCONSISTENT) != 0
    assert 1000 < flagged[-4000:].sum() < 3000 and (~flagged).sum() > 1000


def test_saturating_model_is_bitexact(tmp_path):
    """Scales 64x too large in every layer: most vectors clip somewhere, also under ReLU."""
    m = load_model(random_model(tmp_path / "m", 7, (32, 32), seed=13))
    q = quantize_loaded(m, Robot())
    hot = replace(q, layers=tuple(replace(ly, shift=max(ly.shift - 6, 1)) for ly in q.layers))
    exe = _compile(hot, m.card, tmp_path)
    status = _assert_bitexact(hot, exe, golden_inputs(hot, N_VECTORS, seed=3))
    assert ((status & STATUS_SATURATED) != 0).mean() > 0.5


def test_estimate_backends_agree(tmp_path):
    card = random_model(tmp_path / "m", 7, (16, 16), seed=14)
    m = load_model(card)
    robot = Robot()
    exe = _compile(quantize_loaded(m, robot), m.card, tmp_path)
    X = region_samples(m.card, 300, seed=5)
    X[0, 0] = 5.0  # far outside the region: status bit 1
    header = ",".join(m.inputs)
    rows = "\n".join(",".join(f"{v:.9f}" for v in row) for row in X)
    src = tmp_path / "in.csv"
    src.write_text(header + "\n" + rows + "\n")
    outs = {}
    for kind in ("float", "reference", "firmware"):
        dst = tmp_path / f"{kind}.csv"
        args = ["estimate", "--model", str(card), "--in", str(src), "--out", str(dst),
                "--backend", kind]
        if kind == "firmware":
            args += ["--ss-infer", str(exe)]
        assert main(args) == 0
        outs[kind] = np.loadtxt(dst, delimiter=",", skiprows=1)
    assert np.array_equal(outs["reference"], outs["firmware"])
    # Row 0 saturates the int16 input (an extrapolation); the others are in the region.
    assert np.abs(outs["reference"][1:, :4] - outs["float"][1:, :4]).max() < 2e-3
    assert outs["float"][0, 4] == 1 and outs["reference"][0, 4] == 33
    assert not outs["reference"][1:, 4].any()
    ref = ReferenceBackend(m, robot)
    est, status = ref.estimate(X)
    np.testing.assert_allclose(outs["reference"][:, :4], est, atol=1e-6)


def test_firmware_backend_refuses_a_binary_with_another_model(tmp_path, capsys):
    a = load_model(random_model(tmp_path / "a", 4, (8,), seed=1, name="a"))
    b_card = random_model(tmp_path / "b", 4, (8,), seed=2, name="b")
    exe = _compile(quantize_loaded(a, Robot()), a.card, tmp_path)
    with pytest.raises(BackendError, match="model id"):
        FirmwareBackend(load_model(b_card), Robot(), exe)
    src = tmp_path / "in.csv"
    src.write_text("t_flight,t_stance,phi_td,zeta_td\n0.9,0.5,1.9,0.95\n")
    rc = main(["estimate", "--model", str(b_card), "--in", str(src), "--out",
               str(tmp_path / "o.csv"), "--backend", "firmware", "--ss-infer", str(exe)])
    assert rc == 2 and "model id" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()
    with pytest.raises(BackendError, match="not built"):
        FirmwareBackend(a, Robot(), tmp_path / "missing")


def test_host_build_runs_the_exported_default_model(tmp_path):
    """build/host/ss_infer (`make firmware-host`, which `make test` runs first) links the committed
    export, and `slipsense estimate --backend firmware` through it equals the reference."""
    from slipsense.model_export.fixedpoint.backends import SS_INFER

    assert SS_INFER.is_file(), f"{SS_INFER} missing: run `make firmware-host` first"
    m = load_model("default")
    assert ss_infer_model_id(SS_INFER) == quantize_loaded(m, Robot()).model_id, (
        "build/host is stale: rebuild with `make firmware-host`")
    X = region_samples(m.card, 500, seed=9)
    fw = FirmwareBackend(m, Robot())
    ref = ReferenceBackend(m, Robot())
    got, want = fw.estimate(X), ref.estimate(X)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
