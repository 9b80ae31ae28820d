"""A SIL recording holds exactly the frames the node and the robot sent, in every format; a
recorder that falls behind fails the run with a message naming the loss."""

from __future__ import annotations

import json
import random
import socket
import sys
import time
from pathlib import Path

import can
import pytest

from slipsense.hil_sim.sil.node import NODE_BINARY
from slipsense.hil_sim.sil.report import SilSummary
from slipsense.host.cli import main
from slipsense.host.logger import recorder
from slipsense.host.protocol import bus as bus_mod

GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"
FORMATS = (".mf4", ".blf", ".asc", ".log", ".csv")


def _spec() -> str:
    return f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"


@pytest.fixture(autouse=True)
def _node_built() -> None:
    if not NODE_BINARY.is_file():
        pytest.fail(f"{NODE_BINARY} is missing: run `make firmware-host` first")


@pytest.mark.parametrize("run", range(4))
@pytest.mark.parametrize("suffix", FORMATS)
def test_a_recording_holds_exactly_the_frames_sent(tmp_path: Path, suffix: str, run: int,
                                                   capsys):
    out, js = tmp_path / f"run{suffix}", tmp_path / "s.json"
    rc = main(["sil", "--bus", _spec(), "--strides", "30", "--quiet", "--record", str(out),
               "--json", str(js)])
    summary = json.loads(js.read_text())
    assert rc == 0, capsys.readouterr().out
    expected = summary["node_frames_sent"] + sum(summary["frames_sent"].values())
    assert summary["recording_expected"] == expected
    assert sum(1 for _ in can.LogReader(out)) == summary["recording_frames"] == expected
    assert summary["node_rx_lost"] == summary["robot_kernel_dropped"] == 0


class _LaggingReceiver(recorder._Receiver):
    """A recorder's receiving thread that cannot keep up: its socket's queue (cut to the
    kernel's smallest, far below the deep one the bus asks for) overflows."""

    def run(self) -> None:
        sock = bus_mod._receive_socket(self.bus)
        assert sock is not None
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        time.sleep(1.0)  # the lockstep run bursts thousands of frames meanwhile
        super().run()


def test_a_recorder_that_falls_behind_fails_the_run_naming_the_loss(tmp_path, monkeypatch,
                                                                  capsys):
    monkeypatch.setattr(recorder, "_Receiver", _LaggingReceiver)  # the recorder is forked
    out, js = tmp_path / "run.blf", tmp_path / "s.json"
    rc = main(["sil", "--bus", _spec(), "--strides", "100", "--quiet", "--record", str(out),
               "--json", str(js)])
    stdout = capsys.readouterr().out
    summary = json.loads(js.read_text())
    assert rc == 1, stdout
    lost = summary["recording_expected"] - summary["recording_frames"]
    assert lost > 0 and summary["recorder_kernel_dropped"] == lost
    assert (f"the recording holds {summary['recording_frames']} of the "
            f"{summary['recording_expected']} frames sent ({lost} lost") in stdout
    assert sum(1 for _ in can.LogReader(out)) == summary["recording_frames"]


def _summary(**bus: int | None) -> SilSummary:
    """A run that is OK in every respect but its bus accounting."""
    return SilSummary(
        scenario="s", bus="b", clock="lockstep", mode="estimate", strides_planned=10,
        strides_run=10, wall_s=1.0, strides_per_s=10.0, failure="", estimates=10,
        est_xdot_rms=0.0, est_xdot_max=0.0, est_y_rms=0.0, est_y_max=0.0, pred_xdot_rms=0.0,
        pred_y_rms=0.0, final_xdot=0.0, final_y=0.0, final_distance=0.0, converged=True,
        converged_at=0, controlled_on={"prediction": 10}, frames_sent={"LEG_COMMAND": 10},
        frames_received={}, lost=0, duplicated=0, out_of_order=0, rejected={},
        missing_responses=0, stale_frames=0, injected={}, boot_ids=[1], model_ids=[1],
        second_node=False, node_lost=None, node_counters={}, flagged_estimates=0, **bus)


