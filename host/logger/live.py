"""The live terminal view: latest decoded signals per frame, rates, errors, node state."""

from __future__ import annotations

import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import can

from slipsense.host.logger.dynamics import log_dynamics
from slipsense.host.protocol.framecheck import KINDS, FrameChecker

REFRESH_PERIOD = 0.25  # s (4 Hz)
RATE_WINDOW = 2.0  # s of arrivals a frame rate is averaged over
_CLEAR = "\x1b[H\x1b[2J"
DYNAMICS_ROWS = 800  # the node's last answers (two frames a stride) the dynamics check reads
ANSWERS = ("APEX_ESTIMATE", "APEX_PREDICTION")


@dataclass
class _FrameView:
    signals: dict[str, float | int]
    arrivals: deque[float] = field(default_factory=deque)
    count: int = 0


@dataclass
class LiveView:
    """Feed every frame to update(); render() gives the screen as text."""

    checker: FrameChecker = field(default_factory=FrameChecker)
    frames: dict[str, _FrameView] = field(default_factory=dict)
    total: int = 0
    started: float = field(default_factory=time.monotonic)
    robot_file: Path | None = None  # scales the dynamics check (None: the node's shipped robot)
    answers: deque[dict[str, object]] = field(
        default_factory=lambda: deque(maxlen=DYNAMICS_ROWS))
    identity: dict[str, object] | None = None  # the last NODE_IDENTITY, as a decoded row

    def update(self, msg: can.Message, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        self.total += 1
        result = self.checker.check(msg)
        if result.signals is None or result.frame is None:
            return
        name = result.frame.name
        if name in ANSWERS or name == "NODE_IDENTITY":
            row = {"frame": name, **{f"{name}.{k}": v for k, v in result.signals.items()}}
            if name == "NODE_IDENTITY":
                self.identity = row
            else:
                self.answers.append(row)
        view = self.frames.setdefault(name, _FrameView(result.signals))
        view.signals = result.signals
        view.count += 1
        view.arrivals.append(now)
        while view.arrivals and view.arrivals[0] < now - RATE_WINDOW:
            view.arrivals.popleft()

    def rate(self, name: str, now: float) -> float:
        arrivals = [t for t in self.frames[name].arrivals if t >= now - RATE_WINDOW]
        return len(arrivals) / min(RATE_WINDOW, max(now - self.started, 1e-3))

    def node_line(self) -> str:
        status = self.frames.get("NODE_STATUS")
        if status is None:
            return "node: no NODE_STATUS heard yet"
        s = status.signals
        choices = self.checker.db.get_message_by_name("NODE_STATUS").get_signal_by_name(
            "State").choices or {}  # the state names are the DBC's VAL_ table
        state = str(choices.get(int(s["State"]), f"state {s['State']}"))
        return (f"node: {state}, uptime {s['Uptime']:.1f} s, model id 0x{int(s['ModelId']):04X}, "
                f"boot id {int(s['BootId'])}")

    def render(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        lines = [f"slipsense live: {self.total} frames, {now - self.started:.1f} s",
                 self.node_line()]
        counts = self.checker.counts
        errors = ", ".join(f"{k} {counts[k]}" for k in KINDS if counts[k]) or "none"
        g = self.checker.gaps
        lines.append(f"errors: {errors}")
        lines.append(f"counter gaps: {g.lost} lost, {g.duplicated} duplicated, "
                     f"{g.out_of_order} out of order")
        lines.append("")
        for name in sorted(self.frames):
            view = self.frames[name]
            values = "  ".join(f"{k}={_short(v)}" for k, v in view.signals.items()
                               if k not in ("Counter", "Crc"))
            lines.append(f"{name:<17} {self.rate(name, now):6.1f}/s  {values}")
        rows = [*self.answers, *([self.identity] if self.identity else [])]
        if dynamics := log_dynamics(rows, self.robot_file):
            lines += ["", f"{dynamics} (the last {DYNAMICS_ROWS // 2} strides)"]
        return "\n".join(lines)


def _short(value: float | int) -> str:
    return str(value) if isinstance(value, int) else f"{value:.4g}"


class LiveScreen:
    """Redraws a LiveView on a terminal at most every REFRESH_PERIOD."""

    def __init__(self, view: LiveView, stream: TextIO | None = None) -> None:
        self.view = view
        self.stream = stream
        self.last = 0.0

    def tick(self) -> None:
        now = time.monotonic()
        if now - self.last >= REFRESH_PERIOD:
            self.last = now
            stream = self.stream or sys.stdout  # looked up late: stdout may be redirected
            stream.write(_CLEAR + self.view.render(now) + "\n")
            stream.flush()
