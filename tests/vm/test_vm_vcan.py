"""The micro-VM with a real SocketCAN vcan0 (tests/vm): boot it, check CAN inside, check run.sh.

Each boot takes 5 to 30 s under TCG on a 2-core machine (docs/vcan-vm.md), so the guest-side checks
share one boot (tests/vm/guest_checks.sh writes one file per check) and run.sh's own behaviour
(output, exit status, timeout, VM failure) takes three short boots without Python.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from slipsense.binaries import source_root

REPO = source_root()
RUN = REPO / "tests" / "vm" / "run.sh"

# Kernel constants (linux/if_arp.h, linux/if.h, linux/can.h): a CAN device, IFF_UP, CANFD_MTU.
ARPHRD_CAN = 280
IFF_UP = 0x1
CANFD_MTU = 72

pytestmark = pytest.mark.slow


def run_vm(*args: str, limit_s: float = 300) -> subprocess.CompletedProcess[str]:
    """tests/vm/run.sh ARGS from the checkout's root; limit_s only guards against a hung run.sh."""
    return subprocess.run(
        [str(RUN), *args], cwd=REPO, capture_output=True, text=True, timeout=limit_s
    )


@dataclass(frozen=True)
class GuestRun:
    out: Path  # the folder shared read-write, where guest_checks.sh wrote its files
    proc: subprocess.CompletedProcess[str]


# After the checks the guest command prints an --env variable, its arguments and working directory
# and exits 7, so the same boot shows that run.sh passes environment, arguments, stdout, stderr and
# the exit status through.
PLUMBING = (
    'tests/vm/guest_checks.sh "$1"; shift; '
    'printf "%s|" "$GREETING" "$@"; pwd; echo to-stderr >&2; exit 7'
)
PLUMBING_ARGS = ("a b", "it's", "$HOME", "")


@pytest.fixture(scope="module")
def guest(tmp_path_factory: pytest.TempPathFactory) -> GuestRun:
    """One boot running guest_checks.sh; its results land in a folder shared read-write."""
    out = tmp_path_factory.mktemp("vm-guest")
    opts = ("--timeout", "240", "--env", "GREETING=it's a $test", "--rw", str(out))
    proc = run_vm(*opts, "bash", "-c", PLUMBING, "_", str(out), *PLUMBING_ARGS)
    assert proc.returncode != 124, f"the VM timed out:\n{proc.stderr}"
    assert proc.returncode != 125, f"the VM failed:\n{proc.stderr}"
    return GuestRun(out, proc)


def read(guest: GuestRun, name: str) -> str:
    path = guest.out / name
    assert path.exists(), f"the guest wrote no {name}; run.sh's stderr:\n{guest.proc.stderr}"
    return path.read_text()


def test_vcan0_is_an_up_can_interface(guest: GuestRun) -> None:
    fields = dict(kv.split("=", 1) for kv in read(guest, "link.txt").split())
    assert int(fields["type"]) == ARPHRD_CAN
    assert int(fields["flags"], 16) & IFF_UP
    assert int(fields["mtu"]) == CANFD_MTU


def test_cansend_frame_reaches_candump(guest: GuestRun) -> None:
    assert read(guest, "candump.err").strip().endswith("rc=0"), read(guest, "candump.err")
    lines = read(guest, "candump.txt").splitlines()
    assert [line.split() for line in lines] == [["vcan0", "123", "[4]", "DE", "AD", "BE", "EF"]]


def test_python_can_round_trip_through_open_bus(guest: GuestRun) -> None:
    assert read(guest, "python.err").strip().endswith("rc=0"), read(guest, "python.err")
    report = json.loads(read(guest, "python.json"))
    assert report["bus_class"] == "SocketcanBus"
    assert report["default_bus_spec"] == "socketcan:vcan0"
    assert report["received"] == [
        {"id": 0x180, "extended": False, "data": "0001020304050607"},
        {"id": 0x1ABCDE0, "extended": True, "data": "5aa5"},
        {"id": 0x300, "extended": False, "data": ""},
    ]
    assert report["own_frame_heard"] is False


def test_checkout_is_read_only_inside(guest: GuestRun) -> None:
    assert read(guest, "checkout.txt").strip() == "read-only"
    assert not (REPO / ".vm-ro-probe").exists()


def test_run_sh_passes_arguments_output_and_exit_status(guest: GuestRun) -> None:
    assert guest.proc.returncode == 7, guest.proc.stderr
    assert guest.proc.stdout == f"it's a $test|a b|it's|$HOME||{REPO}\n"
    assert guest.proc.stderr.splitlines()[-1] == "to-stderr"


def test_run_sh_timeout_kills_the_vm() -> None:
    proc = run_vm("--timeout", "2", "sleep", "600", limit_s=60)
    assert proc.returncode == 124
    assert "timed out after 2s" in proc.stderr


def test_run_sh_reports_a_vm_failure() -> None:
    # lo already exists, so creating it as a vcan fails inside the VM, before the command runs.
    proc = run_vm("--vcan", "lo", "true")
    assert proc.returncode == 125
    assert "ip link add dev lo type vcan failed" in proc.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--timeout", "soon", "true"], "--timeout must be a positive whole number"),
        (["--smp", "0", "true"], "--smp must be a positive whole number"),
        (["--vcan", "bad name", "true"], "--vcan: 'bad name' is not a valid interface name"),
        (["--env", "1X=2", "true"], "--env: '1X=2' is not NAME=VALUE"),
        (["--rw", "/tmp/a,b", "true"], "cannot share '/tmp/a,b': a shared path may not"),
        (["--bogus", "true"], "unknown option '--bogus'"),
        ([], "no command given"),
    ],
)
def test_run_sh_rejects_bad_options_before_booting(args: list[str], message: str) -> None:
    proc = run_vm(*args, limit_s=30)
    assert proc.returncode == 125
    assert message in proc.stderr
