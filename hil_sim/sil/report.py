"""Summary of a SIL run: estimate error, convergence, frame counts, lost frames, node health."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slipsense.hil_sim.sil.robot import SilRun
from slipsense.hil_sim.slip.model import Failure
from slipsense.host import protocol
from slipsense.host.logger.dynamics import xdot_innovations
from slipsense.model_export.estimator.dynamics import DynamicsCheck, dynamics_check

# An honest verdict (docs/sil.md): the node's predictions steer at least MIN_STEERED of the
# strides after warm-up, and the estimate's RMS error stays within ERROR_BOUND (non-dimensional:
# 0.063 m/s and 0.02 m for L = 1 m), besides convergence and a healthy bus.
MIN_STEERED = 0.95
ERROR_BOUND = 0.02
# control sources that are the node's answers: its prediction, or the stride filter's made from
# its estimate
STEERED_BY_NODE = ("prediction", "filtered")


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v**2))) if v.size else math.nan


def _max(v: np.ndarray) -> float:
    return float(np.max(np.abs(v))) if v.size else math.nan


@dataclass(frozen=True)
class FrameAccount:
    """What each participant says it put on or lost off the bus (None: it did not say), so a run
    can check its recording holds exactly the frames sent."""

    node_sent: int | None = None  # from the node's stop line
    node_rx_lost: int | None = None  # its stop line, else its last NODE_RX.RxLost
    robot_kernel_dropped: int | None = None
    recorded: int | None = None  # frames the recorder wrote
    recorder_kernel_dropped: int | None = None


@dataclass
class SilSummary:
    scenario: str
    bus: str
    clock: str
    mode: str
    strides_planned: int
    strides_run: int
    wall_s: float
    strides_per_s: float
    failure: str  # the simulator's failure word, "" if none
    # estimate of apex i vs the true apex i (SI units: m/s, m)
    estimates: int
    est_xdot_rms: float
    est_xdot_max: float
    est_y_rms: float
    est_y_max: float
    # prediction of apex i+1 vs the true apex i+1
    pred_xdot_rms: float
    pred_y_rms: float
    # convergence of the true apex to the set-point (non-dimensional)
    final_xdot: float
    final_y: float
    final_distance: float
    converged: bool
    converged_at: int | None  # first stride from which the apex stays within tolerance
    controlled_on: dict[str, int]
    # frames and link
    frames_sent: dict[str, int]
    frames_received: dict[str, int]
    lost: int
    duplicated: int
    out_of_order: int
    rejected: dict[str, int]
    missing_responses: int
    stale_frames: int
    injected: dict[str, int]
    # node
    boot_ids: list[int]
    model_ids: list[int]
    second_node: bool
    node_lost: str | None
    node_counters: dict[str, int]
    flagged_estimates: int
    # self-calibration: the node's last TIMING_BIAS against the scenario's switch (ms)
    true_timing_bias_ms: float = 0.0
    node_timing_bias_ms: float = math.nan
    node_timing_bias_std_ms: float = math.nan
    node_timing_bias_state: str = "none heard"
    node_timing_bias_strides: int = 0
    node_timing_bias_implausible: bool = False  # TIMING_BIAS.Implausible: below the model's floor
    node_step_limit_m: float | None = None  # its last NODE_RX.StepLimit; 0: no two-window check
    # the dynamics check (estimator.dynamics) on the node's answers, non-dimensional
    dynamics_median: float = 0.0
    dynamics_bound: float = 0.0
    dynamics_pairs: int = 0
    speed_scale: float = 1.0  # sqrt(g L), m/s per non-dimensional speed
    length_scale: float = 1.0  # L, m
    # bus accounting (FrameAccount; recording_expected: node and robot frames sent, when known)
    node_frames_sent: int | None = None
    node_rx_lost: int | None = None
    robot_kernel_dropped: int | None = None
    recording_frames: int | None = None
    recording_expected: int | None = None
    recorder_kernel_dropped: int | None = None
    # what the node said it runs (its last NODE_IDENTITY), and the run's robot
    node_robot_hash: int | None = None
    node_firmware: str = ""
    robot_hash: int = 0
    # the controller's stride filter (None: off) and its apex i against the true apex i (m/s, m)
    filter_process_std: float | None = None
    filtered_xdot_rms: float = math.nan
    filtered_y_rms: float = math.nan
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def steered_fraction(self) -> float:
        """Of the strides after the warm-up, the share the node's predictions steered (1.0 in
        truth mode, where the controller is meant to use the true state)."""
        if self.mode == "truth":
            return 1.0
        after = self.strides_run - self.controlled_on.get("warmup", 0)
        steered = sum(self.controlled_on.get(k, 0) for k in STEERED_BY_NODE)
        return steered / after if after > 0 else 0.0

    @property
    def fallbacks(self) -> int:
        """Strides after the warm-up the controller could not steer by a fresh prediction: the
        answer was lost, made with a stale command, or unusable."""
        return sum(v for k, v in self.controlled_on.items()
                   if k not in (*STEERED_BY_NODE, "warmup", "truth"))

    @property
    def dynamics(self) -> DynamicsCheck:
        """Whether the robot runs like the model's leg, from the node's x' estimates against its
        previous predictions."""
        return DynamicsCheck(self.dynamics_median, self.dynamics_bound, self.dynamics_pairs)

    @property
    def error_within_bound(self) -> bool:
        """Estimate RMS within ERROR_BOUND (non-dimensional) in x' and y."""
        return (self.estimates > 0 and self.est_xdot_rms <= ERROR_BOUND * self.speed_scale
                and self.est_y_rms <= ERROR_BOUND * self.length_scale)

    def _identity_text(self) -> str:
        if self.node_robot_hash is None:
            return "no NODE_IDENTITY heard"
        return (f"model made for robot 0x{self.node_robot_hash:04x} (this run's robot "
                f"0x{self.robot_hash:04x}), firmware {self.node_firmware}")

    def _steered_by(self) -> str:
        return ("the node's predictions" if self.filter_process_std is None
                else "the node's estimates, through the stride filter,")

    def problems(self) -> list[str]:
        """Why the run is not OK, one phrase each (empty when it is)."""
        checks = [
            (self.converged, "not converged"),
            (not self.failure, f"simulator failure {self.failure}"),
            (self.node_lost is None, "node lost"),
            (not self.second_node, "a second node on the bus"),
            (self.missing_responses == 0, f"{self.missing_responses} liftoffs unanswered"),
            (self.steered_fraction >= MIN_STEERED,
             f"{self._steered_by()} steered {100 * self.steered_fraction:.0f}% of the strides "
             f"after warm-up (at least {100 * MIN_STEERED:.0f}% needed)"),
            (self.fallbacks == 0, f"{self.fallbacks} strides on a fallback after warm-up"),
            (self.error_within_bound,
             f"estimate error beyond the bound ({ERROR_BOUND} non-dimensional RMS: "
             f"{ERROR_BOUND * self.speed_scale:.3f} m/s, {ERROR_BOUND * self.length_scale:.3f} m)"),
            (not self.node_rx_lost,
             f"the node lost {self.node_rx_lost} frames before reading them (its receive "
             "queue was full)"),
            (not self.robot_kernel_dropped,
             f"the kernel dropped {self.robot_kernel_dropped} frames before the robot read them"),
            (self.recording_complete, self._recording_gap()),
            (not self.dynamics.mismatch, "the robot does not run like the model's leg"),
        ]
        return [why for good, why in checks if not good]

    @property
    def recording_complete(self) -> bool:
        """No recording, or one that holds exactly the frames the node and the robot sent (when
        the node's count is known) and nothing the kernel dropped."""
        if self.recording_frames is None:
            return True
        expected = self.recording_expected
        counted = expected is None or self.recording_frames == expected
        return counted and not self.recorder_kernel_dropped

    def _recording_gap(self) -> str:
        if self.recording_expected is not None and self.recording_frames != self.recording_expected:
            missing = (self.recording_expected or 0) - (self.recording_frames or 0)
            what = (f"{missing} lost" if missing > 0
                    else f"{-missing} more than sent: another sender")
            why = (f", the kernel dropped {self.recorder_kernel_dropped} before the recorder read "
                   "them" if self.recorder_kernel_dropped else "")
            return (f"the recording holds {self.recording_frames} of the {self.recording_expected} "
                    f"frames sent ({what}{why})")
        return (f"the kernel dropped {self.recorder_kernel_dropped} frames before the recorder "
                "read them")

    def accounting_text(self) -> str:
        def count(n: int | None, what: str) -> str:
            return f"{what} not counted" if n is None else f"{n} {what}"
        robot_sent = sum(self.frames_sent.values())
        text = (f"bus accounting: node sent {count(self.node_frames_sent, 'frames')} "
                f"({count(self.node_rx_lost, 'lost before it read them')}), robot sent "
                f"{robot_sent} ({count(self.robot_kernel_dropped, 'dropped by its kernel')})")
        if self.recording_frames is not None:
            expected = ("?" if self.recording_expected is None else str(self.recording_expected))
            text += (f", recording {self.recording_frames} of {expected} "
                     f"({count(self.recorder_kernel_dropped, 'dropped by its kernel')})")
        return text

    @property
    def ok(self) -> bool:
        """A run that shows what the SIL must show: the estimator steered, its error within the
        bound, converged, every liftoff answered, one node, alive (docs/sil.md)."""
        return not self.problems()

    def to_json(self, path: Path) -> None:
        from slipsense.outputs import write_text

        path.parent.mkdir(parents=True, exist_ok=True)
        verdict = {"ok": self.ok, "problems": self.problems(),
                   "steered_fraction": self.steered_fraction, "fallbacks": self.fallbacks}
        write_text(path, json.dumps({**asdict(self), **verdict}, indent=2, sort_keys=True) + "\n")

    def text(self) -> str:
        sent = ", ".join(f"{k} {v}" for k, v in sorted(self.frames_sent.items()))
        recv = ", ".join(f"{k} {v}" for k, v in sorted(self.frames_received.items()))
        rej = ", ".join(f"{k} {v}" for k, v in sorted(self.rejected.items()) if v) or "none"
        conv = (f"converged at stride {self.converged_at}" if self.converged
                else "NOT converged")
        lines = [
            f"scenario {self.scenario} on {self.bus} ({self.clock}, controller on {self.mode}"
            + ("" if self.filter_process_std is None else
               f" through the stride filter, process std {self.filter_process_std:g}") + "): "
            f"{self.strides_run}/{self.strides_planned} strides in {self.wall_s:.2f} s "
            f"({self.strides_per_s:.0f} strides/s)",
            f"estimate error over {self.estimates} strides: x' RMS {self.est_xdot_rms:.4f} m/s "
            f"(max {self.est_xdot_max:.4f}), y RMS {self.est_y_rms:.4f} m (max "
            f"{self.est_y_max:.4f}); prediction RMS x' {self.pred_xdot_rms:.4f} m/s, "
            f"y {self.pred_y_rms:.4f} m"
            + ("" if self.filter_process_std is None else
               f"; the stride filter's apex RMS x' {self.filtered_xdot_rms:.4f} m/s, "
               f"y {self.filtered_y_rms:.4f} m"),
            f"convergence (non-dimensional): final apex x' = {self.final_xdot:.4f}, "
            f"y = {self.final_y:.4f} (distance {self.final_distance:.4f} to the set-point), "
            f"{conv}; commands from "
            + ", ".join(f"{k} {v}" for k, v in sorted(self.controlled_on.items())),
            f"frames sent: {sent}",
            f"frames received: {recv}",
            f"lost frames {self.lost}, duplicated {self.duplicated}, out of order "
            f"{self.out_of_order}, rejected: {rej}; missing responses {self.missing_responses}, "
            f"stale {self.stale_frames}"
            + (f"; injected {self.injected}" if any(self.injected.values()) else ""),
            f"node: boot id(s) {self.boot_ids}, model id(s) "
            f"{[f'0x{m:04x}' for m in self.model_ids]}, {self._identity_text()}, "
            f"{self.flagged_estimates} estimates with status flags, counters "
            f"{self.node_counters or 'none heard'}",
            self.accounting_text(),
        ]
        lines.append(
            f"self-calibration ({self.node_timing_bias_state}, {self.node_timing_bias_strides} "
            f"strides averaged): the node's timing-bias sum {self.node_timing_bias_ms:.3f} ms "
            f"(+- {self.node_timing_bias_std_ms:.3f}), the switch's true sum "
            f"{self.true_timing_bias_ms:.3f} ms"
            + (", implausible: below the floor" if self.node_timing_bias_implausible else ""))
        if self.node_step_limit_m:
            mm = 1000 * self.node_step_limit_m
            lines.append(
                f"terrain-step check: the node's two-window limit {mm:.1f} mm (NODE_RX.StepLimit; "
                "learned from this run's switch between the model's floor and its card's limit)")
        lines.append("dynamics check: " + self.dynamics.describe(self.speed_scale, "m/s"))
        if self.second_node:
            lines.append(f"SECOND NODE on the bus: BootIds {self.boot_ids}")
        if self.node_lost:
            lines.append(f"NODE LOST: {self.node_lost}")
        if self.failure:
            lines.append(f"SIMULATOR FAILURE: {self.failure}")
        if self.mode != "truth":
            lines.append(
                f"steering: {self._steered_by()} steered {100 * self.steered_fraction:.1f}% of "
                f"the strides after warm-up, {self.fallbacks} fallback(s)")
        problems = self.problems()
        lines.append("result: " + ("OK" if not problems else "CHECK: " + "; ".join(problems)))
        return "\n".join(lines)


