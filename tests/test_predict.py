"""The predictor refuses grids the network was not trained on; test-time augmentation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from grasp_studio.checkpoints import CheckpointInfo
from grasp_studio.dataset import dihedral_transform, inverse_dihedral_transform
from grasp_studio.errors import GraspStudioError
from grasp_studio.networks import build_network
from grasp_studio.predict import Predictor


@pytest.fixture
def predictor() -> Predictor:
    model = build_network("unet", base_width=4, levels=2).eval()
    info = CheckpointInfo("unet", base_width=4, levels=2)
    return Predictor(model=model, info=info, device=torch.device("cpu"), bf16=False)


@pytest.mark.parametrize(
    "shape",
    [
        (30, 30, 30),  # would fail deep inside the skip connections
        (16, 16, 16),  # would run, on input the network never saw
        (32, 32, 16),
        (32, 32),
    ],
)
def test_only_the_training_resolution_is_accepted(predictor: Predictor, shape: tuple) -> None:
    grid = np.zeros(shape, dtype=bool)
    with pytest.raises(GraspStudioError, match=r"32, 32, 32.*trained at"):
        predictor.predict(grid)
    with pytest.raises(GraspStudioError, match=r"\(B, 32, 32, 32\)"):
        predictor.predict_batch(grid[None])


def test_training_resolution_gives_probabilities(predictor: Predictor) -> None:
    probabilities = predictor.predict_batch(np.zeros((2, 32, 32, 32), dtype=bool))
    assert probabilities.shape == (2, 32, 32, 32) and probabilities.dtype == np.float32
    assert probabilities.min() >= 0 and probabilities.max() <= 1


def random_grids(seed: int, count: int = 2) -> np.ndarray:
    return np.random.default_rng(seed).random((count, 32, 32, 32)) < 0.1


def test_inverse_dihedral_transform_undoes_each_element_on_batches_and_grids() -> None:
    grids = random_grids(0)
    for element in range(8):
        turned = dihedral_transform(grids, element)
        assert np.array_equal(inverse_dihedral_transform(turned, element), grids)
        # A batch turns as its grids do, one by one.
        assert np.array_equal(turned[1], dihedral_transform(grids[1], element))
    with pytest.raises(ValueError, match=r"0\.\.7"):
        inverse_dihedral_transform(grids, 8)


def test_test_time_augmentation_averages_the_eight_mapped_back_predictions(
    predictor: Predictor,
) -> None:
    grids = random_grids(1)
    # Untrained, the network predicts about 0.003 everywhere; centring its logits on these
    # grids makes its lack of symmetry visible in the probabilities.
    with torch.no_grad():
        logits = predictor.model(torch.from_numpy(grids[:, None].astype(np.float32)))
        predictor.model.head.bias -= logits.median()
    augmented = Predictor(**{**vars(predictor), "test_time_augmentation": True})
    expected = np.mean(
        [
            inverse_dihedral_transform(predictor.predict_batch(dihedral_transform(grids, e)), e)
            for e in range(8)
        ],
        axis=0,
    )
    result = augmented.predict_batch(grids)
    assert np.allclose(result, expected, atol=1e-6)
    # The untrained network is not symmetric, so the average differs from one pass by far
    # more than rounding (about 1e-7 at 0.5) ...
    assert np.abs(result - predictor.predict_batch(grids)).max() > 1e-4
    # ... and the averaged prediction turns exactly with its input, whatever the network.
    for element in range(8):
        turned = augmented.predict_batch(np.ascontiguousarray(dihedral_transform(grids, element)))
        assert np.allclose(turned, dihedral_transform(result, element), atol=1e-5)
