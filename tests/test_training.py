"""The training loop's additions to the paper's recipe: the weight average and its resume,
the Dice term and starting from a checkpoint; the settings
and states it refuses."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from grasp_studio.checkpoints import CheckpointError, load_checkpoint
from grasp_studio.dataset import load_dataset, split_by_model
from grasp_studio.errors import GraspStudioError
from grasp_studio.training import (
    TrainConfig,
    Trainer,
    TrainingStateError,
    epoch_samples,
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
    with pytest.raises(TrainingStateError, match="no weight average"):
        trainer.resume()


def test_resume_refuses_another_network_seed_data_or_split(
    tiny_dataset_zip: Path, tmp_path: Path
) -> None:
    data = load_dataset(tiny_dataset_zip)
    out = tmp_path / "run"
    Trainer(data, _config(1), out).run()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # atomic writes
    other_data = dataclasses.replace(data, sha256="another dataset")
    refusals = {
        "other data": Trainer(other_data, _config(2), out),
        "another train/val/test split": Trainer(
            data, _config(2), out, split=split_by_model(data.categories, seed=1)
        ),
        "seed 0": Trainer(data, _config(2, seed=1), out),
        "base_width 4": Trainer(data, _config(2, base_width=8), out),
        "architecture 'unet'": Trainer(data, _config(2, architecture="encdec"), out),
        "dropout 0.3": Trainer(data, _config(2, dropout=0.5), out),
    }
    for reason, trainer in refusals.items():
        with pytest.raises(TrainingStateError, match=reason) as refused:
            trainer.resume()
        assert str(trainer.paths["state"]) in str(refused.value), reason
        assert len(str(refused.value).splitlines()) == 1
        assert trainer.epoch == 0  # nothing was restored

    # A state written before the data hash and split were recorded still resumes.
    state_path = Trainer(data, _config(2), out).paths["state"]
    state = torch.load(state_path, weights_only=True)
    del state["data_sha256"], state["split"]
    torch.save(state, state_path)
    old = Trainer(other_data, _config(2), out)
    old.resume()
    assert old.epoch == 1 and len(old.history) == 1


def test_damaged_state_is_one_line_naming_the_file(tiny_dataset_zip: Path, tmp_path: Path) -> None:
    data = load_dataset(tiny_dataset_zip)
    trainer = Trainer(data, _config(1), tmp_path / "run")
    path = trainer.paths["state"]
    path.write_bytes(b"not a state")
    with pytest.raises(TrainingStateError, match="not a readable training state") as refused:
        trainer.resume()
    assert str(path) in str(refused.value) and len(str(refused.value).splitlines()) == 1
    torch.save([1, 2, 3], path)
    with pytest.raises(TrainingStateError, match="not a training state"):
        trainer.resume()
    # Settings and an average, but no weights.
    torch.save(
        {"config": dataclasses.asdict(trainer.config), "average": {"n": torch.ones(1)}}, path
    )
    with pytest.raises(TrainingStateError, match="damaged training state"):
        trainer.resume()


@pytest.mark.parametrize(
    ("setting", "value"),
    [
        ("dropout", 1.0),
        ("ema_decay", 1.0),
        ("batch_size", 0),
        ("batch_size", 1),
        ("copies_per_epoch", 0),
        ("levels", 0),
        ("levels", 6),  # the 32³ grid halves five times
        ("decay", 1.0),
        ("split_seed", -1),
        ("loss", "focal"),
        ("device", "gpu"),
        ("dense_levels", -1),
        ("dense_levels", 4),  # the finest of the 3 levels stays sparse
    ],
)
def test_bad_settings_are_refused_up_front(setting: str, value: object) -> None:
    with pytest.raises(GraspStudioError, match=setting):
        TrainConfig(**{setting: value})  # type: ignore[arg-type]


def test_resume_refuses_other_dense_levels(tiny_dataset_zip: Path, tmp_path: Path) -> None:
    data = load_dataset(tiny_dataset_zip)
    sparse = {"architecture": "sparse-unet", "copies_per_epoch": 1}
    Trainer(data, _config(1, **sparse), tmp_path / "run").run()
    trainer = Trainer(data, _config(2, **sparse, dense_levels=1), tmp_path / "run")
    with pytest.raises(TrainingStateError, match="dense_levels 0"):
        trainer.resume()


def test_dense_levels_are_for_the_sparse_networks_only() -> None:
    assert TrainConfig(dense_levels=3).dense_levels == 3
    with pytest.raises(GraspStudioError, match="dense_levels"):
        TrainConfig(architecture="resunet-pre", dense_levels=1)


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


def test_default_epoch_shows_each_model_in_each_symmetry_once() -> None:
    categories = ("mug",) * 5 + ("lamp",) * 2
    models, elements = epoch_samples(len(categories), 8, np.random.default_rng(0))
    assert sorted(zip(models.tolist(), elements.tolist(), strict=True)) == [
        (m, e) for m in range(7) for e in range(8)
    ]


def test_resume_rewrites_the_log_from_the_state_once_per_epoch(
    tiny_dataset_zip: Path, tmp_path: Path
) -> None:
    data = load_dataset(tiny_dataset_zip)
    first = Trainer(data, _config(1), tmp_path / "old")
    first.run()
    log = first.paths["log"]
    rows = list(csv.DictReader(log.open()))
    old_columns = [c for c in rows[0] if c != "val_category_iou"]
    with log.open("w", newline="") as handle:  # as written before the column existed
        writer = csv.DictWriter(handle, fieldnames=old_columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    resumed = Trainer(data, _config(2), tmp_path / "old")
    resumed.resume()
    resumed.run()
    rewritten = list(csv.DictReader(log.open()))
    assert [int(r["epoch"]) for r in rewritten] == [1, 2]
    assert all(r["val_category_iou"] not in ("", None) for r in rewritten)
    # A kill after the state was saved but before (or after) the row was appended: the row
    # is there once either way after resuming.
    with log.open("a", newline="") as handle:
        handle.write(log.read_text().splitlines()[-1] + "\n")
    again = Trainer(data, _config(3), tmp_path / "old")
    again.resume()
    again.run()
    assert [int(r["epoch"]) for r in csv.DictReader(log.open())] == [1, 2, 3]


def test_split_seed_keeps_the_split_while_the_seed_changes_the_weights(
    tiny_dataset_zip: Path, tmp_path: Path
) -> None:
    data = load_dataset(tiny_dataset_zip)
    first = Trainer(data, _config(1), tmp_path / "a")
    rerun = Trainer(data, _config(1, seed=1, split_seed=0), tmp_path / "b")
    other = Trainer(data, _config(1, seed=1), tmp_path / "c")
    assert rerun.split.to_dict()["train"] == first.split.to_dict()["train"]
    assert other.split.to_dict()["train"] != first.split.to_dict()["train"]
    weights = [next(t.model.parameters()) for t in (first, rerun)]
    assert not torch.equal(*weights)
