"""The Cortex-M4 SMLAD dense kernel equals the portable C kernel bit for bit on the target
(QEMU netduinoplus2), on layer shapes and weight alignments the golden vectors do not reach:
n_in not a multiple of 8, odd n_out, weights at an odd halfword. firmware/tests/
arm_kernel_selftest.c does the comparison on the chip; built by `make firmware`."""

from __future__ import annotations

import re
import shutil
import subprocess

from slipsense.binaries import source_root

ROOT = source_root()
ELF = ROOT / "build" / "firmware" / "ss_kernel_selftest.elf"


def test_smlad_kernel_matches_portable_on_target() -> None:
    qemu = shutil.which("qemu-system-arm")
    assert qemu, "qemu-system-arm not found: run `make setup` (Debian qemu-system-arm)"
    assert ELF.exists(), f"{ELF.relative_to(ROOT)} is missing: run `make firmware`"
    proc = subprocess.run(
        [qemu, "-M", "netduinoplus2", "-nographic", "-semihosting-config",
         "enable=on,target=native", "-kernel", str(ELF)],
        capture_output=True, text=True, timeout=60,
    )
    out = proc.stdout + proc.stderr
    m = re.search(r"kernel selftest: (\d+) layers, (\d+) mismatches \((.*?)\)", out)
    assert m, f"no self-test report from the image (exit {proc.returncode}): {out!r}"
    layers, mismatches, kernel = int(m.group(1)), int(m.group(2)), m.group(3)
    assert kernel == "SMLAD kernel", f"the image was built without the DSP kernel: {kernel}"
    assert layers >= 400
    assert mismatches == 0, f"{mismatches} of {layers} layers differ between the kernels"
    assert proc.returncode == 0
