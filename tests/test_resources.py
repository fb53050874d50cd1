"""The shipped networks and sample objects are found by one lookup; a missing dataset says how."""

from __future__ import annotations

import pytest

from grasp_studio.dataset import DatasetError, load_dataset
from grasp_studio.resources import (
    CHECKPOINT_DIR,
    DEFAULT_CHECKPOINT,
    SAMPLE_OBJECTS,
    checkpoints_dir,
    sample_objects_dir,
)


def test_the_shipped_checkpoints_are_found() -> None:
    folder = checkpoints_dir()
    for name in ("resunet", "unet", "encdec"):
        assert (folder / f"{name}.safetensors").is_file(), folder
    assert folder == CHECKPOINT_DIR and DEFAULT_CHECKPOINT.is_file()


def test_the_shipped_sample_objects_are_found() -> None:
    folder = sample_objects_dir()
    assert (folder / "mug-0000.obj").is_file() and (folder / "mug-0000.labels.npz").is_file()
    assert folder == SAMPLE_OBJECTS


def test_a_missing_dataset_says_where_to_get_it_and_which_option_takes_it(tmp_path) -> None:
    with pytest.raises(DatasetError) as caught:
        load_dataset(tmp_path / "dataset.zip")
    message = str(caught.value)
    assert "\n" not in message
    assert "pc-3d-grasp-ds" in message and "dataset.zip" in message and "--data" in message


@pytest.mark.parametrize(
    "argv",
    [
        ["eval", "--data", "{missing}"],
        ["train", "--data", "{missing}", "--out", "{tmp}/run"],
        ["trials", "--objects", "{missing}"],
    ],
)
def test_every_command_that_reads_the_dataset_says_where_to_get_it(
    tmp_path, argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    from grasp_studio.cli import main

    missing = tmp_path / "dataset.zip"
    with pytest.raises(SystemExit) as caught:
        main([a.format(missing=missing, tmp=tmp_path) for a in argv])
    assert caught.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "dataset.zip" in error[0] and "pc-3d-grasp-ds" in error[0]
