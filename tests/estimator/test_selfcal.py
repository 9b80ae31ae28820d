"""The self-calibration's float filter, its run bookkeeping and the bias's direction."""

from __future__ import annotations

import numpy as np
import pytest

from slipsense.hil_sim.slip.sensor import SensorModel, phase_durations
from slipsense.model_export.estimator.features import HISTORY_INPUTS, with_timing_bias
from slipsense.model_export.estimator.selfcal import FloatFilter, Runs, SelfCalibration


def test_runs_number_rows_within_each_run() -> None:
    runs = Runs.from_ids(np.array([7, 7, 7, 2, 2, 9]))
    assert runs.n_runs == 3
    assert runs.run.tolist() == [0, 0, 0, 1, 1, 2]
    assert runs.position.tolist() == [0, 1, 2, 0, 1, 0]
    assert [s.tolist() for s in runs.steps()] == [[0, 3, 5], [1, 4], [2]]


def test_a_run_that_resumes_after_another_is_refused_at_its_row() -> None:
    with pytest.raises(ValueError, match=r"line 4: run 1 continues here"):
        Runs.from_ids(np.array([1, 1, 2, 1]), lambda r: f"line {r + 1}")


def test_the_bias_moves_durations_as_the_switch_model_does() -> None:
    # two strides of true edges; the switch closes 0.002 late and opens 0.001 early
    t_td, t_lo = np.array([[1.0, 3.0]]), np.array([[1.5, 3.6]])
    sensor = SensorModel(bias_td=0.002, bias_lo=-0.001)
    f_true, s_true = phase_durations(t_td, t_lo)
    f_meas, s_meas = phase_durations(*sensor.edge_times(t_td, t_lo))
    clean = {"t_flight": f_true[0, 1], "t_stance": s_true[0, 1], "t_stance_prev": s_true[0, 0]}
    measured = {"t_flight": f_meas[0, 1], "t_stance": s_meas[0, 1],
                "t_stance_prev": s_meas[0, 0]}
    X = np.array([[clean.get(n, 0.5) for n in HISTORY_INPUTS]])
    biased = with_timing_bias(X, HISTORY_INPUTS, 0.003)
    for k, n in enumerate(HISTORY_INPUTS):
        assert biased[0, k] == pytest.approx(measured.get(n, 0.5), abs=1e-12)
    assert np.allclose(with_timing_bias(biased, HISTORY_INPUTS, -0.003), X)


def test_the_float_filter_is_a_running_mean_capped_at_its_window() -> None:
    f = FloatFilter.start(SelfCalibration(window=3, clip=0.01, noise=0.001), 1)
    r, ok = np.array([0]), np.array([True])
    measurements = [0.004, 0.002, 0.003]  # what correction + e measures each stride
    for m in measurements:
        f.update(r, np.array([m - f.applied(r)[0]]), ok)
    assert f.bias[0] == pytest.approx(np.mean(measurements))
    f.update(r, np.array([0.006 - f.applied(r)[0]]), ok)  # n stays 3: weight 1/3
    assert f.n[0] == 3
    assert f.bias[0] == pytest.approx(0.003 + (0.006 - 0.003) / 3)
    assert f.std(r)[0] == pytest.approx(0.001 / np.sqrt(3))
    # the correction: the average less its variance over itself (prior 0)
    assert f.applied(r)[0] == pytest.approx(0.004 - 0.001**2 / 3 / 0.004)


def test_the_float_correction_leaves_a_deviation_within_its_std_unapplied() -> None:
    f = FloatFilter.start(SelfCalibration(window=64, clip=0.01, noise=0.0008), 3, initial=0.001)
    r = np.arange(3)
    f.n[:] = 16  # std 0.0002
    f.bias[:] = [0.0011, 0.00085, 0.003]
    assert f.applied(r) == pytest.approx([0.001, 0.001, 0.003 - 0.0002**2 / 0.002])
    f.n[:] = 0
    assert f.applied(r) == pytest.approx([0.001] * 3)  # nothing averaged: the configured bias


