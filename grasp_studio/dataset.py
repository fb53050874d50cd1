"""The paper's grasp-affordance dataset: loading, validation, split and augmentation.

Layout (the published ``dataset.zip`` of github.com/yikun-li/pc-3d-grasp-ds, or a folder)::

    dataset/{category}_point_cloud_models.npy            (N, 32, 32, 32), 1 = occupied
    dataset/{category}_point_cloud_grasp_affordance.npy  (N, 32, 32, 32), 1 = graspable

Every category found is used. Files are checked up front, so that a malformed file is reported
by name instead of failing deep inside training.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grasp_studio.archives import (
    DATASET_MEMBER_LIMIT,
    ArchiveError,
    load_npy,
    read_zip_member,
    zip_member_names,
)
from grasp_studio.errors import GraspStudioError
from grasp_studio.resources import missing_dataset_hint
from grasp_studio.rotations import yaw_matrix
from grasp_studio.voxelize import GRID_RESOLUTION, grid_transform_for, voxelize_points

MODELS_SUFFIX = "_point_cloud_models.npy"
LABELS_SUFFIX = "_point_cloud_grasp_affordance.npy"


class DatasetError(GraspStudioError):
    """A dataset file is missing, malformed or inconsistent; the message names the file."""


@dataclass(frozen=True)
class GraspDataset:
    """All models of a dataset file set, as boolean grids.

    Attributes:
        occupancy: (N, R, R, R) bool.
        graspable: (N, R, R, R) bool, a subset of ``occupancy``.
        categories: Category name per model, length N.
        source: Where it was read from.
        sha256: Hash of the grids (category order, occupancy then labels): identifies the
            training data in a checkpoint.
    """

    occupancy: np.ndarray
    graspable: np.ndarray
    categories: tuple[str, ...]
    source: str
    sha256: str

    def __len__(self) -> int:
        return len(self.categories)

    @property
    def category_names(self) -> list[str]:
        """Sorted distinct category names."""
        return sorted(set(self.categories))

    def subset(self, indices: np.ndarray | list[int]) -> GraspDataset:
        """The models at ``indices`` (same source and hash)."""
        indices = np.asarray(indices, dtype=np.int64)
        return GraspDataset(
            occupancy=self.occupancy[indices],
            graspable=self.graspable[indices],
            categories=tuple(self.categories[i] for i in indices),
            source=self.source,
            sha256=self.sha256,
        )


def _dataset_members(path: Path) -> dict[str, Callable[[], bytes | Path]]:
    """File name → reader of its content (zip bytes, or the path of a file on disk).

    ``path`` is a zip, a folder, or one ``.npy`` of the layout (then the folder beside it is
    read: its partner lives there). Contents are read only when asked for, so that loading
    one category of a zip does not inflate the others.
    """
    if not path.exists():
        raise DatasetError(f"{path}: no such file or folder; {missing_dataset_hint()}")
    if path.name.endswith((MODELS_SUFFIX, LABELS_SUFFIX)) and path.is_file():
        path = path.parent
    if path.is_dir():
        # functools.partial(Path, p) answers the path itself (a copy), as the zip's readers
        # answer their bytes.
        return {p.name: functools.partial(Path, p) for p in sorted(path.rglob("*.npy"))}
    try:
        names = [n for n in zip_member_names(path) if n.endswith(".npy") and "__MACOSX" not in n]
    except ArchiveError as error:
        raise DatasetError(
            f"{path}: not a zip file, a folder or a dataset .npy ({error})"
        ) from None

    def read(member: str) -> bytes:
        # Checked against the limit before inflating: a small zip can declare gigabytes.
        try:
            return read_zip_member(path, member, limit=DATASET_MEMBER_LIMIT)
        except ArchiveError as error:
            raise DatasetError(str(error)) from None

    return {Path(n).name: functools.partial(read, n) for n in names}


def load_grid_array(name: str, content: bytes | Path) -> np.ndarray:
    """Read one (N, R, R, R) 0/1 array of the dataset layout as bool; errors name ``name``."""
    try:
        array = load_npy(content, name=name, limit=DATASET_MEMBER_LIMIT)
    except ArchiveError as error:
        raise DatasetError(str(error)) from None
    r = GRID_RESOLUTION
    if array.ndim != 4 or array.shape[1:] != (r, r, r):
        raise DatasetError(f"{name}: expected shape (N, {r}, {r}, {r}), got {array.shape}")
    if not np.issubdtype(array.dtype, np.number) and array.dtype != bool:
        raise DatasetError(f"{name}: expected a numeric array, got dtype {array.dtype}")
    values = np.unique(array)
    if not np.isin(values, (0, 1)).all():
        shown = ", ".join(f"{v:g}" for v in values[~np.isin(values, (0, 1))][:3])
        raise DatasetError(f"{name}: values must be 0 or 1, found {shown}")
    return array.astype(bool)


def read_dataset_categories(
    path: str | Path, categories: Iterable[str] | None = None
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Occupancy and graspable grids of each category of a file set in the dataset layout.

    Args:
        path: ``dataset.zip`` (or any zip holding the ``.npy`` pairs), a folder, or one
            ``{category}_point_cloud_models.npy`` (or its partner) beside its partner.
        categories: Only these (default: every category found, sorted; for one ``.npy``
            given as ``path``, its category).

    Returns:
        Category → (occupancy, graspable), bool arrays (N, 32, 32, 32).

    Raises:
        DatasetError: missing partner file, unknown category, wrong shape, non-binary values,
            or graspable voxels outside the occupied ones; the message names the file.
    """
    path = Path(path)
    members = _dataset_members(path)
    if categories is None and path.is_file():
        for suffix in (MODELS_SUFFIX, LABELS_SUFFIX):
            if path.name.endswith(suffix):  # one file of a pair: its category only
                categories = [path.name[: -len(suffix)]]
    found = sorted(name[: -len(MODELS_SUFFIX)] for name in members if name.endswith(MODELS_SUFFIX))
    if categories is None:
        labelled = {name[: -len(LABELS_SUFFIX)] for name in members if name.endswith(LABELS_SUFFIX)}
        for orphan in sorted(labelled - set(found)):
            raise DatasetError(
                f"{orphan}{LABELS_SUFFIX}: its partner {orphan}{MODELS_SUFFIX} is missing"
            )
        if not found:
            raise DatasetError(f"{path}: no *{MODELS_SUFFIX} files found")
        wanted = found
    else:
        wanted = list(categories)
        unknown = [c for c in wanted if c not in found]
        if unknown:
            raise DatasetError(
                f"{path}: no category {unknown[0]!r} (found: {', '.join(found) or 'none'})"
            )
    grids = {}
    for category in wanted:
        models_name, labels_name = category + MODELS_SUFFIX, category + LABELS_SUFFIX
        if labels_name not in members:
            raise DatasetError(f"{models_name}: its partner {labels_name} is missing")
        occupancy = load_grid_array(models_name, members[models_name]())
        labels = load_grid_array(labels_name, members[labels_name]())
        if len(occupancy) != len(labels):
            raise DatasetError(
                f"{labels_name}: {len(labels)} models, but {models_name} has {len(occupancy)}"
            )
        outside = labels & ~occupancy
        if outside.any():
            model = int(np.argwhere(outside.reshape(len(labels), -1).any(axis=1))[0, 0])
            raise DatasetError(
                f"{labels_name}: model {model} has {int(outside[model].sum())} graspable voxel(s) "
                "outside the occupied ones"
            )
        grids[category] = (occupancy, labels)
    return grids


