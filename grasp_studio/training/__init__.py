"""Training with the paper's recipe: the settings (:mod:`.config`), the objective and weight
average (:mod:`.objectives`) and the resumable loop (:mod:`.trainer`).

The settings import without torch (the command line's ``--help`` reads them); the rest is
imported on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from grasp_studio.lazy import lazy_exports
from grasp_studio.training.config import Loss, TrainConfig, output_paths

if TYPE_CHECKING:
    from grasp_studio.training.objectives import make_loss, soft_dice_loss, warmed_up_average
    from grasp_studio.training.trainer import (
        LOG_FIELDS,
        RESUME_FIELDS,
        EpochRecord,
        Trainer,
        TrainingStateError,
        epoch_samples,
        record_split_scores,
        run_split,
    )

_HOMES: dict[str, str] = {
    "make_loss": "objectives",
    "soft_dice_loss": "objectives",
    "warmed_up_average": "objectives",
    "LOG_FIELDS": "trainer",
    "RESUME_FIELDS": "trainer",
    "EpochRecord": "trainer",
    "Trainer": "trainer",
    "TrainingStateError": "trainer",
    "epoch_samples": "trainer",
    "record_split_scores": "trainer",
    "run_split": "trainer",
}


__getattr__ = lazy_exports(__name__, _HOMES, globals())


__all__ = [
    "LOG_FIELDS",
    "RESUME_FIELDS",
    "EpochRecord",
    "Loss",
    "TrainConfig",
    "Trainer",
    "TrainingStateError",
    "epoch_samples",
    "make_loss",
    "output_paths",
    "record_split_scores",
    "run_split",
    "soft_dice_loss",
    "warmed_up_average",
]
