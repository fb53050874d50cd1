from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from grasp_studio.checkpoints import (
    METADATA_KEY,
    CheckpointError,
    CheckpointInfo,
    load_checkpoint,
    read_checkpoint_info,
    recorded_split,
    save_checkpoint,
)
from grasp_studio.dataset import load_dataset, split_by_model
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


def _with_metadata(path: Path, text: str) -> Path:
    """A small network's weights under the given grasp_studio metadata text."""
    model = build_network("unet", base_width=4, levels=2)
    save_file(dict(model.state_dict()), str(path), metadata={METADATA_KEY: text})
    return path


@pytest.mark.parametrize("text", ["[1, 2]", '"unet"', "null", "3"])
def test_metadata_that_is_not_an_object_is_refused(tmp_path: Path, text: str) -> None:
    path = _with_metadata(tmp_path / "list.safetensors", text)
    with pytest.raises(CheckpointError, match=r"list\.safetensors: damaged grasp_studio metadata"):
        load_checkpoint(path)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"levels": 0}, "levels 0"),
        ({"levels": 9}, "levels 9"),
        ({"levels": True}, "levels is bool"),
        ({"base_width": "16"}, "base_width is str"),
        ({"base_width": 0}, "base_width 0"),
        ({"architecture": 3}, "architecture is int"),
        ({"architecture": "vgg"}, "unknown architecture"),
        ({"metrics": []}, "metrics is list"),
        ({"split": {"train": [0]}}, "damaged split"),
        ({"split": "abc"}, "split is str"),
        ({"dense_levels": 1}, "dense_levels 1 is not possible for a unet"),
        ({"dense_levels": "1"}, "dense_levels is str"),
    ],
)
def test_metadata_fields_of_the_wrong_type_or_range_are_refused(
    tmp_path: Path, change: dict, message: str
) -> None:
    fields = {"architecture": "unet", "base_width": 4, "levels": 2, **change}
    path = _with_metadata(tmp_path / "bad.safetensors", json.dumps(fields))
    for read in (read_checkpoint_info, load_checkpoint):
        with pytest.raises(CheckpointError, match=message) as refused:
            read(path)
        assert str(path) in str(refused.value)


def test_a_failed_save_leaves_neither_file_nor_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    from grasp_studio.safe_files import FileWriteError

    def disk_full(descriptor: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("grasp_studio.safe_files.os.fsync", disk_full)
    with pytest.raises(FileWriteError, match=r"net\.safetensors: cannot be written \(No space"):
        _small_checkpoint(tmp_path / "net.safetensors")
    assert list(tmp_path.iterdir()) == []


def test_the_recorded_split_applies_to_the_training_data_only(tiny_dataset_zip: Path) -> None:
    data = load_dataset(tiny_dataset_zip)
    split = split_by_model(data.categories, seed=0)
    info = CheckpointInfo("unet", 4, 2, split=split.to_dict(), data_sha256=data.sha256)
    assert recorded_split("net.safetensors", info, data).to_dict() == split.to_dict()
    other = dataclasses.replace(data, sha256="another dataset")
    with pytest.raises(CheckpointError, match=r"hash differs.*split does not apply"):
        recorded_split("net.safetensors", info, other)
    with pytest.raises(CheckpointError, match=r"net\.safetensors: no split recorded"):
        recorded_split("net.safetensors", dataclasses.replace(info, split=None), data)


def test_a_pickle_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "pickled.safetensors"
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(CheckpointError):
        load_checkpoint(path)


@pytest.mark.skipif(not RESUNET_CHECKPOINT.exists(), reason="no shipped checkpoint yet")
def test_dense_levels_are_recorded_and_old_checkpoints_have_none(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = build_network("sparse-resunet", base_width=4, levels=2, dense_levels=1)
    info = CheckpointInfo(architecture="sparse-resunet", base_width=4, levels=2, dense_levels=1)
    path = save_checkpoint(tmp_path / "dense1.safetensors", model, info)
    loaded, loaded_info = load_checkpoint(path)
    assert loaded_info.dense_levels == 1 and loaded.dense_levels == 1  # type: ignore[attr-defined]
    grid = torch.zeros(1, 1, 32, 32, 32)
    grid[0, 0, 10:20, 14:18, 4:24] = 1
    with torch.no_grad():
        assert torch.equal(loaded(grid), model.eval()(grid))
    # Written before the option: no field in the header, all levels sparse.
    header = json.loads(read_checkpoint_info(RESUNET_CHECKPOINT).to_json())
    header.pop("dense_levels")
    assert CheckpointInfo.from_json(json.dumps(header)).dense_levels == 0
    shipped, shipped_info = load_checkpoint(RESUNET_CHECKPOINT)
    assert shipped_info.dense_levels == 0 and shipped.dense_levels == 0  # type: ignore[attr-defined]


def test_shipped_checkpoint_has_its_metadata() -> None:
    info = read_checkpoint_info(RESUNET_CHECKPOINT)
    assert info.architecture == "sparse-resunet"
    assert info.data_sha256 and info.split is not None and info.epochs >= 1
    assert RESUNET_CHECKPOINT.stat().st_size < 10_000_000


DENSE_CHECKPOINT = RESUNET_CHECKPOINT.parent / "dense" / "resunet.safetensors"


def test_the_kept_dense_checkpoint_still_loads_and_predicts() -> None:
    model, info = load_checkpoint(DENSE_CHECKPOINT)
    assert info.architecture == "resunet-pre" and not model.sparse
    grid = torch.zeros(1, 1, 32, 32, 32)
    grid[0, 0, 10:20, 14:18, 4:24] = 1
    with torch.no_grad():
        probabilities = model.probabilities(grid)
    assert probabilities.shape == grid.shape and torch.isfinite(probabilities).all()
