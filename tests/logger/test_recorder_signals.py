"""A recorder whose main thread is hit by signals while it waits for frames (SIGTERM, SIGHUP, a
profiler's timer) still sees its stop request and ends: no wait may turn into a wait forever."""

from __future__ import annotations

import subprocess
import sys
import textwrap

# The writer loop of host.logger.recorder.record on a bus that never delivers a frame, with a
# signal every 0.2 ms landing inside its timed waits, asked to stop after 3 s. (A
# queue.SimpleQueue.get(timeout) interrupted this way can compute a negative time left and then
# wait forever: CPython 3.11.)
RECORD_UNDER_SIGNALS = textwrap.dedent("""
    import signal, time
    import can
    from slipsense.host.logger import recorder

    hits = [0]
    signal.signal(signal.SIGALRM, lambda *_: hits.__setitem__(0, hits[0] + 1))
    # blocked while record() starts its receiver thread (which inherits the mask), unblocked
    # on the writer's first turn: every signal lands in the writer's waits
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
    unblock = lambda: signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGALRM})
    signal.setitimer(signal.ITIMER_REAL, 0.0002, 0.0002)
    start = time.monotonic()
    with can.Bus(interface="virtual", channel="signals", receive_own_messages=False) as bus:
        stats = recorder.record(bus, None, on_tick=unblock,
                                should_stop=lambda: time.monotonic() - start > 3.0)
    signal.setitimer(signal.ITIMER_REAL, 0)
    print(stats.stopped_by, hits[0])
""")


def test_signals_during_the_writers_waits_do_not_keep_it_from_stopping():
    r = subprocess.run([sys.executable, "-c", RECORD_UNDER_SIGNALS], capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    stopped_by, hits = r.stdout.split()
    assert stopped_by == "stop" and int(hits) > 100  # the signals did land in the waits
