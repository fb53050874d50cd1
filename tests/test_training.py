"""The training loop's additions to the paper's recipe: the weight average and its resume,
the Dice term, and starting from a checkpoint."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from grasp_studio.checkpoints import CheckpointError, load_checkpoint
from grasp_studio.dataset import load_dataset, split_by_model
from grasp_studio.training import (
    TrainConfig,
    Trainer,
    make_loss,
    soft_dice_loss,
    warmed_up_average,
)


def test_average_warms_up_then_holds_its_decay() -> None:
    update = warmed_up_average(0.99)
    averaged, current = [torch.zeros(3)], [torch.ones(3)]
    update(averaged, current, torch.tensor(1))  # decay (1 + 1) / (10 + 1)
    assert averaged[0][0].item() == pytest.approx(1 - 2 / 11)
    late = [torch.zeros(3)]
    update(late, current, torch.tensor(10_000))  # the ramp is past 0.99: capped
    assert late[0][0].item() == pytest.approx(0.01)
    counters = [torch.tensor(3)]
    update(counters, [torch.tensor(7)], torch.tensor(5))  # integer buffers are copied
    assert counters[0].item() == 7
    with pytest.raises(ValueError, match="ema_decay"):
        warmed_up_average(1.0)


def _config(epochs: int, **overrides: object) -> TrainConfig:
    settings: dict = dict(
        architecture="unet", epochs=epochs, base_width=4, threads=1, copies_per_epoch=4
    )
    return TrainConfig(**{**settings, **overrides})


def test_saved_weights_are_the_average_and_resume_restores_it(
    tiny_dataset_zip: Path, tmp_path: Path
) -> None:
    data = load_dataset(tiny_dataset_zip)
    first = Trainer(data, _config(1), tmp_path / "split")
    first.run()  # one epoch: it is the best one, so the checkpoint holds its weights
    average, trained = first.evaluated_model.state_dict(), first.model.state_dict()
    assert any(not torch.equal(average[k], trained[k]) for k in trained)
    saved = load_checkpoint(first.paths["checkpoint"])[0].state_dict()
    assert all(torch.equal(saved[k], average[k].cpu()) for k in average)

    resumed = Trainer(data, _config(2), tmp_path / "split")
    resumed.resume()
    resumed.run()
    straight = Trainer(data, _config(2), tmp_path / "straight")
    straight.run()
    expected = straight.evaluated_model.state_dict()
    for name, tensor in resumed.evaluated_model.state_dict().items():
        assert torch.allclose(tensor.float(), expected[name].float(), atol=1e-6), name


def test_resuming_an_averaged_run_without_the_average_is_refused(
    tiny_dataset_zip: Path, tmp_path: Path
) -> None:
    data = load_dataset(tiny_dataset_zip)
    Trainer(data, _config(1, ema_decay=0.0), tmp_path / "plain").run()
    trainer = Trainer(data, _config(2), tmp_path / "plain")
    with pytest.raises(ValueError, match="no weight average"):
        trainer.resume()


def test_soft_dice_matches_hand_computed_overlap() -> None:
    target = torch.zeros(2, 1, 2, 2, 2)
    target[0, 0, 0, 0, :] = 1  # two graspable voxels; the second object has none
    logits = torch.full_like(target, -30.0)  # probability ~0 ...
    logits[0, 0, 0, 0, 0] = 30.0  # ... except one voxel of the part, probability ~1
    # Object 0: 1 - (2 * 1 + 1) / (1 + 2 + 1) = 0.25; object 1: 1 - 1 / 1 = 0.
    assert soft_dice_loss(logits, target).item() == pytest.approx(0.125, abs=1e-6)
    combined = make_loss("bce+dice")(logits, target)
    bce = make_loss("bce")(logits, target)
    assert combined.item() == pytest.approx(bce.item() + 0.125, abs=1e-5)
    with pytest.raises(ValueError, match="unknown loss"):
        make_loss("focal")  # type: ignore[arg-type]


def test_a_run_can_start_from_a_checkpoint_of_its_own_split_only(
    tiny_dataset_zip: Path, tmp_path: Path
) -> None:
    data = load_dataset(tiny_dataset_zip)
    first = Trainer(data, _config(1), tmp_path / "first")
    first.run()
    saved = load_checkpoint(first.paths["checkpoint"])[0].state_dict()
    tuned = Trainer(
        data, _config(1, loss="bce+dice", init_from=str(first.paths["checkpoint"])), tmp_path / "ft"
    )
    started = tuned.model.state_dict()
    assert all(torch.equal(started[k].cpu(), saved[k]) for k in saved)
    tuned.run()  # the Dice term trains without trouble
    assert load_checkpoint(tuned.paths["checkpoint"])[1].training["loss"] == "bce+dice"

    other_data = dataclasses.replace(data, sha256="another dataset")
    with pytest.raises(CheckpointError, match="other data"):
        Trainer(other_data, _config(1, init_from=str(first.paths["checkpoint"])), tmp_path / "x")
    other_split = split_by_model(data.categories, seed=1)
    with pytest.raises(CheckpointError, match="another split"):
        Trainer(
            data,
            _config(1, init_from=str(first.paths["checkpoint"])),
            tmp_path / "leak",
            split=other_split,
        )
    with pytest.raises(CheckpointError, match="network"):
        Trainer(
            data,
            _config(1, base_width=8, init_from=str(first.paths["checkpoint"])),
            tmp_path / "wide",
        )
