"""K-fold cross-validation: the fold assignment, the fold splits a run trains on, the ranking
statistics, and the script that trains and scores every fold."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grasp_studio.checkpoints import load_checkpoint
from grasp_studio.dataset import Split, fold_assignment, fold_split, load_dataset
from grasp_studio.errors import GraspStudioError
from grasp_studio.training import TrainConfig, run_split
from grasp_studio.training.cross_validation import paired_difference, t_interval

REPO_ROOT = Path(__file__).resolve().parents[1]
# The paper's category sizes in the 451-model copy.
CATEGORIES = ["mug"] * 120 + ["chair"] * 136 + ["knife"] * 115 + ["guitar"] * 40 + ["lamp"] * 40


def test_fold_assignment_is_deterministic_stratified_and_disjoint() -> None:
    first = fold_assignment(CATEGORIES, folds=5, seed=0)
    assert np.array_equal(first, fold_assignment(CATEGORIES, folds=5, seed=0))
    assert not np.array_equal(first, fold_assignment(CATEGORIES, folds=5, seed=1))
    names = np.asarray(CATEGORIES)
    for category in set(CATEGORIES):
        counts = np.bincount(first[names == category], minlength=5)
        assert counts.max() - counts.min() <= 1, category
    totals = np.bincount(first, minlength=5)
    assert totals.max() - totals.min() <= 1
    # Every model in exactly one test fold; within a fold the parts are disjoint.
    tests = [fold_split(CATEGORIES, fold=k, folds=5, seed=0) for k in range(5)]
    assert np.array_equal(np.sort(np.concatenate([s.test for s in tests])), np.arange(451))
    for split in tests:
        parts = [set(split.train.tolist()), set(split.val.tolist()), set(split.test.tolist())]
        assert sum(map(len, parts)) == 451
        assert not (parts[0] & parts[1] or parts[0] & parts[2] or parts[1] & parts[2])
        assert set(names[split.val]) == set(CATEGORIES)


def test_fold_split_round_trips_through_its_record() -> None:
    split = fold_split(CATEGORIES, fold=3, folds=5, seed=7)
    again = Split.from_dict(json.loads(json.dumps(split.to_dict())))
    assert again.fold == (3, 5)
    assert np.array_equal(again.test, split.test) and np.array_equal(again.val, split.val)


def test_the_run_seed_changes_the_weights_never_the_folds() -> None:
    one = run_split(CATEGORIES, TrainConfig(folds=5, fold=2, seed=0))
    other = run_split(CATEGORIES, TrainConfig(folds=5, fold=2, seed=9))
    assert np.array_equal(one.test, other.test) and np.array_equal(one.val, other.val)
    moved = run_split(CATEGORIES, TrainConfig(folds=5, fold=2, split_seed=1))
    assert not np.array_equal(one.test, moved.test)


@pytest.mark.parametrize(("folds", "fold"), [(1, 0), (5, 5), (5, -1)])
def test_bad_fold_settings_are_refused(folds: int, fold: int) -> None:
    with pytest.raises(GraspStudioError, match="fold"):
        TrainConfig(folds=folds, fold=fold)


def test_paired_difference_uses_shared_folds_and_a_t_interval() -> None:
    difference = paired_difference({0: 70.0, 1: 72.0, 2: 74.0}, {0: 69.0, 1: 70.0, 3: 50.0})
    assert difference.n == 2 and difference.mean == pytest.approx(1.5)
    # Two differences 1 and 2: sd 0.707, t(0.975, 1) = 12.706.
    assert difference.high - difference.mean == pytest.approx(12.706 * 0.7071 / 2**0.5, rel=1e-3)
    single = t_interval([3.0])
    assert single.mean == 3.0 and np.isnan(single.low)


def test_cross_validation_trains_every_fold_resumably_and_ranks(
    tiny_dataset_zip: Path, tmp_path: Path
) -> None:
    runs = tmp_path / "cv"
    command = [
        sys.executable, str(REPO_ROOT / "scripts" / "cross_validate.py"), "train",
        "--runs", str(runs), "--data", str(tiny_dataset_zip), "--folds", "3", "--epochs", "1",
        "--", "--arch", "unet", "--base-width", "4", "--levels", "2", "--threads", "1",
        "--copies-per-epoch", "1",
    ]  # fmt: skip
    subprocess.run(command, check=True, cwd=tmp_path, capture_output=True)
    data = load_dataset(tiny_dataset_zip)
    tested = []
    for fold in range(3):
        info = load_checkpoint(runs / f"fold{fold}.safetensors")[1]
        assert info.split is not None and info.split["fold"] == [fold, 3]
        tested.extend(info.split["test"])
    assert sorted(tested) == list(range(len(data)))
    # Finished folds are skipped: a second call trains nothing and leaves the weights alone.
    before = (runs / "fold0.safetensors").read_bytes()
    subprocess.run(command, check=True, cwd=tmp_path, capture_output=True)
    assert (runs / "fold0.safetensors").read_bytes() == before
    copy = tmp_path / "cv-copy"
    shutil.copytree(runs, copy)
    summary = [
        sys.executable, str(REPO_ROOT / "scripts" / "cross_validate.py"), "summary",
        "--runs", str(runs), str(copy), "--data", str(tiny_dataset_zip), "--epochs", "1", "--json",
    ]  # fmt: skip
    done = subprocess.run(summary, check=True, cwd=tmp_path, capture_output=True, text=True)
    report = json.loads(done.stdout)
    entry = report["candidates"][str(runs)]
    assert sorted(entry["per_fold"]) == ["0", "1", "2"] and entry["mean"]["n"] == 3
    # A candidate against its copy: a zero difference over all three folds.
    (pair,) = report["paired"].values()
    assert pair == {"mean": 0.0, "low": 0.0, "high": 0.0, "n": 3}
