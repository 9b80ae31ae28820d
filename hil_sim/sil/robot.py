"""The SIL robot: plays the SLIP runner on a CAN bus against the firmware node.

Per stride i (docs/architecture.md: apex i, touchdown i with command i, stance i, liftoff i):

1. the test controller picks touchdown command i from the node's prediction of apex i (sent at
   liftoff i-1), or from the true apex in "truth" mode and for the first stride, which has no
   prediction; it goes out as LEG_COMMAND. With the scenario's [filter], the prediction it acts
   on is the stride filter's instead (hil_sim.slip.stride_filter: the node's estimate of apex
   i-1 fused with the stride map's prior, carried forward with command i-1);
2. hil_sim.slip.batch.stride_batch (N = 1) advances the true SLIP by one stride with that command;
3. the switch edges (slip.sensor: noise, bias) go out as SIM_CONTACT_EDGE, with SIM_CLOCK ticks
   in between in lockstep so the node's heartbeat runs on simulated time;
4. after liftoff i the robot waits for the node's APEX_ESTIMATE (apex i), APEX_PREDICTION
   (apex i+1) and PHASE_TIMING, then sends the true apex i as SIM_TRUTH_APEX for the logger.

The robot is the clock master: in lockstep it waits for the node's answer before simulated time
moves on, so a run is deterministic; in real time it paces the edges on the wall clock. It never
hangs on a dead node: a silence longer than the scenario's node_lost_s ends the run as "node lost".
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from slipsense.hil_sim.sil.link import FaultInjector, NodeWatch, Received
from slipsense.hil_sim.sil.scenario import Scenario
from slipsense.hil_sim.slip import sensor as sensor_mod
from slipsense.hil_sim.slip.batch import stride_batch
from slipsense.hil_sim.slip.controller import ApexController
from slipsense.hil_sim.slip.model import Failure
from slipsense.hil_sim.slip.stride_filter import StrideFilter, estimate_covariance
from slipsense.host import protocol

TIMER_MODULO = 1 << 32  # the node's microsecond timer
STRIDE_MODULO = 256  # Stride signals are 8 bits
RESPONSE = ("APEX_ESTIMATE", "APEX_PREDICTION", "PHASE_TIMING")
# APEX Status bits that say the node estimated with another command than the robot applied (no
# fresh LEG_COMMAND since the last touchdown, or none since boot): such a prediction is wrong
STALE_COMMAND_BITS = protocol.status_bit("stale_command") | protocol.status_bit("no_command")


class NodeLost(RuntimeError):
    """No frame from the node for longer than the scenario allows."""


@dataclass
class StrideRecord:
    """One stride as the robot played it and as the node answered."""

    index: int
    xdot: float  # true apex i, non-dimensional
    y: float
    h: float  # ground under touchdown i
    # "prediction", "filtered" (the stride filter's prediction), "filter_only" (the filter's
    # prediction from its prior alone: the estimate was lost or stale), "truth" (truth mode),
    # "warmup" (no prediction yet: the true state),
    # "no_prediction" (the answer to the last liftoff was lost: the true state), "stale_command"
    # (the prediction carries STALE_COMMAND_BITS: the true state) or "fallback" (a prediction the
    # controller could not use: the set-point's dead-beat command)
    control_source: str
    phi_td: float  # the controller's command (non-dimensional)
    zeta_td: float
    cmd_raw: tuple[int, int]  # LEG_COMMAND PhiTd, LegLengthTd raw as sent
    t_td_us: int  # edge times sent (32-bit microseconds)
    t_lo_us: int
    failure: int = 0
    response: dict[str, Received] = field(default_factory=dict)
    lo_sent_wall: float = math.nan  # time.time() just before the liftoff edge went out
    filtered: tuple[float, float] | None = None  # the stride filter's apex i (non-dimensional)

    def est(self, name: str, signal: str) -> float:
        r = self.response.get(name)
        return math.nan if r is None else r.phys[signal]


@dataclass
class SilRun:
    """Everything a summary, a plot or a test needs from one run."""

    scenario: Scenario
    bus: str
    records: list[StrideRecord]
    watch: NodeWatch
    injector: FaultInjector
    sent: dict[str, int]
    missing_responses: int  # liftoffs whose estimate frames never came (timeouts)
    stale_frames: int  # response frames that arrived for another stride (late, reordered)
    node_lost: str | None  # why, when the node was lost
    stride_offset: int | None  # node Stride - robot stride index (mod 256)
    wall_s: float
    physics_s: float  # of wall_s, the time spent in the SLIP stride map and the controller
    resyncs: int = 0  # node Stride offset changes taken (restart, missed touchdowns)


def _us(t_s: float) -> int:
    return int(round(t_s * 1e6)) % TIMER_MODULO


def _ground(scn: Scenario) -> np.ndarray:
    t = scn.terrain
    if t.kind == "flat":
        return np.zeros(scn.strides)
    if t.kind == "steps":
        return np.resize(np.asarray(t.heights, dtype=float), scn.strides)
    return np.random.default_rng(t.seed).normal(0.0, t.std, scn.strides)


class SilRobot:
    """Runs one scenario on an open bus (protocol.bus.open_bus) against a node already on it."""

    def __init__(self, scenario: Scenario, bus: can.BusABC, bus_name: str = "",
                 on_stride: Callable[[StrideRecord], None] | None = None) -> None:
        self.scn = scenario
        self.bus = bus
        self.bus_name = bus_name
        self.on_stride = on_stride
        r = scenario.robot
        self.params = r.params()  # what the controller believes
        self.leg = scenario.true_leg or self.params  # what the simulated leg is
        self.L, self.g = r.leg_length_m, r.gravity
        u = r.units()
        self.t_unit = u.time_scale  # seconds per non-dimensional time unit
        self.v_unit = u.speed_scale  # m/s per non-dimensional speed unit
        s = scenario.sensor
        self.sensor = sensor_mod.SensorModel(**s.non_dimensional(u), seed=s.seed)
        self.controller = ApexController(self.params, scenario.setpoint.xdot, scenario.setpoint.y)
        self.filter = None
        if scenario.stride_filter is not None and scenario.mode != "truth":
            # the switch's edge noise: its jitter and the timer's rounding (uniform in a quantum)
            edge_std = math.hypot(s.noise_std_s, s.quantum_s / math.sqrt(12.0)) / self.t_unit
            cov = estimate_covariance(self.params, scenario.setpoint.xdot, scenario.setpoint.y,
                                      edge_std)
            self.filter = StrideFilter(self.params, cov, scenario.stride_filter.process_std)
        self._filter_source = "filtered"  # the last filter step had a fresh estimate
        lk = scenario.link
        self.injector = FaultInjector(lk.drop, lk.duplicate, lk.reorder, lk.seed)
        self.watch = NodeWatch()
        self.sent: dict[str, int] = {}
        self._counter = 0
        self._edge_seq = 0
        self._clock_us: int | None = None  # last simulated time sent (lockstep)
        self._pending: dict[str, list[Received]] = {n: [] for n in RESPONSE}
        self._t0 = time.monotonic()
        self.missing = 0
        self.stale = 0
        self.physics_s = 0.0
        self.offset: int | None = None
        self.resyncs = 0  # times the node's Stride offset changed (restart, missed touchdowns)
        self.lockstep = scenario.clock_mode == "lockstep"
        self._wall0 = 0.0
        self._sim0 = scenario.clock.start_s

    # ---- sending ----------------------------------------------------------------------------

    def _send(self, name: str, signals: dict[str, float], *, raw: bool = False) -> bytes:
        msg_def = protocol.message(name)
        if raw:  # unchecked SIL frames whose integer times must go out exactly
            data = msg_def.encode(signals, scaling=False, strict=True)
        elif name in protocol.CHECKED_FRAMES:
            data = protocol.encode(name, signals, counter=self._counter)
            self._counter += 1
        else:
            data = protocol.encode(name, signals)
        self.bus.send(can.Message(arbitration_id=msg_def.frame_id, data=data,
                                  is_extended_id=False))
        self.sent[name] = self.sent.get(name, 0) + 1
        return data

    def _edge(self, t_us: int, closed: bool) -> None:
        self._send("SIM_CONTACT_EDGE", {"EdgeTime": t_us, "Contact": int(closed),
                                        "EdgeSeq": self._edge_seq % 65536}, raw=True)
        self._edge_seq += 1
        self._clock_us = t_us

    def _ticks_until(self, t_end_s: float, t_from_s: float) -> None:
        """Lockstep: SIM_CLOCK at every tick boundary strictly between two event times."""
        tick = self.scn.clock.tick_s
        k = math.floor(t_from_s / tick) + 1
        while k * tick < t_end_s:
            self._send("SIM_CLOCK", {"SimTime": _us(k * tick)}, raw=True)
            k += 1
        self.pump(0.0)  # take what the node said (heartbeats) without waiting

    # ---- receiving --------------------------------------------------------------------------

    def _take(self, msg: can.Message) -> None:
        for m in self.injector(msg):
            rec = self.watch.take(m)
            if rec is not None and rec.name in self._pending:
                self._pending[rec.name].append(rec)

    def pump(self, timeout: float) -> None:
        """Wait up to `timeout` s for a frame, then take every frame already there; raise
        NodeLost when the node has been silent too long."""
        wait = timeout
        while True:
            try:
                msg = self.bus.recv(timeout=wait)
            except can.CanOperationError:  # a datagram that is no CAN frame: count, go on
                self.watch.malformed += 1
                wait = 0.0
                continue
            if msg is not None:
                self._take(msg)
            silent = self.watch.silent_for(self._t0)
            if silent > self.scn.link.node_lost_s:
                heard = "never heard" if self.watch.last_heard is None else "silent"
                raise NodeLost(f"no frame from the node for {silent:.2f} s ({heard}; the limit "
                               f"is {self.scn.link.node_lost_s} s)")
            if msg is None:
                return
            wait = 0.0

    def _response(self, index: int,
                  expect: tuple[int, int] | None = None) -> dict[str, Received]:
        """Wait for what the node sends at liftoff `index`: APEX_ESTIMATE and APEX_PREDICTION
        (unless the node has no estimate for this stride) and, last, PHASE_TIMING.

        `expect` is (T_f, T_s) in microseconds as the robot sent the edges. A PHASE_TIMING with
        exactly these times but another Stride offset means the node's stride count moved (it
        restarted, or missed touchdowns): the robot takes the new offset, so the loop recovers.
        """
        got: dict[str, Received] = {}
        seen: list[Received] = []
        deadline = time.monotonic() + self.scn.link.response_timeout_s
        while True:
            for name in RESPONSE:
                seen.extend(self._pending[name])
                self._pending[name].clear()
            self._resync(index, seen, expect)
            got = {}
            for rec in seen:
                rel = (rec.raw["Stride"] - index) % STRIDE_MODULO
                if self.offset is None:
                    self.offset = rel
                if rel == self.offset and rec.name not in got:
                    got[rec.name] = rec
                # a second copy for this stride: FrameChecker counted the duplicate
            # PHASE_TIMING goes out after the estimate frames: once it is here, so are they, or
            # they were lost, or the node had no estimate (a 7-input model's first stride).
            if "PHASE_TIMING" in got and (len(got) == len(RESPONSE) or not self._waiting_more()):
                break
            if time.monotonic() >= deadline:
                break
            self.pump(min(0.02, max(0.0, deadline - time.monotonic())))
        # late (reordered, or held up) frames of another stride
        self.stale += sum((r.raw["Stride"] - index) % STRIDE_MODULO != self.offset for r in seen)
        if "PHASE_TIMING" not in got or ("APEX_ESTIMATE" in got) != ("APEX_PREDICTION" in got):
            self.missing += 1
        return got

    def _resync(self, index: int, seen: list[Received], expect: tuple[int, int] | None) -> None:
        if expect is None or self.offset is None:
            return
        if any((r.raw["Stride"] - index) % STRIDE_MODULO == self.offset for r in seen):
            return
        for r in seen:
            if r.name == "PHASE_TIMING" and (r.raw["TFlight"], r.raw["TStance"]) == expect:
                self.offset = (r.raw["Stride"] - index) % STRIDE_MODULO
                self.resyncs += 1
                return

    def _node_boot_id(self) -> int:
        """The node's BootId as last heard (NODE_STATUS): a LEG_COMMAND is for that boot only, so
        after a restart the robot's commands follow the node's new boot."""
        boot = self.watch.last_status.get("BootId")
        return int(boot) if boot is not None else 0

    def _hear_the_node(self, t_start_s: float) -> None:
        """Before the first command: wait for the node's heartbeat, whose BootId the commands
        carry; silence beyond the link's limit is NodeLost. In lockstep the node's clock moves only
        with stimulus frames, and its first heartbeat may have gone out before this bus listened:
        a SIM_CLOCK at the run's start time makes the next one due."""
        while "BootId" not in self.watch.last_status:
            if self.scn.clock_mode == "lockstep":
                self._send("SIM_CLOCK", {"SimTime": _us(t_start_s)}, raw=True)
            self.pump(0.05)

    def _waiting_more(self) -> bool:
        """Give a frame that came out of order a moment (one bus round trip) to arrive."""
        self.pump(0.002)
        return any(self._pending[n] for n in RESPONSE)

    # ---- the run ----------------------------------------------------------------------------

    def _wait_wall(self, t_sim_s: float) -> None:
        """Real time: receive until the wall clock reaches simulated time t_sim_s."""
        while True:
            left = self._wall0 + (t_sim_s - self._sim0) - time.monotonic()
            if left <= 0:
                return
            self.pump(min(left, 0.05))

    def run(self, progress: bool = True) -> SilRun:
        from slipsense.progress import bar

        scn = self.scn
        ground = _ground(scn)
        xdot, y = scn.start.xdot, scn.start.y
        t_apex = scn.clock.start_s
        t_lo_prev = t_apex
        records: list[StrideRecord] = []
        pred: tuple[float, float] | None = None
        had_pred = False
        flagged = False
        lost: str | None = None
        self._t0 = self._wall0 = time.monotonic()
        self.pump(0.0)
        try:
            self._hear_the_node(t_apex)
            for i in bar(range(scn.strides), desc="sil", unit="stride", show=progress):
                src, cx, cy = self._command_source(pred, flagged, had_pred, xdot, y)
                t_phys = time.perf_counter()
                phi, zeta = (float(np.asarray(v).reshape(-1)[0])
                             for v in self.controller(i, np.array([cx]), np.array([cy])))
                if not (math.isfinite(phi) and math.isfinite(zeta)):
                    # a prediction the controller cannot use (x' <= 0): the set-point's command
                    src, phi, zeta = "fallback", self.controller.phi_d, self.controller.zeta_d
                s = stride_batch(self.leg, xdot, y, phi, zeta, h=ground[i])
                self.physics_s += time.perf_counter() - t_phys
                cmd = self._send("LEG_COMMAND", {"PhiTd": phi, "LegLengthTd": zeta * self.L,
                                                 "Stride": i % STRIDE_MODULO,
                                                 "BootId": self._node_boot_id()})
                raw = protocol.message("LEG_COMMAND").decode(cmd, scaling=False)
                fail = int(s.failure[0])
                t_td = t_apex + float(s.t_fall[0]) * self.t_unit
                t_lo = t_td + float(s.t_stance[0]) * self.t_unit
                rec = StrideRecord(i, xdot, y, float(ground[i]), src, phi, zeta,
                                   (int(raw["PhiTd"]), int(raw["LegLengthTd"])), 0, 0, fail)
                if fail != Failure.NONE:
                    records.append(rec)
                    self._truth(rec, i)
                    break
                m_td, m_lo = self.sensor.edge_times(np.array([t_td / self.t_unit]),
                                                    np.array([t_lo / self.t_unit]))
                td_s, lo_s = float(m_td[0]) * self.t_unit, float(m_lo[0]) * self.t_unit
                self._play_edges(rec, td_s, lo_s, t_lo_prev)
                if i >= 1:  # stride 0 has no flight before it: the node cannot estimate it
                    rec.response = self._response(i, self._expect(rec, records[-1]))
                pred, flagged = (self._prediction(rec) if self.filter is None
                                 else self._filtered(rec))
                had_pred = had_pred or pred is not None
                self._truth(rec, i)
                records.append(rec)
                if self.on_stride is not None:
                    self.on_stride(rec)
                xdot, y = float(s.xdot_next[0]), float(s.y_next[0])
                t_lo_prev = lo_s
                t_apex = t_lo + float(s.t_rise[0]) * self.t_unit
            # Let the last heartbeats and any held-back frame arrive before counting.
            self.pump(0.05)
            for m in self.injector.flush():
                self.watch.take(m)
        except NodeLost as exc:
            lost = str(exc)
        return SilRun(scn, self.bus_name, records, self.watch, self.injector, dict(self.sent),
                      self.missing, self.stale, lost, self.offset, time.monotonic() - self._t0,
                      self.physics_s, self.resyncs)

    def _command_source(self, pred: tuple[float, float] | None, flagged: bool, had_pred: bool,
                        xdot: float, y: float) -> tuple[str, float, float]:
        """What the controller acts on this stride, and why: (source, x', y)."""
        if self.scn.mode == "truth":
            return "truth", xdot, y
        if pred is None:  # none yet, lost, or made with a stale command
            src = "stale_command" if flagged else ("no_prediction" if had_pred else "warmup")
            return src, xdot, y
        return ("prediction" if self.filter is None else self._filter_source), pred[0], pred[1]

    def _play_edges(self, rec: StrideRecord, td_s: float, lo_s: float, t_lo_prev: float) -> None:
        """The measured touchdown and liftoff on the bus, each at its time (lockstep: the clock
        ticks up to it; real time: the wall clock waits for it)."""
        rec.t_td_us, rec.t_lo_us = _us(td_s), _us(lo_s)
        for t_s, t_before, t_us, closed in ((td_s, t_lo_prev, rec.t_td_us, True),
                                            (lo_s, td_s, rec.t_lo_us, False)):
            if self.lockstep:
                self._ticks_until(t_s, t_before)
            else:
                self._wait_wall(t_s)
            if not closed:
                rec.lo_sent_wall = time.time()  # before the send: a cause precedes its effect
            self._edge(t_us, closed)

    def _prediction(self, rec: StrideRecord) -> tuple[tuple[float, float] | None, bool]:
        """The node's prediction of the next apex (non-dimensional), None when it sent none or
        made it with a stale or default command; and whether it was flagged so."""
        p = rec.response.get("APEX_PREDICTION")
        flagged = p is not None and bool(p.raw["Status"] & STALE_COMMAND_BITS)
        if p is None or flagged:
            return None, flagged
        return (p.phys["XdotNext"] / self.v_unit, p.phys["YNext"] / self.L), flagged

    def _filtered(self, rec: StrideRecord) -> tuple[tuple[float, float] | None, bool]:
        """The stride filter's prediction of the next apex from the node's estimate of this one;
        without a usable estimate (none came, or it was made with a stale or default command)
        from the filter's prior alone, labelled "filter_only"; and whether it was flagged so."""
        assert self.filter is not None
        e = rec.response.get("APEX_ESTIMATE")
        flagged = e is not None and bool(e.raw["Status"] & STALE_COMMAND_BITS)
        z = None if e is None or flagged else (e.phys["Xdot"] / self.v_unit, e.phys["Y"] / self.L)
        t0 = time.perf_counter()
        pred = self.filter.step(rec.index, z, (rec.phi_td, rec.zeta_td))
        self.physics_s += time.perf_counter() - t0
        self._filter_source = "filtered" if z is not None else "filter_only"
        apex = self.filter.apex
        rec.filtered = None if apex is None else (float(apex[0]), float(apex[1]))
        return pred, flagged

    @staticmethod
    def _expect(rec: StrideRecord, prev: StrideRecord) -> tuple[int, int]:
        """(T_f, T_s) of stride rec in microseconds as its edges were sent (24-bit fields)."""
        t_f = (rec.t_td_us - prev.t_lo_us) % TIMER_MODULO
        return t_f & 0xFFFFFF, ((rec.t_lo_us - rec.t_td_us) % TIMER_MODULO) & 0xFFFFFF

    def _truth(self, rec: StrideRecord, i: int) -> None:
        off = self.offset or 0
        self._send("SIM_TRUTH_APEX", {"Xdot": rec.xdot * self.v_unit, "Y": rec.y * self.L,
                                      "Stride": (i + off) % STRIDE_MODULO,
                                      "Failure": rec.failure})
