"""Fine-tuning a trained network from painted labels: the network learns what a person showed it.

The label sets (:mod:`grasp_studio.label_sets`: each object's ``.labels.npz``, checked against
its object) are voxelized as the pipeline voxelizes what it predicts on, turned by the paper's
augmentation (:func:`grasp_studio.dataset.augment`: the 8 top-view symmetries, sometimes an
arbitrary yaw) and learnt with the paper's optimiser (RMSprop) at a small learning rate. Half of
every batch replays models of the network's own training data, when it is at hand, so the
categories it knew are not forgotten; only the models of the checkpoint's recorded *train*
split are replayed, so its test split stays unseen and ``grasp-studio eval --split test``
still measures the new network honestly.

The result is a new checkpoint beside, never over, its parent: its metadata names the parent
(path and hash) and the label files it learnt from. The network is used as a black box
(``(B, 1, 32, 32, 32)`` occupancy to logits of the same shape), so any network that
:func:`grasp_studio.checkpoints.load_checkpoint` builds can be taught.

:func:`run_finetune` does the whole job and reports progress through a callback; a
:class:`threading.Event` cancels it between steps (the studio runs it on a worker thread).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.label_sets import label_sets_dataset, load_eval_data, load_label_sets
from grasp_studio.option_checks import check_seed, check_threads

if TYPE_CHECKING:
    from torch import nn

    from grasp_studio.checkpoints import CheckpointInfo
    from grasp_studio.dataset import GraspDataset

CHECKPOINT_SUFFIX = ".safetensors"


class FinetuneError(GraspStudioError):
    """Fine-tuning cannot start (bad output path, nothing to learn from)."""


@dataclass(frozen=True)
class FinetuneConfig:
    """How a network is taught from label sets (the ``grasp-studio finetune`` options)."""

    # The defaults are the measured recipe: a new category learned from a few labelled
    # objects at a small cost to the known ones (figures: docs/training.md, "Teaching from
    # labels").
    steps: int = 60
    """Optimiser steps (the budget the learning rate decays over)."""
    max_seconds: float = 300.0
    """A backstop on the training's wall-clock time (0: none); evaluation comes on top. On a
    free core the steps take about 30 s; on a busy machine this stops them sooner."""
    batch_size: int = 12
    """Grids per step (label sets and replayed models together)."""
    learning_rate: float = 3e-4
    """Peak RMSprop learning rate (the paper trains from 1e-3; a taught network starts
    trained)."""
    rho: float = 0.9
    """RMSprop's decay of the squared-gradient average (the paper: 0.9)."""
    schedule: Literal["cosine", "constant"] = "cosine"
    """The learning rate over the run: cosine decay to 0 at the end of the budget (steps or
    max_seconds, whichever ends first), or constant."""
    replay_fraction: float = 0.67
    """Share of each batch drawn from the network's own training data (0: none): 8 of 12, so
    the categories it knew are kept."""
    yaw_probability: float = 0.5
    """Share of the samples also turned by an arbitrary yaw and voxelized again."""
    shrink: float = 0.2
    """With the yaw, the shorter axes are scaled by factors from [1-shrink, 1]."""
    variants: int = 4
    """Voxelizations of each label set, each from another random subset of its points."""
    holdout_fraction: float = 0.2
    """Without --eval: share of the label sets held back to measure the IoU on (none are
    held back from fewer than 3)."""
    freeze_norm: bool = True
    """Freeze the normalisation layers' running statistics (True) or let the new batches move
    them: a few small batches of one new category would shift them for every category."""
    threads: int = 1
    """Torch CPU threads (0: leave as is). One: the sparse network's small operations gain
    little from a second thread, and the studio keeps the other core for painting."""
    seed: int = 0
    """Seeds the hold-back, the batches and the augmentation."""

    def __post_init__(self) -> None:
        checks = [
            (self.steps >= 1, f"steps must be at least 1, got {self.steps}"),
            (self.max_seconds >= 0, f"max_seconds must be >= 0, got {self.max_seconds}"),
            (self.batch_size >= 2, f"batch_size must be at least 2, got {self.batch_size}"),
            (
                0 < self.learning_rate < math.inf,
                f"learning_rate must be positive and finite, got {self.learning_rate}",
            ),
            (0 <= self.rho < 1, f"rho must be in [0, 1), got {self.rho}"),
            (
                0 <= self.replay_fraction < 1,
                f"replay_fraction must be in [0, 1), got {self.replay_fraction}",
            ),
            (
                0 <= self.yaw_probability <= 1,
                f"yaw_probability must be in [0, 1], got {self.yaw_probability}",
            ),
            (0 <= self.shrink < 1, f"shrink must be in [0, 1), got {self.shrink}"),
            (self.variants >= 1, f"variants must be at least 1, got {self.variants}"),
            (
                0 <= self.holdout_fraction < 1,
                f"holdout_fraction must be in [0, 1), got {self.holdout_fraction}",
            ),
            (self.threads >= 0, f"threads must be >= 0, got {self.threads}"),
        ]
        for ok, message in checks:
            if not ok:
                raise FinetuneError(message)
        check_threads("threads", self.threads)
        check_seed("seed", self.seed)


