"""The robot's side of the bus: what it hears from the node, checked and counted.

Every received frame goes through protocol.framecheck.FrameChecker (the DBC checks and the alive
counters: lost, duplicated, out-of-order frames), then this module watches the node itself: when
it was last heard (node lost), which BootIds announce themselves in NODE_STATUS (a second node),
its latest NODE_COUNTERS and what it says it runs (NODE_IDENTITY). A FaultInjector can sit in
front of it to drop, duplicate or reorder frames on purpose, so the counting can be tested.
"""

from __future__ import annotations

import random
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import can

from slipsense.host import protocol
from slipsense.host.protocol.framecheck import FrameChecker

NODE_FRAMES = ("APEX_ESTIMATE", "APEX_PREDICTION", "TIMING_BIAS", "PHASE_TIMING", "NODE_STATUS",
               "NODE_COUNTERS", "NODE_RX", "NODE_IDENTITY")
NODE_IDS = {protocol.message(n).frame_id: n for n in NODE_FRAMES}


@dataclass
class Received:
    """A node frame that passed the checks: its name, raw and physical signals, receive time."""

    name: str
    raw: dict[str, int]
    phys: dict[str, float]
    t_wall: float  # time.monotonic() when the robot took it
    t_bus: float  # the bus's receive timestamp (time.time() scale; kernel time on socketcan/udp)
    data: bytes  # the frame as it was on the bus


@dataclass
class InjectedFaults:
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0


class FaultInjector:
    """Drops, duplicates or swaps node frames with the given probabilities (seeded).

    Faults are kept apart so each one shows as exactly one event in the counters: after a fault on
    an identifier, that identifier's next two frames pass untouched. A swap holds a frame back and
    delivers it after the next frame of the same identifier.
    """

    def __init__(self, drop: float, duplicate: float, reorder: float, seed: int) -> None:
        self.p = (drop, duplicate, reorder)
        self.rng = random.Random(seed)
        self.counts = InjectedFaults()
        self._quiet: dict[int, int] = {}
        self._held: dict[int, can.Message] = {}
        self._drop_pending: dict[int, bool] = {}  # the last thing done to this id was a drop
        self._passed: set[int] = set()  # identifiers of which a frame got through
        self._leading_drops = 0  # drops before any frame of their identifier got through

    @property
    def active(self) -> bool:
        return any(self.p)

    def __call__(self, msg: can.Message) -> Iterator[can.Message]:
        for m in self._inject(msg):
            self._drop_pending[m.arbitration_id] = False
            self._passed.add(m.arbitration_id)
            yield m

    def undetectable_drops(self) -> int:
        """Drops after which no frame of that identifier came, or before the first one that
        came: no counter can see them."""
        trailing = sum(v for fid, v in self._drop_pending.items() if fid in self._passed)
        return trailing + self._leading_drops

    def _inject(self, msg: can.Message) -> Iterator[can.Message]:
        fid = msg.arbitration_id
        held = self._held.pop(fid, None)
        if held is not None:  # the swap: this frame first, then the one held back
            self.counts.reordered += 1  # counted here: a frame held to the end arrives in order
            yield msg
            yield held
            return
        if fid not in NODE_IDS or self._quiet.get(fid, 0) > 0:
            self._quiet[fid] = max(0, self._quiet.get(fid, 0) - 1)
            yield msg
            return
        u = self.rng.random()
        drop, dup, reorder = self.p
        self._quiet[fid] = 2
        if u < drop:
            self.counts.dropped += 1
            self._drop_pending[fid] = True
            self._leading_drops += fid not in self._passed
        elif u < drop + dup:
            self.counts.duplicated += 1
            yield msg
            yield msg
        elif u < drop + dup + reorder:
            self._held[fid] = msg
        else:
            self._quiet[fid] = 0
            yield msg

    def flush(self) -> Iterator[can.Message]:
        """Frames still held back at the end (their swap partner never came): delivered late."""
        held, self._held = self._held, {}
        yield from held.values()


