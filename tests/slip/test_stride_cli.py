"""`slipsense stride`: CSV in, the batch path, CSV out; bad input names the line and field."""

import csv
import math

import numpy as np
import pytest

from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.host.cli import main

HEADER = "xdot,y,phi_td,zeta_td"


def _run(tmp_path, text, *extra):
    inp, out = tmp_path / "in.csv", tmp_path / "sub" / "out.csv"
    inp.write_text(text)
    rc = main(["stride", "--in", str(inp), "--out", str(out), *extra])
    return rc, out


def _read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_rows_go_through_the_batch_path(tmp_path):
    rows = [(1.6, 1.3, 1.93291539, 0.90284158, 0.0), (1.6, 1.4, 1.95, 0.9, 0.1),
            (1.6, 0.85, 1.9, 0.95, 0.0), (1.6, 1.3, 3.0, 0.9, 0.0)]
    text = "h,xdot,y,phi_td,zeta_td\n" + "".join(
        f"{h},{x},{y},{p},{z}\n" for x, y, p, z, h in rows)
    rc, out = _run(tmp_path, text)
    assert rc == 0
    got = _read(out)
    assert list(got[0]) == ["t_fall", "t_stance", "t_rise", "xdot_next", "y_next", "failure"]
    b = stride_batch(SlipParams(), *np.array(rows).T)
    for i, row in enumerate(got):
        for k in ("t_fall", "t_stance", "t_rise", "xdot_next", "y_next"):
            want = getattr(b, k)[i]
            assert (math.isnan(want) and row[k] == "nan") or float(row[k]) == want
    assert [r["failure"] for r in got] == ["", "", "apex_below_touchdown",
                                           "command_out_of_limits"]


def test_params_options_change_the_physics(tmp_path):
    text = f"{HEADER}\n1.6,1.3,1.93291539,0.90284158\n"
    _, out = _run(tmp_path, text)
    stiff = tmp_path / "stiff.csv"
    main(["stride", "--in", str(tmp_path / "in.csv"), "--out", str(stiff), "--beta", "40",
          "--c-zeta", "0", "--c-phi", "0"])
    b = stride_batch(SlipParams(40.0, 0.0, 0.0), 1.6, 1.3, 1.93291539, 0.90284158)
    assert float(_read(stiff)[0]["t_stance"]) == b.t_stance[0]
    assert _read(stiff)[0]["t_stance"] != _read(out)[0]["t_stance"]


@pytest.mark.parametrize(
    "text, message",
    [
        (f"{HEADER}\n1.6,1.3,1.9,0.9\n1.6,abc,1.9,0.9\n", "line 3, field y: not a number: 'abc'"),
        (f"{HEADER}\n1.6,1.3,nan,0.9\n", "line 2, field phi_td: must be finite"),
        (f"{HEADER}\n1.6,inf,1.9,0.9\n", "line 2, field y: must be finite"),
        (f"{HEADER}\n1.6,1.3,3.5,0.9\n", "line 2, field phi_td: must lie in (0, pi)"),
        (f"{HEADER}\n1.6,1.3,0,0.9\n", "line 2, field phi_td: must lie in (0, pi)"),
        (f"{HEADER}\n1.6,1.3,1.9,-0.2\n", "line 2, field zeta_td: must be > 0"),
        (f"{HEADER}\n1.6,1.3,1.9,0.9\n1.6,1.3,1.9\n", "line 3: expected 4 fields, got 3"),
        (f"{HEADER}\n1.6,1.3,1.9,\n", "line 2, field zeta_td: not a number: ''"),
        (f"{HEADER},h\n1.6,1.3,1.9,0.9,-inf\n", "line 2, field h: must be finite"),
        ("xdot,y,phi_td\n1.6,1.3,1.9\n", "line 1: missing column(s) zeta_td"),
        (f"{HEADER},speed\n1,1,1,1,1\n", "line 1: unknown column(s) speed"),
        ("", "empty file"),
    ],
)
def test_bad_input_names_line_and_field_and_writes_nothing(tmp_path, capsys, text, message):
    out = tmp_path / "sub" / "out.csv"
    out.parent.mkdir()
    out.write_text("previous results\n")
    rc, _ = _run(tmp_path, text)
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("slipsense stride: error: ") and message in err
    assert out.read_text() == "previous results\n"  # nothing lost
    assert sorted(p.name for p in out.parent.iterdir()) == ["out.csv"]  # no temp files left


def test_missing_input_file(tmp_path, capsys):
    rc = main(["stride", "--in", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "o.csv")])
    assert rc == 2 and "cannot read" in capsys.readouterr().err


def test_bad_param_option(tmp_path, capsys):
    rc, _ = _run(tmp_path, f"{HEADER}\n1.6,1.3,1.9,0.9\n", "--beta", "0")
    assert rc == 2 and "--beta: must be > 0" in capsys.readouterr().err


def test_blank_lines_are_skipped_and_line_numbers_stay_physical(tmp_path, capsys):
    rc, out = _run(tmp_path, f"{HEADER}\n1.6,1.3,1.9,0.9\n\n1.6,1.3,1.9,0.9\n")
    assert rc == 0 and len(_read(out)) == 2
    rc, _ = _run(tmp_path, f"{HEADER}\n\n\n1.6,x,1.9,0.9\n")
    assert rc == 2 and "line 4, field y" in capsys.readouterr().err
