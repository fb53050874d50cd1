"""Three seeds of each sparse network: train them (resumable), then the spread and the ranking.

Usage::

    python scripts/train_seeds.py train --runs runs/seeds --data dataset.zip   # hours; resumable
    python scripts/train_seeds.py summary --runs runs/seeds --data dataset.zip

``train`` runs ``grasp-studio train`` with the shipped recipe for every (network, seed) in turn,
resuming a run whose ``.state.pt`` exists, so killing it and starting it again loses at most one
epoch. ``summary`` scores every finished run (the checkpoint keeps the best epoch by validation
IoU) on its recorded split, then prints per network the mean, the spread and a 95 % t-interval
over the seeds, and for each pair of networks the mean difference with a paired 95 % t-interval.

A run's seed also seeds its train/val/test split (``TrainConfig.split_seed`` left unset), so the
seeds measure the spread over splits and initialisations together, and seed ``s`` of every
network is trained and scored on the same split ``s``: the networks are compared split by split.
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from grasp_studio.dataset import GraspDataset, load_dataset
from grasp_studio.training import TrainConfig
from grasp_studio.training.cross_validation import (
    finished_epochs,
    paired_difference,
    t_interval,
)

NETWORKS = ("resunet", "unet", "encdec")
SEEDS = (0, 1, 2)


def run_stem(runs: Path, network: str, seed: int) -> Path:
    """The ``--out`` stem of one run."""
    return runs / f"sparse-{network}-s{seed}"


def train(runs: Path, data: Path, *, epochs: int, threads: int) -> None:
    """Train (or resume) every run in turn."""
    runs.mkdir(parents=True, exist_ok=True)
    for network, seed in itertools.product(NETWORKS, SEEDS):
        stem = run_stem(runs, network, seed)
        command = [
            sys.executable, "-m", "grasp_studio", "train",
            "--arch", f"sparse-{network}", "--seed", str(seed), "--epochs", str(epochs),
            "--threads", str(threads), "--data", str(data), "--out", str(stem),
        ]  # fmt: skip
        if stem.with_name(stem.name + ".state.pt").exists():
            command.append("--resume")
        subprocess.run(command, check=True)


def score(stem: Path, dataset: GraspDataset) -> dict[str, float]:
    """Validation and test IoU (category means) of a run's best checkpoint."""
    from grasp_studio.checkpoints import recorded_split
    from grasp_studio.evaluation import evaluate
    from grasp_studio.predict import Predictor

    checkpoint = stem.with_name(stem.name + ".safetensors")
    predictor = Predictor.from_checkpoint(checkpoint, precision="fp32")
    split = recorded_split(checkpoint, predictor.info, dataset)
    return {
        name: evaluate(predictor, dataset.subset(split.indices(name))).mean_iou
        for name in ("val", "test")
    }


def summary(runs: Path, data: Path, *, epochs: int, as_json: bool) -> None:
    """Score the finished runs and print the spread and the pairwise differences."""
    dataset = load_dataset(data)
    scores: dict[str, dict[int, dict[str, float]]] = {}
    for network, seed in itertools.product(NETWORKS, SEEDS):
        stem = run_stem(runs, network, seed)
        if finished_epochs(stem) >= epochs:
            scores.setdefault(network, {})[seed] = score(stem, dataset)
    if as_json:
        print(json.dumps(scores))
        return
    for network, by_seed in scores.items():
        best = max(by_seed, key=lambda seed: by_seed[seed]["val"])
        print(f"{network}: seed {best} is the best by validation (the one to ship)")
    for split in ("val", "test"):
        print(f"{split} IoU (category mean, %), runs of {epochs} epochs")
        for network, by_seed in scores.items():
            values = 100 * np.array([result[split] for result in by_seed.values()])
            spread_interval = t_interval(values)
            low, high = spread_interval.low, spread_interval.high
            spread = values.std(ddof=1) if len(values) > 1 else float("nan")
            seeds = " ".join(f"s{seed} {100 * by_seed[seed][split]:.1f}" for seed in by_seed)
            print(
                f"  {network:<8} mean {values.mean():.1f} sd {spread:.1f} "
                f"95% [{low:.1f}, {high:.1f}]  ({seeds})"
            )
        for first, second in itertools.combinations(scores, 2):
            difference = paired_difference(
                {seed: 100 * result[split] for seed, result in scores[first].items()},
                {seed: 100 * result[split] for seed, result in scores[second].items()},
            )
            print(
                f"  {first} − {second}: {difference.mean:+.1f} points over {difference.n} "
                f"shared splits, paired 95% [{difference.low:+.1f}, {difference.high:+.1f}]"
            )


def main() -> None:
    """Parse the command line and run ``train`` or ``summary``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("train", "summary"))
    parser.add_argument("--runs", type=Path, default=Path("runs/seeds"))
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--epochs", type=int, default=TrainConfig().epochs, help="the recipe's")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    arguments = parser.parse_args()
    if arguments.action == "train":
        train(arguments.runs, arguments.data, epochs=arguments.epochs, threads=arguments.threads)
    else:
        summary(arguments.runs, arguments.data, epochs=arguments.epochs, as_json=arguments.json)


if __name__ == "__main__":
    main()
