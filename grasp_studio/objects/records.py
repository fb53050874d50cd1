"""The object record shared by the loaders, the generator, the simulator and the studio.

Frame convention ("resting frame"): z up, metres, the bounding box centred in x and y, the
lowest point at z = 0, so the object stands on a table at z = 0.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from grasp_studio.errors import GraspStudioError
from grasp_studio.voxelize import DATASET_POINTS, sample_mesh_surface

KNOWN_CATEGORIES: tuple[str, ...] = ("mug", "chair", "knife", "guitar", "lamp")
NOVEL_CATEGORIES: tuple[str, ...] = ("pan", "hammer", "bottle", "spatula", "cup", "screwdriver")

# Realistic longest side (metres) per category, chosen so that a Franka-like hand (8 cm max
# opening, 5 cm fingers) can close around the graspable part. Chairs, guitars and lamps are
# toy-sized: the paper grasps chairs by the top rail of the back frame.
DEFAULT_SIZES: dict[str, float] = {
    "mug": 0.11,
    "chair": 0.22,
    "knife": 0.22,
    "guitar": 0.40,
    "lamp": 0.30,
    "pan": 0.36,
    "hammer": 0.28,
    "bottle": 0.24,
    "spatula": 0.28,
    "cup": 0.10,
    "screwdriver": 0.18,
}
# Files of unknown category keep their own longest side if it lies in this range (metres).
PLAUSIBLE_SIZE_RANGE: tuple[float, float] = (0.03, 0.60)
# ... else they are scaled to this longest side.
DEFAULT_UNKNOWN_SIZE = 0.20

LABEL_SUFFIX = ".labels.npz"

# Used with fullmatch: an anchored "...$" would also accept a trailing newline ("mug\n").
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


class ObjectLoadError(GraspStudioError):
    """An object file or array cannot be used; the message names the file and the reason."""


def check_name(name: str, *, what: str = "name") -> str:
    """Refuse a user-given name that could escape its folder (``../``, ``/``, hidden files).

    Raises:
        ObjectLoadError: if ``name`` is empty, contains a path separator or ``..``, or uses
            characters other than letters, digits, ``_``, ``-`` and ``.``.
    """
    if not isinstance(name, str) or not _SAFE_NAME.fullmatch(name) or ".." in name:
        raise ObjectLoadError(
            f"{what} {name!r} is not allowed: use letters, digits, '_', '-', '.' (no '..' or '/')"
        )
    return name


def physical_size(
    category: str | None, file_extent: float, *, override: float | None = None
) -> float:
    """The size rule: the longest side (metres) an object is scaled to.

    1. ``override`` (the ``--size`` option) wins;
    2. an object of a category with a default in :data:`DEFAULT_SIZES` (the paper's five and
       the generator's never-seen ones; from the generator, the dataset, the user, or guessed
       from the file name) gets that realistic longest side;
    3. any other file keeps its own longest side if that is plausible for a hand-held object
       (3 cm to 60 cm, reading the file's units as metres);
    4. else it is scaled to :data:`DEFAULT_UNKNOWN_SIZE` (20 cm).

    Args:
        category: Category name, or None if unknown.
        file_extent: Longest side of the geometry as stored in the file.
        override: Explicit size in metres.

    Raises:
        ObjectLoadError: if ``override`` is not a positive finite number.
    """
    if override is not None:
        if not (math.isfinite(override) and override > 0.0):
            raise ObjectLoadError(f"size must be a positive number of metres, got {override}")
        return float(override)
    if category is not None and category in DEFAULT_SIZES:
        return DEFAULT_SIZES[category]
    low, high = PLAUSIBLE_SIZE_RANGE
    if math.isfinite(file_extent) and low <= file_extent <= high:
        return float(file_extent)
    return DEFAULT_UNKNOWN_SIZE


def resting_offset(vertices: np.ndarray) -> np.ndarray:
    """Translation that centres the bounding box in x/y and puts the lowest point at z = 0."""
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    return -np.array([(low[0] + high[0]) / 2.0, (low[1] + high[1]) / 2.0, low[2]])


def to_resting_frame(vertices: np.ndarray, size: float) -> np.ndarray:
    """Scale ``vertices`` so the longest side is ``size`` and move them to the resting frame."""
    vertices = np.asarray(vertices, dtype=np.float64)
    extent = float((vertices.max(axis=0) - vertices.min(axis=0)).max())
    if not extent > 0.0:
        raise ObjectLoadError("geometry has no extent: all points coincide")
    scaled = vertices * (size / extent)
    return scaled + resting_offset(scaled)


@dataclass
class GraspObject:
    """One object, as the planner, the simulator and the studio use it.

    Attributes:
        name: Short display name (e.g. ``mug-0003``).
        category: ``"mug"``, ``"knife"``, ... or None if unknown.
        mesh: Triangle mesh in the resting frame (z up, metres), or None for point clouds.
        points: (N, 3) points in the resting frame for point-cloud sources (``mesh`` is None).
        face_labels: (F,) bool, graspable per mesh face, or None if unlabelled.
        point_labels: (N,) bool per row of ``points``, or None.
        size: Longest side in metres (the geometry is already scaled to it).
        source: File path, ``"generated:<category>:<seed>"`` or ``"dataset:<file>:<index>"``.
        part_names: For generated objects, the part name of each face (same length as the
            faces); empty otherwise.
        sample_count: Default number of surface samples of :meth:`sample_points` for meshes:
            :data:`DATASET_POINTS` (dataset-like sparse grids), or None for a dense sampling
            (about 12 points per surface voxel; used for meshes made from dataset grids, whose
            dense sampling gives back exactly the original grid).
    """

    name: str
    category: str | None
    mesh: trimesh.Trimesh | None
    points: np.ndarray | None
    face_labels: np.ndarray | None
    point_labels: np.ndarray | None
    size: float
    source: str
    part_names: tuple[str, ...] = field(default=())
    sample_count: int | None = DATASET_POINTS

    @property
    def graspable_parts(self) -> list[str]:
        """Sorted names of the parts with graspable faces (generated objects; else empty)."""
        if self.face_labels is None or not self.part_names:
            return []
        return sorted({n for n, g in zip(self.part_names, self.face_labels, strict=True) if g})

    @property
    def is_labelled(self) -> bool:
        """True if the object carries graspable labels (per face or per point)."""
        return self.face_labels is not None or self.point_labels is not None

    def sample_points(
        self, n: int | None = None, *, seed: int = 0
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Surface points (N, 3) and their graspable labels (N,) bool (None if unlabelled).

        Meshes are sampled area-weighted, by default :attr:`sample_count` points; point clouds
        return their points, subsampled (without replacement) to ``n`` if given and smaller.

        Args:
            n: Number of points; None for the default (:attr:`sample_count` for meshes, all
                points for point clouds).
            seed: Sampling seed; the same seed gives the same points.
        """
        if n is not None and n < 1:
            raise ObjectLoadError(f"{self.name}: cannot sample {n} points")
        if self.mesh is not None:
            count = self.sample_count if n is None else n
            points, face_index = sample_mesh_surface(self.mesh, n_points=count, seed=seed)
            labels = None if self.face_labels is None else self.face_labels[face_index]
            return points, labels
        if self.points is None:
            raise ObjectLoadError(f"{self.name}: object has neither a mesh nor points")
        points, labels = self.points, self.point_labels
        if n is not None and n < len(points):
            keep = np.sort(np.random.default_rng(seed).choice(len(points), n, replace=False))
            points = points[keep]
            labels = None if labels is None else labels[keep]
        return points, labels


@dataclass
class LabelFile:
    """What :func:`~grasp_studio.objects.save_labels` wrote.

    Attributes:
        points: (N, 3) float64 points the labels refer to (resting frame, metres).
        labels: (N,) bool graspable per point.
        face_labels: (F,) bool per mesh face, or None.
        metadata: Free JSON-compatible dict (category, size, source, author ...).
    """

    points: np.ndarray
    labels: np.ndarray
    face_labels: np.ndarray | None
    metadata: dict[str, object]


def default_label_path(object_path: str | Path) -> Path:
    """Where the label file of an object file lives: ``mug.obj`` → ``mug.labels.npz``."""
    path = Path(object_path)
    return path.with_name(path.stem + LABEL_SUFFIX)
