"""What every evaluation shares: the report context, result rows, measuring a rollout through the
contact switch, steady (dead-beat) gaits and figure output."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from slipsense.hil_sim.slip.controller import TEST_POINT  # noqa: F401 (the report's set-point)
from slipsense.model_export.estimator.features import feature_matrix, window_features

if TYPE_CHECKING:
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.hil_sim.slip.rollout import Rollout
    from slipsense.hil_sim.slip.sensor import SensorModel

# The paper's test point and the controller's set-point.


class Estimator(Protocol):
    """What the report needs of a model: its ordered inputs and predict (N, n_in) -> (N, 4)."""

    @property
    def inputs(self) -> tuple[str, ...]: ...

    def predict(self, X: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Row:
    """One line of the results table: our figure beside the paper's."""

    evaluation: str
    quantity: str
    ours: str
    paper: str
    figure: str = ""


@dataclass
class Section:
    """One evaluation's output: table rows, figures and markdown for docs/results.md."""

    key: str
    title: str
    rows: list[Row] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    text: str = ""
    data: dict[str, Any] = field(default_factory=dict)  # raw numbers, for the tests


@dataclass
class Context:
    """Everything an evaluation needs; quick selects the coarse settings of the tests."""

    params: SlipParams
    models: dict[str, Estimator]  # "history" and "four_input"
    model_names: dict[str, str]
    state_range: dict[str, list[float]]  # {"xdot": [lo, hi], "y": [lo, hi]}
    typical: SensorModel
    figures_dir: Path
    quick: bool = False
    seed: int = 0
    wide: Estimator | None = None  # the training-range ablation's model (report.wide)
    terrain: Any = None  # the history model's terrain network (estimator.terrain), if it has one

    def figure_path(self, name: str) -> Path:
        self.figures_dir.mkdir(parents=True, exist_ok=True)
        return self.figures_dir / f"{name}.png"


def measured_features(
    ro: Rollout, i: int, sensor: SensorModel | None = None
) -> dict[str, np.ndarray]:
    """Every feature of stride i >= 1 of a rollout, its edges measured through `sensor`."""
    if i < 1:
        raise ValueError("stride 0 has no measured flight (T_f,0 is undefined)")
    t_td, t_lo = (ro.t_td, ro.t_lo) if sensor is None else sensor.edge_times(ro)
    w = slice(i - 1, i + 1)
    return window_features(t_td[:, w], t_lo[:, w], ro.phi_td[:, w], ro.zeta_td[:, w])


def predict(model: Estimator, columns: dict[str, np.ndarray]) -> np.ndarray:
    """Run a model on feature columns; rows with a non-finite input give NaN outputs."""
    X = feature_matrix(columns, model.inputs)
    out = np.full((len(X), 4), np.nan)
    ok = np.isfinite(X).all(axis=1)
    if ok.any():
        out[ok] = model.predict(X[ok])
    return out


class SteadyPolicy:
    """Rollout policy holding each runner at its dead-beat command (a steady gait)."""

    def __init__(self, phi_td: np.ndarray, zeta_td: np.ndarray) -> None:
        self.phi_td, self.zeta_td = phi_td, zeta_td

    def __call__(self, stride_index: int, xdot, y):
        return self.phi_td, self.zeta_td


def steady_rollout(params: SlipParams, xdot, y, n_strides: int = 3):
    """Dead-beat gaits at the states (xdot, y): (rollout, gait found mask).

    States without a gait (slip.deadbeat NO_GAIT) get NaN commands: their runners fail at once.
    """
    from slipsense.hil_sim.slip.deadbeat import deadbeat
    from slipsense.hil_sim.slip.rollout import rollout

    db = deadbeat(params, xdot, y)
    phi = np.where(db.ok, db.phi_td, np.nan)
    zeta = np.where(db.ok, db.zeta_td, np.nan)
    # NaN commands make those strides fail as INVALID_INPUT; keep them out of the rollout.
    ok = np.asarray(db.ok)
    ro = rollout(params, np.where(ok, xdot, np.nan), np.where(ok, y, np.nan),
                 SteadyPolicy(phi, zeta), n_strides)
    return ro, ok


def new_figure(nrows: int = 1, ncols: int = 1, **kw):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, **kw)


def save_figure(fig, path: Path) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def fmt(v: float, digits: int = 4) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.{digits}f}"
