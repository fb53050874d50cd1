"""The grasp-success model: its features, its network and checkpoint, and that it can learn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from grasp_studio.success import (
    NUMBER_NAMES,
    FeatureConfig,
    SuccessError,
    SuccessInfo,
    SuccessModel,
    SuccessNet,
    grasp_features,
    load_success_model,
    object_cloud,
    save_success_model,
)
from grasp_studio.success.features import dense_grids, morton_order
from grasp_studio.success.training import (
    OutcomeSet,
    SuccessTrainConfig,
    _fit_network,
    auc,
    held_out_objects,
    mirrored,
)


def _box_cloud(rng: np.random.Generator, n: int = 3000) -> np.ndarray:
    """Points on the surface of a 6 × 3 × 8 cm box standing on the table (z = 0)."""
    size = np.array([0.06, 0.03, 0.08])
    points = rng.uniform(0, 1, (n, 3)) * size
    face = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    points[np.arange(n), face] = side * size[face]
    return points - np.array([0.03, 0.015, 0.0])


def _side_grasps(rng: np.random.Generator, k: int, spread: float) -> tuple[np.ndarray, ...]:
    """Horizontal grasps across the box's thin side, the grasp point moved up to ``spread``."""
    position = np.column_stack(
        [
            rng.uniform(-spread, spread, k),
            np.full(k, 0.00123),  # off the cell boundaries the box's faces lie on
            0.04 + rng.uniform(-spread, spread, k),
        ]
    )
    approach = np.tile([1.0, 0.0, 0.0], (k, 1))
    closing = np.tile([0.0, 1.0, 0.0], (k, 1))
    position[:, 0] += 0.03  # fingertips past the far side
    return position, approach, closing, np.full(k, 0.05)


def test_grid_is_in_the_gripper_frame() -> None:
    """A single point between the pads lands in the grid's middle cells; one behind the
    palm, outside the grid, in no cell; the graspable channel holds only graspable points."""
    config = FeatureConfig()
    point = np.array([[0.0, 0.0, 0.0]])
    cloud = object_cloud(point, np.zeros((0, 3)), table_z=-0.5, config=config)
    # Approach along world +x, closing along world +y; pads centred 25 mm back from the tips.
    position = np.array([[config.centre_depth, 0.0, 0.0]])
    grids, numbers = grasp_features(
        cloud, position, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]), [0.04]
    )
    dense = dense_grids(grids, config.grid)[0]
    occupied = np.argwhere(dense[0])
    assert occupied.tolist() == [[config.grid // 2] * 3]
    assert not dense[1].any()
    far = np.array([[config.centre_depth + 0.2, 0.0, 0.0]])
    grids, _ = grasp_features(
        cloud, far, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]), [0.04]
    )
    assert not grids.any()
    assert numbers.shape == (1, len(NUMBER_NAMES))
    assert numbers[0, NUMBER_NAMES.index("opening")] == pytest.approx(0.5)


def test_morton_order_is_a_permutation_with_contiguous_blocks() -> None:
    order = morton_order(16)
    assert sorted(order.reshape(-1).tolist()) == list(range(16**3))
    # The 2³ block at (0, 0, 0) is the first 8 codes; the 8³ octant the first 512.
    assert sorted(order[:2, :2, :2].reshape(-1).tolist()) == list(range(8))
    assert sorted(order[:8, :8, :8].reshape(-1).tolist()) == list(range(512))
    with pytest.raises(Exception, match="power of two"):
        morton_order(12)


def test_mirrored_grasp_has_mirrored_features() -> None:
    """Features of the grasp with the closing direction reversed equal the mirrored ones."""
    rng = np.random.default_rng(1)
    points = _box_cloud(rng)
    cloud = object_cloud(points, points[points[:, 2] > 0.05], table_z=0.0)
    position, approach, closing, width = _side_grasps(rng, 5, 0.02)
    grids, numbers = grasp_features(cloud, position, approach, closing, width)
    flipped_grids, flipped_numbers = grasp_features(cloud, position, approach, -closing, width)
    expected_grids, expected_numbers = mirrored(grids, numbers, 16)
    np.testing.assert_array_equal(flipped_grids, expected_grids)
    np.testing.assert_allclose(flipped_numbers, expected_numbers, atol=1e-6)


