"""Faults for the SIL beyond what sil_link.FaultInjector does, each switched on for a window of
strides so a test can show the fault's effect and the loop's recovery after it.

- FaultyBus wraps the robot's bus: it counts every node frame on the wire (what the node sent, for
  the "nothing lost" accounting), holds node frames back for a wall-clock delay, and drops or
  duplicates the robot's own frames (LEG_COMMAND) on their way to the node.
- FaultyRobot is a SilRobot whose contact edges go through the switch faults: chatter from
  hil_sim.slip.sensor's bounce model, a stuck switch (edges withheld) and extra edge-time jitter.
- WindowedInjector is sil_link.FaultInjector (drop, duplicate, reorder of node frames) active
  only inside its window.

The window follows the robot's stride index: FaultyRobot sets `stride` on its bus and injector
before each stride.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import can
import numpy as np

from slipsense.hil_sim.sil.link import NODE_IDS, FaultInjector
from slipsense.hil_sim.sil.node import NodeProcess
from slipsense.hil_sim.sil.robot import SilRobot, SilRun, StrideRecord
from slipsense.hil_sim.sil.scenario import Scenario
from slipsense.hil_sim.slip import sensor as sensor_mod
from slipsense.host import protocol

LEG_COMMAND_ID = protocol.message("LEG_COMMAND").frame_id


@dataclass(frozen=True)
class Window:
    """Strides [start, stop) of the robot's index during which a fault is on."""

    start: int
    stop: int

    def __contains__(self, stride: int) -> bool:
        return self.start <= stride < self.stop


NEVER = Window(0, 0)


@dataclass
class BusCounts:
    node_on_wire: dict[str, int] = field(default_factory=dict)  # node frames per name, as sent
    delayed: int = 0
    cmd_dropped: int = 0
    cmd_duplicated: int = 0


class FaultyBus:
    """A robot-side bus proxy (send, recv, shutdown) with the faults of the module doc.

    rx_delay_s: node frames received inside `rx_window` reach the robot that many wall seconds
    late (in order). cmd_drop / cmd_duplicate: inside `tx_window`, every LEG_COMMAND is dropped,
    or sent twice (the same bytes: the node sees a repeated alive counter).
    """

    def __init__(self, bus: can.BusABC, *, rx_delay_s: float = 0.0, rx_window: Window = NEVER,
                 cmd_drop: bool = False, cmd_duplicate: bool = False,
                 tx_window: Window = NEVER) -> None:
        if rx_delay_s < 0 or not math.isfinite(rx_delay_s):
            raise ValueError(f"rx_delay_s: must be finite and >= 0, got {rx_delay_s}")
        if cmd_drop and cmd_duplicate:
            raise ValueError("cmd_drop, cmd_duplicate: pick one")
        self.bus = bus
        self.rx_delay_s, self.rx_window = rx_delay_s, rx_window
        self.cmd_drop, self.cmd_duplicate, self.tx_window = cmd_drop, cmd_duplicate, tx_window
        self.stride = 0
        self.counts = BusCounts()
        self._held: deque[tuple[float, can.Message]] = deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == LEG_COMMAND_ID and self.stride in self.tx_window:
            if self.cmd_drop:
                self.counts.cmd_dropped += 1
                return
            if self.cmd_duplicate:
                self.counts.cmd_duplicated += 1
                self.bus.send(msg, timeout)
        self.bus.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        deadline = time.monotonic() + (timeout or 0.0)
        while True:
            now = time.monotonic()
            if self._held and self._held[0][0] <= now:
                return self._held.popleft()[1]
            wait = deadline - now
            if self._held:
                wait = min(wait, self._held[0][0] - now)
            msg = self.bus.recv(timeout=max(0.0, wait))
            if msg is not None:
                name = NODE_IDS.get(msg.arbitration_id)
                if name is not None:
                    self.counts.node_on_wire[name] = self.counts.node_on_wire.get(name, 0) + 1
                    if self.rx_delay_s > 0 and self.stride in self.rx_window:
                        self.counts.delayed += 1
                        self._held.append((time.monotonic() + self.rx_delay_s, msg))
                        continue
                    if self._held:  # after the window: not delayed, but behind the held ones
                        self._held.append((time.monotonic(), msg))
                        continue
                return msg
            if time.monotonic() >= deadline and not (self._held and self._held[0][0] <= deadline):
                return None

    def shutdown(self) -> None:
        self.bus.shutdown()


