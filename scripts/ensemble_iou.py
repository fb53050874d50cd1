"""IoU of an ensemble that averages the probabilities of several checkpoints.

Every checkpoint must record the same split of the same data (hash), so that no member was
trained on a model of the split evaluated. Prints each member's category-mean IoU and the
ensemble's (prediction: mean probability >= 0.5, the evaluation's usual threshold).

Usage::

    python scripts/ensemble_iou.py checkpoints/resunet.safetensors \\
        runs/v12/resunet-pre-seed1.safetensors --split val --json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from grasp_studio.checkpoints import shared_recorded_split
from grasp_studio.commands import DEFAULT_DATA
from grasp_studio.dataset import load_dataset
from grasp_studio.errors import GraspStudioError
from grasp_studio.evaluation import evaluate_probabilities, predict_probabilities
from grasp_studio.predict import Predictor


def main() -> None:
    """Evaluate each member and the ensemble on one split; print a summary (or JSON)."""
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
        probabilities = [
            predict_probabilities(Predictor.from_checkpoint(p), subset) for p in args.checkpoints
        ]
    except GraspStudioError as error:
        raise SystemExit(f"error: {error}") from None
    members = {
        str(path): evaluate_probabilities(p, subset).mean_iou
        for path, p in zip(args.checkpoints, probabilities, strict=True)
    }
    ensemble = evaluate_probabilities(np.mean(probabilities, axis=0), subset)
    result = {
        "split": args.split,
        "n_models": len(subset),
        "members": members,
        "ensemble_mean_iou": ensemble.mean_iou,
        "ensemble_per_category": ensemble.per_category,
    }
    if args.json:
        print(json.dumps(result))
        return
    for path, iou in members.items():
        print(f"{path}: {iou:.3f}")
    print(f"ensemble, {args.split} ({len(subset)} models): {ensemble.mean_iou:.3f}")


if __name__ == "__main__":
    main()
