"""Firmware inference cost on the STM32F405 image, counted by the project's QEMU TCG plugin.

Instructions per inference and per multiply-accumulate (MAC) of the default network, with the
Cortex-M4 DSP (SMLAD) kernel the flash image uses and with the portable C kernel as the
baseline, both as shipped (-Os) and at -O2; the stride path, the self-calibration's and the
switch-noise network's work after the estimate frames; plus the flash image's flash and static
RAM.
The shipped build compiles ss_mlp.c at -O2 and the rest at -Os; the -Os rows show the kernels
with everything at -Os. QEMU counts instructions, not cycles (it does not model the M4 pipeline
or flash wait states).

    python -m bench.bench_firmware [--vectors N]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slipsense import qemu

VARIANTS = (   # (label, image); the first two are the headline pair, both with ss_mlp.c at -O2
    ("DSP kernel (shipped)", "slipsense_golden"),
    ("portable C kernel", "slipsense_golden_portable_o2"),
    ("DSP kernel, all -Os", "slipsense_golden_dsp_os"),
    ("portable C kernel, all -Os", "slipsense_golden_portable_os"),
)


@dataclass(frozen=True)
class Cost:
    per_inference: float   # instructions in ss_mlp_infer and everything it calls
    kernel: float          # of those, in the dense kernel function(s) (0 when inlined)
    inner_per_mac: float   # the hot MAC loop alone


def vectors(n: int) -> str:
    rng = np.random.default_rng(1)
    lo = np.array([150_000, 100_000, 17_000, 8_000, 100_000, 17_000, 8_000])
    hi = np.array([500_000, 350_000, 22_000, 10_000, 350_000, 22_000, 10_000])
    rows = rng.integers(lo, hi, size=(n, 7), endpoint=True)
    return "".join("M " + " ".join(str(int(v)) for v in r) + "\n" for r in rows)


def measure(elf: Path, records: str, n: int) -> Cost:
    tree = qemu.call_tree(elf, "ss_mlp_infer")
    counts = qemu.count_instructions(records, elf, qemu.symbol_ranges(elf, tree),
                                       profile=True)
    calls = counts.ranges["ss_mlp_infer"].calls
    if calls != n:
        raise RuntimeError(f"{elf.name}: ss_mlp_infer ran {calls} times, expected {n}")
    macs: dict[int, int] = {}
    for f in tree:
        macs.update(qemu.mac_instructions(elf, f))
    kernel = sum(c.insns for name, c in counts.ranges.items() if name != "ss_mlp_infer")
    return Cost(sum(c.insns for c in counts.ranges.values()) / n, kernel / n,
                qemu.inner_loop(counts.profile, macs).per_mac)


def stride_records(n: int) -> str:
    """n strides through the whole application, polled once at each liftoff: each poll drains
    a touchdown and a liftoff edge, runs the estimator and packs APEX_ESTIMATE,
    APEX_PREDICTION, PHASE_TIMING plus the heartbeat pair (due at every liftoff: a stride takes
    longer than the 100 ms heartbeat period)."""
    recs, t = ["S 1", "T 0"], 10_000
    for _ in range(n):
        recs += [f"X {t} 1", f"X {t + 220_000} 0", f"T {t + 220_100}"]
        t += 220_000 + 330_000
    return "\n".join(recs) + "\n"


def stride_path(elf: Path, n: int) -> tuple[float, float, float]:
    """Instructions per ss_app_on_edge (the ISR's core call), per liftoff ss_app_poll (the
    estimate, its frames and the self-calibration's learning step), and of that poll the share in
    ss_mlp_infer_network (the three networks); the first two strides (no history yet) excluded by
    differencing two runs."""
    names = qemu.call_tree(elf, "ss_app_poll") + qemu.call_tree(elf, "ss_app_on_edge")
    ranges = qemu.symbol_ranges(elf, list(dict.fromkeys(names)))
    infer = set(qemu.call_tree(elf, "ss_mlp_infer_network"))
    runs = [qemu.count_instructions(stride_records(k), elf, ranges) for k in (2, 2 + n)]
    def part(c: qemu.Counts, sel: set[str]) -> int:
        return sum(v.insns for name, v in c.ranges.items() if name in sel)
    edge = set(qemu.call_tree(elf, "ss_app_on_edge"))
    poll = set(ranges) - edge
    d_edge = part(runs[1], edge) - part(runs[0], edge)
    d_poll = part(runs[1], poll) - part(runs[0], poll)
    d_inf = part(runs[1], infer) - part(runs[0], infer)
    return d_edge / (2 * n), d_poll / n, d_inf / n


def selfcal_cost(elf: Path, n: int) -> float:
    """Instructions per stride of the self-calibration's learning step (ss_selfcal_observe: the
    bias network and the filter update, run once the estimate frames are out): the golden
    runner's B records (estimate, then observe) minus its M records (the estimate's networks)
    on the same inputs."""
    rows = vectors(n).replace("M ", "B 0 ")
    names = list(dict.fromkeys(qemu.call_tree(elf, "ss_selfcal_estimate")
                               + qemu.call_tree(elf, "ss_selfcal_observe")))
    both = qemu.count_instructions(rows, elf, qemu.symbol_ranges(elf, names))
    plain = qemu.count_instructions(vectors(n), elf, qemu.symbol_ranges(
        elf, qemu.call_tree(elf, "ss_mlp_infer")))
    total = sum(c.insns for c in both.ranges.values())
    return (total - sum(c.insns for c in plain.ranges.values())) / n


def noise_cost(elf: Path, n: int) -> float:
    """Instructions per run of the switch-noise network (what ss_innovation_pair_noise runs
    after the estimate frames of a consecutive stride): the golden runner's N records on the
    same strides as the M records, window i-1 taken as window i's own history."""
    rows = []
    for line in vectors(n).splitlines():
        r = line.split()[1:]
        rows.append("N " + " ".join([*r, r[0], r[4], r[5], r[6]]) + "\n")
    counts = qemu.count_instructions("".join(rows), elf, qemu.symbol_ranges(
        elf, qemu.call_tree(elf, "ss_mlp_infer_network")))
    return sum(c.insns for c in counts.ranges.values()) / n


