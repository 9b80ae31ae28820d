"""`slipsense report --quick`: it runs, writes every figure and its results section, and its
numbers are sane; the closed loop uses the right estimate; a broken estimator shrinks the basin.

The models are the committed ones (model_export/models); REPORT_TEST_HISTORY_MODEL and
REPORT_TEST_FOUR_MODEL point the tests at other model cards.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from slipsense.host.cli import main as slipsense
from slipsense.model_export.report import basin, results, state_space
from slipsense.model_export.report.common import TEST_POINT
from slipsense.model_export.report.loop import WARMUP, run_loop
from slipsense.model_export.report.run import EVALUATIONS, make_context, run_report

HISTORY = os.environ.get("REPORT_TEST_HISTORY_MODEL", "default")
FOUR = os.environ.get("REPORT_TEST_FOUR_MODEL", "four_input")
FIGURES = ("state_space_error", "beta_sensitivity", "timing_bias", "basin", "trajectory",
           "terrain", "ablation_flight_time")


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    return make_context(HISTORY, FOUR, tmp_path_factory.mktemp("report"), quick=True)


@pytest.fixture(scope="module")
def report(ctx):
    md = ctx.figures_dir.parent / "results.md"
    md.write_text("# Results\n\n## Estimator accuracy\n\nE1's table.\n", encoding="utf-8")
    sections = run_report(ctx, md, "slipsense report --quick", progress=False)
    return {s.key: s for s in sections}, md


class Broken:
    """A model whose predictions of apex i+1 are 15% too fast: it must hurt the basin."""

    def __init__(self, model) -> None:
        self.model, self.inputs = model, model.inputs

    def predict(self, X):
        out = self.model.predict(X).copy()
        out[:, 2] *= 1.15
        return out


def test_every_figure_and_the_results_section(report, ctx):
    sections, md = report
    assert len(sections) == len(EVALUATIONS)
    for name in FIGURES:
        png = ctx.figures_dir / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    text = md.read_text(encoding="utf-8")
    assert "E1's table." in text  # the other sections survive
    assert text.count(results.BEGIN) == 1 and text.count(results.END) == 1
    for s in sections.values():
        assert f"### {s.title}" in text
        for f in s.figures:
            assert f"(figures/{f})" in text
    assert "9.4% smaller" in text  # the paper's number sits beside ours


def test_state_space_errors_are_small_and_grow_with_noise(report, ctx):
    d = report[0]["state_space"].data
    gait = d["gait"]
    assert gait.mean() > 0.5  # most of the range has a dead-beat gait
    # Each model over its own card's state range (four_input keeps the older, narrower one).
    sr, (nx, ny) = ctx.state_range, state_space.GRID[True]
    X, Y = np.meshgrid(np.linspace(*sr["xdot"], nx), np.linspace(*sr["y"], ny), indexing="ij")
    for key, bound in (("history", 0.01), ("four_input", 0.03)):
        own = ctx.models[key].card["ranges"]["state"]
        inside = gait & (X >= own["xdot"][0]) & (X <= own["xdot"][1])
        inside &= (Y >= own["y"][0]) & (Y <= own["y"][1])
        assert inside.sum() >= 4
        for out in ("xdot", "y"):
            e = d["clean"][f"{key}_{out}"][inside]
            assert np.isfinite(e).all() and e.mean() < bound, (key, out, e.mean())
    # The typical sensor bias makes x' worse for both models.
    for key in ("history", "four_input"):
        assert d["noisy"][f"{key}_xdot"][gait].mean() > d["clean"][f"{key}_xdot"][gait].mean()


def test_beta_inversion_is_exact_without_model_error_and_degrades_with_it(report):
    d = report[0]["beta"].data
    for e in d["inversion"].values():
        assert e[0].max() < 1e-6  # its own model: the steady inversion recovers the test point
        assert e[-1, 0] > 10 * e[0, 0] and e[-1, 0] > 0.01


def test_timing_bias_error_grows(report):
    d = report[0]["timing_bias"].data
    for e in d["err"].values():
        assert e[-1, 0] > e[0, 0] + 0.05  # 0.06 of bias costs far more than the model error


def test_basin_trajectory_terrain_are_sane(report):
    s = report[0]
    area = s["basin"].data["area"]["full state"]
    assert all(v > 0 for v in area.values())
    final = s["trajectory"].data["final"]
    for x, y, ok in final.values():
        assert ok and abs(x - TEST_POINT[0]) < 0.02 and abs(y - TEST_POINT[1]) < 0.02
    kept = s["terrain"].data["kept"]
    assert kept["full state"][0] == 1.0  # flat ground: everybody keeps going


def test_basin_contains_setpoint_and_broken_estimator_shrinks_it(ctx):
    from slipsense.hil_sim.slip.controller import ApexController
    from slipsense.hil_sim.slip.deadbeat import deadbeat

    ctrl = ApexController(ctx.params, *TEST_POINT)
    X, Y = basin.grid({"xdot": [1.0, 2.2], "y": [1.0, 1.6]}, 7, 5)  # holds (1.6, 1.3)
    at_sp = (np.isclose(X, TEST_POINT[0])) & (np.isclose(Y, TEST_POINT[1]))
    assert at_sp.sum() == 1
    start = deadbeat(ctx.params, X.ravel(), Y.ravel())
    full = basin.basin_map(ctx.params, ctrl, X, Y, start=start)
    good = basin.basin_map(ctx.params, ctrl, X, Y, ctx.models["history"], start=start)
    bad = basin.basin_map(ctx.params, ctrl, X, Y, Broken(ctx.models["history"]), start=start)
    assert full[at_sp].all() and good[at_sp].all()
    assert full.sum() >= 0.5 * full.size
    assert bad.sum() < good.sum() and bad.sum() < full.sum()


def test_closed_loop_uses_the_estimate_of_the_apex_it_commands(ctx):
    from slipsense.hil_sim.slip.controller import ApexController

    ctrl = ApexController(ctx.params, *TEST_POINT)
    run = run_loop(ctx.params, ctrl, [2.0, 1.3], [1.2, 1.5], 6, ctx.models["history"])
    ro = run.rollout
    assert ro.ok.all()
    est = run.estimates[:, WARMUP:]
    truth = np.stack([ro.xdot[:, WARMUP:], ro.y[:, WARMUP:]], axis=-1)
    # The state moves by ~0.1-0.4 per stride here: an off-by-one stride would show. (The first
    # controlled strides overshoot beyond the trained y range, hence medians.)
    assert np.abs(np.diff(truth[..., 0], axis=1)).max() > 0.05
    right = np.median(np.abs(est - truth))
    shifted = np.median(np.abs(est[:, 1:] - truth[:, :-1]))
    assert right < 0.01 and shifted > 3 * right


def test_cli_bad_model_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "nope.json"
    bad.write_text("{}", encoding="utf-8")
    rc = slipsense(["report", "--quick", "--out", str(tmp_path), "--model", str(bad)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "nope.json" in err and "missing key" in err
    assert not (tmp_path / "results.md").exists()


def test_splice_replaces_only_its_block(tmp_path):
    md = tmp_path / "results.md"
    md.write_text("# Results\n\n## A\n\nkeep a\n", encoding="utf-8")
    block1 = f"{results.BEGIN}\nfirst\n{results.END}\n"
    results.splice(md, block1)
    md.write_text(md.read_text() + "\n## B\n\nkeep b\n", encoding="utf-8")
    results.splice(md, f"{results.BEGIN}\nsecond\n{results.END}\n")
    text = md.read_text()
    assert "keep a" in text and "keep b" in text and "second" in text and "first" not in text
    assert text.index("keep a") < text.index("second") < text.index("keep b")
    new = tmp_path / "new.md"
    results.splice(new, block1)
    assert new.read_text().startswith("# Results") and "first" in new.read_text()


def test_ideal_switch_limits_are_tighter_than_the_cards_limit_for_a_real_switch(ctx):
    from slipsense.model_export.report.status import clean_stride_limits

    model = ctx.models["history"]
    limits = clean_stride_limits(ctx, model, 300)
    assert set(limits) == {"check", "self-calibration"}
    for q97, q99 in limits.values():
        # the card's limit tolerates the typical sensor's jitter: an ideal switch needs far less
        assert 0.0 < q97 < q99 < model.check.card["limit"], limits


def test_a_real_switch_needs_wider_limits_on_every_network_a_step_moves(ctx):
    from slipsense.model_export.report.status import clean_stride_limits, switch_of

    model = ctx.models["history"]
    ideal = clean_stride_limits(ctx, model, 300, ctx.terrain)
    typical = clean_stride_limits(ctx, model, 300, ctx.terrain, switch_of(ctx, "typical")[0])
    names = {"check", "self-calibration"} | ({"terrain step"} if ctx.terrain else set())
    assert set(ideal) == set(typical) == names
    for name in names:
        # the jitter and the bias widen every network's output on flat ground
        assert 0.0 < ideal[name][0] < typical[name][0], (name, ideal[name], typical[name])
