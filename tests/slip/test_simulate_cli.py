"""`slipsense simulate`: the table, fixed commands, the plot, and option errors."""

import numpy as np
import pytest

from slipsense.hil_sim.slip.controller import SETPOINT, ApexController
from slipsense.hil_sim.slip.model import SlipParams
from slipsense.hil_sim.slip.rollout import rollout
from slipsense.host.cli import build_parser, main


def _rows(out):
    lines = out.strip().splitlines()
    assert lines[0].split()[:3] == ["stride", "t_apex", "xdot"]
    return [ln.split() for ln in lines[1:] if ln.split()[0].isdigit()]


def test_default_run_regulates_towards_the_setpoint(capsys):
    assert main(["simulate", "--strides", "12"]) == 0
    out = capsys.readouterr().out
    rows = _rows(out)
    assert len(rows) == 12
    assert rows[0][2:4] == ["1.60000", "1.30000"]  # starts at the paper's test point
    # towards the one default set-point, the SIL's too (hil_sim.slip.controller.SETPOINT)
    ro = rollout(SlipParams(), 1.6, 1.3, ApexController(SlipParams(), *SETPOINT), 12)
    assert float(rows[-1][2]) == pytest.approx(ro.xdot[0, -1], abs=1e-5)
    assert float(rows[-1][3]) == pytest.approx(ro.y[0, -1], abs=1e-5)
    assert "final apex" in out


def test_fixed_command_and_leg_length(capsys):
    rc = main(["simulate", "--strides", "3", "--fixed-command", "1.93291539", "0.90284158",
               "--leg-length", "0.5"])
    assert rc == 0
    rows = _rows(capsys.readouterr().out)
    assert all(r[4] == "1.93292" and r[5] == "0.90284" for r in rows)
    assert float(rows[0][9]) == pytest.approx(1.6 * np.sqrt(9.81 * 0.5), abs=1e-4)  # m/s


def test_failure_is_reported_with_status_1(capsys):
    rc = main(["simulate", "--strides", "5", "--fixed-command", "2.6", "0.95", "--xdot", "0.6"])
    out = capsys.readouterr().out
    assert rc == 1 and "runner failed at stride 0:" in out


def test_plot_creates_parent_folders(tmp_path, capsys):
    png = tmp_path / "a" / "b" / "sim.png"
    assert main(["simulate", "--strides", "4", "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


@pytest.mark.parametrize(
    "argv, message",
    [(["--strides", "0"], "--strides: must be >= 1"),
     (["--beta", "-2"], "--beta: must be > 0"),
     (["--c-phi", "nan"], "--c-phi: must be finite"),
     (["--xdot", "inf"], "--xdot: must be finite"),
     (["--leg-length", "0"], "--leg-length: must be > 0"),
     (["--leg-length", "-1.5"], "--leg-length: must be > 0"),
     (["--fixed-command", "3.5", "0.9"], "--fixed-command: phi_td: must lie in (0, pi)"),
     (["--fixed-command", "2.9", "0.9"], "--fixed-command: outside the command limits"),
     (["--rate", "1.5"], "--rate: must lie in [0, 1)"),
     (["--beta", "25", "--c-zeta", "8", "--c-phi", "0"], "--setpoint: no dead-beat gait")],
)
def test_option_errors_name_the_option(capsys, argv, message):
    assert main(["simulate", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("slipsense simulate: error: ") and message in err


@pytest.mark.parametrize("command", ["simulate", "stride"])
def test_help_explains_every_option(command):
    sub = build_parser()._subparsers._group_actions[0].choices[command]
    for action in sub._actions:
        if action.option_strings and action.dest != "help":
            assert action.help and len(action.help) > 10, action.option_strings
