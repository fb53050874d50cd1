"""scripts/label_stats.py: label share and height per category, on hand-made columns."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO_ROOT, write_dataset_zip


def _column(top_labelled: int) -> tuple[np.ndarray, np.ndarray]:
    """A 10-voxel column at z 0..9 whose top ``top_labelled`` voxels are graspable."""
    occupancy = np.zeros((32, 32, 32), dtype=bool)
    occupancy[5, 5, :10] = True
    graspable = np.zeros_like(occupancy)
    graspable[5, 5, 10 - top_labelled : 10] = True
    return occupancy, graspable


def test_share_and_height_per_category(tmp_path: Path) -> None:
    pairs = [_column(2), _column(4)]  # shares 0.2 and 0.4; heights 8.5/9 and 7.5/9
    data = write_dataset_zip(
        tmp_path / "dataset.zip",
        {"pole": (np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs]))},
    )
    ran = subprocess.run(
        [sys.executable, str(REPO_ROOT / "scripts" / "label_stats.py"), "--data", str(data),
         "--json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    pole = json.loads(ran.stdout)["pole"]
    assert pole["n_models"] == 2
    assert pole["share_p50"] == pytest.approx(0.3)
    assert pole["share_p10"] == pytest.approx(0.22)  # linear interpolation between 0.2 and 0.4
    assert pole["height_p50"] == pytest.approx(8.0 / 9.0)
