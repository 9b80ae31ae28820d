"""`slipsense estimate` and the model loader: CSV rules, status bits, model-file errors.

The model here is a tiny network fitted in the test to a known linear map, so the expected
outputs come from that map, not from the code under test.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from slipsense.host.cli import main as slipsense
from slipsense.model_export.estimator import card as card_mod
from slipsense.model_export.estimator.features import FOUR_INPUTS, OUTPUTS
from slipsense.model_export.estimator.train import TrainConfig, fit, network_card

# Known map from the four inputs to the four outputs (any smooth map would do).
A = np.array(
    [[0.5, 0.0, 0.2, -0.1], [0.1, 0.3, 0.0, 0.2], [0.0, 0.4, 0.1, 0.0], [0.2, 0.0, 0.0, 0.5]]
)
LO = np.array([0.6, 0.2, 1.8, 0.85])
HI = np.array([1.2, 0.4, 2.2, 1.0])


def truth(X: np.ndarray) -> np.ndarray:
    return X @ A.T + np.array([1.0, 1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def model_card(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(1)
    X = rng.uniform(LO, HI, (4000, 4))
    res = fit(
        X[:3000],
        truth(X[:3000]),
        X[3000:],
        truth(X[3000:]),
        TrainConfig(hidden=[8], max_epochs=40, patience=40, lr=1e-2, batch_size=256),
        progress=False,
    )
    card = network_card(res, "lin", FOUR_INPUTS, [8], X[:3000])
    return card_mod.save_model(res.net, card, tmp_path_factory.mktemp("models"))


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def run_estimate(model: Path, inp: Path, out: Path, capsys) -> tuple[int, str]:
    rc = slipsense(["estimate", "--model", str(model), "--in", str(inp), "--out", str(out)])
    return rc, capsys.readouterr().err


def test_estimate_matches_known_map_and_flags_out_of_region(model_card, tmp_path, capsys):
    rows = np.array([[0.9, 0.3, 2.0, 0.9], [0.7, 0.25, 1.9, 0.95], [2.0, 0.3, 2.0, 0.9]])
    # Columns in a different order plus an extra one: matched by name.
    text = "zeta_td,phi_td,note,t_stance,t_flight\n" + "".join(
        f"{r[3]},{r[2]},x,{r[1]},{r[0]}\n" for r in rows
    )
    out = tmp_path / "sub" / "out.csv"
    rc, err = run_estimate(model_card, write(tmp_path / "in.csv", text), out, capsys)
    assert rc == 0, err
    lines = out.read_text().splitlines()
    assert lines[0] == ",".join([*OUTPUTS, "status"])
    got = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert got.shape == (3, 5)
    np.testing.assert_allclose(got[:2, :4], truth(rows[:2]), atol=0.03)
    # Status: 0 inside the trained region, bit 1 (OUT_OF_REGION, as in the DBC) for t_flight = 2.
    assert got[:, 4].tolist() == [0, 0, 1]
    # the summary counts the rows by the DBC's bit names
    assert "3 rows" in err and "(1 with a nonzero status: 1 out_of_region (bit 1))" in err


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "line 1: empty file"),
        ("t_flight,t_stance,phi_td\n0.9,0.3,2.0\n", "line 1: missing column(s) ['zeta_td']"),
        (
            "t_flight,t_stance,phi_td,zeta_td\n0.9,0.3,2.0,0.9\n0.9,abc,2.0,0.9\n",
            "line 3: column 't_stance': 'abc' is not a number",
        ),
        (
            "t_flight,t_stance,phi_td,zeta_td\n0.9,0.3,2.0,0.9\n0.9,0.3,nan,0.9\n",
            "line 3: column 'phi_td': 'nan' is not finite",
        ),
        ("t_flight,t_stance,phi_td,zeta_td\n0.9,0.3,2.0\n", "line 2: 3 fields, header has 4"),
        ("t_flight,t_stance,phi_td,zeta_td\n", "no data rows"),
        # a measurement is a plain number: no digit separators, nothing past it
        ("t_flight,t_stance,phi_td,zeta_td\n1_0,0.3,2.0,0.9\n", "'1_0' is not a number"),
        ("t_flight,t_stance,phi_td,zeta_td\n0.9,0.3,2.0,0.9x\n", "'0.9x' is not a number"),
        # one column twice: which one would the model read?
        ("t_flight,t_flight,t_stance,phi_td,zeta_td\n1,1,0.3,2.0,0.9\n",
         "['t_flight'] appear more than once"),
        # a value no bus can carry is refused as the integer backends refuse it, not a NaN
        ("t_flight,t_stance,phi_td,zeta_td\n0.9,0.3,2.0,0.9\n1e38,0.3,2.0,0.9\n",
         "line 3: t_flight = 1e+38 has no int32 raw value"),
    ],
)
def test_bad_csv_is_a_one_line_error_with_line_number(model_card, tmp_path, capsys, text, needle):
    out = tmp_path / "out.csv"
    rc, err = run_estimate(model_card, write(tmp_path / "in.csv", text), out, capsys)
    assert rc == 2
    assert needle in err and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize(
    ("bad_row", "needle"),
    [
        ("0.9,-0.3,2.0,0.9", "column 't_stance': -0.3 (a duration must be > 0)"),
        ("0,0.3,2.0,0.9", "column 't_flight': 0 (a duration must be > 0)"),
        ("0.9,0.3,3.2,0.9", "column 'phi_td': 3.2 (a touchdown angle lies in (0, pi) rad)"),
        ("0.9,0.3,2.0,0", "column 'zeta_td': 0 (a leg length must be > 0)"),
    ],
)
def test_values_no_stride_can_have_are_flagged_and_named(model_card, tmp_path, capsys, bad_row,
                                                         needle):
    # a mix-up of columns or units: the other rows are still estimated, the bad ones flagged
    text = f"t_flight,t_stance,phi_td,zeta_td\n0.9,0.3,2.0,0.9\n{bad_row}\n{bad_row}\n"
    out = tmp_path / "out.csv"
    rc, err = run_estimate(model_card, write(tmp_path / "in.csv", text), out, capsys)
    assert rc == 0, err
    assert f"2 row(s) hold values no stride can have (first: line 3, {needle})" in err
    status = [int(line.split(",")[-1]) for line in out.read_text().splitlines()[1:]]
    assert status[0] == 0 and status[1] & 1 and status[2] & 1


def test_missing_input_file(model_card, tmp_path, capsys):
    rc, err = run_estimate(model_card, tmp_path / "nope.csv", tmp_path / "o.csv", capsys)
    assert rc == 2 and "file not found" in err


def _copy_model(src: Path, dst_dir: Path) -> Path:
    dst_dir.mkdir()
    for suffix in (".json", ".npz"):
        (dst_dir / f"lin{suffix}").write_bytes(src.with_suffix(suffix).read_bytes())
    return dst_dir / "lin.json"


def test_model_file_errors(model_card, tmp_path):
    good = card_mod.load_model(model_card)
    assert good.inputs == FOUR_INPUTS
    # Loading by the weights path resolves the card next to it.
    assert card_mod.load_model(model_card.with_suffix(".npz")).name == "lin"

    with pytest.raises(card_mod.ModelError, match="model card not found"):
        card_mod.load_model(tmp_path / "absent.json")
    junk = write(tmp_path / "junk.json", "this is not json")
    with pytest.raises(card_mod.ModelError, match="not a model card .invalid JSON at line 1"):
        card_mod.load_model(junk)
    with pytest.raises(card_mod.ModelError, match=r"missing key\(s\)"):
        card_mod.load_model(write(tmp_path / "half.json", '{"name": "x"}'))

    # Weights that are not an .npz, or a .pt that is not a torch file (sha256 updated so the
    # format check is what fails).
    for suffix, words in ((".npz", "not an .npz of weights"), (".pt", "not a torch state_dict")):
        d = _copy_model(model_card, tmp_path / f"corrupt{suffix}")
        d.with_suffix(suffix).write_bytes(b"not a weights file")
        card = json.loads(d.read_text())
        card["weights_file"] = f"lin{suffix}"
        card["weights_sha256"] = card_mod.file_sha256(d.with_suffix(suffix))
        d.write_text(json.dumps(card))
        with pytest.raises(card_mod.ModelError, match=words):
            card_mod.load_model(d)

    # Weights changed behind the card's back.
    d = _copy_model(model_card, tmp_path / "tampered")
    d.with_suffix(".npz").write_bytes(d.with_suffix(".npz").read_bytes() + b"\0")
    with pytest.raises(card_mod.ModelError, match="sha256 does not match"):
        card_mod.load_model(d)

    # Card says 16 hidden units, the weights have 8: a shape mismatch named as such.
    d = _copy_model(model_card, tmp_path / "shape")
    card = json.loads(d.read_text())
    card["hidden"] = [16]
    d.write_text(json.dumps(card))
    with pytest.raises(card_mod.ModelError, match=r"weights do not match the card .*hidden \[16\]"):
        card_mod.load_model(d)

    # A vector of the wrong length names its field.
    d = _copy_model(model_card, tmp_path / "vec")
    card = json.loads(d.read_text())
    card["input_std"] = card["input_std"][:3]
    d.write_text(json.dumps(card))
    with pytest.raises(card_mod.ModelError, match="field 'input_std' must be a list of 4 numbers"):
        card_mod.load_model(d)


@pytest.mark.parametrize(("edit", "needle"), [
    (lambda c: c.update(hidden=[True]), "field 'hidden' must be a list of 1 to 16 positive"),
    # a width no machine can allocate is refused before the network is built
    (lambda c: c.update(hidden=[10**9]), "positive integers of at most 4096"),
    (lambda c: c.update(input_mean=[True, 0.0, 0.0, 0.0]), "field 'input_mean' must be a list"),
    (lambda c: c.update(input_min=[5.0] * 4), "'input_min' exceeds 'input_max'"),
    (lambda c: c.update(outputs=None), "field 'outputs' must be"),
    (lambda c: c.update(inputs=None), "field 'inputs' must be a list of feature names"),
    (lambda c: c.update(name=7), "field 'name' must be a non-empty string"),
    (lambda c: c.update(input_std=[0, 0, 0, -(2**63) - 1]), "field 'input_std' must be positive"),
    (lambda c: c.update(input_mean=[10**400, 0, 0, 0]), "'input_mean' has a non-finite entry"),
])
def test_hostile_card_fields_are_named(model_card, tmp_path, edit, needle):
    d = _copy_model(model_card, tmp_path / "bad")
    card = json.loads(d.read_text())
    edit(card)
    d.write_text(json.dumps(card))
    with pytest.raises(card_mod.ModelError, match=re.escape(needle)):
        card_mod.load_model(d)


def test_cli_reports_bad_model_as_one_line(tmp_path, capsys):
    inp = write(tmp_path / "in.csv", "t_flight,t_stance,phi_td,zeta_td\n0.9,0.3,2.0,0.9\n")
    rc, err = run_estimate(write(tmp_path / "m.json", "[]"), inp, tmp_path / "o.csv", capsys)
    assert rc == 2 and "not a model card" in err


def test_predict_rejects_wrong_width(model_card):
    m = card_mod.load_model(model_card)
    with pytest.raises(ValueError, match="takes 4 inputs"):
        m.predict(np.zeros((2, 7)))
