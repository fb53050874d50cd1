"""``grasp-studio train`` and ``grasp-studio eval``."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Annotated, Literal

import tyro

from grasp_studio.errors import GraspStudioError
from grasp_studio.resources import DEFAULT_CHECKPOINT, DEFAULT_DATA
from grasp_studio.training import TrainConfig


def train(
    # A default instance: tyro reads the defaults from it; nothing mutates it.
    config: Annotated[TrainConfig, tyro.conf.arg(name="")] = TrainConfig(),  # noqa: B008
    *,
    data: Path = DEFAULT_DATA,
    out: Path = Path("runs/sparse-resunet"),
    resume: bool = False,
    limit_models: int = 0,
) -> None:
    """Train a network with the recipe of the shipped networks (the paper's RMSprop, plateau
    decay and batch 16, plus the additions listed in docs/training.md).

    Args:
        config: The training settings; every default is the shipped recipe.
        data: The paper's dataset.zip (or a folder in its layout).
        out: Output stem: writes OUT.safetensors (best), OUT.log.csv and OUT.state.pt.
        resume: Continue from OUT.state.pt (--epochs is then the total to reach).
        limit_models: Use only the first N models of each category (0: all); for quick checks.
    """
    import numpy as np
    from tqdm import tqdm

    from grasp_studio.dataset import load_dataset
    from grasp_studio.training import EpochRecord, Trainer, record_split_scores

    # The settings were checked by TrainConfig itself: a bad option is refused before the
    # data is read.
    dataset = load_dataset(data)
    if limit_models > 0:
        names = np.asarray(dataset.categories)
        keep = np.concatenate(
            [np.flatnonzero(names == c)[:limit_models] for c in dataset.category_names]
        )
        # A different set of models is different training data: give it its own hash.
        dataset = dataclasses.replace(
            dataset.subset(np.sort(keep)), sha256=f"{dataset.sha256}-first{limit_models}"
        )

    def report(record: EpochRecord) -> None:
        bar.n = record.epoch
        bar.set_postfix(
            loss=f"{record.train_loss:.4f}",
            val_iou=f"{record.val_iou:.3f}",
            val_category_iou=f"{record.val_category_iou:.3f}",
            lr=f"{record.learning_rate:.1e}",
            s=f"{record.seconds:.0f}",
        )
        bar.refresh()

    # Built and resumed before the bar, so a refused set-up is one line on stderr.
    trainer = Trainer(dataset, config, out, progress=report)
    if resume:
        trainer.resume()
    # `initial`: a resumed bar shows where the run stands now, not only after the next epoch.
    bar = tqdm(
        total=config.epochs,
        initial=trainer.epoch,
        desc=f"train {config.architecture}",
        unit="epoch",
        file=sys.stderr,
    )
    trainer.run()
    bar.close()
    checkpoint = trainer.paths["checkpoint"]
    if trainer.best_epoch == 0:
        raise GraspStudioError("no epoch finished: no checkpoint written")
    info = record_split_scores(
        checkpoint,
        dataset,
        trainer.split,
        device=config.device,
        precision=config.precision,  # type: ignore[arg-type]
    )
    print(json.dumps({"checkpoint": str(checkpoint), **info.metrics}, indent=2))


def eval_(
    *,
    checkpoint: Path = DEFAULT_CHECKPOINT,
    data: Path = DEFAULT_DATA,
    split: Literal["test", "val", "train", "all"] = "test",
    threshold: float = 0.5,
    tta: bool = False,
    device: str = "auto",
    precision: Literal["auto", "fp32", "bf16"] = "auto",
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
) -> None:
    """Evaluate a checkpoint: IoU of the graspable class per object, category and overall.

    Args:
        checkpoint: A .safetensors checkpoint.
        data: A file or folder in the paper's dataset layout.
        split: Which models: the checkpoint's recorded train/val/test split, or all of them
            (use all for any other file in the same format).
        threshold: Probability above which a voxel counts as graspable.
        tta: Test-time augmentation: average the probabilities over the 8 top-view
            symmetries (4 yaws, each also mirrored); 8 forward passes per model.
        device: auto, cpu or cuda.
        precision: auto uses bf16 autocast where the hardware supports it.
        json_output: Print one JSON object instead of a table.
    """
    from grasp_studio.checkpoints import CheckpointError, recorded_split
    from grasp_studio.dataset import load_dataset
    from grasp_studio.evaluation import evaluate
    from grasp_studio.predict import Predictor

    predictor = Predictor.from_checkpoint(
        checkpoint, device=device, precision=precision, test_time_augmentation=tta
    )
    dataset = load_dataset(data)
    if split != "all":
        try:
            recorded = recorded_split(checkpoint, predictor.info, dataset)
        except CheckpointError as error:
            raise GraspStudioError(f"{error}; use --split all") from None
        dataset = dataset.subset(recorded.indices(split))
    tick = time.perf_counter()
    result = evaluate(predictor, dataset, threshold=threshold)
    seconds = time.perf_counter() - tick
    if json_output:
        print(json.dumps(result.to_dict()))
        return
    augmented = ", test-time augmentation" if tta else ""
    print(
        f"{predictor.architecture} on {data} ({split}, {result.n_models} models{augmented}, "
        f"{seconds:.1f} s)"
    )
    print(f"{'category':<12}{'IoU':>8}{'masked':>9}")
    for name, value in result.per_category.items():
        print(f"{name:<12}{value:>8.3f}{result.masked_per_category[name]:>9.3f}")
    print(f"{'mean':<12}{result.mean_iou:>8.3f}{result.masked_mean_iou:>9.3f}")
    print(
        f"other averages: over objects {result.object_mean_iou:.3f}, "
        f"pooled over voxels {result.pooled_iou:.3f}"
    )
