"""One rule for progress bars: on stderr only when it is a terminal, never with --quiet."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

from slipsense.host.cli import build_parser

SLIPSENSE = Path(sys.executable).parent / "slipsense"


def _stderr(args: list[str], terminal: bool) -> str:
    """The command's stderr, on a pseudo-terminal or on a pipe."""
    if not terminal:
        return subprocess.run([str(SLIPSENSE), *args], capture_output=True, text=True,
                              timeout=300, check=True).stderr
    leader, follower = pty.openpty()
    # a terminal of 80 columns (a new pseudo-terminal has none, and tqdm draws nothing in 0)
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    proc = subprocess.Popen([str(SLIPSENSE), *args], stdout=subprocess.DEVNULL,
                            stderr=follower)
    os.close(follower)
    chunks = []
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    assert proc.wait(timeout=300) == 0
    os.close(leader)
    return b"".join(chunks).decode(errors="replace")


def test_a_bar_on_a_terminal_none_on_a_pipe_none_with_quiet(tmp_path):
    args = ["dataset", "--samples", "3000", "--seed", "1", "--out", str(tmp_path / "d.npz")]
    assert "dataset:" in _stderr(args, terminal=True).split("dataset: 3000")[0]  # the bar
    for quiet_one in (_stderr(args, terminal=False), _stderr([*args, "--quiet"], terminal=True)):
        assert "dataset:" not in quiet_one.split("dataset: 3000")[0]


def test_every_command_takes_quiet():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name, command in sub.choices.items():
        assert "--quiet" in command._option_string_actions, name
