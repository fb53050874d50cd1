"""Training with the paper's recipe: the settings (:mod:`.config`), the objective and weight
average (:mod:`.objectives`) and the resumable loop (:mod:`.trainer`)."""

from grasp_studio.training.config import Loss, TrainConfig, output_paths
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
