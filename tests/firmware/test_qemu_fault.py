"""The target's fault handlers (firmware/port/stm32f4/fault_handlers.c, the same objects the
flash image links) record a fault's cause in .noinit RAM, reset the chip, and the restarted image
reports it: run under QEMU with the golden image's K records, which fault on purpose."""

from __future__ import annotations

import re

import pytest

from slipsense import qemu

VECTOR = "M 300000 250000 19000 10000 250000 19000 10000\n"

# ARMv7-M ARM B3.2.15: CFSR.UNDEFINSTR is bit 16; BFSR.PRECISERR bit 9, BFSR.BFARVALID bit 15
UNDEFINSTR, PRECISERR, BFARVALID = 1 << 16, 1 << 9, 1 << 15


def fault_line(kind: int) -> tuple[list[str], dict[str, int]]:
    out = qemu.run_golden_arm(VECTOR + f"K {kind}\n" + VECTOR, check=False).splitlines()
    assert out, "no output at all"
    m = re.fullmatch(r"fault: (\w+)((?: \w+=0x[0-9a-f]{8})+)", out[-1])
    assert m, f"last line is not a fault report: {out[-1]!r}"
    fields = {k: int(v, 16) for k, v in re.findall(r" (\w+)=(0x[0-9a-f]{8})", m.group(2))}
    fields["kind"] = ["hard", "memmanage", "bus", "usage"].index(m.group(1)) + 1
    return out, fields


def test_undefined_instruction_is_recorded_and_reported_after_reset() -> None:
    out, f = fault_line(1)
    assert out[0].startswith("M "), "the line before the fault was lost"
    assert len(out) == 2, "the run went on after the fault"
    assert f["kind"] == 4 and f["cfsr"] & UNDEFINSTR, f
    lo, hi = qemu.symbol_ranges(qemu.GOLDEN_ELF, ["ss_golden_crash_udf"])[
        "ss_golden_crash_udf"]
    assert lo <= f["pc"] < hi, f"stacked PC {f['pc']:#x} is not in ss_golden_crash_udf"


def test_bus_fault_records_the_address() -> None:
    out, f = fault_line(2)
    assert f["kind"] == 3, f
    assert f["cfsr"] & (PRECISERR | BFARVALID) == PRECISERR | BFARVALID, f
    assert f["bfar"] == 0x1FFF7A10
    lo, hi = qemu.symbol_ranges(qemu.GOLDEN_ELF, ["ss_golden_crash_read"])[
        "ss_golden_crash_read"]
    assert lo <= f["pc"] < hi


def test_crash_records_are_refused_on_the_host() -> None:
    with pytest.raises(RuntimeError, match="K: crash records run on the target only"):
        qemu.run_golden_host("K 1\n")