def image_size(elf: Path) -> tuple[int, int]:
    """(flash, static RAM) bytes, the same split as the build's size report."""
    out = subprocess.run([qemu.tool("arm-none-eabi-size"), "-A", "-d", str(elf)],
                         capture_output=True, text=True, check=True).stdout
    sec = {p[0]: int(p[1]) for p in (ln.split() for ln in out.splitlines())
           if len(p) >= 3 and p[0].startswith(".") and p[1].isdigit()}
    flash = sum(sec.get(s, 0) for s in (".isr_vector", ".text", ".ARM.exidx", ".data"))
    ram = sum(sec.get(s, 0) for s in (".data", ".bss", ".noinit", ".stack"))
    return flash, ram


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_firmware", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vectors", type=int, default=50,
                    help="inferences per image (random in-region inputs, seeded; default 50)")
    args = ap.parse_args(argv)
    if args.vectors < 1:
        ap.error("--vectors must be at least 1")
    info = qemu.run_golden_host("I\n").split()
    model_id, n_layers, macs = int(info[1]), int(info[3]), int(info[4])
    records = vectors(args.vectors)
    print(f"model {model_id}: {n_layers} layers, {macs} MACs per inference; "
          f"{args.vectors} inferences per image, instructions counted by insn_count under QEMU")
    print(f"{'kernel':28s} {'instr/inference':>16s} {'instr/MAC':>10s} {'kernel/MAC':>11s} "
          f"{'inner loop/MAC':>15s}")
    costs: dict[str, Cost] = {}
    for label, image in VARIANTS:
        c = measure(qemu.need(qemu.BUILD_FW / f"{image}.elf", "firmware"), records,
                    args.vectors)
        costs[image] = c
        kern = f"{c.kernel / macs:11.2f}" if c.kernel else f"{'inlined':>11s}"
        print(f"{label:28s} {c.per_inference:16.0f} {c.per_inference / macs:10.2f} {kern} "
              f"{c.inner_per_mac:15.2f}")
    dsp, ref = costs["slipsense_golden"], costs["slipsense_golden_portable_o2"]
    print(f"ratio portable / DSP: {ref.per_inference / dsp.per_inference:.2f}x per "
          f"inference, {ref.inner_per_mac / dsp.inner_per_mac:.2f}x in the inner loop")
    edge, poll, inf = stride_path(qemu.GOLDEN_ELF, 20)
    print(f"stride path (shipped core): ss_app_on_edge {edge:.0f} instr per edge; ss_app_poll at a "
          f"liftoff {poll:.0f} instr (of which the networks {inf:.0f}); at 168 MHz and 1 cycle "
          f"per instruction that poll is {poll / 168:.0f} us")
    learn = selfcal_cost(qemu.GOLDEN_ELF, args.vectors)
    print(f"self-calibration after the estimate frames (bias network + filter): {learn:.0f} "
          f"instr per stride, {learn / 168:.0f} us at 168 MHz, outside the liftoff-to-estimate "
          "time")
    noise = noise_cost(qemu.GOLDEN_ELF, args.vectors)
    print(f"switch-noise network after the estimate frames (it teaches the two-window limit): "
          f"{noise:.0f} instr per consecutive stride, {noise / 168:.0f} us at 168 MHz, outside "
          "the liftoff-to-estimate time")
    flash, ram = image_size(qemu.need(qemu.FLASH_ELF, "firmware"))
    print(f"flash image slipsense.elf: flash {flash} B (budget 131072), "
          f"static RAM {ram} B incl. stack (budget 16384)")


if __name__ == "__main__":
    main(sys.argv[1:])
