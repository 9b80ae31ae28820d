"""The real flash image (build/firmware/slipsense.elf) boots under QEMU netduinoplus2 and says it
is alive, so startup and clock code do not hang where the chip is not fully emulated."""

from __future__ import annotations

from slipsense import qemu
from slipsense.hil_sim.slip.robotfile import Robot
from slipsense.model_export.estimator.card import load_model
from slipsense.model_export.fixedpoint.quantize import Robot as ExportRobot
from slipsense.model_export.fixedpoint.quantize import quantize_loaded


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


def test_flash_image_runs_the_default_model_for_the_default_robot() -> None:
    boot = qemu.boot_flash_image(want="running", timeout=10.0)
    model_id = quantize_loaded(load_model("default"), ExportRobot(1.0, 9.81)).model_id
    # the image's longest leg command is its model's robot's leg (1.0 m), not a built-in one
    want = (f"model default id 0x{model_id:08x}, robot 0x{Robot().robot_hash():08x}, "
            "leg 10000 x 0.1 mm")
    assert want in boot.lines, "\n".join(boot.lines)
