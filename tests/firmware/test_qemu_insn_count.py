"""The project's QEMU TCG plugin (firmware/tools/qemu_plugin/insn_count.c) counts what the guest
executes: function entries match the number of inferences asked for, counts scale exactly with the
work, and a bad argument stops QEMU with a message naming it."""

from __future__ import annotations

import subprocess

import pytest

from slipsense import qemu

VECTOR = "M 300000 250000 19000 10000 250000 19000 10000\n"


@pytest.fixture(scope="module")
def tree() -> dict[str, tuple[int, int]]:
    names = qemu.call_tree(qemu.GOLDEN_ELF, "ss_mlp_infer")
    return qemu.symbol_ranges(qemu.GOLDEN_ELF, names)


def n_layers() -> int:
    """Dense layers per inference: the model's and its consistency check's."""
    info = qemu.run_golden_host("I\n").splitlines()[0].split()
    return int(info[3]) + int(info[5])


def test_calls_match_the_inferences_run(tree: dict[str, tuple[int, int]]) -> None:
    counts = qemu.count_instructions(VECTOR * 7, qemu.GOLDEN_ELF, tree)
    assert counts.ranges["ss_mlp_infer"].calls == 7
    kernels = [n for n in tree if n != "ss_mlp_infer"]
    if kernels:   # the dense kernel, unless the compiler inlined it
        assert sum(counts.ranges[k].calls for k in kernels if "dense" in k) == 7 * n_layers()
    inside = sum(c.insns for c in counts.ranges.values())
    assert 0 < inside < counts.total


def test_counts_scale_exactly_with_the_work(tree: dict[str, tuple[int, int]]) -> None:
    few = qemu.count_instructions(VECTOR * 3, qemu.GOLDEN_ELF, tree, profile=True)
    many = qemu.count_instructions(VECTOR * 9, qemu.GOLDEN_ELF, tree, profile=True)
    for name in tree:
        assert many.ranges[name].insns == 3 * few.ranges[name].insns, name
    assert set(many.profile) == set(few.profile)
    assert all(many.profile[a] == 3 * few.profile[a] for a in few.profile)
    # the profile covers exactly the instructions the ranges counted
    assert sum(few.profile.values()) == sum(c.insns for c in few.ranges.values())
    assert all(any(lo <= a < hi for lo, hi in tree.values()) for a in few.profile)


@pytest.mark.parametrize("arg", ["range0=nocolon", "range0=f:0x20:0x10", "bogus=1"])
def test_bad_argument_is_refused_by_name(arg: str) -> None:
    cmd = [qemu.qemu_binary(), *qemu.QEMU_BASE, "-kernel", str(qemu.GOLDEN_ELF),
           "-plugin", f"{qemu.need(qemu.PLUGIN, 'firmware-host')},{arg}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=30, check=False,
                         stdin=subprocess.DEVNULL)
    assert res.returncode != 0
    assert "insn_count: " in res.stderr and arg in res.stderr, res.stderr
