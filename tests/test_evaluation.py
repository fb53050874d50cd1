from __future__ import annotations

import numpy as np
import pytest

from grasp_studio.dataset import GraspDataset
from grasp_studio.evaluation import (
    evaluate_probabilities,
    iou,
    iou_per_object,
    mean_over_categories,
    predict_probabilities,
)


def test_iou_hand_computed_cases() -> None:
    predicted = np.zeros((4, 2, 2, 2), dtype=bool)
    target = np.zeros_like(predicted)
    predicted[0, 0, 0, :] = True  # 2 voxels
    target[0, 0, 0, 0] = True  # 1 of them: IoU 1/2
    predicted[1, 0, 0, 0] = True
    target[1, 1, 1, 1] = True  # disjoint: 0
    predicted[2] = True
    target[2] = True  # identical: 1
    # object 3: both empty: 1 by convention
    assert iou_per_object(predicted, target) == pytest.approx([0.5, 0.0, 1.0, 1.0])


def test_iou_of_one_pair_is_the_per_object_iou() -> None:
    a = np.zeros((4, 4, 4), dtype=bool)
    b = np.zeros_like(a)
    assert iou(a, b) == 1.0  # both empty: the one convention
    a[0, 0, :2] = True
    b[0, 0, 1:3] = True
    assert iou(a, b) == pytest.approx(1 / 3)
    with pytest.raises(ValueError, match="shapes differ"):
        iou(a, b[:2])


def test_category_mean_is_unweighted_over_categories() -> None:
    mean, per_category = mean_over_categories(np.array([1.0, 1.0, 1.0, 0.0]), ["a", "a", "a", "b"])
    assert per_category == {"a": 1.0, "b": 0.0}
    assert mean == 0.5


def test_masked_iou_ignores_predictions_outside_the_object() -> None:
    occupancy = np.zeros((1, 4, 4, 4), dtype=bool)
    occupancy[0, :2] = True
    graspable = np.zeros_like(occupancy)
    graspable[0, 0] = True
    probabilities = np.zeros((1, 4, 4, 4), dtype=np.float32)
    probabilities[0, 0] = 0.9  # right
    probabilities[0, 3] = 0.9  # outside the object: counts only unmasked
    data = GraspDataset(occupancy, graspable, ("x",), "memory", "0")
    result = evaluate_probabilities(probabilities, data)
    assert result.mean_iou == pytest.approx(0.5)
    assert result.masked_mean_iou == pytest.approx(1.0)
    assert set(result.to_dict()) >= {"mean_iou", "per_category", "masked_mean_iou", "n_models"}


def test_object_mean_and_pooled_iou_weigh_objects_differently() -> None:
    occupancy = np.ones((3, 4, 4, 4), dtype=bool)
    graspable = np.zeros_like(occupancy)
    probabilities = np.zeros((3, 4, 4, 4), dtype=np.float32)
    graspable[0, :2] = True  # a large part (32 voxels), found whole: IoU 1
    probabilities[0, :2] = 0.9
    graspable[1, 0, 0, 0] = True  # a one-voxel part, missed: IoU 0
    graspable[2, 0, 0, :2] = True  # two voxels, one of them found: IoU 1/2
    probabilities[2, 0, 0, 0] = 0.9
    data = GraspDataset(occupancy, graspable, ("a", "b", "b"), "memory", "0")
    result = evaluate_probabilities(probabilities, data)
    assert result.mean_iou == pytest.approx(0.625)  # categories a: 1, b: 1/4
    assert result.object_mean_iou == pytest.approx(0.5)  # (1 + 0 + 1/2) / 3
    assert result.pooled_iou == pytest.approx(33 / 35)  # intersections 32 + 1, unions 32 + 1 + 2
    assert result.to_dict()["pooled_iou"] == result.pooled_iou


class _EchoPredictor:
    """Stands in for a network: "predicts" each grid's own occupancy (the probability 1 on
    the voxels it was shown, 0 elsewhere), so what comes back shows where each voxel went."""

    def predict_batch(self, occupancy: np.ndarray) -> np.ndarray:
        return np.asarray(occupancy, dtype=np.float32)


def _models(grids: list[np.ndarray]) -> GraspDataset:
    stacked = np.stack(grids)
    return GraspDataset(stacked, stacked.copy(), ("box",) * len(grids), "test", "hash")


def test_probabilities_come_back_per_model_whatever_the_batch_size() -> None:
    rng = np.random.default_rng(0)
    models = _models([rng.random((8, 8, 8)) < 0.2 for _ in range(5)])
    for batch_size in (1, 2, 16):
        echoed = predict_probabilities(_EchoPredictor(), models, batch_size=batch_size)  # type: ignore[arg-type]
        assert echoed.shape == models.occupancy.shape
        assert np.array_equal(echoed > 0.5, models.occupancy)