@pytest.mark.parametrize(("bus", "problem"), [
    ({}, None),
    ({"recording_frames": 30, "recording_expected": 30, "recorder_kernel_dropped": 0}, None),
    ({"recording_frames": 30, "recording_expected": None}, None),  # no node: not compared
    ({"recording_frames": 28, "recording_expected": 30}, "holds 28 of the 30 frames sent (2 lost)"),
    ({"recording_frames": 31, "recording_expected": 30}, "1 more than sent: another sender"),
    ({"recording_frames": 30, "recording_expected": None, "recorder_kernel_dropped": 4},
     "the kernel dropped 4 frames before the recorder read them"),
    ({"node_rx_lost": 3}, "the node lost 3 frames before reading them"),
    ({"robot_kernel_dropped": 5}, "the kernel dropped 5 frames before the robot read them"),
])
def test_the_verdict_names_every_bus_loss(bus, problem):
    summary = _summary(**bus)
    problems = summary.problems()
    if problem is None:
        assert problems == [] and summary.ok
    else:
        assert len(problems) == 1 and problem in problems[0] and not summary.ok


def test_a_lockstep_recording_replays_at_the_runs_simulated_speed(tmp_path, monkeypatch, capsys):
    import can.player

    out, strides = tmp_path / "run.blf", tmp_path / "strides.csv"
    assert main(["sil", "--bus", _spec(), "--strides", "8", "--quiet", "--record", str(out),
                 "--strides-csv", str(strides)]) == 0, capsys.readouterr().out
    stamps = [m.timestamp for m in can.LogReader(out)]
    span = stamps[-1] - stamps[0]
    last_liftoff_s = int(strides.read_text().splitlines()[-1].split(",")[10]) * 1e-6
    start_s = 1.0  # the default scenario's clock.start_s: the first SIM_CLOCK
    assert abs(span - (last_liftoff_s - start_s)) < 0.15  # simulated, not wall-clock, seconds
    monkeypatch.setattr(sys, "argv", ["can.player", "-i", "virtual", "-c", f"replay-{_spec()}",
                                      str(out)])
    t0 = time.monotonic()
    can.player.main()
    replay_s = time.monotonic() - t0
    assert abs(replay_s - span) <= 0.05 * span, (replay_s, span)


def test_a_wall_clock_recording_is_squashed(tmp_path, capsys):
    out, strides = tmp_path / "run.blf", tmp_path / "strides.csv"
    assert main(["sil", "--bus", _spec(), "--strides", "8", "--quiet", "--record", str(out),
                 "--record-clock", "wall", "--strides-csv", str(strides)]) == 0, \
        capsys.readouterr().out
    stamps = [m.timestamp for m in can.LogReader(out)]
    simulated_s = int(strides.read_text().splitlines()[-1].split(",")[10]) * 1e-6 - 1.0
    assert stamps[-1] - stamps[0] < 0.5 * simulated_s  # lockstep runs faster than real time


def test_decoding_a_recording_tells_the_leg_as_the_run_did(tmp_path, capsys):
    from slipsense.hil_sim.sil.scenario import SCENARIO_DIR

    out, js = tmp_path / "run.log", tmp_path / "s.json"
    rc = main(["sil", "--bus", _spec(), "--scenario", str(SCENARIO_DIR / "leg_mismatch.toml"),
               "--quiet", "--record", str(out), "--json", str(js)])
    summary = json.loads(js.read_text())
    assert rc == 1 and "the robot does not run like the model's leg" in summary["problems"]
    capsys.readouterr()
    assert main(["decode", str(out), "--out", str(tmp_path / "run.csv")]) == 0
    err = capsys.readouterr().err
    median = summary["dynamics_median"] * summary["speed_scale"]
    assert (f"dynamics check (shipped robot default): x' estimate less the previous stride's "
            f"prediction of it: median {median:+.4f} m/s over {summary['dynamics_pairs']} "
            "consecutive unflagged pairs") in err, err
    assert "do not run like the model's leg" in err
