"""Training the grasp-success model on collected outcomes, and the analytic baseline.

The objects (by name) are split once, seeded: ``held_out`` of them are never trained on and
give every reported figure, so a figure says how the model does on objects it has not seen,
not on other grasps of the same objects. Both the network and the baseline (a logistic
regression over the same numbers and the grid pooled to 4³ cells) are fitted on the same
training objects and scored on the same held-out ones. Training doubles the data with the
gripper's symmetry: the same grasp with the closing direction reversed (the frame turned
half a turn about the approach) must get the same prediction.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from grasp_studio.errors import GraspStudioError


@dataclass(frozen=True)
class SuccessTrainConfig:
    """Settings of ``grasps train``.

    Attributes:
        epochs: Passes over the training outcomes.
        batch_size: Outcomes per step.
        learning_rate: AdamW learning rate.
        weight_decay: AdamW weight decay.
        width: Channels of the network's first convolution.
        held_out: Fraction of the objects (by name) held out for the reported figures.
        seed: Seed of the object split, the initialisation and the batches.
        threads: Torch threads.
        max_minutes: Stop training after this many minutes (0: no limit).
    """

    epochs: int = 40
    batch_size: int = 128
    learning_rate: float = 2e-3
    weight_decay: float = 1e-3
    width: int = 8
    held_out: float = 0.2
    seed: int = 0
    threads: int = 1
    max_minutes: float = 25.0

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.threads < 1:
            raise GraspStudioError("epochs, batch size and threads must be at least 1")
        if not 0.0 < self.held_out < 1.0:
            raise GraspStudioError(f"held_out must lie in (0, 1), got {self.held_out}")


@dataclass
class OutcomeSet:
    """Every collected outcome as model inputs.

    Attributes:
        grids: (n, G³, C) bool local grids (Morton order).
        numbers: (n, F) float32 numbers.
        success: (n,) bool outcomes.
        failure: (n,) uint8 failure codes (0: success).
        kind: (n,) candidate kinds (:data:`~grasp_studio.simulation.collect.CANDIDATE_KINDS`).
        scene: (n,) scene id (unique across folders).
        objects: (n,) object names.
    """

    grids: np.ndarray
    numbers: np.ndarray
    success: np.ndarray
    failure: np.ndarray
    kind: np.ndarray
    scene: np.ndarray
    objects: np.ndarray

    def __len__(self) -> int:
        return len(self.success)

    def subset(self, mask: np.ndarray) -> OutcomeSet:
        return OutcomeSet(
            *(getattr(self, name)[mask] for name in self.__dataclass_fields__)  # type: ignore[arg-type]
        )


def load_outcomes(folders: list[Path], grid: int = 16) -> tuple[OutcomeSet, dict[str, int]]:
    """Read collection folders (``grasps collect --out``) into model inputs.

    Returns:
        The outcomes and the count per folder.

    Raises:
        GraspStudioError: a folder without a collection, or no outcome at all.
    """
    from grasp_studio.success.features import (
        FeatureConfig,
        grasp_features,
        object_cloud,
        planner_voxels,
    )

    config = FeatureConfig(grid=grid)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in OutcomeSet.__dataclass_fields__}
    counts: dict[str, int] = {}
    scene_id = 0
    for folder in folders:
        index = folder / "trials.jsonl"
        if not index.is_file():
            raise GraspStudioError(f"{folder}: no trials.jsonl, not a grasps collect folder")
        counts[str(folder)] = 0
        for line in index.read_text(encoding="utf-8").splitlines():
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except ValueError:
                continue  # a line torn by a kill: the scene is not finished
            if not record.get("file"):
                continue
            with np.load(folder / record["file"], allow_pickle=False) as shard:
                arrays = {name: shard[name] for name in shard.files}
            cloud = object_cloud(
                planner_voxels(arrays["object_points"]),
                arrays["graspable_points"],
                float(arrays["table_z"]),
                config,
            )
            grids, numbers = grasp_features(
                cloud,
                arrays["position"],
                arrays["approach"],
                arrays["closing"],
                arrays["width"],
                config=config,
            )
            n = len(numbers)
            parts["grids"].append(grids)
            parts["numbers"].append(numbers)
            parts["success"].append(arrays["success"].astype(bool))
            parts["failure"].append(arrays["failure"].astype(np.uint8))
            parts["kind"].append(arrays["kind"].astype(np.uint8))
            parts["scene"].append(np.full(n, scene_id))
            parts["objects"].append(np.full(n, str(record["object_name"]), dtype=object))
            scene_id += 1
            counts[str(folder)] += n
    if not parts["success"]:
        raise GraspStudioError("no collected outcome in " + ", ".join(map(str, folders)))
    return OutcomeSet(**{k: np.concatenate(v) for k, v in parts.items()}), counts


def held_out_objects(names: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """(n,) True for the outcomes of held-out objects.

    A seeded hash of each name alone decides (held out when it falls in the lowest
    ``fraction`` of the hash range), so an object keeps its side as collections grow: a model
    trained with one seed never saw the objects held out of any later, larger collection.
    Should no name fall there, the lowest-hashed one is held out."""

    def draw(name: str) -> float:
        digest = hashlib.sha256(f"{seed}:{name}".encode()).digest()
        return int.from_bytes(digest[:8], "big") / 2.0**64

    unique = sorted(set(names.tolist()))
    chosen = {name for name in unique if draw(name) < fraction}
    if not chosen and unique:
        chosen = {min(unique, key=draw)}
    return np.array([name in chosen for name in names.tolist()], dtype=bool)


def mirrored(grids: np.ndarray, numbers: np.ndarray, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """The same grasps with the closing direction reversed: the frame turned half a turn
    about the approach (x and y negated), a grasp the symmetric gripper cannot tell apart."""
    from grasp_studio.success.features import NUMBER_NAMES, morton_order

    order = morton_order(grid)
    permutation = np.empty(grid**3, dtype=np.int64)
    permutation[order.reshape(-1)] = order[::-1, ::-1, :].reshape(-1)
    flipped = numbers.copy()
    for name in ("up_x", "up_y", "centroid_x", "centroid_y"):
        flipped[:, NUMBER_NAMES.index(name)] *= -1.0
    return grids[:, permutation], flipped


def pooled(grids: np.ndarray) -> np.ndarray:
    """(n, 64·C) the grids averaged over blocks of 4³ coarse cells (64 consecutive Morton
    cells of a 16³ grid): the baseline's view of the same grid."""
    n, cells, channels = grids.shape
    blocks = 64
    return grids.reshape(n, blocks, cells // blocks, channels).mean(axis=2).reshape(n, -1)


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (ties counted half); NaN with one class only."""
    labels = labels.astype(bool)
    positives, negatives = int(labels.sum()), int((~labels).sum())
    if positives == 0 or negatives == 0:
        return float("nan")
    order = np.argsort(scores, kind="stable")
    ranks = np.empty(len(scores))
    sorted_scores = scores[order]
    # Average ranks over ties.
    _, first, counts = np.unique(sorted_scores, return_index=True, return_counts=True)
    average = first + (counts - 1) / 2.0 + 1.0
    ranks[order] = np.repeat(average, counts)
    return float((ranks[labels].sum() - positives * (positives + 1) / 2) / (positives * negatives))


def ranking_figures(
    probabilities: np.ndarray, data: OutcomeSet, checked_kinds: tuple[int, ...] = (0, 1)
) -> dict[str, Any]:
    """Per scene, among the executed candidates that passed every check (the set the learned
    planner chooses from): the success of the top-ranked one against the improved choice's."""
    top, improved, scenes = 0, 0, 0
    for scene in np.unique(data.scene):
        rows = np.flatnonzero((data.scene == scene) & np.isin(data.kind, checked_kinds))
        choice = rows[data.kind[rows] == 0]
        if len(rows) < 2 or len(choice) != 1:
            continue
        scenes += 1
        top += int(data.success[rows[np.argmax(probabilities[rows])]])
        improved += int(data.success[choice[0]])
    return {
        "scenes": scenes,
        "top_ranked_success": top / max(1, scenes),
        "improved_choice_success": improved / max(1, scenes),
    }


def figures(probabilities: np.ndarray, data: OutcomeSet) -> dict[str, Any]:
    """Held-out AUC (all candidates, and the checked ones only), accuracy at 0.5 and the
    ranking figures."""
    predicted = probabilities >= 0.5
    checked = np.isin(data.kind, (0, 1))
    return {
        "auc": auc(probabilities, data.success),
        # On the candidates that passed every check: the set the learned planner ranks.
        "auc_checked": auc(probabilities[checked], data.success[checked]),
        "checked_base_rate": float(data.success[checked].mean()) if checked.any() else None,
        "accuracy": float((predicted == data.success).mean()),
        "base_rate": float(data.success.mean()),
        **ranking_figures(probabilities, data),
    }


def _baseline(train: OutcomeSet, test: OutcomeSet) -> tuple[np.ndarray, Any]:
    """Logistic regression over the numbers and the pooled grid: held-out probabilities."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    def inputs(data: OutcomeSet) -> np.ndarray:
        return np.concatenate([data.numbers, pooled(data.grids)], axis=1)

    model = make_pipeline(StandardScaler(), LogisticRegression(C=0.1, max_iter=2000))
    model.fit(inputs(train), train.success)
    return model.predict_proba(inputs(test))[:, 1], model


def _fit_network(
    train: OutcomeSet, config: SuccessTrainConfig, grid: int, log: list[dict[str, float]]
) -> Any:
    import torch

    from grasp_studio.success.model import SuccessNet

    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    rng = np.random.default_rng(config.seed)
    net = SuccessNet(grid=grid, width=config.width)
    both_grids, both_numbers = mirrored(train.grids, train.numbers, grid)
    grids = np.concatenate([train.grids, both_grids])
    numbers = np.concatenate([train.numbers, both_numbers])
    labels = np.concatenate([train.success, train.success]).astype(np.float32)
    net.number_mean.copy_(torch.from_numpy(numbers.mean(axis=0)))
    net.number_std.copy_(torch.from_numpy(numbers.std(axis=0) + 1e-3))
    optimiser = torch.optim.AdamW(
        net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    steps = config.epochs * max(1, -(-len(labels) // config.batch_size))
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, max_lr=config.learning_rate, total_steps=steps
    )
    loss_fn = torch.nn.BCEWithLogitsLoss()
    start = time.monotonic()
    net.train()
    for epoch in range(config.epochs):
        order = rng.permutation(len(labels))
        total = 0.0
        for begin in range(0, len(order), config.batch_size):
            batch = order[begin : begin + config.batch_size]
            logits = net(
                torch.from_numpy(grids[batch].astype(np.float32)),
                torch.from_numpy(numbers[batch]),
            )
            loss = loss_fn(logits, torch.from_numpy(labels[batch]))
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            total += float(loss.detach()) * len(batch)
        log.append({"epoch": epoch + 1, "loss": total / len(labels)})
        if config.max_minutes > 0 and time.monotonic() - start > 60.0 * config.max_minutes:
            break
    net.eval()
    return net


def train_success_model(
    folders: list[Path], out: Path, config: SuccessTrainConfig, grid: int = 16
) -> dict[str, Any]:
    """Fit the network and the baseline on the training objects, score both on the held-out
    ones, write ``OUT.safetensors`` (the network, with its provenance) and ``OUT.json``.

    Returns:
        The held-out figures.

    Raises:
        GraspStudioError: no outcomes, or too few objects to hold any out.
    """
    from grasp_studio.safe_files import atomic_write_text
    from grasp_studio.success.features import NUMBER_NAMES
    from grasp_studio.success.model import SuccessInfo, SuccessModel, save_success_model

    tick = time.monotonic()
    data, counts = load_outcomes(folders, grid)
    held = held_out_objects(data.objects, config.held_out, config.seed)
    train, test = data.subset(~held), data.subset(held)
    if len(train) == 0 or len(test) == 0:
        raise GraspStudioError("too few objects to hold some out: collect more scenes")
    log: list[dict[str, float]] = []
    net = _fit_network(train, config, grid, log)
    info = SuccessInfo(grid=grid, width=config.width)
    model = SuccessModel(net=net, info=info)
    network = figures(model.predict_features(test.grids, test.numbers), test)
    baseline_p, _ = _baseline(train, test)
    distance = test.numbers[:, NUMBER_NAMES.index("centroid_distance")]
    report = {
        "outcomes": len(data),
        "train_outcomes": len(train),
        "held_out_outcomes": len(test),
        "train_objects": len(set(train.objects.tolist())),
        "held_out_objects": len(set(test.objects.tolist())),
        "train_success_rate": float(train.success.mean()),
        "network": network,
        "logistic_baseline": figures(baseline_p, test),
        "centroid_distance_auc": auc(-distance, test.success),
        "train_minutes": (time.monotonic() - tick) / 60.0,
        "final_loss": log[-1]["loss"] if log else float("nan"),
        "epochs_run": len(log),
    }
    info = SuccessInfo(
        grid=grid,
        width=config.width,
        data={"folders": counts},
        n_outcomes=len(train),
        metrics=report,
        training=asdict(config),
    )
    save_success_model(out.with_suffix(".safetensors"), net, info)
    atomic_write_text(out.with_suffix(".json"), json.dumps({**report, "log": log}, indent=1))
    return report


def score_held_out(
    folders: list[Path], models: list[Path], *, held_out: float = 0.2, seed: int = 0
) -> dict[str, Any]:
    """Held-out figures of saved success models on the objects :func:`train_success_model`
    holds out of ``folders`` with the same ``held_out`` and ``seed``: a model trained with that
    seed never saw them (see :func:`held_out_objects`), so models compare on one set."""
    from grasp_studio.success.model import load_success_model

    data, _ = load_outcomes(folders)
    test = data.subset(held_out_objects(data.objects, held_out, seed))
    report: dict[str, Any] = {
        "held_out_outcomes": len(test),
        "held_out_objects": len(set(test.objects.tolist())),
    }
    for path in models:
        model = load_success_model(path)
        report[str(path)] = figures(model.predict_features(test.grids, test.numbers), test)
    return report
