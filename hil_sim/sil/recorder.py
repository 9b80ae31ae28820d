"""Record the bus during a SIL run: logger.recorder (what `slipsense log` runs) in its own process.

A separate process, like `slipsense log` in another terminal, so recording costs the robot no
time; it reports when its bus is open, so no frame of the run is missed. Forked (not spawned):
the child has the modules already imported, which matters in the emulated VM of tests/vm.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path

LINGER_S = 0.3


def _record(spec: str, out: str, ready, stop, result) -> None:
    from slipsense.host.logger import recorder
    from slipsense.host.protocol import bus

    try:
        can_bus = bus.open_bus(spec)
    except Exception as exc:  # reported to the parent, which raises it
        ready.put(f"cannot open {spec}: {exc}")
        return
    with can_bus:
        ready.put("")
        stats = recorder.record(can_bus, Path(out), should_stop=stop.is_set)
    result.put((stats.frames, stats.kernel_dropped))


class BusRecorder:
    """Context manager: records spec to out from enter to exit; after it, `frames` is the count
    written and `kernel_dropped` what the kernel dropped before the recorder read it (None where
    unknown)."""

    def __init__(self, spec: str, out: Path, start_timeout_s: float = 60.0) -> None:
        self.spec, self.out, self.timeout = spec, Path(out), start_timeout_s
        ctx = mp.get_context("fork")
        self._ready, self._result = ctx.Queue(), ctx.Queue()
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=_record, daemon=True,
                                 args=(spec, str(self.out), self._ready, self._stop, self._result))
        self.frames: int | None = None
        self.kernel_dropped: int | None = None

    def __enter__(self) -> BusRecorder:
        from slipsense.host.logger import recorder

        self.out.parent.mkdir(parents=True, exist_ok=True)
        try:  # a bad suffix fails here, before anything starts
            recorder.check_out_path(self.out)
        except ValueError as exc:
            raise RuntimeError(f"--record: {exc}") from None
        self._proc.start()
        err = self._ready.get(timeout=self.timeout)
        if err:
            self._proc.join()
            raise RuntimeError(f"recorder: {err}")
        return self

    def __exit__(self, *exc: object) -> None:
        time.sleep(LINGER_S)  # frames still in flight reach the file before it closes
        self._stop.set()
        try:
            self.frames, self.kernel_dropped = self._result.get(timeout=10.0)
        except Exception:
            self.frames = self.kernel_dropped = None
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.terminate()