@dataclass(frozen=True)
class FinetuneProgress:
    """One report of :func:`run_finetune`.

    Attributes:
        phase: ``"loading"``, ``"training"``, ``"evaluating"`` or ``"saving"``.
        step: Optimiser steps done.
        steps: Steps planned (the time limit may stop it sooner).
        loss: Loss of the last step (nan before the first).
        seconds: Wall-clock seconds since the start.
        fraction: Estimated share of the whole job done, 0..1 (for a progress bar).
    """

    phase: Literal["loading", "training", "evaluating", "saving"]
    step: int
    steps: int
    loss: float
    seconds: float
    fraction: float


@dataclass
class FinetuneResult:
    """What a fine-tuning run did.

    Attributes:
        checkpoint: The new checkpoint, or None when cancelled.
        parent: The checkpoint it started from.
        iou_before: Mean IoU on the evaluation sets before fine-tuning (over categories).
        iou_after: The same after.
        evaluated_on: ``"eval"`` (the sets given), ``"held-back"`` (part of the label sets)
            or ``"training"`` (too few sets to hold any back: the IoU on those learnt).
        n_objects: Label sets learnt from.
        n_eval_objects: Objects the IoU is measured on.
        n_replay_models: Training models replayed (0: no replay).
        steps: Optimiser steps done.
        seconds: Wall-clock seconds of the whole run.
        cpu_seconds: CPU time of this process over the run, all its threads (on a shared,
            busy machine the wall clock also counts waiting for a core).
        train_seconds: Of those, the training steps.
        cancelled: Whether the run was cancelled (then nothing is written).
        label_files: The label files learnt from.
        eval_files: The label files (or dataset) the IoU is measured on.
        replay_note: Why there is no replay, or where it came from.
        losses: Loss of every step.
    """

    checkpoint: Path | None
    parent: Path
    iou_before: float
    iou_after: float
    evaluated_on: str
    n_objects: int
    n_eval_objects: int
    n_replay_models: int
    steps: int
    seconds: float
    cpu_seconds: float
    train_seconds: float
    cancelled: bool
    label_files: list[str] = field(default_factory=list)
    eval_files: list[str] = field(default_factory=list)
    replay_note: str = ""
    losses: list[float] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The ``finetune --json`` object."""
        return {
            "iou_before": self.iou_before,
            "iou_after": self.iou_after,
            "n_objects": self.n_objects,
            "seconds": self.seconds,
            "cpu_seconds": self.cpu_seconds,
            "checkpoint": None if self.checkpoint is None else str(self.checkpoint),
            "parent": str(self.parent),
            "evaluated_on": self.evaluated_on,
            "n_eval_objects": self.n_eval_objects,
            "n_replay_models": self.n_replay_models,
            "steps": self.steps,
            "train_seconds": self.train_seconds,
            "cancelled": self.cancelled,
            "replay": self.replay_note,
        }


# --- replay ----------------------------------------------------------------------------------


def load_replay(
    data_path: str | Path | None, parent: str | Path, info: CheckpointInfo
) -> tuple[GraspDataset | None, str]:
    """The training models of the parent network (its recorded split's train part).

    Returns:
        The models, or None with the reason there are none (no data given, missing file,
        other data than the network learnt from, no split recorded).
    """
    from grasp_studio.checkpoints import CheckpointError, recorded_split
    from grasp_studio.dataset import load_dataset

    if data_path is None:
        return None, "no training data given"
    data_path = Path(data_path)
    if not data_path.exists():
        return None, f"{data_path}: not found"
    data = load_dataset(data_path)
    try:
        split = recorded_split(parent, info, data)
    except CheckpointError as error:
        return None, str(error)
    return data.subset(split.train), f"{data_path} (train split, {len(split.train)} models)"


# --- output ----------------------------------------------------------------------------------


def user_networks_dir() -> Path:
    """The per-user folder for taught networks (XDG data home), which the studio lists."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "grasp_studio" / "networks"


def output_path(out: str | Path, parent: str | Path, *, protected: Sequence[Path] = ()) -> Path:
    """Where the new checkpoint goes: ``out`` itself if it names a ``.safetensors`` file, else
    the first free ``<parent>-taught-<k>.safetensors`` in the folder ``out``.

    Raises:
        FinetuneError: the path is the parent, lies inside a protected folder (the shipped
            checkpoints), or is an existing file (a checkpoint is never overwritten).
    """
    out, parent = Path(out), Path(parent)
    if out.suffix == CHECKPOINT_SUFFIX:
        path = out
    else:
        stem = parent.name.removesuffix(CHECKPOINT_SUFFIX).split("-taught-")[0]
        k = 1
        while (out / f"{stem}-taught-{k}{CHECKPOINT_SUFFIX}").exists():
            k += 1
        path = out / f"{stem}-taught-{k}{CHECKPOINT_SUFFIX}"
    resolved = path.resolve()
    if resolved == parent.resolve():
        raise FinetuneError(f"{path}: that is the parent checkpoint; choose another --out")
    for folder in protected:
        if resolved.is_relative_to(Path(folder).resolve()):
            raise FinetuneError(
                f"{path}: inside {folder}, the shipped checkpoints; choose another --out"
            )
    if path.exists():
        raise FinetuneError(f"{path}: exists; a checkpoint is never overwritten")
    return path


def _save_new(
    target: Path,
    out: str | Path,
    parent: Path,
    protected: Sequence[Path],
    model: nn.Module,
    info: Any,
) -> Path:
    """Save to ``target``, claiming the name atomically: a file that appeared there meanwhile
    (another run) is kept, and the next free name is taken if the name was chosen here."""
    from grasp_studio.checkpoints import save_checkpoint
    from grasp_studio.safe_files import NameTakenError

    while True:
        try:
            return save_checkpoint(target, model, info, exclusive=True)  # type: ignore[arg-type]
        except NameTakenError as error:
            if Path(out).suffix == CHECKPOINT_SUFFIX:
                raise FinetuneError(str(error)) from None
            target = output_path(out, parent, protected=protected)


def file_sha256(path: str | Path) -> str:
    """Hash of a file's bytes (names a parent checkpoint exactly)."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# --- training --------------------------------------------------------------------------------


def mean_iou(model: nn.Module, data: GraspDataset, *, batch_size: int = 8) -> float:
    """Mean IoU over categories of ``model`` on ``data`` (see :mod:`grasp_studio.evaluation`)."""
    import torch

    from grasp_studio.evaluation import evaluate_probabilities

    was_training = model.training
    model.eval()
    parts = []
    with torch.inference_mode():
        for start in range(0, len(data), batch_size):
            x = torch.from_numpy(
                data.occupancy[start : start + batch_size, None].astype(np.float32)
            )
            parts.append(torch.sigmoid(model(x))[:, 0].float().numpy())
    model.train(was_training)
    return evaluate_probabilities(np.concatenate(parts), data).mean_iou


def _train_mode(model: nn.Module, *, freeze_norm: bool) -> None:
    """Training mode, with the normalisation layers' running statistics kept if asked."""
    from torch import nn

    model.train()
    if freeze_norm:
        for module in model.modules():
            if isinstance(module, nn.modules.batchnorm._NormBase):
                module.eval()


def finetune_model(
    model: nn.Module,
    train: GraspDataset,
    *,
    replay: GraspDataset | None = None,
    config: FinetuneConfig = FinetuneConfig(),
    on_step: Callable[[int, float, float], None] | None = None,
    cancel: threading.Event | None = None,
) -> tuple[list[float], float, bool]:
    """Fine-tune ``model`` in place on ``train``'s grids (and ``replay``'s, mixed in).

    Each step draws ``batch_size`` grids: a ``replay_fraction`` share from ``replay`` (if
    given), the rest from ``train``, each turned by :func:`grasp_studio.dataset.augment`.

    Args:
        model: Maps (B, 1, 32, 32, 32) occupancy to logits of that shape.
        train: The label sets' grids.
        replay: Models of the network's own training data, or None.
        config: Steps, time limit, batch, learning rate, augmentation.
        on_step: Called after each step with (steps done, loss, training seconds).
        cancel: Set to stop after the current step.

    Returns:
        (loss per step, training seconds, whether it was cancelled).
    """
    import torch

    from grasp_studio.dataset import augment
    from grasp_studio.training import make_loss

    threads = torch.get_num_threads()
    if config.threads > 0:
        torch.set_num_threads(config.threads)
    rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    optimizer = torch.optim.RMSprop(
        [p for p in model.parameters() if p.requires_grad],
        lr=config.learning_rate,
        alpha=config.rho,
    )

    def set_rate(step: int, seconds: float) -> None:
        # RMSprop's average of squared gradients starts at zero, which makes its first steps
        # about 1/sqrt(1 - rho^t) times too long (3.2x at the first): enough to knock a
        # trained network off what it knew. Scaling the rate by sqrt(1 - rho^t) removes that
        # start-up bias, as Adam's bias correction does. The cosine decay runs over the
        # budget (steps or seconds, whichever ends first), so the last steps settle.
        rate = config.learning_rate * math.sqrt(1.0 - config.rho ** (step + 1))
        if config.schedule == "cosine":
            by_time = seconds / config.max_seconds if config.max_seconds > 0 else 0.0
            done = min(1.0, max(step / config.steps, by_time))
            rate *= 0.5 * (1.0 + math.cos(math.pi * done))
        for group in optimizer.param_groups:
            group["lr"] = rate

    loss_fn = make_loss("bce")
    n_replay = (
        0
        if replay is None or len(replay) == 0
        else round(config.batch_size * config.replay_fraction)
    )
    n_own = config.batch_size - n_replay
    losses: list[float] = []
    start = time.perf_counter()
    _train_mode(model, freeze_norm=config.freeze_norm)
    # Every label-set grid under each of the 8 symmetries before any repeats.
    own_order = np.zeros(0, dtype=np.int64)
    cancelled = False
    try:
        for step in range(config.steps):
            if cancel is not None and cancel.is_set():
                cancelled = True
                break
            if len(own_order) < n_own:
                own_order = np.concatenate([own_order, rng.permutation(len(train) * 8)])
            own, own_order = own_order[:n_own], own_order[n_own:]
            pairs = [
                augment(
                    train.occupancy[k // 8],
                    train.graspable[k // 8],
                    rng,
                    yaw_probability=config.yaw_probability,
                    shrink=config.shrink,
                    element=int(k % 8),
                )
                for k in own
            ]
            if n_replay:
                assert replay is not None
                pairs += [
                    augment(
                        replay.occupancy[k],
                        replay.graspable[k],
                        rng,
                        yaw_probability=config.yaw_probability,
                        shrink=config.shrink,
                    )
                    for k in rng.integers(0, len(replay), n_replay)
                ]
            x = torch.from_numpy(np.stack([p[0] for p in pairs]).astype(np.float32))[:, None]
            y = torch.from_numpy(np.stack([p[1] for p in pairs]).astype(np.float32))[:, None]
            loss = loss_fn(model(x).float(), y)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            set_rate(step, time.perf_counter() - start)
            optimizer.step()
            losses.append(float(loss.detach()))
            seconds = time.perf_counter() - start
            if on_step is not None:
                on_step(step + 1, losses[-1], seconds)
            if config.max_seconds > 0 and seconds >= config.max_seconds:
                break
    finally:
        model.eval()
        torch.set_num_threads(threads)
    return losses, time.perf_counter() - start, cancelled


def _holdout(n: int, fraction: float, seed: int) -> np.ndarray:
    """Indices of the label sets held back (none from fewer than 3 sets)."""
    if n < 3 or fraction <= 0:
        return np.zeros(0, dtype=np.int64)
    count = min(n - 1, max(1, round(fraction * n)))
    return np.sort(np.random.default_rng(seed).permutation(n)[:count])


def run_finetune(
    labels: str | Path | Sequence[str | Path],
    *,
    checkpoint: str | Path,
    out: str | Path,
    eval_data: str | Path | None = None,
    replay_data: str | Path | None = None,
    config: FinetuneConfig = FinetuneConfig(),
    protected: Sequence[Path] = (),
    progress: Callable[[FinetuneProgress], None] | None = None,
    cancel: threading.Event | None = None,
) -> FinetuneResult:
    """Teach the network of ``checkpoint`` the label sets of ``labels``; write a new checkpoint.

    Args:
        labels: A folder of label sets, or label files (see :func:`load_label_sets`).
        checkpoint: The parent checkpoint; read, never written.
        out: Folder for the new checkpoint, or its ``.safetensors`` path (see
            :func:`output_path`).
        eval_data: Label sets or dataset-layout data to measure the IoU on; None holds back
            part of ``labels`` instead (:attr:`FinetuneConfig.holdout_fraction`).
        replay_data: The parent's training data (dataset layout), replayed if it is what the
            parent learnt from; None: no replay.
        config: The fine-tuning settings.
        protected: Folders no checkpoint may be written to (the shipped checkpoints).
        progress: Called with a :class:`FinetuneProgress` at each phase and step.
        cancel: Set it to stop; a cancelled run writes nothing.

    Raises:
        LabelSetError: a bad label file (named), or none to learn from.
        FinetuneError: an output path that would overwrite a checkpoint.
        CheckpointError: an unreadable parent.
    """
    from grasp_studio.checkpoints import load_checkpoint

    started, cpu_started = time.perf_counter(), time.process_time()
    checkpoint = Path(checkpoint)

    def report(phase: Any, step: int = 0, loss: float = math.nan, fraction: float = 0.0) -> None:
        if progress is not None:
            seconds = time.perf_counter() - started
            progress(FinetuneProgress(phase, step, config.steps, loss, seconds, fraction))

    report("loading")
    target = output_path(out, checkpoint, protected=protected)
    model, info = load_checkpoint(checkpoint)
    parent_hash = file_sha256(checkpoint)
    sets = load_label_sets(labels)
    if eval_data is not None:
        evaluation, eval_files = load_eval_data(eval_data)
        learn, evaluated_on = sets, "eval"
    else:
        held = _holdout(len(sets), config.holdout_fraction, config.seed)
        learn = [s for i, s in enumerate(sets) if i not in set(held.tolist())]
        shown = [sets[i] for i in held] if len(held) else learn
        evaluated_on = "held-back" if len(held) else "training"
        evaluation, eval_files = label_sets_dataset(shown), [str(s.label_path) for s in shown]
    train = label_sets_dataset(learn, variants=config.variants, seed=config.seed)
    replay, replay_note = (
        load_replay(replay_data, checkpoint, info)
        if config.replay_fraction > 0
        else (None, "replay off")
    )
    report("evaluating", fraction=0.02)
    iou_before = mean_iou(model, evaluation)

    def on_step(step: int, loss: float, seconds: float) -> None:
        by_time = seconds / config.max_seconds if config.max_seconds > 0 else 0.0
        report("training", step, loss, 0.05 + 0.9 * min(1.0, max(step / config.steps, by_time)))

    losses, train_seconds, cancelled = finetune_model(
        model, train, replay=replay, config=config, on_step=on_step, cancel=cancel
    )
    result = FinetuneResult(
        checkpoint=None,
        parent=checkpoint,
        iou_before=iou_before,
        iou_after=math.nan,
        evaluated_on=evaluated_on,
        n_objects=len(learn),
        n_eval_objects=len(evaluation),
        n_replay_models=0 if replay is None else len(replay),
        steps=len(losses),
        seconds=0.0,
        cpu_seconds=0.0,
        train_seconds=train_seconds,
        cancelled=cancelled,
        label_files=[str(s.label_path) for s in learn],
        eval_files=eval_files,
        replay_note=replay_note,
        losses=losses,
    )
    if cancelled:
        result.seconds = time.perf_counter() - started
        result.cpu_seconds = time.process_time() - cpu_started
        return result
    report("evaluating", len(losses), losses[-1] if losses else math.nan, 0.96)
    result.iou_after = mean_iou(model, evaluation)
    report("saving", len(losses), losses[-1] if losses else math.nan, 0.99)
    new_info = dataclasses.replace(
        info,
        # The parent's figures were measured on the parent's weights.
        metrics={
            "finetune_iou_before": result.iou_before,
            "finetune_iou_after": result.iou_after,
        },
        training={
            "parent": str(checkpoint),
            "parent_sha256": parent_hash,
            "label_files": result.label_files,
            "eval_files": eval_files,
            "evaluated_on": evaluated_on,
            "replay": replay_note,
            "steps": result.steps,
            "finetune": dataclasses.asdict(config),
            "parent_training": info.training,
        },
    )
    result.checkpoint = _save_new(target, out, checkpoint, protected, model, new_info)
    result.seconds = time.perf_counter() - started
    result.cpu_seconds = time.process_time() - cpu_started
    report("saving", len(losses), losses[-1] if losses else math.nan, 1.0)
    return result
