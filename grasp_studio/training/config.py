"""The settings of one training run: :class:`TrainConfig`, stored in the checkpoint, from
which the ``grasp-studio train`` command line is built; its defaults are the recipe the shipped
networks were trained with."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, get_args

import tyro

from grasp_studio.errors import GraspStudioError
from grasp_studio.networks import (
    ARCHITECTURES,
    MAX_LEVELS,
    SPARSE_ARCHITECTURES,
    Architecture,
    Precision,
)

Loss = Literal["bce", "bce+dice"]


@dataclass
class TrainConfig:
    """Settings of one training run (stored in the checkpoint).

    Attributes:
        architecture: Network to train.
        epochs: Epochs to run (a resumed run continues up to this number).
        batch_size: Paper: 16.
        learning_rate: Paper: 1e-3.
        min_learning_rate: Paper: 0.5e-6.
        patience: Epochs without validation-loss improvement before decay (paper: 5).
        decay: Learning-rate factor on plateau (paper: sqrt(0.1)).
        rho: RMSprop smoothing constant (paper: 0.9).
        base_width: Channels of the first stage.
        levels: Down-sampling stages.
        dropout: Channel dropout after the bottleneck (0: none, as the paper describes).
        dense_levels: Sparse networks: how many of the coarsest levels compute on every cell
            of their grid, so that context crosses empty space (0: none, the shipped networks;
            1: the bottleneck; 2: the bottleneck and the level above; the finest stays sparse).
        seed: Seeds the split (unless ``split_seed`` is set), the augmentation and the weights.
        split_seed: Seeds the train/val/test split instead of ``seed`` (None: ``seed``). With
            it a recipe can be rerun on the same split with other weights and augmentation,
            to measure how much a rerun alone moves the IoU.
        folds: K-fold cross-validation (0: the 70/15/15 split): the test part is fold
            ``fold`` of a stratified ``folds``-fold partition fixed by ``split_seed`` (None: 0,
            so that ``seed`` varies the weights, never the folds); validation is drawn from
            the other folds (see :func:`grasp_studio.dataset.fold_split`).
        fold: Which fold is the test part, in ``[0, folds)``.
        yaw_probability: Chance of an arbitrary-yaw augmentation per sample.
        shrink: With the yaw, the shorter axes are scaled by factors from ``[1 - shrink, 1]``.
        ema_decay: Per-step decay of the weight average that is validated and saved, after a
            warm-up (see :func:`warmed_up_average`); 0: the trained weights, as in the paper.
        loss: ``bce`` (the paper) or ``bce+dice``, which adds a per-object soft-Dice term.
            Graspable voxels are about 0.3 % of the grid, so the mean cross-entropy barely
            registers a part's boundary; the Dice term scores the overlap that IoU measures.
        init_from: Checkpoint whose weights start the run (empty: random initialisation). Its
            architecture, widths and split must match this run's, so no validation or test
            model was ever trained on.
        copies_per_epoch: Augmented copies of each training model per epoch; 8 (each of the
            paper's symmetries once) reproduces the paper's epoch size.
        device: ``auto``, ``cpu`` or ``cuda``.
        precision: ``auto`` (bf16 where the hardware has it), ``fp32`` or ``bf16``.
        threads: CPU threads for torch (0: all cores).
        max_minutes: Stop after the epoch that passes this wall-clock budget (0: no limit).
    """

    # ``--arch`` as well as ``--architecture`` on the command line built from this class.
    architecture: Annotated[Architecture, tyro.conf.arg(aliases=("--arch",))] = "sparse-resunet"
    epochs: int = 20
    batch_size: int = 16
    learning_rate: float = 1e-3
    min_learning_rate: float = 0.5e-6
    patience: int = 5
    decay: float = math.sqrt(0.1)
    rho: float = 0.9
    base_width: int = 16
    levels: int = 3
    dropout: float = 0.3
    dense_levels: int = 0
    seed: int = 0
    split_seed: Annotated[
        int | None, tyro.conf.arg(metavar="INT", help_behavior_hint="(default: --seed)")
    ] = None
    folds: int = 0
    fold: int = 0
    yaw_probability: float = 0.5
    shrink: float = 0.2
    ema_decay: float = 0.998
    loss: Loss = "bce+dice"
    init_from: Annotated[
        str, tyro.conf.arg(help_behavior_hint="(default: random initialisation)")
    ] = ""
    copies_per_epoch: int = 8
    device: str = "auto"
    precision: str = "auto"
    threads: int = 0
    max_minutes: float = 0.0

    def __post_init__(self) -> None:
        """Refuse settings that would crash deep inside the run or silently train nothing.

        Raises:
            GraspStudioError: the first setting out of range, named with its value.
        """
        requirements = (
            ("architecture", self.architecture in ARCHITECTURES, f"one of {ARCHITECTURES}"),
            ("epochs", self.epochs >= 1, "at least 1"),
            # Batch norm needs two samples per step; smaller batches are skipped.
            ("batch_size", self.batch_size >= 2, "at least 2"),
            ("learning_rate", self.learning_rate > 0, "positive"),
            ("min_learning_rate", self.min_learning_rate >= 0, "at least 0"),
            ("patience", self.patience >= 0, "at least 0"),
            ("decay", 0 < self.decay < 1, "in (0, 1)"),
            ("rho", 0 <= self.rho < 1, "in [0, 1)"),
            ("base_width", self.base_width >= 1, "at least 1"),
            ("levels", 1 <= self.levels <= MAX_LEVELS, f"in [1, {MAX_LEVELS}]"),
            ("dropout", 0 <= self.dropout < 1, "in [0, 1)"),
            (
                "dense_levels",
                0
                <= self.dense_levels
                <= (self.levels if self.architecture in SPARSE_ARCHITECTURES else 0),
                "in [0, levels] for a sparse network, 0 for a dense one",
            ),
            ("split_seed", self.split_seed is None or self.split_seed >= 0, "None or >= 0"),
            ("folds", self.folds == 0 or self.folds >= 2, "0 or at least 2"),
            ("fold", self.folds == 0 or 0 <= self.fold < self.folds, "in [0, folds)"),
            ("yaw_probability", 0 <= self.yaw_probability <= 1, "in [0, 1]"),
            ("shrink", 0 <= self.shrink < 1, "in [0, 1)"),
            ("ema_decay", 0 <= self.ema_decay < 1, "in [0, 1)"),
            ("loss", self.loss in get_args(Loss), f"one of {get_args(Loss)}"),
            ("copies_per_epoch", self.copies_per_epoch >= 1, "at least 1"),
            ("precision", self.precision in get_args(Precision), f"one of {get_args(Precision)}"),
            ("threads", self.threads >= 0, "at least 0"),
            ("max_minutes", self.max_minutes >= 0, "at least 0"),
        )
        for name, valid, requirement in requirements:
            if not valid:
                raise GraspStudioError(f"{name} must be {requirement}, got {getattr(self, name)!r}")
        if self.device != "auto":
            import torch

            try:
                torch.device(self.device)
            except RuntimeError:
                raise GraspStudioError(
                    f"device must be auto, cpu or cuda[:N], got {self.device!r}"
                ) from None


def output_paths(out: str | Path) -> dict[str, Path]:
    """The files a run with ``--out out`` writes."""
    out = Path(out)
    stem = out.with_suffix("") if out.suffix == ".safetensors" else out
    return {
        "checkpoint": stem.with_name(stem.name + ".safetensors"),
        "log": stem.with_name(stem.name + ".log.csv"),
        "state": stem.with_name(stem.name + ".state.pt"),
    }
