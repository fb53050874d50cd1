"""How consistent are the dataset's graspable labels within each category?

Per category: how much of an object is labelled graspable (graspable voxels / occupied
voxels) and where the label sits (mean height of the graspable voxels, 0 at the object's
lowest occupied voxel, 1 at its highest), as medians with 10th and 90th percentiles over the
models. A category whose labels sit at very different heights or cover very different shares
of the object is one a network cannot fit well from shape alone.

Usage::

    python scripts/label_stats.py [--data PATH/dataset.zip] [--json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from grasp_studio.commands import DEFAULT_DATA
from grasp_studio.dataset import GraspDataset, load_dataset


def label_share_and_height(occupancy: np.ndarray, graspable: np.ndarray) -> tuple[float, float]:
    """(graspable / occupied voxels, mean label height in [0, 1]) of one model.

    Raises:
        ValueError: a model with no graspable voxel (its occupied voxels hold the labels).
    """
    if not graspable.any():
        raise ValueError("model has no graspable voxel")
    heights = np.nonzero(occupancy)[2]
    low, high = heights.min(), heights.max()
    label_heights = np.nonzero(graspable)[2]
    share = float(graspable.sum() / occupancy.sum())
    return share, float((label_heights.mean() - low) / max(high - low, 1))


def category_label_stats(data: GraspDataset) -> dict[str, dict[str, float]]:
    """Per category: model count and the 10th / 50th / 90th percentiles of share and height."""
    names = np.asarray(data.categories)
    stats: dict[str, dict[str, float]] = {}
    for category in data.category_names:
        values = np.array(
            [
                label_share_and_height(data.occupancy[i], data.graspable[i])
                for i in np.flatnonzero(names == category)
                if data.graspable[i].any()
            ]
        )
        row: dict[str, float] = {"n_models": float(len(values))}
        for column, name in enumerate(("share", "height")):
            for percentile in (10, 50, 90):
                row[f"{name}_p{percentile}"] = float(np.percentile(values[:, column], percentile))
        stats[category] = row
    return stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    stats = category_label_stats(load_dataset(args.data))
    if args.json:
        print(json.dumps(stats))
        return
    print(f"{'category':<10}{'models':>7}  share p10 / p50 / p90   height p10 / p50 / p90")
    for category, row in stats.items():
        share = " / ".join(f"{row[f'share_p{p}']:.3f}" for p in (10, 50, 90))
        height = " / ".join(f"{row[f'height_p{p}']:.2f}" for p in (10, 50, 90))
        print(f"{category:<10}{int(row['n_models']):>7}  {share:<22} {height}")


if __name__ == "__main__":
    main()