class WindowedInjector(FaultInjector):
    """sil_link.FaultInjector that injects only while `stride` is inside `window`; `passed`
    keeps every frame it let through, in order (what a logger behind the fault would record)."""

    def __init__(self, window: Window, drop: float = 0.0, duplicate: float = 0.0,
                 reorder: float = 0.0, seed: int = 0) -> None:
        super().__init__(drop, duplicate, reorder, seed)
        self.window = window
        self.stride = 0
        self._p_on = self.p
        self.passed: list[can.Message] = []

    def __call__(self, msg: can.Message) -> Iterator[can.Message]:
        self.p = self._p_on if self.stride in self.window else (0.0, 0.0, 0.0)
        for m in super().__call__(msg):
            self.passed.append(m)
            yield m

    def flush(self) -> Iterator[can.Message]:
        for m in super().flush():
            self.passed.append(m)
            yield m


@dataclass(frozen=True)
class SwitchFaults:
    """Contact switch faults on the edges the robot sends, each inside its window.

    bounce: every true edge chatters once (hil_sim.slip.sensor's bounce model with bounce_prob 1)
    within bounce_s, which must stay under the node's debounce (5 ms). stuck: no edge at all (a
    switch stuck open). jitter_s: extra Gaussian noise on each edge time, seconds.
    """

    bounce: Window = NEVER
    bounce_s: float = 0.002
    stuck: Window = NEVER
    jitter: Window = NEVER
    jitter_s: float = 0.0
    seed: int = 0


class FaultyRobot(SilRobot):
    """SilRobot with SwitchFaults on its edges; keeps `stride` of bus and injector current."""

    def __init__(self, scenario: Scenario, bus: FaultyBus, bus_name: str = "",
                 switch: SwitchFaults = SwitchFaults(),
                 injector: WindowedInjector | None = None,
                 on_stride: Callable[[StrideRecord], None] | None = None) -> None:
        super().__init__(scenario, bus, bus_name, on_stride=on_stride)  # type: ignore[arg-type]
        self.faulty_bus = bus
        self.switch = switch
        if injector is not None:
            self.injector = injector
        self.bounce_model = sensor_mod.SensorModel(
            bounce_prob=1.0, bounce_duration=switch.bounce_s / self.t_unit,
            quantum=1e-6 / self.t_unit, seed=switch.seed)
        self.rng = np.random.default_rng(switch.seed)
        self.withheld = 0
        self.states: list[int] = []  # NODE_STATUS.State at the start of each stride (-1: none)
        self.chatter = 0
        self._stride = 0

    def _set_stride(self, i: int) -> None:
        # the node's State as last heard, when stride i begins
        self.states.append(int(self.watch.last_status.get("State", -1)))
        self._stride = self.faulty_bus.stride = i
        if isinstance(self.injector, WindowedInjector):
            self.injector.stride = i

    def _send(self, name: str, signals: dict[str, float], *, raw: bool = False) -> bytes:
        if name == "LEG_COMMAND":  # the first frame of stride i, one per stride
            self._set_stride(self.sent.get("LEG_COMMAND", 0))
        return super()._send(name, signals, raw=raw)

    def _edge(self, t_us: int, closed: bool) -> None:
        i, sw = self._stride, self.switch
        if i in sw.stuck:
            self.withheld += 1
            return
        if i in sw.jitter and sw.jitter_s > 0:
            t_us = int(round(t_us + self.rng.normal(0.0, sw.jitter_s) * 1e6)) % (1 << 32)
        super()._edge(t_us, closed)
        if i in sw.bounce:
            for t_b, c_b in self._chatter(t_us, closed):
                self.chatter += 1
                super()._edge(t_b, c_b)

    def _chatter(self, t_us: int, closed: bool) -> list[tuple[int, bool]]:
        """The opposite edge and the repeat that the bounce model puts after one true edge."""
        far = 1.0  # a partner edge one time unit away, whose own chatter is left out
        t = t_us * 1e-6 / self.t_unit
        td, lo = (t, t + far) if closed else (t - far, t)
        el = self.bounce_model.bouncing_edges(np.array([td]), np.array([lo]))
        keep = (el.time > t) & (el.time < t + far / 2)
        return [(int(round(tb * self.t_unit * 1e6)) % (1 << 32), bool(cb))
                for tb, cb in zip(el.time[keep], el.closed[keep], strict=True)]


def run_faulty(scn: Scenario, spec: str, *, bus_faults: dict | None = None,
               switch: SwitchFaults = SwitchFaults(), injector: WindowedInjector | None = None,
               on_stride: Callable[[StrideRecord], None] | None = None,
               boot_id: int | None = 17,
               start_node: bool = True) -> tuple[SilRun, FaultyRobot]:
    """One lockstep run against a fresh node on `spec` (or one already there: start_node False)."""
    from slipsense.host.protocol import bus as host_bus

    node = NodeProcess(spec, lockstep=scn.clock_mode == "lockstep", boot_id=boot_id)
    if start_node:
        node.start()
    try:
        with host_bus.open_bus(spec) as bus:
            robot = FaultyRobot(scn, FaultyBus(bus, **(bus_faults or {})), spec, switch=switch,
                                injector=injector, on_stride=on_stride)
            return robot.run(progress=False), robot
    finally:
        node.stop()
