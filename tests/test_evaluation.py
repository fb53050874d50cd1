from __future__ import annotations

import numpy as np
import pytest

from grasp_studio.dataset import GraspDataset, rotate_grids_about_z
from grasp_studio.evaluation import (
    evaluate_probabilities,
    iou_per_object,
    mean_over_categories,
    predict_probabilities,
    square_to_grid,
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
    assert set(result.to_json()) >= {"mean_iou", "per_category", "masked_mean_iou", "n_models"}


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
    assert result.to_json()["pooled_iou"] == result.pooled_iou


class _EchoPredictor:
    """Stands in for a network: "predicts" each grid's own occupancy (the probability 1 on
    the voxels it was shown, 0 elsewhere), so what comes back shows where each voxel went."""

    def predict_batch(self, occupancy: np.ndarray) -> np.ndarray:
        return np.asarray(occupancy, dtype=np.float32)


def _models(grids: list[np.ndarray]) -> GraspDataset:
    stacked = np.stack(grids)
    return GraspDataset(stacked, stacked.copy(), ("box",) * len(grids), "test", "hash")


def test_alignment_leaves_a_square_grid_alone_and_turns_a_yawed_one_square() -> None:
    square = np.zeros((32, 32, 32), dtype=bool)
    square[2:30, 10:20, 0:6] = True
    square[3:29, 11:19, 1:5] = False  # a hollow box, as a shell
    yawed, _ = rotate_grids_about_z(square, square, np.radians(30.0))
    models = _models([square, yawed])

    turned, carry_back = square_to_grid(models.occupancy, method="rectangle")
    assert np.array_equal(turned[0], square)  # footprint yaw 0: not voxelized again

    # The yawed box comes back square: 28 × 10 voxels in the top view, scaled to 32 long,
    # is about 32 × 11.4; at 30° its top view spans 32 × 24.
    def top_view_extents(grid: np.ndarray) -> list[int]:
        return sorted(int(np.ptp(axis)) + 1 for axis in np.nonzero(grid.any(axis=2)))

    assert top_view_extents(yawed) == [24, 32]
    assert top_view_extents(turned[1])[1] == 32 and top_view_extents(turned[1])[0] <= 13
    for (occupied, flat), grid in zip(carry_back, models.occupancy, strict=True):
        assert len(occupied) == grid.sum() == len(flat)

    # Every occupied voxel carries back the prediction of the voxel it fell in; the echo
    # "network" says 1 there, so exactly the occupied voxels come back as 1.
    for method in ("rectangle", "principal-axis"):
        carried = predict_probabilities(_EchoPredictor(), models, align=method)  # type: ignore[arg-type]
        assert np.array_equal(carried > 0.5, models.occupancy)
    plain = predict_probabilities(_EchoPredictor(), models)  # type: ignore[arg-type]
    assert np.array_equal(plain, models.occupancy)