def test_the_float_correction_leaves_a_deviation_within_the_deadband_unapplied() -> None:
    cal = SelfCalibration(window=64, clip=0.01, noise=0.0008, deadband=0.0003)
    f = FloatFilter.start(cal, 3, initial=0.001)
    r = np.arange(3)
    f.n[:] = 16  # std 0.0002: the bound is sqrt(0.0002^2 + 0.0003^2) = 0.00036
    f.bias[:] = [0.00135, 0.00063, 0.003]  # 0.00035 and -0.00037 from the prior, then 0.002
    assert f.applied(r) == pytest.approx([0.001, 0.00063 + 0.0002**2 / 0.00037,
                                          0.003 - 0.0002**2 / 0.002])


def test_the_float_filter_skips_unusable_and_clipped_strides() -> None:
    f = FloatFilter.start(SelfCalibration(window=8, clip=0.01, noise=0.0), 2)
    f.update(np.array([0, 1]), np.array([0.02, 0.005]), np.array([True, False]))
    assert f.bias.tolist() == [0.0, 0.0] and f.n.tolist() == [0, 0]
    assert np.isinf(f.std(np.array([0]))[0])


# --- the committed default along biased runs, and `slipsense estimate --self-calibrate`

@pytest.fixture(scope="module")
def default_model():
    from slipsense.model_export.estimator.card import load_model

    return load_model("default")


@pytest.fixture(scope="module")
def biased(default_model):
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.model_export.report.selfcal import biased_runs

    return biased_runs(SlipParams(**default_model.card["params"]), "er", 30, 60, seed=3)


def test_the_default_learns_each_runs_bias(default_model, biased) -> None:
    from slipsense.model_export.estimator.selfcal import selfcal_predict

    est, _, bias = selfcal_predict(default_model, biased.X, biased.runs)
    late = biased.runs.position >= 30
    assert late.sum() > 300
    # each run's own bias (up to 2 ms, 0.0063 non-dimensional) learned to a tenth of a ms
    assert np.mean(np.abs(bias[late] - biased.bias[late])) < 0.1e-3 / 0.3193
    err = np.abs(est[late, 0] - biased.truth[late, 0])
    plain = np.abs(default_model.predict(biased.X)[late, 0] - biased.truth[late, 0])
    assert err.mean() < 0.5 * plain.mean()


def test_each_rows_bias_is_the_correction_after_its_stride(default_model, biased) -> None:
    from slipsense.model_export.estimator.features import with_timing_bias
    from slipsense.model_export.estimator.selfcal import selfcal_predict

    est, _, bias = selfcal_predict(default_model, biased.X, biased.runs)
    first = np.flatnonzero(biased.runs.position == 0)
    second = np.flatnonzero(biased.runs.position == 1)
    # a run's first row is estimated uncorrected, yet reports what it learned
    assert np.allclose(est[first], default_model.predict(biased.X[first]))
    assert np.mean(np.abs(bias[first]) > 0) > 0.8
    # the next row of the same run used that value
    prev = second - 1
    assert np.array_equal(biased.runs.run[prev], biased.runs.run[second])
    want = default_model.predict(with_timing_bias(biased.X[second], default_model.inputs,
                                                  -bias[prev]))
    assert np.allclose(est[second], want)


def _runs_csv(path, model, data, rows=slice(None)) -> None:
    cols = [*model.inputs, "run"]
    table = np.column_stack([data.X, data.runs.run])[rows]
    lines = [",".join(cols)] + [",".join(f"{v:.9g}" for v in r[:-1]) + f",{int(r[-1])}"
                                for r in table]
    path.write_text("\n".join(lines) + "\n")


def test_estimate_self_calibrate_writes_the_bias_column(default_model, biased, tmp_path, capsys):
    from slipsense.host.cli import main as slipsense
    from slipsense.model_export.estimator.selfcal import selfcal_predict

    src, out = tmp_path / "runs.csv", tmp_path / "out.csv"
    _runs_csv(src, default_model, biased)
    assert slipsense(["estimate", "--self-calibrate", "--in", str(src), "--out", str(out)]) == 0
    assert "self-calibrated" in capsys.readouterr().err
    lines = out.read_text().splitlines()
    assert lines[0] == "xdot,y,xdot_next,y_next,status,timing_bias"
    table = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    X = np.array([[float(v) for v in ln.split(",")[:-1]]
                  for ln in src.read_text().splitlines()[1:]])
    est, _, bias = selfcal_predict(default_model, X, biased.runs)
    assert np.allclose(table[:, 5], bias, atol=1e-7)
    assert np.allclose(table[:, :4], est, atol=1e-6)


