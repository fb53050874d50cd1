"""Is one network's IoU really higher than another's? A paired, stratified bootstrap.

The validation and test splits hold 6 guitars and 6 lamps each, and the IoU is averaged per
category first, so one object moves the mean by up to 3 points. This script evaluates two
checkpoints on the same split, then resamples the objects of each category with replacement
(the same draw for both networks, so the comparison stays paired) and reports the
category-mean IoU of each and their difference with 95 % intervals. ``--tta`` turns on
test-time augmentation for one or both sides; a checkpoint compared with itself under
``--tta second`` measures what the augmentation changes. ``--orientations`` scores each object
by its mean IoU over the 8 top-view orientations (the models turned, grids and labels alike),
which takes the luck of one orientation out of the comparison. ``--yaws N`` scores each object
by its mean over N yaws between the symmetries instead (the models turned and voxelized again,
as the simulator sees them), and ``--align`` turns the models square to the grid before a
network sees them (``evaluate(..., align=...)``) for one or both sides. An aligned prediction
reaches only the occupied voxels, so compare it with ``--masked`` (both sides restricted to
the occupied voxels, as the planner uses them).

Usage::

    python scripts/compare_networks.py checkpoints/resunet.safetensors \\
        checkpoints/unet.safetensors --split test --json
    python scripts/compare_networks.py checkpoints/resunet.safetensors \\
        checkpoints/resunet.safetensors --tta second --split val --json
    python scripts/compare_networks.py checkpoints/resunet.safetensors \\
        checkpoints/resunet.safetensors --yaws 6 --align second --masked --split val --json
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
from grasp_studio.evaluation import evaluate, mean_over_categories
from grasp_studio.predict import Predictor


def paired_bootstrap(
    first: np.ndarray,
    second: np.ndarray,
    categories: list[str],
    *,
    resamples: int,
    seed: int,
) -> np.ndarray:
    """(resamples, 2) category-mean IoU of both networks on stratified resamples."""
    rng = np.random.default_rng(seed)
    names = np.asarray(categories)
    groups = [np.flatnonzero(names == c) for c in sorted(set(categories))]
    out = np.empty((resamples, 2))
    for r in range(resamples):
        picks = [rng.choice(g, size=len(g), replace=True) for g in groups]
        out[r, 0] = np.mean([first[p].mean() for p in picks])
        out[r, 1] = np.mean([second[p].mean() for p in picks])
    return out


def main() -> None:
    """Evaluate both checkpoints, bootstrap, print a summary (or JSON)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("first", type=Path)
    parser.add_argument("second", type=Path)
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--split", default="test", choices=("train", "val", "test"))
    parser.add_argument("--tta", default="none", choices=("none", "first", "second", "both"))
    parser.add_argument("--orientations", action="store_true")
    parser.add_argument("--yaws", type=int, default=0, help="score N in-between yaws instead")
    parser.add_argument("--align", default="none", choices=("none", "first", "second", "both"))
    parser.add_argument(
        "--align-method", default="rectangle", choices=("rectangle", "principal-axis")
    )
    parser.add_argument("--masked", action="store_true", help="score occupied voxels only")
    parser.add_argument("--resamples", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.yaws < 0 or (args.yaws and args.orientations):
        raise SystemExit("error: --yaws takes N ≥ 1 and cannot be combined with --orientations")

    try:
        data = load_dataset(args.data)
        split = shared_recorded_split((args.first, args.second), data)
        subset = data.subset(split.indices(args.split))
        if args.yaws:
            views = [subset.yawed(np.radians(a)) for a in in_between_yaws_degrees(args.yaws)]
        else:  # element 0 is the models as stored: without --orientations, one view
            views = [subset.turned(e) for e in range(DIHEDRAL_ELEMENTS if args.orientations else 1)]
        predictors = [
            Predictor.from_checkpoint(path, test_time_augmentation=args.tta in (side, "both"))
            for path, side in ((args.first, "first"), (args.second, "second"))
        ]
        aligns = [
            args.align_method if args.align in (side, "both") else None
            for side in ("first", "second")
        ]
        scores = "masked_per_object" if args.masked else "per_object"
        per_object = [
            np.mean(
                [getattr(evaluate(predictor, view, align=align), scores) for view in views],
                axis=0,
            )
            for predictor, align in zip(predictors, aligns, strict=True)
        ]
    except GraspStudioError as error:
        raise SystemExit(f"error: {error}") from None
    categories = list(subset.categories)
    samples = paired_bootstrap(*per_object, categories, resamples=args.resamples, seed=args.seed)
    difference = samples[:, 0] - samples[:, 1]

    def interval(values: np.ndarray) -> list[float]:
        return [round(float(v), 4) for v in np.percentile(values, [2.5, 97.5])]

    result = {
        "split": args.split,
        "n_models": len(subset),
        "first": str(args.first),
        "second": str(args.second),
        "tta": args.tta,
        "orientations": args.orientations,
        "yaws": args.yaws,
        "align": args.align,
        "align_method": args.align_method,
        "masked": args.masked,
        "first_mean_iou": mean_over_categories(per_object[0], categories)[0],
        "second_mean_iou": mean_over_categories(per_object[1], categories)[0],
        "first_interval_95": interval(samples[:, 0]),
        "second_interval_95": interval(samples[:, 1]),
        "difference_interval_95": interval(difference),
        "p_first_better": float((difference > 0).mean()),
        "resamples": args.resamples,
    }
    if args.json:
        print(json.dumps(result))
        return
    print(
        f"{args.split} ({len(subset)} models): {args.first.name} {result['first_mean_iou']:.3f} "
        f"{result['first_interval_95']}, {args.second.name} {result['second_mean_iou']:.3f} "
        f"{result['second_interval_95']}\ndifference 95 % interval "
        f"{result['difference_interval_95']}, share of resamples where the first is better "
        f"{result['p_first_better']:.2f}"
    )


if __name__ == "__main__":
    main()
