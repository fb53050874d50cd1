"""A scene cloud split into objects: table removal, then clustering.

1. **Table removal.** Points within ``table_margin`` of the table plane (or below it), and
   points outside the workspace square, are dropped (label -1).
2. **Clustering.** ``"voxels"`` (default): Euclidean clustering on a voxel grid, the points'
   occupied cells of edge ``voxel`` joined when they touch (26-neighbourhood), i.e. two points
   are in one segment when a chain of occupied cells links them; ``"dbscan"``: scikit-learn's
   DBSCAN with ``dbscan_eps``. Segments of fewer than ``min_points`` points are noise (-1).

Segments are numbered by size, largest first. :func:`segments_from_ids` turns the simulator's
own per-point body ids into the same record (the ``true`` segmentation ablation).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy import ndimage

from grasp_studio.errors import GraspStudioError

ClusterMethod = Literal["voxels", "dbscan"]


@dataclass(frozen=True)
class SegmentationConfig:
    """Settings of :func:`segment_scene`.

    Attributes:
        method: ``"voxels"`` (connected cells of a voxel grid) or ``"dbscan"``.
        voxel: Cell edge (m) of the voxel clustering: points further apart than about one cell
            (and no chain of points between them) fall in different segments.
        dbscan_eps: DBSCAN's neighbourhood radius (m).
        min_points: Fewest points a segment keeps; smaller ones are noise.
        table_margin: Points lower than this above the table plane are the table (m).
        workspace: Side of the square around the table centre kept (m); None keeps all.
    """

    method: ClusterMethod = "voxels"
    voxel: float = 0.004
    dbscan_eps: float = 0.006
    min_points: int = 30
    table_margin: float = 0.003
    workspace: float | None = 0.30

    def __post_init__(self) -> None:
        if self.method not in ("voxels", "dbscan"):
            raise GraspStudioError(f"clustering must be voxels or dbscan, got {self.method!r}")
        if not (self.voxel > 0 and self.dbscan_eps > 0 and self.min_points >= 1):
            raise GraspStudioError("voxel and dbscan_eps must be positive, min_points ≥ 1")


@dataclass
class Segmentation:
    """Per-point segment labels of a scene cloud.

    Attributes:
        labels: (N,) segment of each point, -1 for the table, the outside and noise.
        n_segments: Number of segments (labels 0 … n-1, largest first).
        timings: Milliseconds of ``table_ms`` and ``cluster_ms``.
    """

    labels: np.ndarray
    n_segments: int
    timings: dict[str, float] = field(default_factory=dict)

    def indices(self, segment: int) -> np.ndarray:
        """Indices of the points of ``segment``."""
        return np.flatnonzero(self.labels == segment)

    def sizes(self) -> np.ndarray:
        """(n_segments,) points per segment."""
        return np.bincount(self.labels[self.labels >= 0], minlength=self.n_segments)


def above_table(points: np.ndarray, *, table_z: float, config: SegmentationConfig) -> np.ndarray:
    """(N,) bool: the points that are neither table nor outside the workspace."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    keep = points[:, 2] > table_z + config.table_margin
    if config.workspace is not None:
        keep &= np.all(np.abs(points[:, :2]) <= config.workspace / 2, axis=1)
    return keep


def _relabel_by_size(raw: np.ndarray, min_points: int) -> tuple[np.ndarray, int]:
    """Labels ≥ 0 renumbered largest first; segments under ``min_points`` become -1."""
    labels = np.full(len(raw), -1, dtype=np.int64)
    valid = raw >= 0
    if not valid.any():
        return labels, 0
    ids, inverse, counts = np.unique(raw[valid], return_inverse=True, return_counts=True)
    # Largest first; ties by the original id, so the numbering is deterministic.
    order = np.lexsort((ids, -counts))
    rank = np.empty(len(ids), dtype=np.int64)
    rank[order] = np.arange(len(ids))
    kept = counts >= min_points
    new_id = np.where(kept, rank, -1)
    # Ranks of kept segments are contiguous from 0 because kept ones are the largest.
    labels[valid] = new_id[inverse]
    return labels, int(kept.sum())


def cluster_points(points: np.ndarray, config: SegmentationConfig) -> np.ndarray:
    """(N,) raw cluster id of every point (ids arbitrary, no size filter)."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    if config.method == "dbscan":
        from sklearn.cluster import DBSCAN

        return np.asarray(
            DBSCAN(eps=config.dbscan_eps, min_samples=4).fit_predict(points), dtype=np.int64
        )
    cells = np.floor((points - points.min(axis=0)) / config.voxel).astype(np.int64)
    grid = np.zeros(cells.max(axis=0) + 1, dtype=bool)
    grid[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    components, _ = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    return components[cells[:, 0], cells[:, 1], cells[:, 2]].astype(np.int64) - 1


def segment_scene(
    points: np.ndarray, *, table_z: float, config: SegmentationConfig = SegmentationConfig()
) -> Segmentation:
    """Split a scene cloud into objects (module docstring).

    Raises:
        GraspStudioError: points that are not an (N, 3) array of finite numbers.
    """
    points = _checked(points)
    tick = time.perf_counter()
    keep = above_table(points, table_z=table_z, config=config)
    table_ms = (time.perf_counter() - tick) * 1e3
    tick = time.perf_counter()
    raw = np.full(len(points), -1, dtype=np.int64)
    raw[keep] = cluster_points(points[keep], config)
    labels, n = _relabel_by_size(raw, config.min_points)
    cluster_ms = (time.perf_counter() - tick) * 1e3
    return Segmentation(labels, n, {"table_ms": table_ms, "cluster_ms": cluster_ms})


def segments_from_ids(
    points: np.ndarray,
    ids: np.ndarray,
    *,
    table_z: float,
    config: SegmentationConfig = SegmentationConfig(),
) -> Segmentation:
    """The same record from given per-point ids (the simulator's truth; -1: no object).

    The table removal and the size filter are those of :func:`segment_scene`.
    """
    points = _checked(points)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    if len(ids) != len(points):
        raise GraspStudioError(f"{len(ids)} ids for {len(points)} points")
    tick = time.perf_counter()
    raw = np.where(above_table(points, table_z=table_z, config=config), ids, -1)
    labels, n = _relabel_by_size(raw, config.min_points)
    return Segmentation(
        labels, n, {"table_ms": 0.0, "cluster_ms": (time.perf_counter() - tick) * 1e3}
    )


def _checked(points: np.ndarray) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3 or not np.isfinite(array).all():
        raise GraspStudioError("a scene cloud must be an (N, 3) array of finite numbers")
    return array
