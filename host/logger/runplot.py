"""One figure per run: estimate against truth for x' and y, phase times, status flags.

Input is a decoded table (logger.decoder rows, or the CSV ``slipsense decode`` wrote). Estimates
(APEX_ESTIMATE) and truths (SIM_TRUTH_APEX) are matched by stride; the 8-bit Stride counters are
unwrapped first so runs longer than 256 strides still line up.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slipsense.host import protocol
from slipsense.host.logger.decoder import BASE_COLUMNS

STRIDE_PERIOD = 256  # Stride signals are 8 bits
STATUS_BITS = len(protocol.choices("APEX_ESTIMATE", "Status"))  # the bits the DBC names


def is_decoded_csv(path: Path) -> bool:
    with open(path, newline="") as f:
        header = f.readline().strip().split(",")
    return tuple(header[: len(BASE_COLUMNS)]) == BASE_COLUMNS


def read_decoded_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def frame_columns(rows: Iterable[Mapping[str, object]], frame: str,
                  signals: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Columns of one frame's rows as float arrays (FRAME.Signal values), plus ``t``."""
    picked = [r for r in rows if r["frame"] == frame]
    out = {"t": np.array([float(r["t"]) for r in picked])}  # type: ignore[arg-type]
    for s in signals:
        out[s] = np.array([float(r[f"{frame}.{s}"]) for r in picked])  # type: ignore[arg-type]
    return out


def unwrap_strides(strides: np.ndarray) -> np.ndarray:
    return np.unwrap(strides, period=STRIDE_PERIOD).astype(np.int64) if strides.size else strides


@dataclass
class RunSummary:
    strides: int
    xdot_rms: float
    y_rms: float
    flagged: int
    failures: int
    rejects: int

    def good(self) -> bool:
        return self.strides > 0 and self.failures == 0 and self.rejects == 0

    def text(self) -> str:
        verdict = "GOOD" if self.good() else "CHECK"
        return (f"{verdict}: {self.strides} strides matched, x' RMS error {self.xdot_rms:.4g}, "
                f"y RMS error {self.y_rms:.4g}, {self.flagged} flagged, {self.failures} sim "
                f"failures, {self.rejects} rejected frames")


def plot_run(rows: list[Mapping[str, object]], out: Path, title: str, rejects: int = 0
             ) -> RunSummary:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    est = frame_columns(rows, "APEX_ESTIMATE", ("Xdot", "Y", "Stride", "Status"))
    truth = frame_columns(rows, "SIM_TRUTH_APEX", ("Xdot", "Y", "Stride", "Failure"))
    timing = frame_columns(rows, "PHASE_TIMING", ("TFlight", "TStance", "Stride"))
    se, st = unwrap_strides(est["Stride"]), unwrap_strides(truth["Stride"])
    common, ie, it = np.intersect1d(se, st, return_indices=True)
    dx = est["Xdot"][ie] - truth["Xdot"][it]
    dy = est["Y"][ie] - truth["Y"][it]
    status = est["Status"].astype(np.int64)
    summary = RunSummary(
        strides=int(common.size),
        xdot_rms=float(np.sqrt(np.mean(dx**2))) if dx.size else float("nan"),
        y_rms=float(np.sqrt(np.mean(dy**2))) if dy.size else float("nan"),
        flagged=int(np.count_nonzero(status)),
        failures=int(np.count_nonzero(truth["Failure"])),
        rejects=rejects,
    )

    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True,
                           gridspec_kw={"height_ratios": [3, 3, 2, 1.4]})
    for a, sig, unit in ((ax[0], "Xdot", "x' (m/s)"), (ax[1], "Y", "apex y (m)")):
        a.plot(st, truth[sig], "-", color="0.3", lw=1.5, label="truth (SIM_TRUTH_APEX)")
        a.plot(se, est[sig], "o", ms=3.5, color="tab:blue", label="estimate (APEX_ESTIMATE)")
        a.set_ylabel(unit)
        a.legend(loc="best", fontsize=8)
        a.grid(alpha=0.3)
    ts = unwrap_strides(timing["Stride"])
    ax[2].plot(ts, timing["TFlight"], ".-", label="T flight")
    ax[2].plot(ts, timing["TStance"], ".-", label="T stance")
    ax[2].set_ylabel("time (s)")
    ax[2].legend(loc="best", fontsize=8)
    ax[2].grid(alpha=0.3)
    bits = (status[:, None] >> np.arange(STATUS_BITS)) & 1
    xs, ys = np.nonzero(bits)
    ax[3].scatter(se[xs], ys, marker="s", s=14, color="tab:red")
    fail = np.nonzero(truth["Failure"])[0]
    ax[3].scatter(st[fail], np.full(fail.size, STATUS_BITS), marker="x", color="k")
    ax[3].set_yticks(range(STATUS_BITS + 1),
                     [str(1 << b) for b in range(STATUS_BITS)] + ["sim fail"])
    ax[3].set_ylim(-0.5, STATUS_BITS + 0.5)
    ax[3].set_ylabel("Status bit\n(DBC comment)")
    ax[3].set_xlabel("stride")
    ax[3].grid(alpha=0.3)
    fig.suptitle(f"{title}\n{summary.text()}", fontsize=10,
                 color="darkgreen" if summary.good() else "darkred")
    fig.tight_layout()
    from slipsense.outputs import output_file

    with output_file(out, "wb") as f:
        fig.savefig(f, dpi=110, format=Path(out).suffix.lstrip(".") or "png")
    plt.close(fig)
    return summary
