"""One robot file from the dataset to the export: the robot's leg and switch reach the card, the
typical-switch metrics, the export and the report, and nothing falls back to the 1 m robot."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from slipsense.hil_sim.slip.robotfile import (
    DEFAULT_ROBOT,
    TYPICAL_SWITCH,
    Robot,
    RobotFileError,
    load_robot,
)
from slipsense.host.cli import main
from slipsense.model_export.estimator.baseline import invert_history
from slipsense.model_export.estimator.card import MODELS_DIR, ModelError, load_model
from slipsense.model_export.estimator.dataset import generate
from slipsense.model_export.estimator.features import HISTORY_INPUTS, feature_matrix
from slipsense.model_export.estimator.robot import robot_of

ROBOT18 = 'name = "leg18"\n[robot]\nleg_length_m = 0.8\nbeta = 18.0\nc_zeta = 0.35\nc_phi = 0.01\n'


def test_the_shipped_default_robot_is_the_code_default_and_the_committed_models_robot():
    rf = load_robot("default")
    assert rf.path == DEFAULT_ROBOT and rf.robot == Robot() and rf.sensor == TYPICAL_SWITCH
    for name in ("default", "four_input"):
        assert robot_of(load_model(name).card).robot == Robot()


def test_robot_hash_changes_with_every_number_and_is_never_zero():
    base = Robot()
    hashes = {base.robot_hash()}
    for key, value in (("leg_length_m", 0.8), ("gravity", 9.80665), ("beta", 25.000001),
                       ("c_zeta", 0.21), ("c_phi", 0.0)):
        hashes.add(replace(base, **{key: value}).robot_hash())
    assert len(hashes) == 6 and 0 not in hashes


@pytest.mark.parametrize(("text", "needle"), [
    ("[robot]\nlegs = 2\n", "robot.legs: unknown key"),
    ("[robot]\nleg_length_m = 0\n", "robot.leg_length_m: must be finite, > 0"),
    ("[robot]\nbeta = 'stiff'\n", "robot.beta: must be a number"),
    ("[sensor]\nnoise_std_s = -1\n", "sensor.noise_std_s"),
    ("[robots]\n", "robots: unknown key"),
    ("[robot\n", "Expected ']'"),
])
def test_a_bad_robot_file_names_file_and_key(tmp_path, text, needle):
    p = tmp_path / "r.toml"
    p.write_text(text)
    with pytest.raises(RobotFileError) as exc:
        load_robot(p)
    assert str(exc.value).startswith(str(p)) and needle in str(exc.value)


def test_a_missing_robot_names_the_shipped_ones():
    with pytest.raises(RobotFileError, match="no such robot file .*shipped robots: default"):
        load_robot("nosuchrobot")


@pytest.fixture(scope="module")
def robot18_model(tmp_path_factory) -> Path:
    """A tiny model trained on a dataset of the 0.8 m, beta 18 robot, by the CLI."""
    d = tmp_path_factory.mktemp("r18")
    (d / "r18.toml").write_text(ROBOT18)
    assert main(["dataset", "--robot", str(d / "r18.toml"), "--samples", "3000",
                 "--out", str(d / "ds.npz"), "--quiet"]) == 0
    assert main(["train", "--dataset", str(d / "ds.npz"), "--hidden", "8", "--epochs", "2",
                 "--name", "leg18", "--out-dir", str(d / "m"), "--quiet"]) == 0
    return d


def test_the_card_records_the_robot_and_its_typical_switch_in_its_units(robot18_model):
    card = json.loads((robot18_model / "m" / "leg18.json").read_text())
    assert card["robot"]["leg_length_m"] == 0.8 and card["params"]["beta"] == 18.0
    # a 0.15 ms jitter is more of a 0.8 m leg's time unit sqrt(L/g) than of a 1 m leg's
    t_unit = math.sqrt(0.8 / 9.81)
    assert card["sensor"]["typical"]["noise_std"] == pytest.approx(150e-6 / t_unit, rel=1e-12)
    assert card["sensor"]["typical"]["bias_td"] == pytest.approx(300e-6 / t_unit, rel=1e-12)
    assert robot_of(card).robot == Robot(leg_length_m=0.8, beta=18.0, c_zeta=0.35, c_phi=0.01)


def test_export_takes_the_cards_robot_without_being_told(robot18_model, tmp_path):
    assert main(["export", "--model", str(robot18_model / "m"), "--out", str(tmp_path),
                 "--quiet"]) == 0
    h = (tmp_path / "model_leg18.h").read_text()
    assert "#define SS_MODEL_LEG18_LEG_LENGTH_M 0.8 " in h
    want = Robot(leg_length_m=0.8, beta=18.0, c_zeta=0.35, c_phi=0.01).robot_hash()
    assert f"#define SS_MODEL_LEG18_ROBOT_HASH 0x{want:04X}u" in h


def test_export_refuses_a_robot_file_of_other_physics(robot18_model, tmp_path, capsys):
    assert main(["export", "--model", str(robot18_model / "m"), "--robot", "default",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "is not the one model 'leg18' was trained for" in err and "build-model" in err
    assert not any(tmp_path.iterdir())


def test_the_report_refuses_models_of_another_robot(robot18_model, tmp_path):
    from slipsense.model_export.report.run import make_context

    with pytest.raises(ModelError, match="--four-model 'four_input' was made for another robot"):
        make_context(robot18_model / "m" / "leg18.json", "four_input", tmp_path, quick=True)


def test_train_defaults_are_the_committed_defaults_recipe():
    from slipsense.host.cli import build_parser

    args = build_parser().parse_args(["train"])
    t = load_model("default").card["training"]
    assert args.hidden == t["hidden"] and args.batch_size == t["batch_size"]
    assert args.epochs == t["max_epochs"] and args.schedule == t["schedule"]
    assert args.lr == t["lr"] and args.min_lr == t["min_lr"]
    assert args.out_dir.resolve() != MODELS_DIR.resolve()


@pytest.mark.parametrize("command, entry", [("train-check", "consistency"),
                                            ("train-selfcal", "self_calibration")])
def test_small_network_defaults_are_the_committed_defaults_recipe(command, entry):
    from slipsense.host.cli import build_parser

    args = build_parser().parse_args([command, "--model", "default"])
    e = load_model("default").card[entry]
    assert args.hidden == e["hidden"] and args.epochs == e["training"]["max_epochs"]
    assert args.perturbation == e["perturbation"] and args.near_zero == e["near_zero"]
    assert args.seed == e["training"]["seed"]
    if entry == "self_calibration":
        assert args.window == e["window"]


def test_the_history_inversion_converges_on_another_robot():
    # beta 18 and more damping: one start converged on about 91% of such strides
    robot = Robot(leg_length_m=0.8, beta=18.0, c_zeta=0.35, c_phi=0.01)
    ds = generate(1200, params=robot.params(), seed=5, progress=False)
    X = feature_matrix(ds.features(), HISTORY_INPUTS)
    inv = invert_history(robot.params(), X)
    err = np.abs(inv.estimate[:, :2] - ds.targets[:, :2])
    assert np.mean(inv.converged) >= 0.99
    assert np.nanmean(err) < 2e-3 and np.nanpercentile(err, 95) < 1e-8


def test_the_firmware_backend_of_a_model_folder_is_its_own_build(robot18_model, tmp_path, capsys):
    csv = tmp_path / "in.csv"
    csv.write_text(",".join(HISTORY_INPUTS) + "\n2.6,0.5,1.93,0.87,0.5,1.93,0.87\n")
    folder = robot18_model / "m"
    assert main(["estimate", "--model", str(folder), "--backend", "firmware", "--in", str(csv),
                 "--out", str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err
    assert f"{folder.resolve()}/build/host/ss_infer: not built" in err
    assert f"make firmware-host MODEL={folder.resolve()}" in err


@pytest.mark.parametrize(("args", "needle"), [
    (["--out", str(MODELS_DIR / "mine")], "holds or is inside the committed models"),
    (["--out", "{tmp}/m", "--name", "default"], "--name default is the committed model's name"),
    (["--out", "{tmp}/m", "--name", "Bad-Name"], "a C identifier in lower case"),
    (["--out", "{tmp}/m", "--samples", "10"], "--samples 10: at least"),
    (["--out", "{tmp}/m", "--max-minutes", "0"], "--max-minutes 0.0: must be > 0"),
])
def test_build_model_refuses_bad_options_in_one_line(tmp_path, capsys, args, needle):
    robot = tmp_path / "r.toml"
    robot.write_text(ROBOT18)
    argv = ["build-model", "--robot", str(robot), *[a.format(tmp=tmp_path) for a in args]]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not (tmp_path / "m").exists() and not (MODELS_DIR / "mine").exists()


def test_a_leg_that_cannot_run_is_one_line_not_a_traceback(tmp_path, capsys):
    robot = tmp_path / "mush.toml"
    robot.write_text('name = "mush"\n[robot]\nbeta = 1.5\nc_zeta = 3.0\n')
    assert main(["build-model", "--robot", str(robot), "--out", str(tmp_path / "m"),
                 "--samples", "3000", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "robot mush" in err and "no dead-beat gait" in err and "Traceback" not in err


def test_the_report_runs_another_robots_models_without_the_default_robots_wide_model(
        robot18_model, tmp_path):
    from slipsense.model_export.report.run import make_context

    card = robot18_model / "m" / "leg18.json"
    ctx = make_context(card, card, tmp_path, quick=True)
    assert ctx.wide is None and ctx.params.beta == 18.0  # left out, not run under beta 18
    assert make_context("default", "four_input", tmp_path, quick=True).wide is not None
    with pytest.raises(ModelError, match="--wide-model 'wide_history' was made for another"):
        from slipsense.model_export.report import wide
        make_context(card, card, tmp_path, quick=True, wide_model=wide.card_path())
