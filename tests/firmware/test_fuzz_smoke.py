"""The libFuzzer harnesses of firmware/fuzz/ (docs/reliability.md, Fuzzing): they build with
clang, replay the committed seed corpus and regression inputs without a finding, and survive a
short fuzzing run each (about 10 s or 200 000 executions). Any crash, sanitizer report, broken
invariant or hang fails the test with the harness's own report."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from slipsense.binaries import source_root

ROOT = source_root()
FUZZ_SRC = ROOT / "firmware" / "fuzz"
BUILD = ROOT / "build" / "fuzz"
HARNESSES = ("can_rx", "contact", "mlp", "msgpack", "selfcal")


@pytest.fixture(scope="module")
def built() -> Path:
    assert shutil.which("clang"), "clang is missing: `make setup` installs it"
    for cmd in (["cmake", "-S", str(FUZZ_SRC), "-B", str(BUILD), "-DCMAKE_C_COMPILER=clang"],
                ["cmake", "--build", str(BUILD), "-j", "2"]):
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return BUILD


def replay_inputs(harness: str) -> list[Path]:
    """The committed seeds plus every regression input (a past finding, kept after its fix)."""
    files = sorted((FUZZ_SRC / "corpus" / harness).glob("*"))
    files += sorted((FUZZ_SRC / "regressions" / harness).glob("*"))
    return [f for f in files if f.is_file()]


def finding(output: str) -> str | None:
    """The first line of a libFuzzer / sanitizer / invariant report, if the output has one."""
    m = re.search(r"^.*(ERROR: |fuzz invariant broken|runtime error:|SUMMARY: ).*$", output,
                  re.MULTILINE)
    return m.group(0) if m else None


@pytest.mark.parametrize("harness", HARNESSES)
def test_seed_corpus_and_regressions_replay_cleanly(built: Path, harness: str) -> None:
    inputs = replay_inputs(harness)
    assert len(inputs) >= 3, f"firmware/fuzz/corpus/{harness}/ has too few seeds"
    p = subprocess.run([str(built / f"fuzz_{harness}"), *map(str, inputs)], capture_output=True,
                       text=True, timeout=120)
    out = p.stdout + p.stderr
    assert p.returncode == 0 and finding(out) is None, out[-4000:]
    assert out.count("Executed ") == len(inputs), out[-2000:]


@pytest.mark.parametrize("harness", HARNESSES)
def test_short_fuzzing_run_finds_nothing(built: Path, harness: str, tmp_path: Path) -> None:
    work = tmp_path / "corpus"
    work.mkdir()
    cmd = [str(built / f"fuzz_{harness}"), str(work), str(FUZZ_SRC / "corpus" / harness),
           "-runs=200000", "-max_total_time=10", "-max_len=512", "-timeout=10", "-seed=1",
           f"-artifact_prefix={tmp_path}/", "-print_final_stats=1"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    out = p.stdout + p.stderr
    assert p.returncode == 0 and finding(out) is None, out[-4000:]
    assert not list(tmp_path.glob("crash-*")) and not list(tmp_path.glob("timeout-*"))
    runs = re.search(r"stat::number_of_executed_units: (\d+)", out)
    assert runs and int(runs.group(1)) >= 1000, out[-2000:]  # it really fuzzed
