"""K-fold cross-validation of training recipes: train every fold (resumable), then rank.

Usage::

    python scripts/cross_validate.py train --runs runs/cv/resunet --data dataset.zip \
        -- --arch sparse-resunet          # any further `grasp-studio train` options after --
    python scripts/cross_validate.py summary --runs runs/cv/resunet runs/cv/unet --data dataset.zip

``train`` runs ``grasp-studio train --folds K --fold k --split-seed S`` for k = 0 … K-1 into
``RUNS/fold{k}``, resuming a run whose ``.state.pt`` exists and skipping a finished one, and
records the fold of every model in ``RUNS/folds.json``. The folds depend on ``--fold-seed``
only, so every candidate trained with the same seed is tested on the same models.
``summary`` scores each finished run's best checkpoint on its own test fold and prints, per
candidate, the category-mean IoU per fold with its mean and 95 % t-interval over the folds,
the per-category means, and for each pair of candidates the paired difference over the folds
both finished. See docs/training.md.
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
from pathlib import Path

from grasp_studio.dataset import GraspDataset, fold_assignment, load_dataset
from grasp_studio.training import TrainConfig
from grasp_studio.training.cross_validation import (
    finished_epochs,
    fold_stem,
    paired_difference,
    t_interval,
)


def record_folds(runs: Path, dataset: GraspDataset, *, folds: int, seed: int) -> None:
    """Write (or check) ``RUNS/folds.json``: the fold of every model, the seed, the data hash."""
    assignment = fold_assignment(dataset.categories, folds=folds, seed=seed)
    record = {
        "folds": folds,
        "seed": seed,
        "data_sha256": dataset.sha256,
        "fold_of_model": assignment.tolist(),
        "categories": list(dataset.categories),
    }
    path = runs / "folds.json"
    if path.exists():
        if json.loads(path.read_text()) != record:
            raise SystemExit(f"error: {path} records other folds or data; use another --runs")
        return
    path.write_text(json.dumps(record))


def train(runs: Path, data: Path, *, folds: int, seed: int, epochs: int, extra: list[str]) -> None:
    """Train (or resume) the candidate on every fold in turn."""
    runs.mkdir(parents=True, exist_ok=True)
    record_folds(runs, load_dataset(data), folds=folds, seed=seed)
    for fold in range(folds):
        stem = fold_stem(runs, fold)
        if finished_epochs(stem) >= epochs:
            continue
        command = [
            sys.executable, "-m", "grasp_studio", "train", "--folds", str(folds),
            "--fold", str(fold), "--split-seed", str(seed), "--epochs", str(epochs),
            "--data", str(data), "--out", str(stem), *extra,
        ]  # fmt: skip
        if stem.with_name(stem.name + ".state.pt").exists():
            command.append("--resume")
        subprocess.run(command, check=True)


def score(stem: Path, dataset: GraspDataset) -> tuple[float, dict[str, float]]:
    """Test-fold IoU (category mean, and per category) of a run's best checkpoint."""
    from grasp_studio.checkpoints import recorded_split
    from grasp_studio.evaluation import evaluate
    from grasp_studio.predict import Predictor

    checkpoint = stem.with_name(stem.name + ".safetensors")
    predictor = Predictor.from_checkpoint(checkpoint, precision="fp32")
    split = recorded_split(checkpoint, predictor.info, dataset)
    result = evaluate(predictor, dataset.subset(split.test))
    return result.mean_iou, result.per_category


def summary(candidates: list[Path], data: Path, *, epochs: int, as_json: bool) -> None:
    """Score every finished fold of every candidate; print means, intervals, paired differences."""
    dataset = load_dataset(data)
    means: dict[str, dict[int, float]] = {}
    categories: dict[str, dict[int, dict[str, float]]] = {}
    for runs in candidates:
        record = json.loads((runs / "folds.json").read_text())
        for fold in range(record["folds"]):
            stem = fold_stem(runs, fold)
            if finished_epochs(stem) >= epochs:
                mean, per_category = score(stem, dataset)
                means.setdefault(str(runs), {})[fold] = 100 * mean
                categories.setdefault(str(runs), {})[fold] = {
                    name: 100 * value for name, value in per_category.items()
                }
    report = {
        "candidates": {
            name: {
                "per_fold": by_fold,
                "mean": t_interval(list(by_fold.values())).to_dict(),
                "per_category": {
                    category: t_interval(
                        [values[category] for values in categories[name].values()]
                    ).to_dict()
                    for category in dataset.category_names
                },
            }
            for name, by_fold in means.items()
        },
        "paired": {
            f"{first} - {second}": paired_difference(means[first], means[second]).to_dict()
            for first, second in itertools.combinations(means, 2)
        },
    }
    if as_json:
        print(json.dumps(report))
        return
    print(f"test-fold IoU (category mean, %), runs of {epochs} epochs, 95 % t-intervals")
    for name, entry in report["candidates"].items():
        mean = entry["mean"]
        folds_text = " ".join(f"f{fold} {value:.1f}" for fold, value in entry["per_fold"].items())
        print(
            f"  {name}: {mean['mean']:.1f} [{mean['low']:.1f}, {mean['high']:.1f}] ({folds_text})"
        )
        per_category = ", ".join(
            f"{category} {value['mean']:.1f}" for category, value in entry["per_category"].items()
        )
        print(f"    per category: {per_category}")
    for pair, difference in report["paired"].items():
        print(
            f"  {pair}: {difference['mean']:+.1f} points over {difference['n']} folds, "
            f"paired 95% [{difference['low']:+.1f}, {difference['high']:+.1f}]"
        )


def main() -> None:
    """Parse the command line and run ``train`` or ``summary``."""
    extra: list[str] = []
    if "--" in sys.argv:
        cut = sys.argv.index("--")
        sys.argv, extra = sys.argv[:cut], sys.argv[cut + 1 :]
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("action", choices=("train", "summary"))
    parser.add_argument("--runs", type=Path, nargs="+", required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--fold-seed", type=int, default=0)
    parser.add_argument("--epochs", type=int, default=TrainConfig().epochs, help="the recipe's")
    parser.add_argument("--json", action="store_true")
    arguments = parser.parse_args()
    if arguments.action == "train":
        if len(arguments.runs) != 1:
            raise SystemExit("error: train takes one --runs folder (one candidate)")
        train(
            arguments.runs[0], arguments.data, folds=arguments.folds, seed=arguments.fold_seed,
            epochs=arguments.epochs, extra=extra,
        )  # fmt: skip
    else:
        summary(arguments.runs, arguments.data, epochs=arguments.epochs, as_json=arguments.json)


if __name__ == "__main__":
    main()
