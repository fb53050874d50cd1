"""IoU of the graspable class, per object, per category and over categories.

As in the paper, IoU is computed per object and then averaged: first within each category,
then over categories (so that the 40 guitars weigh as much as the 136 chairs). An object whose
prediction and label are both empty scores 1 (nothing to find, nothing found).

Two other averages are reported beside it, because papers differ on which they quote: the mean
over objects (ShapeNet part segmentation's "instance" mean) and the pooled IoU, one
intersection over one union summed over every voxel of every object (what a running IoU
metric computed over batches during training reports). The pooled figure weighs an object by
the size of its graspable part, so large, easy parts (chair rails) count most.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_studio.dataset import GraspDataset
from grasp_studio.errors import GraspStudioError
from grasp_studio.predict import DEFAULT_THRESHOLD, Predictor


def iou_per_object(predicted: np.ndarray, target: np.ndarray) -> np.ndarray:
    """IoU of boolean grids (B, ...) against (B, ...), one value per object.

    Two empty grids score 1.0: nothing to find and nothing found is a perfect answer (so an
    object without a graspable part, correctly predicted empty, does not lower the mean).

    Raises:
        ValueError: the two batches differ in shape.
    """
    predicted = np.asarray(predicted, dtype=bool).reshape(len(predicted), -1)
    target = np.asarray(target, dtype=bool).reshape(len(target), -1)
    if predicted.shape != target.shape:
        raise ValueError(f"shapes differ: {predicted.shape} vs {target.shape}")
    intersection = (predicted & target).sum(axis=1)
    union = (predicted | target).sum(axis=1)
    return np.where(union > 0, intersection / np.maximum(union, 1), 1.0)


def iou(predicted: np.ndarray, target: np.ndarray) -> float:
    """IoU of two boolean grids of one object; 1.0 when both are empty (see :func:`iou_per_object`).

    Raises:
        ValueError: the grids differ in shape.
    """
    return float(iou_per_object(np.asarray(predicted)[None], np.asarray(target)[None])[0])


def mean_over_categories(
    values: np.ndarray, categories: tuple[str, ...] | list[str]
) -> tuple[float, dict[str, float]]:
    """Per-category means of per-object values, and their unweighted mean."""
    names = np.asarray(categories)
    per_category = {c: float(values[names == c].mean()) for c in sorted(set(categories))}
    return float(np.mean(list(per_category.values()))), per_category


@dataclass(frozen=True)
class EvaluationResult:
    """IoU of one network on a set of models.

    Attributes:
        mean_iou: Mean over categories of per-category mean IoU.
        per_category: Mean IoU per category.
        masked_mean_iou: Same, with the prediction restricted to occupied voxels.
        masked_per_category: Per category, restricted to occupied voxels.
        n_models: Number of models evaluated.
        per_object: IoU per model (unmasked).
        masked_per_object: IoU per model, restricted to occupied voxels.
        object_mean_iou: Mean over objects, every model weighing the same.
        pooled_iou: Intersection over union summed over all voxels of all models.
    """

    mean_iou: float
    per_category: dict[str, float]
    masked_mean_iou: float
    masked_per_category: dict[str, float]
    n_models: int
    per_object: np.ndarray
    masked_per_object: np.ndarray
    object_mean_iou: float
    pooled_iou: float

    def to_dict(self) -> dict[str, object]:
        """The ``eval --json`` object."""
        return {
            "mean_iou": self.mean_iou,
            "per_category": self.per_category,
            "masked_mean_iou": self.masked_mean_iou,
            "masked_per_category": self.masked_per_category,
            "n_models": self.n_models,
            "object_mean_iou": self.object_mean_iou,
            "pooled_iou": self.pooled_iou,
        }


def evaluate_probabilities(
    probabilities: np.ndarray,
    dataset: GraspDataset,
    *,
    threshold: float = DEFAULT_THRESHOLD,
) -> EvaluationResult:
    """Score predicted probabilities (N, R, R, R) against a dataset's labels."""
    predicted = probabilities >= threshold
    per_object = iou_per_object(predicted, dataset.graspable)
    masked = iou_per_object(predicted & dataset.occupancy, dataset.graspable)
    mean_iou, per_category = mean_over_categories(per_object, dataset.categories)
    masked_mean, masked_per_category = mean_over_categories(masked, dataset.categories)
    union = int((predicted | dataset.graspable).sum())
    pooled = int((predicted & dataset.graspable).sum()) / union if union else 1.0
    return EvaluationResult(
        mean_iou=mean_iou,
        per_category=per_category,
        masked_mean_iou=masked_mean,
        masked_per_category=masked_per_category,
        n_models=len(dataset),
        per_object=per_object,
        masked_per_object=masked,
        object_mean_iou=float(per_object.mean()),
        pooled_iou=pooled,
    )


def evaluate(
    predictor: Predictor,
    dataset: GraspDataset,
    *,
    threshold: float = DEFAULT_THRESHOLD,
    batch_size: int = 16,
) -> EvaluationResult:
    """Run ``predictor`` on every model of ``dataset`` and score it.

    Raises:
        GraspStudioError: ``dataset`` holds no model (there is nothing to score).
    """
    if len(dataset) == 0:
        raise GraspStudioError(f"{dataset.source}: no models to evaluate (an empty selection)")
    probabilities = predict_probabilities(predictor, dataset, batch_size=batch_size)
    return evaluate_probabilities(probabilities, dataset, threshold=threshold)


def predict_probabilities(
    predictor: Predictor,
    dataset: GraspDataset,
    *,
    batch_size: int = 16,
) -> np.ndarray:
    """Probabilities (N, R, R, R) of ``predictor`` on every model of ``dataset``, in batches.

    Args:
        predictor: A loaded network.
        dataset: The models.
        batch_size: Grids per forward pass.
    """
    grids = dataset.occupancy
    return np.concatenate(
        [
            predictor.predict_batch(grids[start : start + batch_size])
            for start in range(0, len(grids), batch_size)
        ]
    )
