"""The vcan micro-VM's costs: boot to power-off, and a Python import inside it against the host.

Each figure is the median wall time of --repeat runs of tests/vm/run.sh (which includes its cache
check and QEMU's start); the in-VM Python cost is the run with `import protocol.bus` minus the empty
run, against the same import on the host, in the same session. The load average is printed
because under TCG every figure scales with the CPU the VM gets.
Run: .venv/bin/python -m bench.bench_vm
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
RUN = REPO / "tests" / "vm" / "run.sh"
PY = REPO / ".venv" / "bin" / "python"
IMPORT = [str(PY), "-c", "import slipsense.host.protocol.bus"]


def wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=REPO, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (median reported)")
    ap.add_argument("--smp", type=int, default=1, help="guest CPUs (run.sh --smp)")
    args = ap.parse_args(argv)
    if args.repeat < 1 or args.smp < 1:
        sys.exit("bench_vm: --repeat and --smp must be at least 1")

    subprocess.run([str(REPO / "tests" / "vm" / "build.sh")], check=True, stdout=subprocess.DEVNULL)
    vm = [str(RUN), "--smp", str(args.smp), "--"]
    jobs = {"host import": IMPORT, "vm empty": [*vm, "true"], "vm import": [*vm, *IMPORT]}
    times: dict[str, list[float]] = {name: [] for name in jobs}
    load0 = os.getloadavg()[0]
    with tqdm(total=args.repeat * len(jobs), desc="bench_vm", unit="run") as bar:
        for _ in range(args.repeat):  # interleaved, so a load change hits every figure alike
            for name, cmd in jobs.items():
                times[name].append(wall(cmd))
                bar.update()
    med = {name: statistics.median(t) for name, t in times.items()}
    vm_import = med["vm import"] - med["vm empty"]
    print(f"load average (1 min) before/after: {load0:.2f} / {os.getloadavg()[0]:.2f}")
    print(f"host: python -c 'import host.protocol.bus'         {med['host import']:7.2f} s")
    print(f"VM (smp {args.smp}): run.sh true, boot to power-off {med['vm empty']:7.2f} s")
    print(f"VM: the same import, boot subtracted        {vm_import:7.2f} s")
    print(f"VM / host import time ratio                 {vm_import / med['host import']:7.1f} x")


if __name__ == "__main__":
    main()
