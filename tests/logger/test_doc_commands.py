"""Every command for an outside tool (cantools, can-utils, python-can's tools, asammdf) that the
docs print runs here exactly as printed, read from the docs, never retyped: the ones a UDP machine
can run on this machine, the kernel-CAN ones inside the vcan micro-VM (tests/vm) beside the node."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import can
import pytest

from slipsense.binaries import source_root
from slipsense.host import protocol

REPO = source_root()
RUNNER = REPO / "tests" / "logger" / "doc_commands.sh"
VM_RUN = REPO / "tests" / "vm" / "run.sh"
VENV_BIN = Path(sys.executable).parent
TOOLS = ("cantools ", "candump ", "canplayer ", "cansend ", "log2asc ", "asc2log ",
         "python -m can.", 'python -c "from asammdf')
KERNEL_CAN_TOOLS = ("candump ", "cansend ", "canplayer ")  # can-utils that open a CAN socket
COMMENT = re.compile(r"\s+#\s.*$")


@dataclass(frozen=True)
class DocCommand:
    doc: str
    line: int
    block: int  # the code block's number over all docs
    text: str  # as printed, its trailing comment left out

    @property
    def id(self) -> str:
        return f"{Path(self.doc).stem}-{self.line}"

    @property
    def kind(self) -> str:
        if self.text.startswith("cantools monitor"):
            return "tty"
        if self.text.startswith("candump ") and " -n " not in self.text:
            return "bg"  # records until stopped
        return "fg"

    @property
    def kernel_can(self) -> bool:
        return self.text.startswith(KERNEL_CAN_TOOLS) or "-i socketcan" in self.text


def doc_commands() -> list[DocCommand]:
    found, block = [], 0
    for doc in [*sorted((REPO / "docs").glob("*.md")), REPO / "README.md"]:
        inside = False
        for n, line in enumerate(doc.read_text().splitlines(), 1):
            if line.lstrip().startswith("```"):
                inside = not inside
                block += inside
                continue
            text = COMMENT.sub("", line.strip())
            if inside and text.startswith(TOOLS):
                found.append(DocCommand(str(doc.relative_to(REPO)), n, block, text))
    return found


COMMANDS = doc_commands()
NODE_LINE = re.compile(r"^build/host/slipsense_node (--bus socketcan:vcan0 [^&#]*?)\s*&", re.M)


def documented_node_args() -> str:
    """The node the kernel-CAN lines are for, as docs/host.md starts it (its BootId, which the
    documented TIMING_BIAS_COMMAND payloads carry): the VM starts that node."""
    found = NODE_LINE.findall((REPO / "docs" / "host.md").read_text())
    assert len(found) == 1, found
    return found[0]


def _record(tmp: Path, suffix: str) -> Path:
    out = tmp / f"run{suffix}"
    r = subprocess.run([str(VENV_BIN / "slipsense"), "sil", "--strides", "20", "--quiet",
                        "--record", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return out


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """A SIL run's recordings, the files the docs' commands name (run.log, run.blf, run.mf4)."""
    tmp = tmp_path_factory.mktemp("recordings")
    return [_record(tmp, s) for s in (".log", ".blf", ".mf4")]


def _prepare(work: Path, commands: list[DocCommand], recordings: list[Path]) -> None:
    for block in sorted({c.block for c in commands}):
        folder = work / f"block{block:03d}"
        folder.mkdir(parents=True)
        for rec in recordings:
            shutil.copy(rec, folder / rec.name)
        (folder / "host").symlink_to(REPO / "host")  # host/protocol/slipsense.dbc as printed
        (folder / "commands.tsv").write_text("".join(
            f"{c.id}\t{c.kind}\t{c.text}\n" for c in commands if c.block == block))


def _result(work: Path, c: DocCommand) -> tuple[Path, str, str, str]:
    folder = work / f"block{c.block:03d}"
    read = lambda ext: (folder / f"{c.id}.{ext}").read_text(errors="replace")  # noqa: E731
    return folder, read("rc").strip(), read("out"), read("err")


def _frames(path: Path) -> list[can.Message]:
    return list(can.LogReader(path))


def _check(work: Path, c: DocCommand) -> None:
    """What the command must have done, judged from its tool and its own arguments."""
    folder, rc, out, err = _result(work, c)
    where = f"{c.doc}:{c.line}: {c.text}\nrc {rc}\nstdout {out[-2000:]}\nstderr {err[-2000:]}"
    if c.kind == "fg":
        assert rc == "0" and "Traceback" not in err, where
    else:
        assert rc == "stopped", where  # it ran until the block was done with it
    names = "|".join(m.name for m in protocol.database().messages)
    if "cantools decode" in c.text:
        assert re.search(rf"\b({names})\(", out), where
    if c.text.startswith("cantools monitor"):  # its screen lists the frames it decoded
        assert "Received:" in out and re.search(rf"\b({names})\b", out), where
    if c.text.startswith("cantools plot"):
        png = re.search(r"-o (\S+)", c.text)
        assert png and (folder / png.group(1)).stat().st_size > 1000, where
    if c.text.startswith("candump "):
        redirect = re.search(r"> (\S+)$", c.text)
        lines = ((folder / redirect.group(1)).read_text() if redirect else out).splitlines()
        assert lines, where  # the node's heartbeats at least
        wanted = re.search(r"vcan0,([0-9A-Fa-f]+):7FF", c.text)
        if wanted:  # a filter: only that identifier
            assert all(f" {wanted.group(1).zfill(3).upper()} " in f" {ln.upper()} "
                       or f" {wanted.group(1).upper()}#" in ln.upper() for ln in lines), where
        if redirect:
            assert _frames(folder / redirect.group(1)), where
    for opt in re.findall(r"-O (\S+)", c.text):  # log2asc / asc2log outputs
        assert _frames(folder / opt), where
    if "can.logconvert" in c.text:
        src, dst = c.text.split()[-2:]
        assert len(_frames(folder / dst)) == len(_frames(folder / src)) > 0, where
    if "asammdf" in c.text:
        assert any(p.stat().st_size > 0 for p in folder.glob("signals*.csv")), where


def _run_here(work: Path) -> None:
    env = {**os.environ, "PATH": f"{VENV_BIN}:{os.environ['PATH']}"}
    subprocess.run(["bash", str(RUNNER), str(work), "4", "120"], env=env, check=True,
                   timeout=900)


def test_the_docs_name_the_outside_tools():
    texts = [c.text for c in COMMANDS]
    for tool in ("cantools decode", "cantools monitor", "cantools plot", "candump", "cansend",
                 "canplayer", "log2asc", "asc2log", "python -m can.player",
                 "python -m can.logconvert", "asammdf"):
        assert any(t.startswith(tool) or tool in t for t in texts), tool
    assert any(c.kernel_can for c in COMMANDS) and any(not c.kernel_can for c in COMMANDS)


def test_the_documented_commands_are_for_the_documented_node():
    """Each cansend of a checked frame carries a right Crc, and a command the documented node's
    BootId: sent as printed, the node takes it and answers."""
    boot = re.search(r"--boot-id (\d+)", documented_node_args())
    assert boot, "docs/host.md starts the node with a known --boot-id"
    sent = [c for c in COMMANDS if c.text.startswith("cansend ")]
    assert sent
    for c in sent:
        frame_id, data = c.text.split()[2].split("#")
        msg = protocol.message(int(frame_id, 16))
        payload = bytes.fromhex(data)
        assert protocol.check_ok(msg.frame_id, payload), c.text
        if "BootId" in [s.name for s in msg.signals]:
            assert msg.decode(payload)["BootId"] == int(boot[1]), c.text


HERE = [c for c in COMMANDS if not c.kernel_can]
# Python tools on kernel CAN (can.player -i socketcan, cantools on vcan0) start so slowly in the
# emulated guest that their windows are not reliable on a loaded 2-core machine: they run with
# SLIPSENSE_DOCS_VM_PYTHON=1 (a long run); the can-utils ones always do.
VM_PYTHON = os.environ.get("SLIPSENSE_DOCS_VM_PYTHON") == "1"
IN_VM = [c for c in COMMANDS if c.kernel_can
         and (VM_PYTHON or not (c.text.startswith("python") or "cantools" in c.text))]


@pytest.fixture(scope="module")
def ran_here(tmp_path_factory: pytest.TempPathFactory, recordings: list[Path]) -> Path:
    work = tmp_path_factory.mktemp("docs-here")
    _prepare(work, HERE, recordings)
    _run_here(work)
    return work


@pytest.mark.parametrize("command", HERE, ids=lambda c: c.id)
def test_a_documented_command_runs_as_printed(ran_here: Path, command: DocCommand):
    _check(ran_here, command)


@pytest.fixture(scope="module")
def ran_in_vm(tmp_path_factory: pytest.TempPathFactory, recordings: list[Path]) -> Path:
    """One boot: the node on vcan0 (heartbeats, answers to cansend), then the runner."""
    work = tmp_path_factory.mktemp("docs-vm")
    _prepare(work, IN_VM, recordings)
    # cantools imports matplotlib, whose first import builds a font cache: minutes under the
    # VM's emulation. Build it here, where the VM reads the same fonts (/usr is shared).
    mpl = work / "matplotlib"
    subprocess.run([sys.executable, "-c", "import matplotlib.font_manager"], check=True,
                   env={**os.environ, "MPLCONFIGDIR": str(mpl)}, timeout=300)
    node = REPO / "build" / "host" / "slipsense_node"
    script = (f"{node} {documented_node_args()} --quiet & sleep 1; "
              f"bash {RUNNER} {work} 45 240; kill %1")
    r = subprocess.run([str(VM_RUN), "--timeout", "540", "--rw", str(work),
                        "--env", f"PATH={VENV_BIN}:/usr/bin:/bin", "--env", f"MPLCONFIGDIR={mpl}",
                        "bash", "-c", script],
                       cwd=REPO, capture_output=True, text=True, timeout=620)
    assert r.returncode == 0, r.stdout + r.stderr
    return work


@pytest.mark.slow
@pytest.mark.parametrize("command", IN_VM, ids=lambda c: c.id)
def test_a_documented_kernel_can_command_runs_as_printed_in_the_vm(ran_in_vm: Path,
                                                                   command: DocCommand):
    _check(ran_in_vm, command)