@pytest.mark.parametrize("backend", ["float", "reference"])
def test_a_leg_softer_than_the_models_is_named_by_its_negative_bias(default_model, biased,
                                                                    tmp_path, capsys, backend):
    """A leg 2% softer is learned as about -2.2 ms of bias (docs/robot.md), which no contact
    switch has; a leg of the model's stiffness under the same switches is not named."""
    import dataclasses

    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.host.cli import main as slipsense
    from slipsense.model_export.report.selfcal import biased_runs

    own = SlipParams(**default_model.card["params"])
    soft = biased_runs(dataclasses.replace(own, beta=own.beta * 0.98), "er", 30, 60, seed=3,
                       edge_bias_max_s=0.0)
    for data, named in ((biased, False), (soft, True)):
        src, out = tmp_path / "runs.csv", tmp_path / "out.csv"
        _runs_csv(src, default_model, data)
        assert slipsense(["estimate", "--self-calibrate", "--backend", backend, "--in", str(src),
                          "--out", str(out)]) == 0
        err = capsys.readouterr().err
        assert ("negative learned timing-bias sum" in err) is named, err
        if named:
            assert "softer than the model's" in err and f"of {data.runs.n_runs} run(s)" in err


def _negative_first_duration(text: str) -> str:
    head, first, *rest = text.splitlines()
    return "\n".join([head, "-" + first, *rest]) + "\n"


@pytest.mark.parametrize("backend", ["float", "reference"])
@pytest.mark.parametrize("edit, needle", [
    (lambda t: t.replace(",0\n", ",0.5\n", 1), "is not an integer run number"),
    (lambda t: t + t.splitlines()[1] + "\n", "continues here after other runs"),
])
def test_bad_run_column_is_a_one_line_error(default_model, biased, tmp_path, capsys, edit,
                                            needle, backend) -> None:
    from slipsense.host.cli import main as slipsense

    src, out = tmp_path / "runs.csv", tmp_path / "out.csv"
    _runs_csv(src, default_model, biased, slice(0, 120))
    src.write_text(edit(src.read_text()))
    assert slipsense(["estimate", "--self-calibrate", "--in", str(src), "--out", str(out),
                      "--backend", backend]) == 2
    err = capsys.readouterr().err
    assert needle in err and "line" in err
    assert not out.exists()


@pytest.mark.parametrize("backend", ["float", "reference"])
def test_a_run_with_an_impossible_row_is_estimated_flagged_and_named(default_model, biased,
                                                                     tmp_path, capsys,
                                                                     backend) -> None:
    from slipsense.host.cli import main as slipsense

    src, out = tmp_path / "runs.csv", tmp_path / "out.csv"
    _runs_csv(src, default_model, biased, slice(0, 120))
    src.write_text(_negative_first_duration(src.read_text()))
    assert slipsense(["estimate", "--self-calibrate", "--in", str(src), "--out", str(out),
                      "--backend", backend]) == 0
    assert "1 row(s) hold values no stride can have (first: line 2, column 't_flight'" in \
        capsys.readouterr().err
    rows = out.read_text().splitlines()[1:]
    assert len(rows) == 120 and int(rows[0].split(",")[4]) & 1


def test_a_model_without_the_network_says_so(tmp_path, capsys) -> None:
    from slipsense.host.cli import main as slipsense

    src, out = tmp_path / "runs.csv", tmp_path / "out.csv"
    src.write_text("t_flight,t_stance,phi_td,zeta_td,run\n2.5,0.5,1.9,0.9,0\n")
    assert slipsense(["estimate", "--model", "four_input", "--self-calibrate", "--in", str(src),
                      "--out", str(out)]) == 2
    assert "cannot self-calibrate" in capsys.readouterr().err
    assert not out.exists()
