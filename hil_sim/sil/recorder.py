"""Record the bus during a SIL run: logger.recorder (what `slipsense log` runs) in its own process.

A separate process, like `slipsense log` in another terminal, so recording costs the robot no
time; it reports when its bus is open, so no frame of the run is missed. Forked (not spawned):
the child has the modules already imported, which matters in the emulated VM of tests/vm.
The recording goes to a temporary file beside the target and replaces it only when complete
(`publish`), so an earlier recording is never cut and two runs never write one file.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path

LINGER_S = 0.3


def _record(spec: str, out: str, sim_time: bool, ready, stop, result) -> None:
    from slipsense.host.logger import recorder
    from slipsense.host.logger.simtime import SimTimeStamps
    from slipsense.host.protocol import bus

    try:
        can_bus = bus.open_bus(spec)
    except Exception as exc:  # reported to the parent, which raises it
        ready.put(f"cannot open {spec}: {exc}")
        return
    with can_bus:
        ready.put("")
        stats = recorder.record(can_bus, Path(out), should_stop=stop.is_set,
                                stamp=SimTimeStamps() if sim_time else None)
    result.put((stats.frames, stats.kernel_dropped))


class BusRecorder:
    """Context manager: records spec from enter to exit into `written`, a temporary file beside
    out; after it, `frames` is the count written and `kernel_dropped` what the kernel dropped
    before the recorder read it (None where unknown). `publish()` moves the file to out; exit
    does it itself when an exception (Ctrl-C, SIGTERM) ends the run. With sim_time the frames
    carry the lockstep run's simulated time (host.logger.simtime), else the bus's receive time."""

    def __init__(self, spec: str, out: Path, *, sim_time: bool = False,
                 start_timeout_s: float = 60.0) -> None:
        self.spec, self.out, self.timeout = spec, Path(out), start_timeout_s
        self.sim_time = sim_time
        self.written: Path | None = None
        self.frames: int | None = None
        self.kernel_dropped: int | None = None

    def __enter__(self) -> BusRecorder:
        from slipsense.host.logger import recorder
        from slipsense.host.logger.logread import format_suffix
        from slipsense.outputs import OutputError, temp_beside

        self.out.parent.mkdir(parents=True, exist_ok=True)
        try:  # a bad suffix fails here, before anything starts
            recorder.check_out_path(self.out)
            self.written = temp_beside(self.out, suffix=format_suffix(self.out))
        except (ValueError, OutputError) as exc:
            raise RuntimeError(f"--record: {exc}") from None
        ctx = mp.get_context("fork")
        self._ready, self._result = ctx.Queue(), ctx.Queue()
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=_record, daemon=True, args=(
            self.spec, str(self.written), self.sim_time, self._ready, self._stop, self._result))
        self._proc.start()
        err = self._ready.get(timeout=self.timeout)
        if err:
            self._proc.join()
            self.written.unlink(missing_ok=True)
            raise RuntimeError(f"recorder: {err}")
        return self

    def publish(self) -> Path:
        """Move the finished recording to out (once; later calls return out)."""
        from slipsense.outputs import publish

        if self.written is not None and self.written.exists():
            publish(self.written, self.out)
        self.written = None
        return self.out

    def __exit__(self, *exc: object) -> None:
        self._finish()
        if exc[0] is not None:
            self.publish()

    def _finish(self) -> None:
        time.sleep(LINGER_S)  # frames still in flight reach the file before it closes
        self._stop.set()
        try:
            self.frames, self.kernel_dropped = self._result.get(timeout=10.0)
        except Exception:
            self.frames = self.kernel_dropped = None
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.terminate()
