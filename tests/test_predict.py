"""The predictor refuses grids the network was not trained on."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from grasp_studio.checkpoints import CheckpointInfo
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