def summarize(run: SilRun, account: FrameAccount | None = None) -> SilSummary:
    """The run's summary; `account` adds the bus accounting (node, robot, recorder counts)."""
    account = account or FrameAccount()
    robot_sent = sum(run.sent.values())
    expected = None if account.node_sent is None else account.node_sent + robot_sent
    scn = run.scenario
    recs = run.records
    L = scn.robot.leg_length_m
    v = math.sqrt(scn.robot.gravity * L)
    xd = np.array([r.xdot for r in recs]) * v
    yd = np.array([r.y for r in recs]) * L
    est_x = np.array([r.est("APEX_ESTIMATE", "Xdot") for r in recs])
    est_y = np.array([r.est("APEX_ESTIMATE", "Y") for r in recs])
    have = np.isfinite(est_x)
    pr_x = np.array([r.est("APEX_PREDICTION", "XdotNext") for r in recs])[:-1]
    pr_y = np.array([r.est("APEX_PREDICTION", "YNext") for r in recs])[:-1]
    have_p = np.isfinite(pr_x)
    dx_p = (pr_x - xd[1:])[have_p]
    dy_p = (pr_y - yd[1:])[have_p]
    filt = [(r.filtered[0] * v - r.xdot * v, r.filtered[1] * L - r.y * L)
            for r in recs if r.filtered is not None]
    filt_err = np.array(filt).reshape(-1, 2)
    fail = next((Failure(r.failure).word for r in recs if r.failure), "")
    ok_recs = [r for r in recs if not r.failure]
    dist = np.array([math.hypot(r.xdot - scn.setpoint.xdot, r.y - scn.setpoint.y)
                     for r in ok_recs])
    inside = dist <= scn.tolerance
    converged_at = None
    if inside.size and inside[-1]:
        outside = np.flatnonzero(~inside)
        converged_at = int(outside[-1] + 1) if outside.size else 0
    finished = len(ok_recs) == scn.strides and run.node_lost is None
    final = ok_recs[-1] if ok_recs else None
    sources: dict[str, int] = {}
    for r in recs:
        sources[r.control_source] = sources.get(r.control_source, 0) + 1
    w = run.watch
    status = [r.response["APEX_ESTIMATE"].raw["Status"] for r in recs
              if "APEX_ESTIMATE" in r.response]
    dynamics = _dynamics(recs, v)
    return SilSummary(
        scenario=scn.name, bus=run.bus, clock=scn.clock_mode, mode=scn.mode,
        strides_planned=scn.strides, strides_run=len(recs), wall_s=run.wall_s,
        strides_per_s=len(recs) / run.wall_s if run.wall_s > 0 else math.nan,
        failure=fail,
        estimates=int(have.sum()),
        est_xdot_rms=_rms((est_x - xd)[have]), est_xdot_max=_max((est_x - xd)[have]),
        est_y_rms=_rms((est_y - yd)[have]), est_y_max=_max((est_y - yd)[have]),
        pred_xdot_rms=_rms(dx_p), pred_y_rms=_rms(dy_p),
        final_xdot=final.xdot if final else math.nan, final_y=final.y if final else math.nan,
        final_distance=float(dist[-1]) if dist.size else math.nan,
        converged=bool(finished and converged_at is not None), converged_at=converged_at,
        controlled_on=sources,
        frames_sent=dict(run.sent), frames_received=dict(w.received),
        lost=w.checker.gaps.lost, duplicated=w.checker.gaps.duplicated,
        out_of_order=w.checker.gaps.out_of_order,
        rejected={**{k: v for k, v in w.checker.counts.items() if k != "counter_gap"},
                  **({"malformed_datagram": w.malformed} if w.malformed else {})},
        missing_responses=run.missing_responses, stale_frames=run.stale_frames,
        injected=asdict(run.injector.counts),
        boot_ids=list(w.boot_ids), model_ids=sorted(w.model_ids), second_node=w.second_node,
        node_robot_hash=None if w.identity is None else w.identity[1],
        node_firmware="" if w.identity is None else w.identity[2],
        robot_hash=run.scenario.robot.robot_hash(),
        node_lost=run.node_lost, node_counters=dict(w.last_counters),
        flagged_estimates=sum(1 for s in status if s),
        node_step_limit_m=w.last_step_limit_m,
        dynamics_median=dynamics.median, dynamics_bound=dynamics.bound,
        dynamics_pairs=dynamics.pairs,
        **_timing_bias(run),
        filter_process_std=(None if scn.stride_filter is None or scn.mode == "truth"
                            else scn.stride_filter.process_std),
        filtered_xdot_rms=_rms(filt_err[:, 0]), filtered_y_rms=_rms(filt_err[:, 1]),
        speed_scale=v, length_scale=L,
        node_frames_sent=account.node_sent, node_rx_lost=account.node_rx_lost,
        robot_kernel_dropped=account.robot_kernel_dropped,
        recording_frames=account.recorded, recording_expected=expected,
        recorder_kernel_dropped=account.recorder_kernel_dropped,
    )


