"""scripts/ensemble_iou.py: an ensemble averages its members' probabilities on one split."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grasp_studio.dataset import load_dataset, split_by_model
from grasp_studio.evaluation import evaluate_probabilities
from grasp_studio.predict import Predictor
from tests.conftest import REPO_ROOT, centred_checkpoint


def _ensemble(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(REPO_ROOT / "scripts" / "ensemble_iou.py"), *args, "--threads", "1"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_ensemble_scores_the_mean_probability(tiny_dataset_zip: Path, tmp_path: Path) -> None:
    first = centred_checkpoint(tmp_path / "a.safetensors", tiny_dataset_zip, seed=1)
    second = centred_checkpoint(tmp_path / "b.safetensors", tiny_dataset_zip, seed=2)
    ran = _ensemble(str(first), str(second), "--data", str(tiny_dataset_zip), "--json")
    assert ran.returncode == 0, ran.stderr
    result = json.loads(ran.stdout)

    data = load_dataset(tiny_dataset_zip)
    val = data.subset(split_by_model(data.categories, seed=0).val)
    probabilities = [
        Predictor.from_checkpoint(p).predict_batch(val.occupancy) for p in (first, second)
    ]
    members = [evaluate_probabilities(p, val).mean_iou for p in probabilities]
    expected = evaluate_probabilities(np.mean(probabilities, axis=0), val).mean_iou
    assert result["n_models"] == len(val) and result["split"] == "val"
    assert list(result["members"].values()) == pytest.approx(members)
    assert result["ensemble_mean_iou"] == pytest.approx(expected)

    alone = json.loads(
        _ensemble(str(first), str(first), "--data", str(tiny_dataset_zip), "--json").stdout
    )
    assert alone["ensemble_mean_iou"] == pytest.approx(members[0])
    # The case is not trivial: the two members and their ensemble all score differently.
    assert len({round(v, 6) for v in (*members, expected)}) == 3 and min(members) > 0


def test_members_of_different_splits_are_one_line_error(
    tiny_dataset_zip: Path, tmp_path: Path
) -> None:
    first = centred_checkpoint(tmp_path / "a.safetensors", tiny_dataset_zip, seed=1)
    other = centred_checkpoint(tmp_path / "b.safetensors", tiny_dataset_zip, seed=1, split_seed=5)
    ran = _ensemble(str(first), str(other), "--data", str(tiny_dataset_zip))
    assert ran.returncode == 1
    assert ran.stderr.strip() == "error: the checkpoints were not all trained on the same split"
