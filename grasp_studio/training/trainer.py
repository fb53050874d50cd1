"""The training loop with the paper's recipe.

RMSprop (rho 0.9), learning rate 1e-3 multiplied by sqrt(0.1) whenever the validation loss has
not improved for 5 epochs, down to 0.5e-6; binary cross-entropy; batch 16. One epoch shows every
training model under each of the paper's 8 top-view symmetries, and half of those samples also
under an arbitrary yaw (with the shorter axes slightly shrunk), so two copies of one model never
meet on both sides of the split.

Additions to the paper, each switchable in :class:`TrainConfig` (the defaults are the recipe
the shipped networks were trained with): the validated and saved weights are an exponential
moving average of the trained ones (``ema_decay``; the raw weights swung by up to 0.08
validation IoU from one epoch to the next), the ``shrink`` augmentation, a soft-Dice term beside
the cross-entropy (``loss="bce+dice"``) and channel dropout after the bottleneck. A run can
also start from a trained checkpoint's weights (``init_from``; its split must be this run's).

Files written for ``out = checkpoints/NAME``:

* ``NAME.safetensors``: the weights of the best validation IoU so far, with metadata;
* ``NAME.log.csv``: one row per epoch (losses, IoU, learning rate, seconds);
* ``NAME.state.pt``: the full training state for ``--resume`` (tensors only, read back with
  ``weights_only=True``), with the data hash, split and settings that a resumed run must share.
"""

from __future__ import annotations

import csv
import io
import math
import pickle
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from torch.optim.swa_utils import AveragedModel

from grasp_studio.checkpoints import (
    CheckpointError,
    CheckpointInfo,
    first_line,
    load_checkpoint,
    save_checkpoint,
)
from grasp_studio.dataset import GraspDataset, Split, augment, fold_split, split_by_model
from grasp_studio.errors import GraspStudioError
from grasp_studio.evaluation import iou_per_object, mean_over_categories
from grasp_studio.networks import GraspNet, build_network
from grasp_studio.predict import Precision, resolve_device, to_channels_last_3d, use_bf16
from grasp_studio.safe_files import FileWriteError, atomic_write_bytes, check_replaceable
from grasp_studio.training.config import TrainConfig, output_paths
from grasp_studio.training.objectives import make_loss, warmed_up_average

LOG_FIELDS = (
    "epoch",
    "train_loss",
    "train_iou",
    "val_loss",
    "val_iou",
    "val_category_iou",
    "learning_rate",
    "seconds",
)

# Settings a resumed run must share with the saved state: the network's shape (and dropout),
# and the seed, which picks the fixed validation copies (and the split, unless split_seed
# does; the split itself is checked separately).

RESUME_FIELDS = (
    "architecture",
    "base_width",
    "levels",
    "dropout",
    "dense_levels",
    "seed",
)


class TrainingStateError(CheckpointError):
    """A training state cannot be resumed: unreadable, damaged, or from another run."""


@dataclass
class EpochRecord:
    """One row of the training log."""

    epoch: int
    train_loss: float
    train_iou: float
    val_loss: float
    val_iou: float
    learning_rate: float
    seconds: float
    # Logs and states written before this column existed have none.
    val_category_iou: float = math.nan


def _iou_at_logit_zero(logits: torch.Tensor, target: torch.Tensor) -> list[float]:
    """Per-sample IoU at probability 0.5 (logit 0), by the evaluation's definition."""
    predicted = (logits > 0).cpu().numpy()
    return iou_per_object(predicted, (target > 0.5).cpu().numpy()).tolist()


