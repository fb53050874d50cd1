"""Scoring a network in each of the 8 top-view orientations, and with test-time augmentation.

Covers scripts/orientation_iou.py and the --orientations and --tta switches of
scripts/compare_networks.py; each expected figure is computed here another way.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from grasp_studio.dataset import dihedral_transform, load_dataset, split_by_model
from grasp_studio.evaluation import evaluate, iou_per_object, mean_over_categories
from grasp_studio.predict import Predictor
from tests.conftest import REPO_ROOT, centred_checkpoint


def _script(name: str, *args: str) -> dict[str, Any]:
    ran = subprocess.run(
        [sys.executable, str(REPO_ROOT / "scripts" / name), *args, "--threads", "1", "--json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    return json.loads(ran.stdout)


def _per_object_by_element(
    predictor: Predictor, occupancy: np.ndarray, labels: np.ndarray
) -> np.ndarray:
    """IoU per object (8, N) of the models turned by each element, turned by hand here."""
    rows = []
    for element in range(8):
        grids = np.ascontiguousarray(dihedral_transform(occupancy, element))
        probabilities = predictor.predict_batch(grids)
        rows.append(iou_per_object(probabilities >= 0.5, dihedral_transform(labels, element)))
    return np.array(rows)


def test_each_orientation_is_scored_and_averaged(tiny_dataset_zip: Path, tmp_path: Path) -> None:
    checkpoint = centred_checkpoint(tmp_path / "a.safetensors", tiny_dataset_zip, seed=1)
    data = load_dataset(tiny_dataset_zip)
    train = data.subset(split_by_model(data.categories, seed=0).train)
    by_element = _per_object_by_element(
        Predictor.from_checkpoint(checkpoint), train.occupancy, train.graspable
    )
    expected = [mean_over_categories(row, train.categories)[0] for row in by_element]

    result = _script("orientation_iou.py", str(checkpoint), "--data", str(tiny_dataset_zip),
                     "--split", "train")  # fmt: skip
    row = result["networks"][str(checkpoint)]
    assert result["n_models"] == len(train)
    assert row["per_element"] == pytest.approx(expected)
    assert row["mean_over_elements"] == pytest.approx(np.mean(expected))
    assert row["mean_over_turned_elements"] == pytest.approx(np.mean(expected[1:]))
    # Untrained, the network is not symmetric: the orientations score differently.
    assert len({round(v, 6) for v in expected}) > 1


def test_compare_averages_orientations_and_applies_tta(
    tiny_dataset_zip: Path, tmp_path: Path
) -> None:
    checkpoint = centred_checkpoint(tmp_path / "a.safetensors", tiny_dataset_zip, seed=1)
    data = load_dataset(tiny_dataset_zip)
    train = data.subset(split_by_model(data.categories, seed=0).train)
    predictor = Predictor.from_checkpoint(checkpoint)
    by_element = _per_object_by_element(predictor, train.occupancy, train.graspable)
    args = (str(checkpoint), str(checkpoint), "--data", str(tiny_dataset_zip), "--split", "train")

    turned = _script("compare_networks.py", *args, "--orientations")
    expected = mean_over_categories(by_element.mean(axis=0), train.categories)[0]
    assert turned["first_mean_iou"] == pytest.approx(expected)
    assert turned["second_mean_iou"] == pytest.approx(expected)

    augmented = _script("compare_networks.py", *args, "--tta", "second")
    averaged = Predictor.from_checkpoint(checkpoint, test_time_augmentation=True)
    tta_iou = iou_per_object(averaged.predict_batch(train.occupancy) >= 0.5, train.graspable)
    plain = mean_over_categories(by_element[0], train.categories)[0]
    assert augmented["first_mean_iou"] == pytest.approx(plain)
    assert augmented["second_mean_iou"] == pytest.approx(
        mean_over_categories(tta_iou, train.categories)[0]
    )
    assert augmented["first_mean_iou"] != pytest.approx(augmented["second_mean_iou"])


def test_yaws_are_scored_plain_and_aligned(tiny_dataset_zip: Path, tmp_path: Path) -> None:
    checkpoint = centred_checkpoint(tmp_path / "a.safetensors", tiny_dataset_zip, seed=1)
    data = load_dataset(tiny_dataset_zip)
    train = data.subset(split_by_model(data.categories, seed=0).train)
    predictor = Predictor.from_checkpoint(checkpoint)
    views = [train.yawed(np.radians(a)) for a in (15.0, 45.0, 75.0)]

    def score(align: str | None, masked: bool = False) -> tuple[list[float], float]:
        per_view = [evaluate(predictor, v, align=align) for v in views]  # type: ignore[arg-type]
        by_object = np.mean(
            [r.masked_per_object if masked else r.per_object for r in per_view], axis=0
        )
        return [r.mean_iou for r in per_view], mean_over_categories(by_object, train.categories)[0]

    data_args = ("--data", str(tiny_dataset_zip), "--split", "train")
    result = _script("orientation_iou.py", str(checkpoint), *data_args, "--yaws", "3")
    row = result["networks"][str(checkpoint)]
    assert result["yaw_degrees"] == pytest.approx([15.0, 45.0, 75.0])
    plain_per_yaw, plain = score(None)
    assert row["per_yaw"] == pytest.approx(plain_per_yaw)
    assert row["mean_over_yaws"] == pytest.approx(np.mean(plain_per_yaw))

    aligned = _script("compare_networks.py", str(checkpoint), str(checkpoint), *data_args,
                      "--yaws", "3", "--align", "second")  # fmt: skip
    assert aligned["first_mean_iou"] == pytest.approx(plain)
    assert aligned["second_mean_iou"] == pytest.approx(score("rectangle")[1])
    assert aligned["second_mean_iou"] != pytest.approx(plain)
    # An aligned prediction reaches only occupied voxels: --masked scores both sides so.
    masked = _script("compare_networks.py", str(checkpoint), str(checkpoint), *data_args,
                     "--yaws", "3", "--align", "second", "--masked")  # fmt: skip
    assert masked["first_mean_iou"] == pytest.approx(score(None, masked=True)[1])
    assert masked["first_mean_iou"] != pytest.approx(plain)
    assert masked["second_mean_iou"] == pytest.approx(score("rectangle", masked=True)[1])
