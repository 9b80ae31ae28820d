"""The training-range ablation's model: the history network trained over the states the closed
loop visits, not only the start states.

The test controller's first strides from the basin's edge throw the runner up to y ~ 3 and down
to x' ~ 0.5, outside the committed models' state range (x' 1.0-2.5, y 1.0-1.6), where a network
extrapolates. This model is trained the same way (model_export.estimator.dataset.generate and
train.train_on_dataset, 32-32) over WIDE_STATE. Regenerate it with

    python -m slipsense.model_export.report.wide

(about 6 minutes on 2 cores); the report only loads it.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

MODEL_DIR = Path(__file__).resolve().parent / "models"
NAME = "wide_history"
WIDE_STATE = {"xdot": [0.5, 2.6], "y": [1.0, 3.0]}
SAMPLES = 150_000
SEED = 5


def card_path() -> Path:
    return MODEL_DIR / f"{NAME}.json"


def main() -> None:
    from slipsense.model_export.estimator.dataset import RANGES, TYPICAL_SENSOR, generate
    from slipsense.model_export.estimator.features import HISTORY_INPUTS
    from slipsense.model_export.estimator.train import TrainConfig, train_on_dataset

    ranges = copy.deepcopy(RANGES)
    ranges["state"] = WIDE_STATE
    ds = generate(SAMPLES, seed=SEED, ranges=ranges)
    cfg = TrainConfig(hidden=[32, 32], max_epochs=400, patience=30, max_seconds=360)
    train_on_dataset(ds, NAME, HISTORY_INPUTS, cfg, MODEL_DIR, typical=TYPICAL_SENSOR,
                     created_with="python -m slipsense.model_export.report.wide "
                     + " ".join(sys.argv[1:]))


if __name__ == "__main__":
    main()
