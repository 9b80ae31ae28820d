"""Run slipsense STM32F405 images under QEMU's netduinoplus2: the golden-vector runner, the
flash image's boot, and instruction counts with the project's insn_count TCG plugin.

Used by the firmware tests and bench/bench_firmware.py; every missing tool or build product
raises QemuSetupError with what to run.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from slipsense.binaries import firmware_build_dir, host_build_dir

BUILD_FW = firmware_build_dir() or Path("build/firmware")
BUILD_HOST = host_build_dir() or Path("build/host")
FLASH_ELF = BUILD_FW / "slipsense.elf"
GOLDEN_ELF = BUILD_FW / "slipsense_golden.elf"
GOLDEN_PORTABLE_ELF = BUILD_FW / "slipsense_golden_portable.elf"
GOLDEN_HOST = BUILD_HOST / "slipsense_golden"
PLUGIN = BUILD_HOST / "qemu" / "libinsn_count.so"
QEMU_BASE = ["-M", "netduinoplus2", "-nographic", "-semihosting-config",
             "enable=on,target=native"]


class QemuSetupError(RuntimeError):
    """A tool or build product the QEMU runs need is missing."""


def need(path: Path, make_target: str) -> Path:
    if not path.exists():
        raise QemuSetupError(f"{path} is missing: run `make {make_target}`")
    return path


def qemu_binary() -> str:
    exe = shutil.which("qemu-system-arm")
    if exe is None:
        raise QemuSetupError("qemu-system-arm not found: run `make setup` (Debian qemu-system-arm)")
    return exe


def tool(name: str) -> str:
    exe = shutil.which(name)
    if exe is None:
        raise QemuSetupError(f"{name} not found: run `make setup` (Debian binutils-arm-none-eabi)")
    return exe


def run_golden_host(records: str) -> str:
    exe = need(GOLDEN_HOST, "firmware-host")
    res = subprocess.run([str(exe)], input=records, capture_output=True, text=True, timeout=60,
                         check=False)
    if res.returncode != 0:
        raise RuntimeError(f"host golden runner failed ({res.returncode}): {res.stdout[-500:]}"
                           f"{res.stderr[-500:]}")
    return res.stdout


def run_golden_arm(records: str, elf: Path = GOLDEN_ELF, plugin_args: list[str] | None = None,
                   timeout: float = 120.0, check: bool = True) -> str:
    """Run the golden image on records (the golden.h format); returns its output text. With
    check=False a failing exit status is returned as is (the output says why)."""
    need(elf, "firmware")
    with tempfile.TemporaryDirectory(prefix="ss_qemu_") as tmp:
        src, dst = Path(tmp) / "in.txt", Path(tmp) / "out.txt"
        src.write_text(records)
        cmd = [qemu_binary(), *QEMU_BASE, "-kernel", str(elf), "-append", f"{src} {dst}"]
        if plugin_args is not None:
            cmd += ["-plugin", ",".join([str(need(PLUGIN, "firmware-host")), *plugin_args])]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False,
                             stdin=subprocess.DEVNULL)
        out = dst.read_text() if dst.exists() else ""
        if res.returncode != 0 and check:
            raise RuntimeError(f"QEMU golden run failed ({res.returncode}): {res.stderr[-800:]}"
                               f" output tail: {out[-300:]}")
        return out


@dataclass(frozen=True)
class Boot:
    lines: list[str]
    seconds: float      # until `want` appeared (or the timeout)
    running: bool       # QEMU was still running when killed (the image did not stop or lock up)


def watch_output(cmd: list[str], want: str, timeout: float, linger: float = 0.3) -> Boot:
    """Run cmd with stdout and stderr into one log until `want` appears in it, the process ends
    or the timeout passes; `linger` seconds more, then kill it. Returns every non-empty line."""
    with tempfile.TemporaryDirectory(prefix="ss_watch_") as tmp:
        log_path = Path(tmp) / "output.log"
        # The process writes through its own file description and the polling reads through
        # fresh ones: with a shared offset, a seek here moves where its next bytes land.
        with log_path.open("w") as log:
            t0 = time.monotonic()
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, text=True)
        try:
            while time.monotonic() - t0 < timeout and proc.poll() is None:
                if want in log_path.read_text(errors="replace"):
                    break
                time.sleep(0.05)
            elapsed = time.monotonic() - t0
            time.sleep(linger)
            running = proc.poll() is None
        finally:
            proc.kill()
            proc.wait(timeout=10)
        text = log_path.read_text(errors="replace")
    return Boot([ln.strip() for ln in text.splitlines() if ln.strip()], elapsed, running)


def boot_flash_image(want: str = "slipsense alive", timeout: float = 10.0,
                     elf: Path | None = None) -> Boot:
    """Boot the real flash image (or `elf`, e.g. DIR/build/firmware/slipsense.elf of
    `make firmware MODEL=DIR`), collect its USART (stdout) and semihosting (stderr) lines until
    one contains `want` or the timeout passes (and the init lines right after it), then kill
    QEMU."""
    image = FLASH_ELF if elf is None else Path(elf)
    need(image, "firmware")
    return watch_output([qemu_binary(), *QEMU_BASE, "-kernel", str(image)], want, timeout)


def symbol_ranges(elf: Path, names: list[str]) -> dict[str, tuple[int, int]]:
    """[start, end) of each function symbol, Thumb bit cleared, from arm-none-eabi-nm -S."""
    res = subprocess.run([tool("arm-none-eabi-nm"), "-S", str(elf)], capture_output=True,
                         text=True, check=True)
    found: dict[str, tuple[int, int]] = {}
    for line in res.stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tT" and parts[3] in names:
            start = int(parts[0], 16) & ~1
            found[parts[3]] = (start, start + int(parts[1], 16))
    missing = [n for n in names if n not in found]
    if missing:
        raise QemuSetupError(f"{elf.name} has no function symbol(s) {', '.join(missing)}")
    return found


def callees(elf: Path, func: str) -> list[str]:
    """Functions `func` calls directly (bl/b.w to a symbol), from the disassembly."""
    res = subprocess.run([tool("arm-none-eabi-objdump"), "-d", f"--disassemble={func}", str(elf)],
                         capture_output=True, text=True, check=True)
    out = set(re.findall(r"\tb(?:l|\.w)?\s+[0-9a-f]+ <([A-Za-z_][A-Za-z0-9_.]*)>", res.stdout))
    out.discard(func)
    return sorted(out)


def call_tree(elf: Path, root: str) -> list[str]:
    """root and every function it reaches through direct calls, root first."""
    seen = [root]
    todo = [root]
    while todo:
        for callee in callees(elf, todo.pop()):
            if callee not in seen:
                seen.append(callee)
                todo.append(callee)
    return seen


# Multiply-accumulates per instruction of the Cortex-M4 MAC instructions the kernels use.
MAC_OPS = {"smlad": 2, "smladx": 2, "mla": 1, "smlabb": 1, "smlabt": 1, "smlatb": 1, "smlatt": 1}


def mac_instructions(elf: Path, func: str) -> dict[int, int]:
    """Address -> multiply-accumulates of each MAC instruction in `func` (from the disassembly)."""
    res = subprocess.run([tool("arm-none-eabi-objdump"), "-d", f"--disassemble={func}", str(elf)],
                         capture_output=True, text=True, check=True)
    macs: dict[int, int] = {}
    for line in res.stdout.splitlines():
        m = re.match(r"\s*([0-9a-f]+):\t[0-9a-f]{4}(?: [0-9a-f]{4})?\s*\t([a-z]+)", line)
        if m and m.group(2) in MAC_OPS:
            macs[int(m.group(1), 16)] = MAC_OPS[m.group(2)]
    return macs


@dataclass(frozen=True)
class InnerLoop:
    insns: int     # instructions executed by the hot loop
    macs: int      # multiply-accumulates it did

    @property
    def per_mac(self) -> float:
        return self.insns / self.macs


def inner_loop(profile: dict[int, int], mac_ops: dict[int, int]) -> InnerLoop:
    """The kernel's hot loop from an instruction profile: every instruction that ran at least as
    often as the most-run MAC instruction (the loop body and its test; the per-row set-up,
    requantization and tail loops run less often)."""
    hot = max((profile.get(a, 0) for a in mac_ops), default=0)
    if hot == 0:
        raise RuntimeError("no MAC instruction of the kernel ran")
    in_loop = {a: c for a, c in profile.items() if c >= hot}
    return InnerLoop(sum(in_loop.values()),
                     sum(c * mac_ops[a] for a, c in in_loop.items() if a in mac_ops))


@dataclass(frozen=True)
class RangeCount:
    insns: int
    calls: int


@dataclass(frozen=True)
class Counts:
    ranges: dict[str, RangeCount]
    total: int                       # instructions of the whole run
    profile: dict[int, int]          # address -> executions (profile=True only)


def count_instructions(records: str, elf: Path, ranges: dict[str, tuple[int, int]],
                       profile: bool = False) -> Counts:
    """Run the golden image on records with the insn_count plugin over the given ranges."""
    with tempfile.TemporaryDirectory(prefix="ss_icount_") as tmp:
        report = Path(tmp) / "counts.txt"
        args = [f"range{i}={name}:{lo:#x}:{hi:#x}"
                for i, (name, (lo, hi)) in enumerate(ranges.items())]
        if profile:
            args.append("profile=on")
        run_golden_arm(records, elf, [*args, f"out={report}"])
        counts: dict[str, RangeCount] = {}
        prof: dict[int, int] = {}
        total = -1
        for line in report.read_text().splitlines():
            m = re.fullmatch(r"insn ([0-9a-f]+) (\d+)", line)
            if m:
                prof[int(m.group(1), 16)] = int(m.group(2))
            if line.startswith("profile incomplete"):
                raise RuntimeError(f"insn_count: {line}")
            m = re.fullmatch(r"range (\S+) insns (\d+) calls (\d+)", line)
            if m:
                counts[m.group(1)] = RangeCount(int(m.group(2)), int(m.group(3)))
            m = re.fullmatch(r"total insns (\d+)", line)
            if m:
                total = int(m.group(1))
        if set(counts) != set(ranges) or total < 0:
            raise RuntimeError(f"insn_count report incomplete: {report.read_text()[:500]!r}")
        return Counts(counts, total, prof)
