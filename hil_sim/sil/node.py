"""Start and stop the SIL firmware node (slipsense_node, found by slipsense.binaries) as a child
process."""

from __future__ import annotations

import os
import re
import selectors
import signal
import subprocess
import time
from pathlib import Path

from slipsense.binaries import node_binary

NODE_BINARY = node_binary()
READY_PREFIX = "slipsense_node: ready"
STOPPED_PREFIX = "slipsense_node: stopped"


class NodeStartError(RuntimeError):
    """The node binary is missing, exited at start, or never said it was ready."""


class NodeProcess:
    """The node on a bus; a context manager that stops it with SIGTERM (then SIGKILL) on exit."""

    def __init__(self, bus: str, *, lockstep: bool, binary: Path | None = None,
                 boot_id: int | None = None, extra: tuple[str, ...] = (),
                 start_timeout_s: float = 5.0, missing_hint: str = "make firmware-host") -> None:
        self.binary = Path(binary) if binary is not None else NODE_BINARY
        self.missing_hint = missing_hint
        self.args = [str(self.binary), "--bus", bus]
        if lockstep:
            self.args.append("--lockstep")
        if boot_id is not None:
            self.args += ["--boot-id", str(boot_id)]
        self.args += list(extra)
        self.start_timeout_s = start_timeout_s
        self.proc: subprocess.Popen[str] | None = None
        self.ready_line = ""
        self.output: list[str] = []

    def start(self) -> NodeProcess:
        if not os.access(self.binary, os.X_OK):
            raise NodeStartError(f"{self.binary}: SIL node not built (run `{self.missing_hint}`)")
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1)
        assert self.proc.stdout is not None
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + self.start_timeout_s
        try:
            while time.monotonic() < deadline:
                if not sel.select(timeout=max(0.0, deadline - time.monotonic())):
                    continue
                line = self.proc.stdout.readline()
                if not line:  # EOF: it exited
                    self.proc.wait()
                    raise NodeStartError(f"{self.binary} exited at start (status "
                                         f"{self.proc.returncode}): {' '.join(self.output)}")
                self.output.append(line.strip())
                if line.startswith(READY_PREFIX):
                    self.ready_line = line.strip()
                    return self
        finally:
            sel.close()
        self.stop()
        raise NodeStartError(f"{self.binary} did not report ready within {self.start_timeout_s} s")

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL: the node dies the way a crashed or unplugged board does."""
        if self.alive():
            assert self.proc is not None
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait()

    def stop(self, timeout_s: float = 3.0) -> int | None:
        """SIGTERM and wait (SIGKILL after timeout_s); returns the exit status; collects output."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        assert self.proc.stdout is not None
        rest = self.proc.stdout.read()
        self.proc.stdout.close()
        self.output += [ln for ln in rest.splitlines() if ln.strip()]
        return self.proc.returncode

    def frames_sent(self) -> int | None:
        """Frames the node put on the bus, from its stop line (None before it stopped)."""
        return self._stop_count(r"(\d+) frames sent")

    def kernel_dropped(self) -> int | None:
        """Frames the kernel dropped before the node read them, from its stop line (None before
        it stopped, or where the kernel does not count them)."""
        return self._stop_count(r"(\d+) dropped by the kernel")

    def _stop_count(self, pattern: str) -> int | None:
        for line in self.output:
            if line.startswith(STOPPED_PREFIX):
                found = re.search(pattern, line)
                return int(found.group(1)) if found else None
        return None

    def __enter__(self) -> NodeProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
