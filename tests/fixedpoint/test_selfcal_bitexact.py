"""The self-calibration's integer reference (fixedpoint.qselfcal) against the host-built firmware
(ss_infer --self-calibrate: the node's ss_selfcal_estimate and ss_selfcal_observe) on >= 10,000
strides: long runs with a biased switch, steady gaits in the learn corner, and runs of hostile raw
inputs that exercise the clip, the limits and saturation (exporter.selfcal_golden_runs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.selfcal import Runs
from slipsense.model_export.fixedpoint.backends import run_ss_infer
from slipsense.model_export.fixedpoint.exporter import selfcal_golden_runs
from slipsense.model_export.fixedpoint.qselfcal import learnable, selfcal_infer
from slipsense.model_export.fixedpoint.quantize import Robot, quantize_loaded

pytestmark = [pytest.mark.needs_host_build, pytest.mark.slow]


def test_firmware_self_calibration_matches_the_reference(ss_infer_binary: Path) -> None:
    m = load_model("default")
    q = quantize_loaded(m, Robot())
    assert q.selfcal is not None and q.selfcal_window > 0
    raw, ids = selfcal_golden_runs(m, Robot())
    assert len(raw) >= 10_000
    runs = Runs.from_ids(ids)

    want_out, want_status, want_bias = selfcal_infer(q, raw, runs)
    got_out, extra = run_ss_infer(ss_infer_binary, raw, run=ids)
    bad = np.flatnonzero(np.any(got_out != want_out, axis=1) | (extra[:, 0] != want_status)
                         | (extra[:, 1] != want_bias))
    assert bad.size == 0, (f"{bad.size} of {len(raw)} differ; first row {bad[0]}: firmware "
                           f"{got_out[bad[0]].tolist()} {extra[bad[0]].tolist()}, reference "
                           f"{want_out[bad[0]].tolist()} {want_status[bad[0]]} {want_bias[bad[0]]}")
    # the filter moved on the biased runs, and on the hostile runs (the last rows) every way
    assert np.abs(want_bias).max() > 300
    assert (~learnable(q, want_out)).sum() > 100  # strides in the learn corner were there
    assert len(np.unique(want_bias[-1000:])) > 10
