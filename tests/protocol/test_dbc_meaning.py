"""The DBC is the one source of what a status bit, a flag or a state means: this test reads every
VAL_ table from the DBC and checks that the firmware's constants are the names cantools generated
from it, and that the Python lookups give the same values. Nothing here is copied by hand."""

from __future__ import annotations

import re

import pytest

from slipsense.binaries import source_root
from slipsense.host import protocol
from slipsense.model_export.estimator import card
from slipsense.model_export.fixedpoint import qref

ROOT = source_root()
GEN = (ROOT / "firmware" / "gen" / "slipsense.h").read_text()
CORE = {name: (ROOT / "firmware" / "core" / "include" / name).read_text()
        for name in ("ss_app.h", "ss_mlp.h", "ss_contact.h", "ss_selfcal.h")}


def _generated(frame: str, signal: str) -> dict[str, int]:
    """The CHOICE macros cantools generated for a signal, by choice name."""
    prefix = f"SLIPSENSE_{frame}_{signal.upper()}_"
    return {m[1].lower(): int(m[2]) for m in
            re.finditer(rf"#define {prefix}(\w+)_CHOICE \((\d+)u\)", GEN)}


def _core_define(macro: str) -> str:
    for text in CORE.values():
        m = re.search(rf"#define {macro}\s+(\w+)", text)
        if m:
            return m[1]
    raise AssertionError(f"{macro} is not defined in firmware/core/include")


@pytest.mark.parametrize(("frame", "signal"), [("APEX_ESTIMATE", "Status"),
                                               ("APEX_PREDICTION", "Status"),
                                               ("PHASE_TIMING", "Flags"),
                                               ("NODE_STATUS", "State"),
                                               ("TIMING_BIAS", "State"),
                                               ("TIMING_BIAS", "Implausible"),
                                               ("TIMING_BIAS_COMMAND", "Action")])
def test_generated_names_are_the_dbc_tables(frame, signal):
    table = protocol.choices(frame, signal)
    assert table and _generated(frame, signal) == table
    if signal not in ("State", "Action"):  # bit fields: one bit per name
        assert all(v & (v - 1) == 0 for v in table.values())


@pytest.mark.parametrize(("macro", "frame", "signal", "name"), [
    ("SS_MLP_STATUS_OUT_OF_REGION", "APEX_ESTIMATE", "Status", "out_of_region"),
    ("SS_MLP_STATUS_SATURATED", "APEX_ESTIMATE", "Status", "saturated"),
    ("SS_MLP_STATUS_INCONSISTENT", "APEX_ESTIMATE", "Status", "inconsistent"),
    ("SS_STATUS_DEBOUNCE", "APEX_ESTIMATE", "Status", "debounce"),
    ("SS_STATUS_MISSING", "APEX_ESTIMATE", "Status", "missing_edge"),
    ("SS_STATUS_STALE_CMD", "APEX_ESTIMATE", "Status", "stale_command"),
    ("SS_STATUS_NO_CMD", "APEX_ESTIMATE", "Status", "no_command"),
    ("SS_STATUS_STUCK", "APEX_ESTIMATE", "Status", "stuck_switch"),
    ("SS_STRIDE_DEBOUNCE", "PHASE_TIMING", "Flags", "debounce"),
    ("SS_STRIDE_MISSING", "PHASE_TIMING", "Flags", "missing_edge"),
    ("SS_STRIDE_STUCK", "PHASE_TIMING", "Flags", "stuck_switch"),
    ("SS_STRIDE_WRAPPED", "PHASE_TIMING", "Flags", "timer_wrap"),
    ("SS_STATE_BOOTING", "NODE_STATUS", "State", "booting"),
    ("SS_STATE_WAITING", "NODE_STATUS", "State", "waiting"),
    ("SS_STATE_RUNNING", "NODE_STATUS", "State", "running"),
    ("SS_STATE_FAULT", "NODE_STATUS", "State", "fault"),
    ("SS_SELFCAL_UNAVAILABLE", "TIMING_BIAS", "State", "unavailable"),
    ("SS_SELFCAL_LEARNING", "TIMING_BIAS", "State", "learning"),
    ("SS_SELFCAL_FROZEN", "TIMING_BIAS", "State", "frozen"),
])
def test_firmware_constants_are_the_generated_names(macro, frame, signal, name):
    assert _core_define(macro) == f"SLIPSENSE_{frame}_{signal.upper()}_{name.upper()}_CHOICE"
    assert name in protocol.choices(frame, signal)


def test_python_lookups_agree_with_the_dbc():
    status = protocol.choices("APEX_ESTIMATE", "Status")
    assert qref.STATUS_OUT_OF_REGION == card.STATUS_OUT_OF_REGION == status["out_of_region"]
    assert qref.STATUS_SATURATED == status["saturated"]
    assert qref.STATUS_INCONSISTENT == card.STATUS_INCONSISTENT == status["inconsistent"]
    # the comment that explains the bits names every bit of the table
    comment = protocol.message("APEX_ESTIMATE").get_signal_by_name("Status").comment
    assert all(f"{v} " in comment for v in status.values())
