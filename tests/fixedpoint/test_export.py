"""`slipsense export`: the files it writes, that they are reproducible, that the committed firmware
models are exactly the export of the committed estimator models, and the models it refuses
(with a clear error and no file written)."""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest
from quantize_support import REPO, random_model

from slipsense.host.cli import main
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.estimator.selfcal import LEARNED_BIAS_FLOOR
from slipsense.model_export.fixedpoint.exporter import (
    ExportError,
    check_runnable,
    export_model,
    header_limits,
    render,
    render_c,
    render_h,
)
from slipsense.model_export.fixedpoint.quantize import Robot, quantize_loaded

COMMITTED = (("default", 7), ("four_input", 4))


def _export(args: list[str]) -> int:
    return main(["export", *args])


def test_export_writes_c_header_and_golden_reproducibly(tmp_path):
    card = random_model(tmp_path / "m", 7, (32, 32))
    assert _export(["--model", str(card), "--out", str(tmp_path / "a"), "--name", "x"]) == 0
    assert _export(["--model", str(card), "--out", str(tmp_path / "b"), "--name", "x"]) == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["golden_x.csv", "model_x.c", "model_x.h"]
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes(), n
    c = (tmp_path / "a" / "model_x.c").read_text()
    h = (tmp_path / "a" / "model_x.h").read_text()
    q = quantize_loaded(load_model(card), Robot())
    assert f".model_id = 0x{q.model_id:04X}u" in c
    assert "const ss_model_t ss_model_x = {" in c and "static const _Alignas(4) int16_t" in c
    assert "extern const ss_model_t ss_model_x;" in h
    assert "#define SS_MODEL_X_BETA 25.0" in h and "#define SS_MODEL_X_LEG_LENGTH_M 1.0" in h
    golden = (tmp_path / "a" / "golden_x.csv").read_text().splitlines()
    assert golden[0].startswith("t_flight,t_stance,phi_td,zeta_td,t_stance_prev")
    assert len(golden) == 1 + 1000


def test_leg_length_changes_the_export(tmp_path):
    card = random_model(tmp_path / "m", 4, (8,))
    _export(["--model", str(card), "--out", str(tmp_path / "a"), "--name", "x"])
    _export(["--model", str(card), "--out", str(tmp_path / "b"), "--name", "x",
             "--leg-length", "0.5"])
    a, b = (tmp_path / d / "model_x.c" for d in "ab")
    assert a.read_bytes() != b.read_bytes()
    assert "--leg-length 0.5" in b.read_text()
    assert "#define SS_MODEL_X_LEG_LENGTH_M 0.5" in (tmp_path / "b" / "model_x.h").read_text()


@pytest.mark.parametrize("name,n_inputs", COMMITTED)
def test_committed_firmware_model_is_the_export_of_the_committed_model(tmp_path, name, n_inputs):
    """firmware/models/model_<name>.* must be regenerated whenever the model changes."""
    card = REPO / "model_export" / "models" / f"{name}.json"
    assert card.is_file(), f"{card} is missing: the estimator's committed model"
    assert json.loads(card.read_text())["inputs"][:4] == ["t_flight", "t_stance", "phi_td",
                                                           "zeta_td"]
    export_model(load_model(name), tmp_path, name, Robot())
    for f in (f"model_{name}.c", f"model_{name}.h", f"golden_{name}.csv"):
        committed = REPO / "firmware" / "models" / f
        fresh = (tmp_path / f).read_bytes()
        assert committed.read_bytes() == fresh, f"{committed} is not the export of {card}"


@pytest.mark.parametrize("leg_length,floor_us", [(1.0, -200), (0.8, -179)])
def test_a_self_calibrating_model_gets_the_bias_floor_in_its_robots_microseconds(
        leg_length, floor_us):
    """SS_MODEL_<NAME>_BIAS_FLOOR_US: selfcal.LEARNED_BIAS_FLOOR (non-dimensional) times
    sqrt(L/g), rounded to the us: -200 at L = 1 m, scaling with sqrt(L); nothing else moves."""
    m = load_model("default")
    robot = Robot(leg_length=leg_length)
    q = quantize_loaded(m, robot)
    assert q.selfcal is not None and q.selfcal_window > 0
    assert round(LEARNED_BIAS_FLOOR * (leg_length / 9.81) ** 0.5 * 1e6) == floor_us
    assert floor_us == round(-200 * leg_length ** 0.5)
    h = render_h(q, "x", m.card, robot)
    defines = re.findall(r"^#define SS_MODEL_X_BIAS_FLOOR_US (-?\d+) /\* .+ \*/$", h, re.MULTILINE)
    assert defines == [str(floor_us)]
    # in the header only: not in the descriptor, not in the model id (the committed default's)
    assert "bias_floor" not in render_c(q, "x", m.card, robot, "cmd").lower()
    assert f"#define SS_MODEL_X_ID 0x{q.model_id:04X}u\n" in h
    if leg_length == 1.0:  # the committed firmware model, exported with the header's floor
        committed = (REPO / "firmware" / "models" / "model_default.h").read_text()
        assert f"#define SS_MODEL_DEFAULT_ID 0x{q.model_id:04X}u\n" in committed
    # a bias network that is not used (window 0): the model cannot self-calibrate, no floor
    assert "BIAS_FLOOR" not in render_h(replace(q, selfcal_window=0), "x", m.card, robot)