def load_dataset(path: str | Path) -> GraspDataset:
    """Read the paper's dataset, every category, as one :class:`GraspDataset`.

    Args:
        path: ``dataset.zip`` (or any zip holding the ``.npy`` pairs), a folder, or one
            ``.npy`` of a pair (that category only).

    Raises:
        DatasetError: see :func:`read_dataset_categories`.
    """
    grids = read_dataset_categories(path)
    digest = hashlib.sha256()
    for category, (occupancy, labels) in grids.items():
        digest.update(category.encode())
        digest.update(np.packbits(occupancy).tobytes())
        digest.update(np.packbits(labels).tobytes())
    return GraspDataset(
        occupancy=np.concatenate([occupancy for occupancy, _ in grids.values()]),
        graspable=np.concatenate([labels for _, labels in grids.values()]),
        categories=tuple(c for c, (occupancy, _) in grids.items() for _ in range(len(occupancy))),
        source=str(path),
        sha256=digest.hexdigest(),
    )


@dataclass(frozen=True)
class Split:
    """Model indices of each part; a model and all its augmented copies stay in one part."""

    train: np.ndarray
    val: np.ndarray
    test: np.ndarray
    seed: int
    fractions: tuple[float, float, float] = field(default=(0.7, 0.15, 0.15))
    # (k, K) when the test part is fold k of a K-fold partition (see :func:`fold_split`).
    fold: tuple[int, int] | None = None

    def indices(self, name: str) -> np.ndarray:
        """Indices of ``train``, ``val``, ``test`` or ``all``."""
        if name == "all":
            return np.sort(np.concatenate([self.train, self.val, self.test]))
        if name not in ("train", "val", "test"):
            raise ValueError(f"unknown split {name!r}; choose train, val, test or all")
        return getattr(self, name)

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly form (stored in checkpoints)."""
        return {
            "seed": self.seed,
            "fractions": list(self.fractions),
            "train": self.train.tolist(),
            "val": self.val.tolist(),
            "test": self.test.tolist(),
            **({"fold": list(self.fold)} if self.fold is not None else {}),
        }

    @classmethod
    def from_dict(cls, data: dict) -> Split:
        """Inverse of :meth:`to_dict`."""
        return cls(
            train=np.asarray(data["train"], dtype=np.int64),
            val=np.asarray(data["val"], dtype=np.int64),
            test=np.asarray(data["test"], dtype=np.int64),
            seed=int(data["seed"]),
            fractions=tuple(data["fractions"]),  # type: ignore[arg-type]
            fold=(int(data["fold"][0]), int(data["fold"][1])) if "fold" in data else None,
        )


def split_by_model(
    categories: tuple[str, ...] | list[str],
    *,
    seed: int = 0,
    fractions: tuple[float, float, float] = (0.7, 0.15, 0.15),
) -> Split:
    """Seeded split of model indices, stratified per category.

    Each category is shuffled and cut by ``fractions`` (train, val, test); every category with
    at least three models gets at least one validation and one test model.
    """
    if not np.isclose(sum(fractions), 1.0) or min(fractions) < 0:
        raise ValueError(f"split fractions must be non-negative and sum to 1, got {fractions}")
    rng = np.random.default_rng(seed)
    parts: dict[str, list[int]] = {"train": [], "val": [], "test": []}
    names = np.asarray(categories)
    for category in sorted(set(categories)):
        members = np.flatnonzero(names == category)
        rng.shuffle(members)
        n = len(members)
        n_val = round(fractions[1] * n)
        n_test = round(fractions[2] * n)
        if n >= 3:
            n_val, n_test = max(n_val, 1), max(n_test, 1)
        parts["test"].extend(members[:n_test].tolist())
        parts["val"].extend(members[n_test : n_test + n_val].tolist())
        parts["train"].extend(members[n_test + n_val :].tolist())
    return Split(
        train=np.sort(np.asarray(parts["train"], dtype=np.int64)),
        val=np.sort(np.asarray(parts["val"], dtype=np.int64)),
        test=np.sort(np.asarray(parts["test"], dtype=np.int64)),
        seed=seed,
        fractions=fractions,
    )


def fold_assignment(
    categories: tuple[str, ...] | list[str], *, folds: int, seed: int
) -> np.ndarray:
    """Fold of every model: stratified (each category dealt round-robin over the folds after a
    seeded shuffle), so fold sizes per category differ by at most one, and deterministic."""
    if folds < 2:
        raise ValueError(f"cross-validation needs at least 2 folds, got {folds}")
    rng = np.random.default_rng(seed)
    names = np.asarray(categories)
    assignment = np.empty(len(names), dtype=np.int64)
    for category in sorted(set(categories)):
        members = np.flatnonzero(names == category)
        rng.shuffle(members)
        if len(members) < folds:
            raise ValueError(
                f"category {category!r} has {len(members)} models, fewer than {folds} folds"
            )
        # Rotating the first fold per category keeps the folds' totals within one model.
        start = int(rng.integers(folds))
        assignment[members] = (np.arange(len(members)) + start) % folds
    return assignment


def fold_split(
    categories: tuple[str, ...] | list[str],
    *,
    fold: int,
    folds: int = 5,
    seed: int = 0,
    val_fraction: float = 0.15,
) -> Split:
    """Split whose test part is fold ``fold`` of a stratified ``folds``-fold partition.

    The validation part (early stopping and the learning-rate schedule) is drawn, per
    category and seeded by ``seed`` and ``fold``, from the other folds; the rest is trained on.
    Over ``fold = 0 … folds-1`` every model is tested exactly once.
    """
    if not 0 <= fold < folds:
        raise ValueError(f"fold must be in [0, {folds}), got {fold}")
    assignment = fold_assignment(categories, folds=folds, seed=seed)
    rng = np.random.default_rng([seed, fold])
    names = np.asarray(categories)
    train: list[int] = []
    val: list[int] = []
    for category in sorted(set(categories)):
        members = np.flatnonzero(names == category)
        rest = members[assignment[members] != fold]
        rng.shuffle(rest)
        n_val = max(1, round(val_fraction * len(members)))
        val.extend(rest[:n_val].tolist())
        train.extend(rest[n_val:].tolist())
    test_fraction = 1.0 / folds
    return Split(
        train=np.sort(np.asarray(train, dtype=np.int64)),
        val=np.sort(np.asarray(val, dtype=np.int64)),
        test=np.flatnonzero(assignment == fold).astype(np.int64),
        seed=seed,
        fractions=(1.0 - val_fraction - test_fraction, val_fraction, test_fraction),
        fold=(fold, folds),
    )


# The top-view symmetries of the paper's augmentation: 4 yaws about z, each also mirrored.
DIHEDRAL_ELEMENTS = 8


def dihedral_transform(grid: np.ndarray, element: int) -> np.ndarray:
    """One of the 8 top-view symmetries of the paper's augmentation.

    ``element`` 0-3 rotate about z by 0/90/180/270°, 4-7 do the same after a horizontal
    flip (x mirrored); the paper's vertical flip is element 6 (a horizontal flip and 180°).
    It acts on the last three axes (x, y, z), so a batch (B, R, R, R) turns as one.
    """
    if not 0 <= element < DIHEDRAL_ELEMENTS:
        raise ValueError(f"dihedral element must be 0..7, got {element}")
    out = np.flip(grid, axis=-3) if element >= 4 else grid
    return np.rot90(out, k=element % 4, axes=(-3, -2))


def inverse_dihedral_transform(grid: np.ndarray, element: int) -> np.ndarray:
    """Undo :func:`dihedral_transform` with the same ``element``: turn back, then unflip."""
    if not 0 <= element < DIHEDRAL_ELEMENTS:
        raise ValueError(f"dihedral element must be 0..7, got {element}")
    out = np.rot90(grid, k=-(element % 4), axes=(-3, -2))
    return np.flip(out, axis=-3) if element >= 4 else out


def rotate_grids_about_z(
    occupancy: np.ndarray,
    graspable: np.ndarray,
    angle: float,
    *,
    rng: np.random.Generator | None = None,
    shorter_axes_scale: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Rotate a model by an arbitrary yaw: voxel centres → points, rotate, voxelize again.

    One point per occupied voxel centre: finer sub-sampling thickens the shell (8 points per
    voxel made rotated mugs 2-3× as many voxels as the originals), whereas centres alone keep
    the voxel count within a few percent at any angle. The re-voxelization uses the paper's
    shift-and-resize on the rotated points, exactly what happens to an object seen at that yaw
    in the simulator; labels follow with the same transform, so they stay inside the occupied
    voxels.

    ``shorter_axes_scale`` scales the two axes other than the longest (of the rotated points)
    before re-voxelizing: a slimmer or squatter instance of the same object. Only factors up to
    1 are allowed: stretching a shorter axis would spread the one-point-per-voxel shell into
    holes once the longest side is resized to the grid.
    """
    r = occupancy.shape[0]
    occupied = np.argwhere(occupancy)
    labels = graspable[tuple(occupied.T)]
    points = occupied + 0.5
    if rng is not None:  # sub-voxel jitter: varies the rounding like a real re-scan
        points = points + rng.uniform(-0.2, 0.2, size=points.shape)
    centre = np.array([r / 2.0, r / 2.0, 0.0])
    points = (points - centre) @ yaw_matrix(angle).T + centre
    if shorter_axes_scale is not None:
        if not all(0.0 < f <= 1.0 for f in shorter_axes_scale):
            raise ValueError(f"shorter-axis scales must be in (0, 1], got {shorter_axes_scale}")
        shorter = np.delete(np.arange(3), int(np.argmax(np.ptp(points, axis=0))))
        points[:, shorter] *= np.asarray(shorter_axes_scale, dtype=float)
    grid = voxelize_points(points, transform=grid_transform_for(points, resolution=r))
    new_labels = np.zeros(r**3, dtype=bool)
    new_labels[grid.point_index[labels]] = True
    return grid.occupancy, new_labels.reshape(r, r, r)


