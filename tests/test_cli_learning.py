from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from grasp_studio.checkpoints import read_checkpoint_info
from grasp_studio.cli import main


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "grasp_studio", *args], capture_output=True, text=True, timeout=300
    )


def test_train_one_epoch_then_eval_json(tiny_dataset_zip: Path, tmp_path: Path) -> None:
    out = tmp_path / "tiny"
    trained = _run(
        "train",
        "--arch",
        "unet",
        "--data",
        str(tiny_dataset_zip),
        "--out",
        str(out),
        "--epochs",
        "1",
        "--base-width",
        "4",
        "--threads",
        "1",
    )
    assert trained.returncode == 0, trained.stderr
    checkpoint = out.with_name("tiny.safetensors")
    info = read_checkpoint_info(checkpoint)
    assert info.architecture == "unet" and info.epochs == 1 and info.split is not None
    assert "test_mean_iou" in info.metrics and "seconds_per_epoch" in info.metrics
    log = out.with_name("tiny.log.csv").read_text().splitlines()
    assert log[0].startswith("epoch,train_loss") and len(log) == 2

    evaluated = _run(
        "eval", "--checkpoint", str(checkpoint), "--data", str(tiny_dataset_zip), "--json"
    )
    assert evaluated.returncode == 0, evaluated.stderr
    result = json.loads(evaluated.stdout)
    assert isinstance(result["mean_iou"], float) and isinstance(result["masked_mean_iou"], float)
    assert set(result["per_category"]) == {"boxrod", "rodbox"}
    assert result["n_models"] == 2  # one test model per category

    # Resume continues from the saved state up to the new total.
    resumed = _run(
        "train",
        "--arch",
        "unet",
        "--data",
        str(tiny_dataset_zip),
        "--out",
        str(out),
        "--epochs",
        "2",
        "--base-width",
        "4",
        "--threads",
        "1",
        "--resume",
    )
    assert resumed.returncode == 0, resumed.stderr
    assert read_checkpoint_info(checkpoint).epochs == 2
    assert len(out.with_name("tiny.log.csv").read_text().splitlines()) == 3

    # Fine-tuning from the checkpoint with the Dice term; another network is refused.
    common = ["--data", str(tiny_dataset_zip), "--epochs", "1", "--threads", "1"]
    tuned = _run(
        "train", "--arch", "unet", "--base-width", "4", "--out", str(tmp_path / "ft"),
        "--init-from", str(checkpoint), "--loss", "bce+dice", "--learning-rate", "3e-4", *common,
    )  # fmt: skip
    assert tuned.returncode == 0, tuned.stderr
    training = read_checkpoint_info(tmp_path / "ft.safetensors").training
    assert training["loss"] == "bce+dice" and training["learning_rate"] == 3e-4
    assert training["init_from"] == str(checkpoint)
    refused = _run(
        "train", "--arch", "resunet", "--base-width", "4", "--out", str(tmp_path / "other"),
        "--init-from", str(checkpoint), *common,
    )  # fmt: skip
    assert refused.returncode == 2
    assert "network" in refused.stderr and len(refused.stderr.strip().splitlines()) == 1


def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken.safetensors"
    broken.write_bytes(b"not a checkpoint")
    with pytest.raises(SystemExit) as exit_info:
        main(["eval", "--checkpoint", str(broken), "--data", str(tmp_path)])
    assert exit_info.value.code == 2
    message = capsys.readouterr().err.strip()
    assert message.startswith("error: ") and "broken.safetensors" in message
    assert len(message.splitlines()) == 1