def _fixed_validation_set(
    data: GraspDataset, seed: int, yaw_probability: float, shrink: float
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Validation models as they are, plus one seeded augmented copy of each (fixed per run).

    Returns:
        Occupancy and graspable grids, and the category name of each grid.
    """
    rng = np.random.default_rng(seed + 1_000_003)
    occupancy, graspable = [data.occupancy], [data.graspable]
    copies = [
        augment(o, g, rng, yaw_probability=yaw_probability, shrink=shrink)
        for o, g in zip(data.occupancy, data.graspable, strict=True)
    ]
    occupancy.append(np.stack([c[0] for c in copies]))
    graspable.append(np.stack([c[1] for c in copies]))
    return np.concatenate(occupancy), np.concatenate(graspable), data.categories * 2


def epoch_samples(
    n_models: int, copies: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The (model index, symmetry element) pairs of one epoch, in training order.

    Each model appears ``copies`` times, and with 8 copies each of the paper's 8 symmetries
    once; with fewer, the symmetries are drawn at random.
    """
    n_samples = n_models * copies
    order = rng.permutation(n_samples)
    models = order // copies
    elements = order % copies % 8 if copies >= 8 else rng.integers(0, 8, n_samples)
    return models, elements


def run_split(categories: tuple[str, ...] | list[str], config: TrainConfig) -> Split:
    """The train/val/test split a run with ``config`` trains and scores on."""
    if config.folds > 0:
        fold_seed = 0 if config.split_seed is None else config.split_seed
        return fold_split(categories, fold=config.fold, folds=config.folds, seed=fold_seed)
    split_seed = config.seed if config.split_seed is None else config.split_seed
    return split_by_model(categories, seed=split_seed)


class Trainer:
    """Runs the paper's training recipe on a dataset; resumable and interruptible."""

    def __init__(
        self,
        data: GraspDataset,
        config: TrainConfig,
        out: str | Path,
        *,
        split: Split | None = None,
        progress: Callable[[EpochRecord], None] | None = None,
    ) -> None:
        self.data = data
        self.config = config
        self.paths = output_paths(out)
        self.split = split or run_split(data.categories, config)
        self.progress = progress
        if config.threads > 0:
            torch.set_num_threads(config.threads)
        torch.manual_seed(config.seed)
        self.device = resolve_device(config.device)
        self.model = build_network(
            config.architecture,
            base_width=config.base_width,
            levels=config.levels,
            dropout=config.dropout,
            dense_levels=config.dense_levels,
        )
        # The sparse kernels run in fp32: their gathers gain nothing from bf16.
        self.bf16 = not self.model.sparse and use_bf16(self.device, config.precision)  # type: ignore[arg-type]
        if config.init_from:
            self._load_initial_weights(Path(config.init_from))
        to_channels_last_3d(self.model.to(self.device))
        # The average starts as a copy; with use_buffers the batch-norm statistics follow too.
        self.average = (
            AveragedModel(
                self.model, multi_avg_fn=warmed_up_average(config.ema_decay), use_buffers=True
            )
            if config.ema_decay > 0
            else None
        )
        self.optimizer = torch.optim.RMSprop(
            self.model.parameters(), lr=config.learning_rate, alpha=config.rho
        )
        # step size rescales away; decoupled decay shrinks the weights directly.
        self.scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            self.optimizer,
            mode="min",
            factor=config.decay,
            patience=config.patience,
            min_lr=config.min_learning_rate,
        )
        self.loss_fn = make_loss(config.loss)
        self.rng = np.random.default_rng(config.seed)
        self.epoch = 0
        self.best_val_iou = -1.0
        self.best_epoch = 0
        self.history: list[EpochRecord] = []
        self.train_set = data.subset(self.split.train)
        val = data.subset(self.split.val)
        if len(self.train_set) * config.copies_per_epoch < 2 or len(val) == 0:
            raise GraspStudioError(
                f"{data.source}: too few models for a run ({len(self.train_set)} to train on, "
                f"{len(val)} to validate on)"
            )
        self.val_occupancy, self.val_graspable, self.val_categories = _fixed_validation_set(
            val, config.seed, config.yaw_probability, config.shrink
        )

    def _load_initial_weights(self, path: Path) -> None:
        """Start from a checkpoint's weights, refusing one trained on other data or split.

        Raises:
            CheckpointError: unreadable checkpoint, another network, other data or split.
        """
        model, info = load_checkpoint(path)
        config = self.config
        ours = (config.architecture, config.base_width, config.levels, config.dense_levels)
        theirs = (info.architecture, info.base_width, info.levels, info.dense_levels)
        if theirs != ours:
            raise CheckpointError(f"{path} holds a {theirs} network; this run trains {ours}")
        if info.data_sha256 != self.data.sha256 or info.split != self.split.to_dict():
            raise CheckpointError(
                f"{path} was trained on other data or another split; its weights would leak"
            )
        self.model.load_state_dict(model.state_dict())

    @property
    def evaluated_model(self) -> GraspNet:
        """The weights that are validated and saved: the average, or the trained ones."""
        return self.model if self.average is None else cast(GraspNet, self.average.module)

    # -- state ------------------------------------------------------------------------------

    def save_state(self) -> None:
        """Write the resumable training state (tensors and plain values only)."""
        state = {
            "model": self.model.state_dict(),
            "average": {} if self.average is None else self.average.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "epoch": self.epoch,
            "best_val_iou": self.best_val_iou,
            "best_epoch": self.best_epoch,
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "history": [asdict(r) for r in self.history],
            "config": asdict(self.config),
            "data_sha256": self.data.sha256,
            "split": self.split.to_dict(),
        }
        buffer = io.BytesIO()  # serialised first: a full disk fails in our write, named
        torch.save(state, buffer)
        atomic_write_bytes(self.paths["state"], buffer.getvalue())

    def resume(self) -> None:
        """Continue from ``NAME.state.pt``.

        Raises:
            FileNotFoundError: if there is no state to resume from.
            TrainingStateError: an unreadable or damaged state, or one of another run (see
                :meth:`_check_same_run`).
        """
        path = self.paths["state"]
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no training state to resume from")
        try:
            state = torch.load(path, map_location=self.device, weights_only=True)
        except (RuntimeError, OSError, EOFError, ValueError, pickle.UnpicklingError) as error:
            raise TrainingStateError(
                f"{path}: not a readable training state ({first_line(error)})"
            ) from None
        if not isinstance(state, dict) or not isinstance(state.get("config"), dict):
            raise TrainingStateError(f"{path}: not a training state (no settings in it)")
        self._check_same_run(path, state)
        if self.average is not None and not state.get("average"):
            raise TrainingStateError(f"{path} has no weight average; resume with --ema-decay 0")
        try:
            self.model.load_state_dict(state["model"])
            if self.average is not None:
                self.average.load_state_dict(state["average"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.scheduler.load_state_dict(state["scheduler"])
            self.epoch = int(state["epoch"])
            self.best_val_iou = float(state["best_val_iou"])
            self.best_epoch = int(state["best_epoch"])
            self.rng.bit_generator.state = state["rng"]
            torch.set_rng_state(state["torch_rng"])
            self.history = [EpochRecord(**r) for r in state["history"]]
        except (KeyError, RuntimeError, TypeError, ValueError) as error:
            raise TrainingStateError(
                f"{path}: damaged training state ({first_line(error)})"
            ) from None
        # The state is the record: the log is rewritten from it, so a run killed between
        # saving the state and appending its row neither loses nor repeats an epoch.
        self._write_log(self.history, append=False)

    def _check_same_run(self, path: Path, state: dict[str, Any]) -> None:
        """Refuse a state of another network, seed, data or split.

        Resuming on other data or another split would train on models the saved run held out
        for validation and test. A field the state lacks (written before it was recorded) is
        not checked.

        Raises:
            TrainingStateError: naming ``path`` and the first difference.
        """
        saved, ours = state["config"], asdict(self.config)
        for name in RESUME_FIELDS:
            if name in saved and saved[name] != ours[name]:
                raise TrainingStateError(
                    f"{path} was trained with {name} {saved[name]!r}, this run has "
                    f"{ours[name]!r}; resume with the same settings or train into another --out"
                )
        if "data_sha256" in state and state["data_sha256"] != self.data.sha256:
            raise TrainingStateError(
                f"{path} was trained on other data (hash differs) than {self.data.source}; "
                "resuming would train on its validation and test models"
            )
        if "split" in state and state["split"] != self.split.to_dict():
            raise TrainingStateError(
                f"{path} was trained on another train/val/test split; "
                "resuming would train on its validation and test models"
            )

    def checkpoint_info(self) -> CheckpointInfo:
        """Metadata for the best checkpoint."""
        seconds = [r.seconds for r in self.history]
        best = next((r for r in self.history if r.epoch == self.best_epoch), None)
        metrics: dict[str, float] = {
            "seconds_per_epoch": float(np.median(seconds)) if seconds else 0.0
        }
        if best is not None:
            metrics.update(
                val_iou=best.val_iou,
                val_category_iou=best.val_category_iou,
                val_loss=best.val_loss,
                train_iou=best.train_iou,
            )
        return CheckpointInfo(
            architecture=self.config.architecture,
            base_width=self.config.base_width,
            levels=self.config.levels,
            dense_levels=self.config.dense_levels,
            split=self.split.to_dict(),
            data_sha256=self.data.sha256,
            data_source=Path(self.data.source).name,
            epochs=self.epoch,
            best_epoch=self.best_epoch,
            metrics=metrics,
            training={**asdict(self.config), "bf16": self.bf16, "device": str(self.device)},
        )

    # -- loop -------------------------------------------------------------------------------

    def _to_tensor(self, grids: np.ndarray) -> torch.Tensor:
        x = torch.from_numpy(np.ascontiguousarray(grids, dtype=np.float32))[:, None]
        return x.to(self.device).contiguous(memory_format=torch.channels_last_3d)

    def _autocast(self) -> torch.autocast:
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16)

    def train_epoch(self) -> tuple[float, float]:
        """One epoch; returns (mean loss, mean IoU) over its batches."""
        self.model.train()
        models, elements = epoch_samples(
            len(self.train_set), self.config.copies_per_epoch, self.rng
        )
        losses, ious = [], []
        for start in range(0, len(models), self.config.batch_size):
            batch = range(start, min(start + self.config.batch_size, len(models)))
            if len(batch) < 2:  # batch norm needs two samples
                continue
            pairs = [
                augment(
                    self.train_set.occupancy[models[k]],
                    self.train_set.graspable[models[k]],
                    self.rng,
                    yaw_probability=self.config.yaw_probability,
                    shrink=self.config.shrink,
                    element=int(elements[k]),
                )
                for k in batch
            ]
            x = self._to_tensor(np.stack([p[0] for p in pairs]))
            y = self._to_tensor(np.stack([p[1] for p in pairs]))
            with self._autocast():
                logits = self.model(x)
            loss = self.loss_fn(logits.float(), y)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            if self.average is not None:
                self.average.update_parameters(self.model)
            losses.append(float(loss.detach()))
            ious.extend(_iou_at_logit_zero(logits.detach(), y))
        return float(np.mean(losses)), float(np.mean(ious))

    @torch.inference_mode()
    def validate(self) -> tuple[float, float, float]:
        """Loss, mean IoU over objects and mean over categories, on the validation set."""
        model = self.evaluated_model
        model.eval()
        losses, ious = [], []
        for start in range(0, len(self.val_occupancy), self.config.batch_size):
            x = self._to_tensor(self.val_occupancy[start : start + self.config.batch_size])
            y = self._to_tensor(self.val_graspable[start : start + self.config.batch_size])
            with self._autocast():
                logits = model(x).float()
            losses.append(float(self.loss_fn(logits, y)) * len(x))
            ious.extend(_iou_at_logit_zero(logits, y))
        per_object = np.asarray(ious)
        return (
            float(np.sum(losses) / len(self.val_occupancy)),
            float(per_object.mean()),
            mean_over_categories(per_object, self.val_categories)[0],
        )

    def _write_log(self, records: list[EpochRecord], *, append: bool) -> None:
        check_replaceable(self.paths["log"])  # appended to in place: never a FIFO or a link
        try:
            with self.paths["log"].open("a" if append else "w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=LOG_FIELDS)
                if not append:
                    writer.writeheader()
                writer.writerows(asdict(r) for r in records)
        except OSError as error:
            raise FileWriteError(self.paths["log"], error) from None

    def _append_log(self, record: EpochRecord) -> None:
        append = self.paths["log"].exists() and self.epoch > 1
        self._write_log([record], append=append)

    def run(self) -> CheckpointInfo:
        """Train up to ``config.epochs``; Ctrl-C stops after saving a usable checkpoint."""
        self.paths["checkpoint"].parent.mkdir(parents=True, exist_ok=True)
        started = time.monotonic()
        try:
            while self.epoch < self.config.epochs:
                tick = time.monotonic()
                train_loss, train_iou = self.train_epoch()
                val_loss, val_iou, val_category_iou = self.validate()
                self.scheduler.step(val_loss)
                self.epoch += 1
                record = EpochRecord(
                    epoch=self.epoch,
                    train_loss=train_loss,
                    train_iou=train_iou,
                    val_loss=val_loss,
                    val_iou=val_iou,
                    val_category_iou=val_category_iou,
                    learning_rate=float(self.optimizer.param_groups[0]["lr"]),
                    seconds=time.monotonic() - tick,
                )
                self.history.append(record)
                if val_iou > self.best_val_iou:
                    self.best_val_iou, self.best_epoch = val_iou, self.epoch
                    save_checkpoint(
                        self.paths["checkpoint"], self.evaluated_model, self.checkpoint_info()
                    )
                self.save_state()
                # After the state: a kill between the two loses a log row that --resume
                # rewrites from the state, instead of logging an epoch twice.
                self._append_log(record)
                if self.progress is not None:
                    self.progress(record)
                budget = self.config.max_minutes * 60.0
                if budget > 0 and time.monotonic() - started > budget:
                    break
        except KeyboardInterrupt:
            # The last finished epoch is already on disk; keep the best weights' metadata
            # (epochs trained so far) consistent with it.
            pass
        if self.best_epoch > 0:
            self._refresh_best_metadata()
        return self.checkpoint_info()

    def _refresh_best_metadata(self) -> None:
        """Rewrite the best checkpoint's metadata with the final epoch count and timings."""
        model, _ = load_checkpoint(self.paths["checkpoint"])
        save_checkpoint(self.paths["checkpoint"], model, self.checkpoint_info())


def record_split_scores(
    checkpoint: str | Path,
    data: GraspDataset,
    split: Split,
    *,
    device: str = "auto",
    precision: Precision = "auto",
) -> CheckpointInfo:
    """Score a trained checkpoint on each part of its split and store the IoUs in it.

    The category means of the untouched train, validation and test models are written to the
    checkpoint's metrics as ``{part}_mean_iou`` and ``{part}_masked_mean_iou``.

    Returns:
        The updated metadata.
    """
    from grasp_studio.evaluation import evaluate
    from grasp_studio.predict import Predictor

    predictor = Predictor.from_checkpoint(checkpoint, device=device, precision=precision)
    info = predictor.info
    for part in ("train", "val", "test"):
        result = evaluate(predictor, data.subset(split.indices(part)))
        info.metrics[f"{part}_mean_iou"] = result.mean_iou
        info.metrics[f"{part}_masked_mean_iou"] = result.masked_mean_iou
    save_checkpoint(checkpoint, predictor.model, info)
    return info