def _dynamics(recs: list, speed_scale: float) -> DynamicsCheck:
    """The dynamics check on the node's answers, paired stride by stride as a decoded recording
    of the run is (host.logger.dynamics)."""
    rows = [{"frame": name, **{f"{name}.{k}": v for k, v in r.response[name].phys.items()}}
            for r in recs for name in ("APEX_ESTIMATE", "APEX_PREDICTION") if name in r.response]
    d, clean = xdot_innovations(rows)
    return dynamics_check(d / speed_scale, clean)


def _timing_bias(run: SilRun) -> dict[str, Any]:
    """The summary's self-calibration fields: the scenario's true bias sum (touchdown lateness
    plus liftoff earliness) and what the node last reported."""
    sensor = run.scenario.sensor
    fields: dict[str, Any] = {"true_timing_bias_ms": 1e3 * (sensor.bias_td_s - sensor.bias_lo_s)}
    rec = run.watch.last_timing_bias
    if rec is not None:
        std_unknown = rec.raw["BiasStd"] == 0xFFFF
        fields.update(
            node_timing_bias_ms=1e3 * rec.phys["BiasSum"],
            node_timing_bias_std_ms=math.inf if std_unknown else 1e3 * rec.phys["BiasStd"],
            node_timing_bias_state=next(
                (k for k, v in protocol.choices("TIMING_BIAS", "State").items()
                 if v == rec.raw["State"]), str(rec.raw["State"])),
            node_timing_bias_strides=rec.raw["Strides"],
            node_timing_bias_implausible=rec.raw["Implausible"]
            == protocol.choices("TIMING_BIAS", "Implausible")["below_floor"],
        )
    return fields