def augment(
    occupancy: np.ndarray,
    graspable: np.ndarray,
    rng: np.random.Generator,
    *,
    yaw_probability: float = 0.5,
    element: int | None = None,
    shrink: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """One of the paper's 8 symmetries (random unless ``element`` is given), then sometimes
    an arbitrary yaw.

    Args:
        occupancy: (R, R, R) bool grid.
        graspable: Its labels.
        rng: Source of every random choice.
        yaw_probability: Chance of the arbitrary-yaw re-voxelization.
        element: Dihedral element 0..7 (random when None).
        shrink: With the yaw, each axis except the longest is scaled by a factor drawn from
            ``[1 - shrink, 1]`` (0: shape kept).
    """
    if element is None:
        element = int(rng.integers(DIHEDRAL_ELEMENTS))
    occupancy = dihedral_transform(occupancy, element)
    graspable = dihedral_transform(graspable, element)
    if rng.random() < yaw_probability:
        angle = float(rng.uniform(0.0, np.pi / 2))
        scale = None
        if shrink > 0:
            first, second = rng.uniform(1.0 - shrink, 1.0, size=2)
            scale = (float(first), float(second))
        occupancy, graspable = rotate_grids_about_z(
            occupancy, graspable, angle, rng=rng, shorter_axes_scale=scale
        )
    return np.ascontiguousarray(occupancy), np.ascontiguousarray(graspable)