@dataclass
class NodeWatch:
    """What the robot knows about the node(s) on the bus."""

    checker: FrameChecker = field(default_factory=FrameChecker)
    boot_ids: list[int] = field(default_factory=list)  # in the order they first appeared
    model_ids: set[int] = field(default_factory=set)
    last_heard: float | None = None  # time.monotonic() of the last node frame
    last_status: dict[str, float] = field(default_factory=dict)
    last_counters: dict[str, int] = field(default_factory=dict)
    last_rx_lost: int | None = None  # the latest NODE_RX.RxLost
    last_step_limit_m: float | None = None  # the latest NODE_RX.StepLimit (two-window limit)
    # the latest NODE_IDENTITY: (ModelId, RobotHash, firmware version "X.Y.Z")
    identity: tuple[int, int, str] | None = None
    last_timing_bias: Received | None = None  # the node's latest self-calibration report
    received: dict[str, int] = field(default_factory=dict)  # node frames per name, passed checks
    uptime_backwards: int = 0  # NODE_STATUS.Uptime decreasing: a second node or a reboot
    malformed: int = 0  # datagrams on the bus that are no CAN frame
    _last_uptime: float | None = None

    def take(self, msg: can.Message) -> Received | None:
        """Check one frame; a node frame that passed comes back decoded, anything else None."""
        name = NODE_IDS.get(msg.arbitration_id)
        if name is None or msg.is_extended_id or msg.is_error_frame:
            return None  # the robot's own frames (looped back on some buses) and strangers
        now = time.monotonic()
        self.last_heard = now
        if name == "NODE_STATUS" and self.boot_ids and self._new_boot(msg):
            self.checker.forget_counters()  # a restarted node: its counters start over
        result = self.checker.check(msg)
        if result.signals is None:
            return None  # rejected: FrameChecker counted why
        raw = protocol.message(name).decode(bytes(msg.data), decode_choices=False, scaling=False)
        rec = Received(name, {k: int(v) for k, v in raw.items()}, dict(result.signals), now,
                       msg.timestamp, bytes(msg.data))
        self.received[name] = self.received.get(name, 0) + 1
        if name == "NODE_STATUS":
            self._status(rec)
        elif name == "NODE_COUNTERS":
            self.last_counters = dict(rec.raw)
        elif name == "NODE_RX":
            self.last_rx_lost = rec.raw["RxLost"]
            self.last_step_limit_m = rec.phys["StepLimit"]
        elif name == "NODE_IDENTITY":
            r = rec.raw
            self.identity = (r["ModelId"], r["RobotHash"],
                             f"{r['FwMajor']}.{r['FwMinor']}.{r['FwPatch']}")
        elif name == "TIMING_BIAS":
            self.last_timing_bias = rec
        return rec

    def _new_boot(self, msg: can.Message) -> bool:
        frame = protocol.message("NODE_STATUS")
        if len(msg.data) != frame.length:
            return False  # the checker rejects and counts it
        raw = frame.decode(bytes(msg.data), decode_choices=False, scaling=False)
        return int(raw["BootId"]) not in self.boot_ids

    def _status(self, rec: Received) -> None:
        boot = rec.raw["BootId"]
        if boot not in self.boot_ids:
            self.boot_ids.append(boot)
        self.model_ids.add(rec.raw["ModelId"])
        up = rec.phys["Uptime"]
        if self._last_uptime is not None and up < self._last_uptime:
            self.uptime_backwards += 1
        self._last_uptime = up
        self.last_status = dict(rec.phys)

    @property
    def second_node(self) -> bool:
        return len(self.boot_ids) > 1

    def silent_for(self, since: float) -> float:
        """Seconds without a node frame (counting from `since` when nothing was ever heard)."""
        return time.monotonic() - (self.last_heard if self.last_heard is not None else since)
