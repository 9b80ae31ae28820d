"""Trajectory plot of one runner's rollout (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slipsense.hil_sim.slip.model import ApexState, SlipParams, TouchdownCommand
from slipsense.hil_sim.slip.reference import trajectory
from slipsense.hil_sim.slip.rollout import Rollout


def plot_rollout(params: SlipParams, ro: Rollout, path: Path, runner: int = 0,
                 setpoint: tuple[float, float] | None = None) -> None:
    """Body path (flight and stance, feet, ground) and the apex states per stride, to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_path, ax_apex) = plt.subplots(2, 1, figsize=(11, 6.5), height_ratios=(1.3, 1))
    n = ro.shape[1]
    done = np.isfinite(ro.t_fall[runner])
    for i in np.flatnonzero(done):
        cmd = TouchdownCommand(ro.phi_td[runner, i], ro.zeta_td[runner, i])
        apex = ApexState(ro.xdot[runner, i], ro.y[runner, i])
        _, x, y, st = trajectory(params, apex, cmd, ro.h[runner, i])
        x = x + ro.x_apex[runner, i]
        ax_path.plot(x[~st], y[~st], color="tab:blue", lw=1)
        ax_path.plot(x[st], y[st], color="tab:red", lw=1.5)
        foot = ro.x_foot[runner, i]
        if np.isfinite(foot):
            ax_path.plot([foot], [ro.h[runner, i]], "k^", ms=4)
    ax_path.axhline(0.0, color="0.4", lw=0.8)
    ax_path.set_xlabel("x / L")
    ax_path.set_ylabel("y / L")
    ax_path.set_title("body path: flight (blue), stance (red), feet (triangles)")
    ax_path.set_aspect("equal", adjustable="datalim")

    k = np.arange(n + 1)
    xd = np.append(ro.xdot[runner], ro.xdot_next[runner, -1])
    yy = np.append(ro.y[runner], ro.y_next[runner, -1])
    ax_apex.plot(k, xd, "o-", ms=3, label="apex x'")
    ax_apex.plot(k, yy, "s-", ms=3, label="apex y")
    if setpoint is not None:
        ax_apex.axhline(setpoint[0], color="tab:blue", ls=":", lw=1)
        ax_apex.axhline(setpoint[1], color="tab:orange", ls=":", lw=1)
    ax_apex.set_xlabel("apex index")
    ax_apex.legend(loc="best")
    ax_apex.grid(alpha=0.3)
    fig.tight_layout()
    from slipsense.outputs import output_file

    path.parent.mkdir(parents=True, exist_ok=True)
    with output_file(path, "wb") as f:
        fig.savefig(f, dpi=110, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
