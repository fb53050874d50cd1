"""How much does a network's IoU depend on which top-view orientation an object is shown in?

The dataset's models stand in ShapeNet's canonical orientation; the networks were trained on
all 8 top-view symmetries of them (4 yaws, each also mirrored) equally often, so no
orientation is favoured by training. This script turns the models of a split (grids and labels
alike) by each symmetry and scores the checkpoint on each: the spread is how much a change of
orientation alone moves the IoU. On the split the best epoch was chosen on (val), element 0,
the canonical orientation, carries that choice; the other seven do not.

``--yaws N`` also turns the models by N yaws between the symmetries (evenly spaced in
(0°, 90°)) and voxelizes them again, as the simulator sees an object standing at that yaw:
the dataset's split holds only the canonical orientation, the simulator any.

Usage::

    python scripts/orientation_iou.py checkpoints/resunet.safetensors \\
        checkpoints/unet.safetensors --split val --json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from grasp_studio.checkpoints import shared_recorded_split
from grasp_studio.commands import DEFAULT_DATA
from grasp_studio.dataset import DIHEDRAL_ELEMENTS, in_between_yaws_degrees, load_dataset
from grasp_studio.errors import GraspStudioError
from grasp_studio.evaluation import evaluate
from grasp_studio.predict import Predictor


def main() -> None:
    """Score each checkpoint in each orientation; print a summary (or JSON)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--split", default="val", choices=("train", "val", "test"))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--yaws", type=int, default=0, help="also score N in-between yaws")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.yaws < 0:
        raise SystemExit(f"error: --yaws must be 0 or more, got {args.yaws}")

    try:
        data = load_dataset(args.data)
        split = shared_recorded_split(args.checkpoints, data)
        subset = data.subset(split.indices(args.split))
        predictors = [Predictor.from_checkpoint(p) for p in args.checkpoints]
    except GraspStudioError as error:
        raise SystemExit(f"error: {error}") from None
    views = [subset.turned(element) for element in range(DIHEDRAL_ELEMENTS)]
    yaw_degrees = in_between_yaws_degrees(args.yaws)
    yawed_views = [subset.yawed(np.radians(angle)) for angle in yaw_degrees]
    networks = {}
    for path, predictor in zip(args.checkpoints, predictors, strict=True):
        results = [evaluate(predictor, view) for view in views]
        per_element = [r.mean_iou for r in results]
        networks[str(path)] = {
            "per_element": per_element,
            "mean_over_elements": float(np.mean(per_element)),
            "mean_over_turned_elements": float(np.mean(per_element[1:])),
            "per_category_mean_over_elements": {
                name: float(np.mean([r.per_category[name] for r in results]))
                for name in subset.category_names
            },
        }
        if yawed_views:
            per_yaw = [evaluate(predictor, view).mean_iou for view in yawed_views]
            networks[str(path)] |= {"per_yaw": per_yaw, "mean_over_yaws": float(np.mean(per_yaw))}
    result = {
        "split": args.split,
        "n_models": len(subset),
        "yaw_degrees": yaw_degrees,
        "networks": networks,
    }
    if args.json:
        print(json.dumps(result))
        return
    print(f"{args.split} ({len(subset)} models), category-mean IoU per orientation 0..7:")
    for path, row in networks.items():
        cells = " ".join(f"{v:.3f}" for v in row["per_element"])
        print(f"{path}: {cells}  mean {row['mean_over_elements']:.3f}")
        if "per_yaw" in row:
            cells = " ".join(f"{v:.3f}" for v in row["per_yaw"])
            print(f"  at yaws {yaw_degrees} degrees: {cells}  mean {row['mean_over_yaws']:.3f}")


if __name__ == "__main__":
    main()
