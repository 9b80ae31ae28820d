"""The live view: what it shows for a synthetic run, bad frames and counter gaps included."""

from __future__ import annotations

import io
import re

import can

from slipsense.host.logger.live import LiveScreen, LiveView
from slipsense.host.logger.synthetic import BOOT_ID, MODEL_ID, START_TIME, synthetic_run


def _feed(view: LiveView, msgs: list[can.Message]) -> float:
    view.started = msgs[0].timestamp - START_TIME
    for m in msgs:
        view.update(m, now=m.timestamp - START_TIME)
    return msgs[-1].timestamp - START_TIME


def test_live_view_shows_node_rates_and_signals():
    msgs = synthetic_run(40)
    view = LiveView()
    now = _feed(view, msgs)
    screen = view.render(now)
    last_beat = max(m.timestamp for m in msgs if m.arbitration_id == 0x300) - START_TIME
    shown = re.search(r"node: running, uptime ([0-9.]+) s", screen)
    assert shown and abs(float(shown.group(1)) - last_beat) <= 0.06  # shown to 0.1 s
    assert f"model id 0x{MODEL_ID:04X}, boot id {BOOT_ID}" in screen
    assert "errors: none" in screen and "counter gaps: 0 lost, 0 duplicated" in screen
    # NODE_STATUS is a 10 Hz heartbeat; a stride takes about 0.57 s here.
    status_line = next(ln for ln in screen.splitlines() if ln.startswith("NODE_STATUS"))
    assert abs(float(status_line.split()[1].removesuffix("/s")) - 10.0) <= 0.6
    est_line = next(ln for ln in screen.splitlines() if ln.startswith("APEX_ESTIMATE"))
    assert abs(float(est_line.split()[1].removesuffix("/s")) - 1 / 0.57) < 0.5
    assert "Stride=40" in est_line and "Counter" not in est_line


def test_live_view_counts_errors_and_gaps():
    msgs = synthetic_run(10)
    t = msgs[50].timestamp
    msgs.insert(51, can.Message(timestamp=t, arbitration_id=0x555, data=bytes(8),
                                is_extended_id=False))
    est = [i for i, m in enumerate(msgs) if m.arbitration_id == 0x180]
    del msgs[est[4]]
    view = LiveView()
    screen = view.render(_feed(view, msgs))
    assert "unknown_id 1" in screen and "counter_gap 1" in screen
    assert "counter gaps: 1 lost" in screen


def test_screen_refresh_is_rate_limited():
    out = io.StringIO()
    screen = LiveScreen(LiveView(), stream=out)
    for _ in range(50):
        screen.tick()
    assert out.getvalue().count("\x1b[2J") == 1
    assert "node: no NODE_STATUS heard yet" in out.getvalue()


def test_cli_live_watch_only_draws_the_screen(capsys):
    import threading
    import time
    import uuid

    from slipsense.host.cli import main
    from slipsense.host.protocol import bus

    spec = f"virtual:{uuid.uuid4()}"
    msgs = synthetic_run(3)
    stop = threading.Event()

    def send() -> None:  # repeats the run until the watcher is done (it may join late)
        with bus.open_bus(spec) as tx:
            while not stop.is_set():
                for m in msgs:
                    tx.send(m)
                time.sleep(0.01)

    t = threading.Thread(target=send)
    t.start()
    try:
        assert main(["log", "--bus", spec, "--live", "--duration", "0.8"]) == 0
    finally:
        stop.set()
        t.join()
    captured = capsys.readouterr()
    screens = captured.out.split("\x1b[H\x1b[2J")[1:]
    assert 2 <= len(screens) <= 5  # 4 Hz for 0.8 s
    assert f"model id 0x{MODEL_ID:04X}" in screens[-1] and "\nAPEX_ESTIMATE " in screens[-1]
    assert "stopped by duration" in captured.err


def _answers(strides: int, offset_m_s: float, robot_hash: int) -> list[can.Message]:
    """The node's answers on a leg whose every estimate lies offset_m_s from the previous
    stride's prediction, and its NODE_IDENTITY."""
    from slipsense.host import protocol

    msgs, t = [], 10.0
    for s in range(strides):
        for name, signals in (("APEX_ESTIMATE", {"Xdot": 5.0 + offset_m_s, "Y": 1.3, "Stride": s,
                                                 "Status": 0}),
                              ("APEX_PREDICTION", {"XdotNext": 5.0, "YNext": 1.3, "Stride": s,
                                                   "Status": 0})):
            frame = protocol.message(name)
            msgs.append(can.Message(timestamp=t, arbitration_id=frame.frame_id,
                                    data=protocol.encode(name, signals, counter=s),
                                    is_extended_id=False))
        t += 0.5
    ident = protocol.message("NODE_IDENTITY")
    msgs.append(can.Message(timestamp=t, arbitration_id=ident.frame_id, is_extended_id=False,
                            data=protocol.encode("NODE_IDENTITY", {
                                "ModelId": MODEL_ID, "RobotHash": robot_hash, "FwMajor": 0,
                                "FwMinor": 1, "FwPatch": 0, "Counter": 0})))
    return msgs


def test_live_view_tells_a_leg_unlike_the_models():
    from slipsense.hil_sim.slip.robotfile import DEFAULT_ROBOT, load_robot

    default = load_robot(DEFAULT_ROBOT).robot.robot_hash()
    for offset, verdict in ((-0.05, "do not run like the model's leg"),
                            (0.0, "the strides run like the model's leg")):
        view = LiveView()
        for m in _answers(40, offset, default):
            view.update(m, now=m.timestamp)
        line = next(ln for ln in view.render(30.0).splitlines() if "dynamics check" in ln)
        assert line.startswith("dynamics check (shipped robot default): ") and verdict in line
        assert "over 39 consecutive unflagged pairs" in line
    view = LiveView()
    for m in _answers(40, -0.05, 0x1234):
        view.update(m, now=m.timestamp)
    assert "no verdict: the node's robot 0x1234 is no shipped robot" in view.render(30.0)
