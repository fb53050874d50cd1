"""How much does a network's IoU depend on which top-view orientation an object is shown in?

The dataset's models stand in ShapeNet's canonical orientation; the networks were trained on
all 8 top-view symmetries of them (4 yaws, each also mirrored) equally often, so no
orientation is favoured by training. This script turns the models of a split (grids and labels
alike) by each symmetry and scores the checkpoint on each: the spread is how much a change of
orientation alone moves the IoU. On the split the best epoch was chosen on (val), element 0,
the canonical orientation, carries that choice; the other seven do not.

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
from grasp_studio.dataset import DIHEDRAL_ELEMENTS, load_dataset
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
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    try:
        data = load_dataset(args.data)
        split = shared_recorded_split(args.checkpoints, data)
        subset = data.subset(split.indices(args.split))
        predictors = [Predictor.from_checkpoint(p) for p in args.checkpoints]
    except GraspStudioError as error:
        raise SystemExit(f"error: {error}") from None
    views = [subset.turned(element) for element in range(DIHEDRAL_ELEMENTS)]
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
    result = {"split": args.split, "n_models": len(subset), "networks": networks}
    if args.json:
        print(json.dumps(result))
        return
    print(f"{args.split} ({len(subset)} models), category-mean IoU per orientation 0..7:")
    for path, row in networks.items():
        cells = " ".join(f"{v:.3f}" for v in row["per_element"])
        print(f"{path}: {cells}  mean {row['mean_over_elements']:.3f}")


if __name__ == "__main__":
    main()
