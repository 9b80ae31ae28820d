"""Run every evaluation and write the figures and the docs/results.md section."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

from slipsense.model_export.estimator.families import FAMILIES
from slipsense.model_export.report import (
    ablations,
    basin,
    beta,
    families,
    results,
    selfcal,
    state_space,
    status,
    terrain,
    timing_bias,
    trajectory,
)
from slipsense.model_export.report.common import Context, Section

EVALUATIONS = (
    state_space, families, status, beta, timing_bias, basin, trajectory, terrain, ablations,
    selfcal,
)
# Progress ticks per evaluation (basin: one per variant and resolution; terrain: per step size).
BASIN_TICKS = 10


def _ticks(quick: bool) -> int:
    return (4 + BASIN_TICKS + len(terrain.STEPS[quick]) + 1 + 2 * len(FAMILIES) + 1
            + len(selfcal.FAMILIES))


def make_context(
    history, four_input, out: Path, quick: bool, seed: int = 0, wide_model=None
) -> Context:
    """Context for two models (card paths, committed names, or objects with inputs/predict);
    wide_model: the training-range ablation's model (default: report.wide's committed card)."""
    from slipsense.hil_sim.slip.model import SlipParams
    from slipsense.hil_sim.slip.sensor import SensorModel
    from slipsense.model_export.estimator.card import ModelError, load_model
    from slipsense.model_export.estimator.dataset import RANGES, TYPICAL_SENSOR
    from slipsense.model_export.estimator.robot import robot_of, typical_of
    from slipsense.model_export.report import wide

    wide_given = wide_model is not None
    wide_model = wide.card_path() if wide_model is None else wide_model

    models, names = {}, {}
    for key, m in (("history", history), ("four_input", four_input)):
        models[key] = load_model(m) if isinstance(m, str | Path) else m
        names[key] = getattr(models[key], "name", key)
    card = getattr(models["history"], "card", {})
    params = SlipParams(**card["params"]) if card.get("params") else SlipParams()
    state = card.get("ranges", RANGES)["state"]
    t = typical_of(robot_of(card)) if card else TYPICAL_SENSOR
    typical = SensorModel(t.noise_std, t.bias_td, t.bias_lo, t.quantum, seed=seed)
    if isinstance(wide_model, str | Path):
        if not Path(wide_model).is_file():
            raise ModelError(f"{wide_model}: model card not found (make it with "
                             "`python -m slipsense.model_export.report.wide`)")
        wide_model = load_model(wide_model)
    if card and not wide_given and not _shares_physics(card, wide_model):
        wide_model = None  # the committed wide model is the default robot's: leave it out
    if card:  # every model is run under the history model's physics: they must share it
        _same_robot(card, {"--four-model": models["four_input"], "--wide-model": wide_model})
    return Context(params, models, names, state, typical, Path(out) / "figures", quick, seed,
                   wide_model, _terrain_of(names["history"], params))


def _terrain_of(name: str, params):
    """The committed terrain network of the history model (MODEL_terrain.json), when there is
    one made for the same physics; else None."""
    from slipsense.model_export.estimator.terrain import load_terrain_model, terrain_card_path

    path = terrain_card_path(name)
    if not path.is_file():
        return None
    model = load_terrain_model(path)
    p = model.card["params"]
    same = (p["beta"], p["c_zeta"], p["c_phi"]) == (params.beta, params.c_zeta, params.c_phi)
    return model if same else None


def _shares_physics(card: dict, model) -> bool:
    from slipsense.model_export.estimator.robot import robot_of, same_physics

    other = getattr(model, "card", None)
    return other is None or same_physics(robot_of(card).robot, robot_of(other).robot)


def _same_robot(card: dict, others: dict) -> None:
    """ModelError when another model was made for another robot than the history model."""
    from slipsense.model_export.estimator.card import ModelError
    from slipsense.model_export.estimator.robot import robot_of, same_physics

    mine = robot_of(card).robot
    for option, model in others.items():
        other_card = getattr(model, "card", None)
        if other_card is None:
            continue
        theirs = robot_of(other_card).robot
        if not same_physics(mine, theirs):
            raise ModelError(
                f"{option} {other_card['name']!r} was made for another robot ({theirs.describe()}) "
                f"than --model {card['name']!r} ({mine.describe()}); the report runs every model "
                f"under --model's physics: give models of one robot ({option} MODEL, made with "
                "`slipsense build-model` or `slipsense train` on that robot's dataset)")


def run_report(ctx: Context, results_md: Path | None, command: str,
               progress: bool = True) -> list[Section]:
    """Every evaluation in order; writes figures, and the results section if results_md."""
    from slipsense.progress import bar as progress_bar

    t0 = time.perf_counter()
    bar = progress_bar(total=_ticks(ctx.quick), desc="report", unit="step", show=progress)
    sections = []
    for mod in EVALUATIONS:
        bar.set_postfix_str(mod.__name__.rsplit(".", 1)[1])
        sections.append(mod.evaluate(ctx, progress=lambda: bar.update(1)))
    bar.close()
    if results_md is not None:
        meta = {
            "command": command,
            "machine": f"a {os.cpu_count()}-core {platform.machine()} machine",
            "seconds": f"{time.perf_counter() - t0:.0f} s",
            "models": ", ".join(f"{k}: `{v}`" for k, v in ctx.model_names.items()),
        }
        rel = Path("figures")
        results.splice(results_md, results.render(sections, meta, rel.as_posix()))
    return sections
