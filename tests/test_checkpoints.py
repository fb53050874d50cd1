from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from grasp_studio.checkpoints import (
    CheckpointError,
    CheckpointInfo,
    load_checkpoint,
    read_checkpoint_info,
    save_checkpoint,
)
from grasp_studio.networks import build_network
from grasp_studio.predict import Predictor
from tests.conftest import RESUNET_CHECKPOINT


def _small_checkpoint(path: Path, architecture: str = "unet") -> Path:
    torch.manual_seed(0)
    model = build_network(architecture, base_width=4, levels=2)  # type: ignore[arg-type]
    info = CheckpointInfo(
        architecture=architecture,
        base_width=4,
        levels=2,  # type: ignore[arg-type]
        epochs=3,
        metrics={"val_iou": 0.5},
    )
    return save_checkpoint(path, model, info)


def test_round_trip_keeps_weights_and_metadata(tmp_path: Path) -> None:
    path = _small_checkpoint(tmp_path / "net.safetensors")
    model, info = load_checkpoint(path)
    assert info.architecture == "unet" and info.epochs == 3 and info.metrics["val_iou"] == 0.5
    again = build_network("unet", base_width=4, levels=2)
    torch.manual_seed(0)
    reference = build_network("unet", base_width=4, levels=2)
    again.load_state_dict(model.state_dict())
    for a, b in zip(again.state_dict().values(), reference.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    predictor = Predictor.from_checkpoint(path, precision="fp32")
    probabilities = predictor.predict(np.zeros((32, 32, 32), dtype=bool))
    assert probabilities.shape == (32, 32, 32) and probabilities.dtype == np.float32


def test_corrupt_truncated_and_mismatched_files(tmp_path: Path) -> None:
    path = _small_checkpoint(tmp_path / "net.safetensors")
    data = path.read_bytes()
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"truncated\.safetensors"):
        load_checkpoint(truncated)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00" * 100)
    with pytest.raises(CheckpointError, match="not a readable safetensors"):
        read_checkpoint_info(garbage)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "absent.safetensors")
    # Metadata that claims another architecture than the weights hold.
    model = build_network("unet", base_width=4, levels=2)
    lying = save_checkpoint(
        tmp_path / "lying.safetensors",
        model,
        CheckpointInfo(architecture="resunet", base_width=4, levels=2),
    )
    with pytest.raises(CheckpointError, match="do not match a resunet network"):
        load_checkpoint(lying)


def test_a_pickle_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "pickled.safetensors"
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(CheckpointError):
        load_checkpoint(path)


@pytest.mark.skipif(not RESUNET_CHECKPOINT.exists(), reason="no shipped checkpoint yet")
def test_shipped_checkpoint_has_its_metadata() -> None:
    info = read_checkpoint_info(RESUNET_CHECKPOINT)
    assert info.architecture in ("resunet", "resunet-pre")  # either residual unit
    assert info.data_sha256 and info.split is not None and info.epochs >= 1
    assert RESUNET_CHECKPOINT.stat().st_size < 10_000_000