def test_numpy_scoring_equals_the_network() -> None:
    torch.manual_seed(0)
    net = SuccessNet()
    for parameter in net.parameters():
        torch.nn.init.normal_(parameter, std=0.3)
    model = SuccessModel(net=net.eval(), info=SuccessInfo())
    rng = np.random.default_rng(0)
    grids = rng.random((7, 16**3, 2)) < 0.1
    numbers = rng.normal(size=(7, len(NUMBER_NAMES))).astype(np.float32)
    with torch.no_grad():
        expected = torch.sigmoid(
            net(torch.from_numpy(grids.astype(np.float32)), torch.from_numpy(numbers))
        ).numpy()
    np.testing.assert_allclose(model.predict_features(grids, numbers), expected, atol=1e-5)
    assert len(set(np.round(expected, 4).tolist())) > 1  # not a constant


def test_checkpoint_round_trip_and_damage(tmp_path: Path) -> None:
    net = SuccessNet()
    info = SuccessInfo(n_outcomes=12, metrics={"auc": 0.7}, data={"folders": {"x": 12}})
    path = save_success_model(tmp_path / "s.safetensors", net, info)
    loaded = load_success_model(path)
    assert loaded.info == info
    for name, tensor in net.state_dict().items():
        assert torch.equal(tensor, loaded.net.state_dict()[name])
    (tmp_path / "bad.safetensors").write_bytes(path.read_bytes()[:100])
    with pytest.raises(SuccessError):
        load_success_model(tmp_path / "bad.safetensors")
    with pytest.raises(SuccessError, match="no such"):
        load_success_model(tmp_path / "missing.safetensors")


def test_auc() -> None:
    assert auc(np.array([0.1, 0.2, 0.8, 0.9]), np.array([0, 0, 1, 1])) == 1.0
    assert auc(np.array([0.9, 0.8, 0.2, 0.1]), np.array([0, 0, 1, 1])) == 0.0
    assert auc(np.array([0.5, 0.5, 0.5, 0.5]), np.array([0, 1, 0, 1])) == 0.5


def test_learns_that_grasps_far_from_the_centre_slip() -> None:
    """A toy rule: grasps more than 2 cm from the box's centre fail. Trained on some boxes,
    the model ranks grasps of other boxes by it (held-out AUC), and a rule it cannot see
    (random labels) it does not learn."""
    rng = np.random.default_rng(0)
    grids, numbers, labels, names = [], [], [], []
    for box in range(12):
        points = _box_cloud(rng, 2000) + np.array([rng.uniform(-0.05, 0.05), 0.0, 0.0])
        cloud = object_cloud(points, points[points[:, 2] > 0.04], table_z=0.0)
        position, approach, closing, width = _side_grasps(rng, 60, 0.035)
        position[:, 0] += cloud.centroid[0]
        g, x = grasp_features(cloud, position, approach, closing, width)
        offset = position[:, [0, 2]] - np.array([cloud.centroid[0] + 0.03, 0.04])
        grids.append(g)
        numbers.append(x)
        labels.append(np.linalg.norm(offset, axis=1) < 0.02)
        names.append(np.full(60, f"box-{box}", dtype=object))
    data = OutcomeSet(
        grids=np.concatenate(grids),
        numbers=np.concatenate(numbers),
        success=np.concatenate(labels),
        failure=np.zeros(720, np.uint8),
        kind=np.ones(720, np.uint8),
        scene=np.repeat(np.arange(12), 60),
        objects=np.concatenate(names),
    )
    held = held_out_objects(data.objects, 0.25, seed=0)
    assert 0 < held.sum() < len(held)
    config = SuccessTrainConfig(epochs=25, batch_size=64, learning_rate=5e-3, max_minutes=0)
    train, test = data.subset(~held), data.subset(held)
    net = _fit_network(train, config, 16, [])
    model = SuccessModel(net=net, info=SuccessInfo())
    assert auc(model.predict_features(test.grids, test.numbers), test.success) > 0.9
    shuffled = train.subset(np.ones(len(train), bool))
    shuffled.success = np.random.default_rng(5).permutation(shuffled.success)
    net = _fit_network(shuffled, config, 16, [])
    model = SuccessModel(net=net, info=SuccessInfo())
    assert auc(model.predict_features(test.grids, test.numbers), test.success) < 0.8


def test_an_object_keeps_its_side_of_the_split_as_collections_grow() -> None:
    small = np.array([f"object-{i}" for i in range(40)], dtype=object)
    large = np.array([f"object-{i}" for i in range(400)], dtype=object)
    held_small = held_out_objects(small, 0.2, seed=0)
    held_large = held_out_objects(large, 0.2, seed=0)
    assert np.array_equal(held_small, held_large[:40])  # the same names, the same side
    assert 0.15 < held_large.mean() < 0.25
    assert not np.array_equal(held_large, held_out_objects(large, 0.2, seed=1))
    assert held_out_objects(small[:1], 0.2, seed=0).tolist() == [True]  # never none held out
