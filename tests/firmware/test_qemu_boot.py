"""The real flash image (build/firmware/slipsense.elf) boots under QEMU netduinoplus2 and says it
is alive, so startup and clock code do not hang where the chip is not fully emulated."""

from __future__ import annotations

from slipsense import qemu


def test_flash_image_boots_and_reports_alive() -> None:
    boot = qemu.boot_flash_image(want="running", timeout=10.0)
    text = "\n".join(boot.lines)
    alive = [ln for ln in boot.lines if ln.startswith("slipsense alive")]
    assert alive, f"no 'slipsense alive' line within 10 s; output:\n{text}"
    # QEMU has no RCC model: the clock code must time out on HSE and fall back to the HSI.
    assert "clock: 16 MHz HSI (fallback: hse-timeout)" in alive[0], alive[0]
    assert any(ln.startswith("init: app ok") for ln in boot.lines), text
    assert "running" in boot.lines, text
    assert not any(ln.startswith("fault:") for ln in boot.lines), text
    assert boot.running, f"QEMU stopped by itself (lockup or exit):\n{text}"
