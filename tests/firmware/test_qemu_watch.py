"""The QEMU output watcher keeps every byte the watched process writes while it polls."""

from __future__ import annotations

import sys

from slipsense import qemu

N = 20000
WRITER = f"""
import os, time
for i in range({N}):
    os.write(1 if i % 2 else 2, b"line %05d abcdefghijklmnop\\n" % i)
    if i % 50 == 0:
        time.sleep(0.002)
os.write(1, b"done\\n")
time.sleep(5)
"""


def test_polling_loses_no_line_of_a_process_writing_while_it_is_watched() -> None:
    seen = qemu.watch_output([sys.executable, "-c", WRITER], want="done", timeout=30.0,
                             linger=0.0)
    assert seen.lines[-1] == "done", seen.lines[-3:]
    assert seen.lines[:-1] == [f"line {i:05d} abcdefghijklmnop" for i in range(N)]
    assert seen.running, "the writer was still sleeping when the watcher stopped it"


def test_a_process_that_ends_before_the_wanted_text_is_reported_as_stopped() -> None:
    seen = qemu.watch_output([sys.executable, "-c", "print('bye')"], want="never", timeout=30.0,
                             linger=0.0)
    assert seen.lines == ["bye"]
    assert not seen.running
    assert seen.seconds < 30.0