STRIDE_COLUMNS = (
    "stride", "xdot", "y", "h", "control_source", "phi_td", "zeta_td", "phi_raw", "leg_raw",
    "t_td_us", "t_lo_us", "failure", "est_xdot", "est_y", "pred_xdot_next", "pred_y_next",
    "status", "t_flight", "t_stance", "estimate_hex", "prediction_hex", "timing_hex",
    "filtered_xdot", "filtered_y",
)


def write_strides_csv(run: SilRun, path: Path) -> None:
    """One row per stride: the truth (non-dimensional), the command, the edges sent, and the
    node's answer in SI units and as the raw frame bytes (comparable across buses), and the
    stride filter's apex in SI units when the run had one."""
    from slipsense.outputs import output_file

    L = run.scenario.robot.leg_length_m
    v = math.sqrt(run.scenario.robot.gravity * L)
    path.parent.mkdir(parents=True, exist_ok=True)
    with output_file(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(STRIDE_COLUMNS)
        for r in run.records:
            resp = r.response

            def hexdata(name: str, resp=resp) -> str:
                return resp[name].data.hex() if name in resp else ""

            status = resp["APEX_ESTIMATE"].raw["Status"] if "APEX_ESTIMATE" in resp else ""
            w.writerow([
                r.index, f"{r.xdot:.12g}", f"{r.y:.12g}", f"{r.h:.12g}", r.control_source,
                f"{r.phi_td:.12g}", f"{r.zeta_td:.12g}", r.cmd_raw[0], r.cmd_raw[1], r.t_td_us,
                r.t_lo_us, Failure(r.failure).word,
                *(f"{v:.6g}" if math.isfinite(v) else "" for v in (
                    r.est("APEX_ESTIMATE", "Xdot"), r.est("APEX_ESTIMATE", "Y"),
                    r.est("APEX_PREDICTION", "XdotNext"), r.est("APEX_PREDICTION", "YNext"))),
                status,
                *(f"{v:.6f}" if math.isfinite(v) else "" for v in (
                    r.est("PHASE_TIMING", "TFlight"), r.est("PHASE_TIMING", "TStance"))),
                hexdata("APEX_ESTIMATE"), hexdata("APEX_PREDICTION"), hexdata("PHASE_TIMING"),
                *(("", "") if r.filtered is None else
                  (f"{r.filtered[0] * v:.6g}", f"{r.filtered[1] * L:.6g}")),
            ])
