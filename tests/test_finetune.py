"""Fine-tuning from label sets: the IoU rises, the parent stays as it was, bad files are refused."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from grasp_studio.checkpoints import CheckpointInfo, read_checkpoint_info, save_checkpoint
from grasp_studio.finetune import (
    FinetuneConfig,
    FinetuneError,
    FinetuneProgress,
    output_path,
    run_finetune,
)
from grasp_studio.label_sets import (
    LabelSetError,
    find_label_sets,
    label_set_grids,
    load_label_set,
    load_label_sets,
)
from grasp_studio.networks import build_network
from grasp_studio.objects import generate_object, load_labels, save_labels, save_object
from tests.conftest import REPO_ROOT

# The dense Res-U-Net finds no graspable part on the generated bottles (IoU 0): two steps at a
# constant rate on two bottles teach it the neck (a step of the dense network, unlike the
# shipped sparse one's, moves it far).
DENSE_RESUNET = REPO_ROOT / "checkpoints" / "dense" / "resunet.safetensors"
FEW_STEPS = FinetuneConfig(
    steps=2,
    max_seconds=0.0,
    batch_size=2,
    learning_rate=3e-4,
    schedule="constant",
    variants=1,
    threads=1,
)
# The other tests need the loop, not the learning: a tiny network, one step.
ONE_STEP = FinetuneConfig(steps=1, max_seconds=0.0, batch_size=2, variants=1, threads=1)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _generated(folder: Path, category: str, seeds: range) -> Path:
    """Generated objects saved with their labels, as ``grasp-studio objects generate`` does."""
    for seed in seeds:
        save_object(generate_object(category, seed), folder)
    return folder


@pytest.fixture(scope="module")
def parent(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = build_network("unet", base_width=4, levels=2).eval()
    path = tmp_path_factory.mktemp("parent") / "tiny.safetensors"
    return save_checkpoint(path, model, CheckpointInfo("unet", base_width=4, levels=2))


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    if not DENSE_RESUNET.is_file():
        pytest.skip(f"{DENSE_RESUNET} is not there")
    labels = _generated(tmp_path_factory.mktemp("labels"), "bottle", range(2))
    before = _sha256(DENSE_RESUNET)
    reports: list[FinetuneProgress] = []
    result = run_finetune(
        labels,
        checkpoint=DENSE_RESUNET,
        out=tmp_path_factory.mktemp("out"),
        config=FEW_STEPS,
        protected=(DENSE_RESUNET.parent,),
        progress=reports.append,
    )
    return result, reports, before, labels


def test_iou_rises_and_progress_is_reported(taught: tuple) -> None:
    result, reports, _, _ = taught
    assert result.iou_before < 0.05
    assert result.iou_after > result.iou_before + 0.2
    assert result.evaluated_on == "training" and result.n_objects == 2
    assert result.steps == FEW_STEPS.steps and not result.cancelled
    steps = [r.step for r in reports if r.phase == "training"]
    assert steps == list(range(1, FEW_STEPS.steps + 1))
    assert reports[-1].fraction == 1.0
    assert all(a.fraction <= b.fraction for a, b in itertools.pairwise(reports))


def test_parent_unchanged_and_named_in_the_new_checkpoint(taught: tuple) -> None:
    result, _, before, labels = taught
    assert _sha256(DENSE_RESUNET) == before
    assert result.checkpoint is not None
    assert result.checkpoint.parent != DENSE_RESUNET.parent
    info = read_checkpoint_info(result.checkpoint)
    assert info.training["parent"] == str(DENSE_RESUNET)
    assert info.training["parent_sha256"] == before
    assert sorted(info.training["label_files"]) == sorted(
        str(p) for p, _ in find_label_sets(labels)
    )
    assert info.metrics["finetune_iou_after"] == result.iou_after
    assert set(result.to_dict()) >= {
        "iou_before",
        "iou_after",
        "n_objects",
        "seconds",
        "checkpoint",
    }


def test_shipped_folder_and_parent_are_refused(tmp_path: Path, parent: Path) -> None:
    with pytest.raises(FinetuneError, match="parent checkpoint"):
        output_path(parent, parent)
    with pytest.raises(FinetuneError, match="shipped"):
        output_path(parent.parent / "sub", parent, protected=(parent.parent,))
    existing = save_checkpoint(
        tmp_path / "x.safetensors",
        build_network("unet", base_width=2, levels=1),
        CheckpointInfo("unet", base_width=2, levels=1),
    )
    with pytest.raises(FinetuneError, match="never overwritten"):
        output_path(existing, parent)
    # A folder gets the next free name.
    assert output_path(tmp_path, parent).name == "tiny-taught-1.safetensors"


def test_cancel_writes_nothing(tmp_path: Path, parent: Path) -> None:
    labels = _generated(tmp_path / "labels", "cup", range(1))
    cancel = threading.Event()

    def stop_after_first_step(report: FinetuneProgress) -> None:
        if report.phase == "training":
            cancel.set()

    result = run_finetune(
        labels,
        checkpoint=parent,
        out=tmp_path / "out",
        config=dataclasses.replace(ONE_STEP, steps=3),
        progress=stop_after_first_step,
        cancel=cancel,
    )
    assert result.cancelled and result.steps == 1 and result.checkpoint is None
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def test_wrong_length_labels_refused_naming_the_file(tmp_path: Path) -> None:
    obj = generate_object("bottle", 0)
    _, label_path = save_object(obj, tmp_path)
    assert label_path is not None
    stored = load_labels(label_path)
    save_labels(
        label_path,
        stored.points,
        stored.labels,
        face_labels=stored.face_labels[:-5],
        metadata=stored.metadata,
    )
    with pytest.raises(LabelSetError) as error:
        load_label_sets(tmp_path)
    message = str(error.value)
    assert str(label_path) in message and "face labels" in message and "\n" not in message


def test_point_cloud_label_count_must_match(tmp_path: Path) -> None:
    points = generate_object("cup", 0).sample_points(1500, seed=0)[0]
    cloud = tmp_path / "cup-cloud.npy"
    np.save(cloud, points)
    label_path = tmp_path / "cup-cloud.labels.npz"
    save_labels(label_path, points[:1000], np.ones(1000, dtype=bool), metadata={})
    with pytest.raises(
        LabelSetError, match=r"\(1000 points\) do not fit cup-cloud \(1500 points\)"
    ):
        load_label_set(label_path, cloud)


def test_another_objects_labels_refused(tmp_path: Path) -> None:
    bottle_path, _ = save_object(generate_object("bottle", 0), tmp_path / "a")
    _, mug_labels = save_object(generate_object("mug", 0), tmp_path / "b")
    assert mug_labels is not None
    wrong = tmp_path / "a" / "bottle-0000.labels.npz"
    wrong.write_bytes(mug_labels.read_bytes())
    with pytest.raises(LabelSetError) as error:
        load_label_set(wrong, bottle_path)
    assert str(wrong) in str(error.value) and "do not fit bottle-0000" in str(error.value)
    # Its own labels fit.
    _, own = save_object(generate_object("bottle", 0), tmp_path / "c")
    assert load_label_set(own, tmp_path / "c" / "bottle-0000.obj").labels.any()


def test_label_file_alone_counts_and_grids_follow_the_pipeline(tmp_path: Path) -> None:
    obj = generate_object("mug", 1)
    points, labels = obj.sample_points(20_000, seed=0)
    save_labels(tmp_path / "mug-1.labels.npz", points, labels, metadata={"category": "mug"})
    (label_set,) = load_label_sets(tmp_path)
    assert label_set.object_path is None and label_set.category == "mug"
    occupancy, graspable = label_set_grids(label_set)
    assert occupancy.shape == (32, 32, 32) and not (graspable & ~occupancy).any()
    # The network's input density (about 2048 points), not the dense 20 000-point shell.
    dense = label_set_grids(label_set, network_points=0)[0]
    assert occupancy.sum() < 0.8 * dense.sum()
    assert graspable.any()


def test_unlabelled_and_empty_folders_refused(tmp_path: Path) -> None:
    with pytest.raises(LabelSetError, match="no label sets"):
        load_label_sets(tmp_path)
    points = generate_object("cup", 0).sample_points(500, seed=0)[0]
    save_labels(tmp_path / "cup.labels.npz", points, np.zeros(500, dtype=bool), metadata={})
    with pytest.raises(LabelSetError, match="nothing to learn"):
        load_label_sets(tmp_path)


def test_cli_refuses_bad_label_file_in_one_line(
    tmp_path: Path, parent: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from grasp_studio.cli import main

    broken = tmp_path / "labels"
    broken.mkdir()
    (broken / "cup.labels.npz").write_bytes(b"not a zip")
    with pytest.raises(SystemExit) as exit_info:
        main(
            [
                "finetune",
                "--labels",
                str(broken),
                "--checkpoint",
                str(parent),
                "--out",
                str(tmp_path / "out"),
                "--json",
            ]
        )
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "cup.labels.npz" in err and "\n" not in err


def test_cli_json(tmp_path: Path, parent: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from grasp_studio.cli import main

    labels = _generated(tmp_path / "labels", "cup", range(1))
    main(
        [
            "finetune",
            "--labels",
            str(labels),
            "--checkpoint",
            str(parent),
            "--out",
            str(tmp_path / "out"),
            "--steps",
            "1",
            "--batch-size",
            "2",
            "--threads",
            "1",
            "--data",
            str(tmp_path / "missing.zip"),
            "--json",
        ]
    )
    printed = json.loads(capsys.readouterr().out)
    assert printed["n_objects"] == 1 and printed["steps"] == 1
    assert Path(printed["checkpoint"]).is_file() and "not found" in printed["replay"]


def test_replay_takes_the_recorded_train_split_only(tmp_path: Path, tiny_dataset_zip: Path) -> None:
    from grasp_studio.dataset import Split, load_dataset
    from grasp_studio.finetune import load_replay
    from tests.conftest import centred_checkpoint

    checkpoint = centred_checkpoint(tmp_path / "c.safetensors", tiny_dataset_zip, seed=0)
    info = read_checkpoint_info(checkpoint)
    replay, note = load_replay(tiny_dataset_zip, checkpoint, info)
    split = Split.from_dict(info.split)
    data = load_dataset(tiny_dataset_zip)
    assert replay is not None and "train split" in note
    assert np.array_equal(replay.occupancy, data.occupancy[split.train])
    other = tmp_path / "other.safetensors"
    save_checkpoint(
        other,
        build_network("unet", base_width=2, levels=1),
        CheckpointInfo("unet", base_width=2, levels=1),
    )
    none, why = load_replay(tiny_dataset_zip, other, read_checkpoint_info(other))
    assert none is None and "no split recorded" in why


def test_a_checkpoint_appearing_at_the_chosen_name_is_kept(tmp_path: Path, parent: Path) -> None:
    """The free name is claimed when the file is written, not only when it was chosen."""
    labels = _generated(tmp_path / "labels", "cup", range(1))
    out = tmp_path / "out"
    chosen = out / "tiny-taught-1.safetensors"

    def another_run_saves_first(report: FinetuneProgress) -> None:
        if report.phase == "saving" and not chosen.exists():
            out.mkdir(exist_ok=True)
            chosen.write_bytes(b"another run's checkpoint")

    result = run_finetune(
        labels, checkpoint=parent, out=out, config=ONE_STEP, progress=another_run_saves_first
    )
    assert chosen.read_bytes() == b"another run's checkpoint"
    assert result.checkpoint == out / "tiny-taught-2.safetensors"
    assert read_checkpoint_info(result.checkpoint).architecture == "unet"


def test_diverged_weights_are_not_saved(tmp_path: Path, parent: Path) -> None:
    """A learning rate finite as a float64 but infinite as float32 weights: nothing written."""
    from grasp_studio.checkpoints import CheckpointError

    labels = _generated(tmp_path / "labels", "cup", range(1))
    out = tmp_path / "out"
    with pytest.raises(FinetuneError, match="learning_rate must be positive and finite"):
        dataclasses.replace(ONE_STEP, learning_rate=math.inf)
    config = dataclasses.replace(ONE_STEP, learning_rate=1e39)
    with pytest.raises(CheckpointError, match=r"not written: \d+ of \d+ weights are not finite"):
        run_finetune(labels, checkpoint=parent, out=out, config=config)
    assert not out.exists() or not list(out.iterdir())
