"""Shared fixtures: a tiny dataset in the paper's layout, written by the tests themselves."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

REPO_ROOT = Path(__file__).resolve().parents[1]
DEV_DATA = REPO_ROOT.parent / "shared" / "data" / "pc-3d-grasp-ds" / "pc-3d-grasp-ds-dev.zip"
RESUNET_CHECKPOINT = REPO_ROOT / "checkpoints" / "resunet.safetensors"


class ConstantPredictor:
    """Stand-in network predicting the same probability everywhere (constructed cases)."""

    architecture = "constant"

    def __init__(self, value: float) -> None:
        self.value = value

    def predict(self, occupancy: np.ndarray) -> np.ndarray:
        return np.full(np.shape(occupancy), self.value, dtype=np.float32)


def make_rod_model(rng: np.random.Generator, r: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """A hollow box with a rod sticking out; the rod is the graspable part."""
    occupancy = np.zeros((r, r, r), dtype=bool)
    low = int(rng.integers(2, 6))
    occupancy[low : r - low, low:20, 0:20] = True
    occupancy[low + 1 : r - low - 1, low + 1 : 19, 1:19] = False  # hollow shell
    graspable = np.zeros_like(occupancy)
    graspable[14:17, 20:31, 8:11] = True
    occupancy |= graspable
    return occupancy, graspable


def write_dataset_zip(path: Path, models: dict[str, tuple[np.ndarray, np.ndarray]]) -> Path:
    """Write {category: (occupancy (N,R,R,R), graspable)} as the paper's dataset.zip."""
    with zipfile.ZipFile(path, "w") as archive:
        for category, (occupancy, graspable) in models.items():
            for suffix, array in (
                ("_point_cloud_models.npy", occupancy),
                ("_point_cloud_grasp_affordance.npy", graspable),
            ):
                buffer = io.BytesIO()
                np.save(buffer, array.astype(np.float64))
                archive.writestr(f"dataset/{category}{suffix}", buffer.getvalue())
    return path


@pytest.fixture
def tiny_dataset_zip(tmp_path: Path) -> Path:
    """Two categories of six synthetic models each."""
    rng = np.random.default_rng(0)
    models = {}
    for category in ("rodbox", "boxrod"):
        pairs = [make_rod_model(rng) for _ in range(6)]
        models[category] = (np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs]))
    return write_dataset_zip(tmp_path / "dataset.zip", models)


def centred_checkpoint(path: Path, data_zip: Path, *, seed: int, split_seed: int = 0) -> Path:
    """An untrained small U-Net saved as a checkpoint of ``data_zip``'s split, its logits centred
    on the data so that it predicts about half the voxels (and different seeds differ)."""
    from grasp_studio.checkpoints import CheckpointInfo, save_checkpoint
    from grasp_studio.dataset import load_dataset, split_by_model
    from grasp_studio.networks import build_network

    data = load_dataset(data_zip)
    torch.manual_seed(seed)
    info = CheckpointInfo(
        "unet",
        base_width=4,
        levels=2,
        split=split_by_model(data.categories, seed=split_seed).to_dict(),
        data_sha256=data.sha256,
    )
    model = build_network("unet", base_width=4, levels=2).eval()
    # Untrained, the network predicts nothing above 0.5; centred, its outputs differ.
    with torch.no_grad():
        logits = model(torch.from_numpy(data.occupancy[:, None].astype(np.float32)))
        model.head.bias -= logits.median()
    return save_checkpoint(path, model, info)
