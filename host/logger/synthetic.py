"""A deterministic synthetic bus recording: plausible frames of a SIL run, for the logger's tests.

This is not the physics (that lives in hil_sim): the apex states are smooth made-up sequences with
estimator-like noise, so that decode/plot have something realistic to chew on before the SIL robot
exists. Every payload is built through slipsense.host.protocol.encode, i.e. through the DBC.
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np

from slipsense.host import protocol

START_TIME = 1_800_000_000.0  # a fixed epoch time, so every run is byte-identical
HEARTBEAT_PERIOD = 0.1  # NODE_STATUS at 10 Hz, as the DBC comment says
MODEL_ID = 0x5A17
BOOT_ID = 0x3C


def _us(t: float) -> float:
    """Times on the microsecond grid every log format stores exactly."""
    return round(t * 1e6) / 1e6


class _Builder:
    def __init__(self, channel: str) -> None:
        self.channel = channel
        self.counters: dict[str, int] = {}
        self.out: list[can.Message] = []

    def add(self, t: float, name: str, signals: dict[str, float]) -> None:
        frame = protocol.message(name)
        values = dict(signals)
        counter = None
        if any(s.name == "Counter" for s in frame.signals):
            counter = self.counters.get(name, 0)
            self.counters[name] = (counter + 1) % protocol.COUNTER_MODULO
            if name not in protocol.CHECKED_FRAMES:
                values["Counter"] = counter
                counter = None
        data = protocol.encode(name, values, counter=counter)
        self.out.append(can.Message(timestamp=_us(t), arbitration_id=frame.frame_id, data=data,
                                    is_extended_id=False, is_rx=True, channel=self.channel))


def synthetic_run(strides: int = 40, seed: int = 0, channel: str = "vcan0") -> list[can.Message]:
    """The frames of a run of ``strides`` strides in time order (same arguments, same frames)."""
    rng = np.random.default_rng(seed)
    i = np.arange(strides + 1)
    xdot = 1.5 + 0.2 * np.sin(i / 7.0)          # true apex speed, m/s
    y = 1.05 + 0.03 * np.cos(i / 5.0)           # true apex height, m
    t_flight = 0.36 + 0.02 * np.sin(i / 6.0)    # s
    t_stance = 0.21 + 0.01 * np.cos(i / 4.0)    # s
    est_noise = rng.normal(0.0, [0.01, 0.004], size=(strides + 1, 2))
    pred_noise = rng.normal(0.0, [0.02, 0.008], size=(strides + 1, 2))
    out_of_region = rng.random(strides + 1) < 0.08

    b = _Builder(channel)
    t_lo = START_TIME + 0.5  # the first liftoff; the node boots at START_TIME
    events: list[tuple[float, str, dict[str, float]]] = []
    for k in range(1, strides + 1):
        stride = k % 256
        t_td = t_lo + t_flight[k]
        t_apex = t_lo + 0.45 * t_flight[k]
        status = 1 if out_of_region[k] else 0
        events += [
            (t_apex, "SIM_TRUTH_APEX", {"Xdot": xdot[k], "Y": y[k], "Stride": stride,
                                        "Failure": 0}),
            (t_apex + 0.002, "LEG_COMMAND", {"PhiTd": 2.0 + 0.05 * np.sin(k / 3.0),
                                             "LegLengthTd": 0.95, "Stride": stride,
                                             "BootId": BOOT_ID}),
            (t_td, "SIM_CONTACT_EDGE", {"EdgeTime": (t_td - START_TIME), "Contact": 1,
                                        "EdgeSeq": (2 * k) % 65536}),
        ]
        t_lo = t_td + t_stance[k]
        events += [
            (t_lo, "SIM_CONTACT_EDGE", {"EdgeTime": (t_lo - START_TIME), "Contact": 0,
                                        "EdgeSeq": (2 * k + 1) % 65536}),
            (t_lo + 0.0003, "PHASE_TIMING", {"TFlight": t_flight[k], "TStance": t_stance[k],
                                             "Stride": stride, "Flags": 0}),
            (t_lo + 0.0004, "APEX_ESTIMATE", {"Xdot": xdot[k] + est_noise[k, 0],
                                              "Y": y[k] + est_noise[k, 1],
                                              "Stride": stride, "Status": status}),
            (t_lo + 0.0005, "APEX_PREDICTION", {"XdotNext": xdot[k] + pred_noise[k, 0],
                                                "YNext": y[k] + pred_noise[k, 1],
                                                "Stride": stride, "Status": status}),
        ]
    end = t_lo + 0.1
    for n, t in enumerate(np.arange(START_TIME + 0.05, end, HEARTBEAT_PERIOD)):
        state = 1 if t < START_TIME + 0.5 else 2
        uptime = t - START_TIME
        events += [
            (t, "NODE_STATUS", {"Uptime": uptime, "ModelId": MODEL_ID, "BootId": BOOT_ID,
                                "State": state}),
            (t + 0.0001, "NODE_COUNTERS", {"CmdRejected": 0, "DebounceRejects": 0,
                                           "StuckSwitch": 0, "MissingEdges": 0,
                                           "OutOfRegion": int(out_of_region[: 1 + n // 5].sum())
                                           % 256,
                                           "RxUnknown": 0, "TxDropped": 0}),
            (t + 0.0002, "NODE_RX", {"RxLost": 0, "StepLimit": 0.0061}),
        ]
    for t, name, signals in sorted(events, key=lambda e: e[0]):
        b.add(t, name, signals)
    return b.out


def write_log(msgs: list[can.Message], path: Path) -> Path:
    """Write frames with the python-can writer for the suffix of ``path`` (as `slipsense log`)."""
    writer = can.Logger(path)
    try:
        for m in msgs:
            writer.on_message_received(m)
    finally:
        writer.stop()
    return path