def test_a_model_without_self_calibration_gets_no_bias_floor(tmp_path):
    for m in (load_model("four_input"), load_model(random_model(tmp_path, 7, (8,)))):
        q = quantize_loaded(m, Robot())
        assert q.selfcal is None
        assert "BIAS_FLOOR" not in render_h(q, "x", m.card, Robot())


def _assert_nothing_written(out):
    assert not out.exists() or not any(out.iterdir())


def test_missing_card_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    assert _export(["--model", str(tmp_path / "nope.json"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
    _assert_nothing_written(out)


def test_wrong_shapes_are_refused(tmp_path, capsys):
    card = random_model(tmp_path / "m", 7, (32, 32))
    data = json.loads(card.read_text())
    data["hidden"] = [32, 16]  # the checkpoint holds 32, 32
    card.write_text(json.dumps(data))
    out = tmp_path / "out"
    assert _export(["--model", str(card), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "do not match the card" in err and "the card says (16, 32)" in err
    _assert_nothing_written(out)


def test_too_wide_for_the_engine_is_refused(tmp_path, capsys):
    width = header_limits()["SS_MLP_MAX_WIDTH"] + 2
    card = random_model(tmp_path / "m", 4, (width,))
    out = tmp_path / "out"
    assert _export(["--model", str(card), "--out", str(out)]) == 2
    assert "SS_MLP_MAX_WIDTH" in capsys.readouterr().err
    _assert_nothing_written(out)


def test_overflowing_weights_are_refused(tmp_path, capsys):
    def edit(net):
        net[2].bias.fill_(1e12)

    card = random_model(tmp_path / "m", 7, (16, 16), edit=edit)
    out = tmp_path / "out"
    out.mkdir()
    assert _export(["--model", str(card), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "layer 1" in err and "overflow" in err
    _assert_nothing_written(out)


def test_per_channel_and_too_many_layers_cannot_be_exported(tmp_path):
    m = load_model(random_model(tmp_path, 4, (8, 8)))
    q = quantize_loaded(m, Robot(), per_channel=True)
    with pytest.raises(ExportError, match="per-channel"):
        render(q, "x", m.card, Robot(), "cmd")
    q = quantize_loaded(m, Robot())
    limits = dict(header_limits(), SS_MLP_MAX_LAYERS=2)
    with pytest.raises(ExportError, match="at most 2"):
        check_runnable(q, limits)


def test_bad_name_is_refused(tmp_path, capsys):
    card = random_model(tmp_path / "m", 4, (8,))
    out = tmp_path / "out"
    assert _export(["--model", str(card), "--out", str(out), "--name", "Bad-Name"]) == 2
    assert "--name" in capsys.readouterr().err
    _assert_nothing_written(out)


def test_engine_limits_are_read_from_the_header():
    text = (REPO / "firmware" / "core" / "include" / "ss_mlp.h").read_text()
    limits = header_limits()
    for key, value in limits.items():
        assert re.search(rf"^#define {key}\s+{value}u?\b", text, re.MULTILINE), key


def test_golden_vectors_cover_region_edges_and_saturation(tmp_path):
    m = load_model(random_model(tmp_path, 7, (16,)))
    q = quantize_loaded(m, Robot())
    files = render(q, "x", m.card, Robot(), "cmd")
    rows = np.loadtxt(files.files["golden_x.csv"].decode().splitlines()[1:], delimiter=",",
                      dtype=np.int64)
    status = rows[:, -1]
    assert (status == 0).sum() > 100  # inside the region and clean
    assert ((status & 1) != 0).sum() > 100 and ((status & 32) != 0).sum() > 100
    assert rows[:, :7].min() == -(2**31) and rows[:, :7].max() == 2**31 - 1


def test_card_text_cannot_inject_c(tmp_path):
    """Whatever a card's name, code version or parameter names say, the export compiles to the
    model's symbols only: comment terminators are broken up, nothing reaches the C code."""
    import json
    import shutil
    import subprocess

    src = REPO / "model_export" / "models"
    card = json.loads((src / "four_input.json").read_text())
    shutil.copy(src / "four_input.npz", tmp_path / "evil.npz")
    card.update(name="evil */ int injected_by_card = 1; /*", weights_file="evil.npz",
                code_version="x */ int injected_cv = 2; /*")
    card["params"]["beta */ int injected_p = 3; /*"] = 25.0
    (tmp_path / "evil.json").write_text(json.dumps(card))
    assert _export(["--model", str(tmp_path / "evil.json"), "--out", str(tmp_path / "fw"),
                    "--name", "evil", "--golden", "5"]) == 0
    obj = tmp_path / "evil.o"
    subprocess.run(["gcc", "-std=c11", "-Wall", "-Wextra", "-Werror", "-c",
                    f"-I{REPO / 'firmware' / 'core' / 'include'}", f"-I{REPO / 'firmware' / 'gen'}",
                    f"-I{tmp_path / 'fw'}",
                    str(tmp_path / "fw" / "model_evil.c"), "-o", str(obj)], check=True)
    symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    assert "injected" not in symbols and "ss_model_evil" in symbols
