"""Label sets: one object's painted graspable labels, read, checked and voxelized for learning.

A *label set* is a ``.labels.npz`` (see :mod:`grasp_studio.objects.labels`) beside the mesh or
point cloud it belongs to, or a label file alone (the studio keeps those of read-only objects in
its own folder; the file holds the points it labels). :func:`load_label_set` refuses, in one
line naming the file, labels that do not fit their object (the check of
:func:`grasp_studio.objects.labels.check_labels_fit`) and labels with nothing graspable.
:func:`label_set_grids` voxelizes a set as the pipeline voxelizes what it predicts on.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from grasp_studio.errors import GraspStudioError

if TYPE_CHECKING:
    from grasp_studio.dataset import GraspDataset


class LabelSetError(GraspStudioError):
    """A label file cannot be learnt from; the message names the file and the reason."""


@dataclass(frozen=True)
class LabelSet:
    """One object's labelled points, checked against the object they belong to.

    Attributes:
        label_path: The ``.labels.npz``.
        object_path: The mesh or point cloud beside it, or None for a label file alone.
        name: Display name (the object file's stem, else the label file's).
        category: Category from the label file's metadata or the object, or None.
        points: (N, 3) points in the object's resting frame.
        labels: (N,) bool graspable per point.
    """

    label_path: Path
    object_path: Path | None
    name: str
    category: str | None
    points: np.ndarray
    labels: np.ndarray


def find_label_sets(folder: str | Path) -> list[tuple[Path, Path | None]]:
    """The label sets of a folder: each ``.labels.npz`` with the object file it labels.

    An object file ``NAME.ext`` owns ``NAME.labels.npz``; any other label file (a named set
    ``NAME-v2.labels.npz``, or one the studio keeps without its object) stands alone.
    Sub-folders (the studio's autosaves) are not searched.

    Returns:
        ``(label_path, object_path or None)`` pairs, sorted by label file.

    Raises:
        LabelSetError: ``folder`` is not a folder.
    """
    from grasp_studio.objects import LABEL_SUFFIX, list_object_files

    folder = Path(folder)
    if not folder.is_dir():
        raise LabelSetError(f"{folder}: not a folder of label sets")
    files = list_object_files(folder)
    labels = [p for p in files if p.name.endswith(LABEL_SUFFIX)]
    objects: dict[str, Path] = {}
    for path in files:
        if not path.name.endswith(LABEL_SUFFIX):
            # Two files of one stem (mug.obj, mug.ply): the first in sorted order owns it.
            objects.setdefault(path.stem, path)
    return [(label, objects.get(label.name[: -len(LABEL_SUFFIX)])) for label in labels]


def load_label_set(label_path: str | Path, object_path: str | Path | None = None) -> LabelSet:
    """Read one label set and check that it labels its object.

    Args:
        label_path: The ``.labels.npz``.
        object_path: The object file it belongs to; None for a label file alone (its own
            points are the object).

    Raises:
        LabelSetError: an unreadable file, or labels that do not fit the object (another
            object's, see :func:`~grasp_studio.objects.labels.check_labels_fit`); the message
            is one line and names the label file.
    """
    from grasp_studio.objects import (
        LABEL_SUFFIX,
        ObjectLoadError,
        check_labels_fit,
        label_points_in_scale,
        load_labels,
        load_object,
    )

    label_path = Path(label_path)
    try:
        label_file = load_labels(label_path)
    except GraspStudioError as error:
        raise LabelSetError(str(error).splitlines()[0]) from None
    points, labels = label_file.points, label_file.labels
    category = label_file.metadata.get("category")
    name = label_path.name[: -len(LABEL_SUFFIX)]
    if object_path is not None:
        object_path = Path(object_path)
        try:
            obj = load_object(object_path, labels=None)
        except ObjectLoadError as error:
            raise LabelSetError(f"{label_path}: its object {error}") from None
        try:
            check_labels_fit(label_file, obj, label_path)
        except ObjectLoadError as error:
            raise LabelSetError(str(error)) from None
        name, category = obj.name, category if category is not None else obj.category
        points = label_points_in_scale(label_file, obj)
    if not labels.any():
        raise LabelSetError(f"{label_path}: no point is labelled graspable; nothing to learn")
    return LabelSet(
        label_path=label_path,
        object_path=None if object_path is None else Path(object_path),
        name=name,
        category=category if isinstance(category, str) else None,
        points=points,
        labels=labels,
    )


def load_label_sets(folder_or_paths: str | Path | Sequence[str | Path]) -> list[LabelSet]:
    """Every label set of a folder (see :func:`find_label_sets`), or of the label files given
    (each paired with the object file beside it that owns it, if any).

    Raises:
        LabelSetError: the first bad label file, or none found.
    """
    from grasp_studio.objects import LABEL_SUFFIX

    if isinstance(folder_or_paths, (str, Path)):
        pairs = find_label_sets(folder_or_paths)
        where = str(folder_or_paths)
    else:
        pairs = []
        for path in map(Path, folder_or_paths):
            if not path.name.endswith(LABEL_SUFFIX):
                raise LabelSetError(f"{path}: not a label file (*{LABEL_SUFFIX})")
            owner = dict(find_label_sets(path.parent)).get(path) if path.parent.is_dir() else None
            pairs.append((path, owner))
        where = ", ".join(str(p) for p in folder_or_paths) or "(no files)"
    if not pairs:
        raise LabelSetError(f"{where}: no label sets (*{LABEL_SUFFIX}) found")
    return [load_label_set(label, owner) for label, owner in pairs]


def label_set_grids(
    label_set: LabelSet, *, seed: int = 0, network_points: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy and graspable 32³ grids of a label set, as the pipeline would see the object.

    The pipeline (:func:`grasp_studio.pipeline.run_pipeline`) voxelizes all points, then shows
    the network a dataset-density subset in the same transform
    (:func:`grasp_studio.voxelize.network_input_grid`); the graspable voxels are the occupied
    ones of that grid that hold a graspable point.

    Args:
        label_set: The labelled points.
        seed: Seeds the subset (another seed, another variant of the same object).
        network_points: Subset size (default: the dataset's density).
    """
    from grasp_studio.voxelize import DATASET_POINTS, network_input_grid, voxelize_points

    points = label_set.points
    grid = voxelize_points(points)
    network = network_input_grid(
        points,
        grid,
        max_points=DATASET_POINTS if network_points is None else network_points,
        seed=seed,
    )
    flat = voxelize_points(points, transform=network.transform).point_index
    graspable = np.zeros(network.occupancy.size, dtype=bool)
    graspable[flat[label_set.labels]] = True
    occupancy = network.occupancy
    return occupancy, graspable.reshape(occupancy.shape) & occupancy


def label_sets_dataset(
    label_sets: Sequence[LabelSet], *, variants: int = 1, seed: int = 0
) -> GraspDataset:
    """The label sets' grids as a :class:`~grasp_studio.dataset.GraspDataset` (``variants``
    grids per set, seeds ``seed`` .. ``seed + variants - 1``); categories default to
    ``custom``."""
    from grasp_studio.dataset import GraspDataset

    grids = [
        label_set_grids(label_set, seed=seed + k)
        for label_set in label_sets
        for k in range(variants)
    ]
    digest = hashlib.sha256()
    for occupancy, graspable in grids:
        digest.update(np.packbits(occupancy).tobytes())
        digest.update(np.packbits(graspable).tobytes())
    return GraspDataset(
        occupancy=np.stack([g[0] for g in grids]),
        graspable=np.stack([g[1] for g in grids]),
        categories=tuple(s.category or "custom" for s in label_sets for _ in range(variants)),
        source=", ".join(str(s.label_path) for s in label_sets),
        sha256=digest.hexdigest(),
    )


def load_eval_data(path: str | Path) -> tuple[GraspDataset, list[str]]:
    """What ``--eval`` names: a folder of label sets, or data in the dataset layout.

    Returns:
        The grids, and the files they came from.

    Raises:
        LabelSetError / DatasetError: unreadable or bad files.
    """
    from grasp_studio.dataset import MODELS_SUFFIX, load_dataset

    path = Path(path)
    in_layout = path.is_file() or (path.is_dir() and any(path.rglob(f"*{MODELS_SUFFIX}")))
    if in_layout and not (path.is_dir() and find_label_sets(path)):
        return load_dataset(path), [str(path)]
    sets = load_label_sets(path)
    return label_sets_dataset(sets), [str(s.label_path) for s in sets]
