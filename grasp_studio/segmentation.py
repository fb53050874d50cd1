"""A scene cloud split into objects: table removal, then clustering.

1. **Table removal.** Points within ``table_margin`` of the table plane (or below it), and
   points outside the workspace square, are dropped (label -1).
2. **Clustering** on a grid of cells of edge ``voxel`` (26-neighbourhood):
   ``"regions"`` (default): smooth convex patches merged where most of the boundary between
   them is convex (:func:`_region_clusters`); ``"convex"``: touching cells joined unless they
   meet in a concave crease; ``"voxels"``: touching cells joined, i.e. two points are in one
   segment when a chain of occupied cells links them; ``"dbscan"``: scikit-learn's DBSCAN with
   ``dbscan_eps``. Segments of fewer than ``min_points`` points are noise (-1).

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

ClusterMethod = Literal["regions", "convex", "voxels", "dbscan"]
# The 13 forward neighbours of a cell in its 26-neighbourhood (each pair of cells once).
_FORWARD = np.array(
    [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) > (0, 0, 0)]
)


@dataclass(frozen=True)
class SegmentationConfig:
    """Settings of :func:`segment_scene`.

    Attributes:
        method: ``"regions"`` (smooth convex patches merged by a vote over their boundary),
            ``"convex"`` (touching cells joined unless they meet in a concave crease),
            ``"voxels"`` (touching cells joined) or ``"dbscan"``.
        voxel: Cell edge (m) of the voxel clustering: points further apart than about one cell
            (and no chain of points between them) fall in different segments.
        dbscan_eps: DBSCAN's neighbourhood radius (m).
        crease_deg: ``"convex"``: neighbouring cells whose normals differ by less than this
            are joined whatever the shape (a smooth surface, a noisy normal).
        concave_tolerance: ``"convex"``: how concave (the cosine-like measure
            ``(n_a - n_b)·(x_a - x_b) / |x_a - x_b|``) a joint may be and still join.
        region_deg: ``"regions"``: most a pair's normals may differ within one patch.
        region_tolerance: ``"regions"``: how concave a joint within one patch may be.
        small_region: ``"regions"``: patches of fewer cells join their best neighbour.
        boundary_vote: ``"regions"``: share of the cell pairs between two patches that must
            pass the ``"convex"`` test for the two to merge.
        min_boundary: ``"regions"``: fewest touching cell pairs by which two patches merge.
        small_segment: ``"regions"``: segments of fewer cells join the neighbour they touch
            most.
        min_points: Fewest points a segment keeps; smaller ones are noise.
        table_margin: Points lower than this above the table plane are the table (m).
        workspace: Side of the square around the table centre kept (m); None keeps all.
    """

    method: ClusterMethod = "regions"
    voxel: float = 0.004
    crease_deg: float = 25.0
    concave_tolerance: float = 0.15
    region_deg: float = 20.0
    region_tolerance: float = 0.05
    small_region: int = 8
    boundary_vote: float = 0.85
    min_boundary: int = 3
    small_segment: int = 80
    dbscan_eps: float = 0.006
    min_points: int = 30
    table_margin: float = 0.003
    workspace: float | None = 0.30

    def __post_init__(self) -> None:
        if self.method not in ("regions", "convex", "voxels", "dbscan"):
            raise GraspStudioError(
                f"clustering must be regions, convex, voxels or dbscan, got {self.method!r}"
            )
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


def cluster_points(
    points: np.ndarray, config: SegmentationConfig, viewpoints: np.ndarray | None = None
) -> np.ndarray:
    """(N,) raw cluster id of every point (ids arbitrary, no size filter).

    ``viewpoints`` (N, 3): where the camera that saw each point stood; ``"regions"`` and
    ``"convex"`` need them to orient the normals (without them they cluster as ``"voxels"``).
    """
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    if config.method == "regions" and viewpoints is not None:
        return _region_clusters(points, viewpoints, config)
    if config.method == "convex" and viewpoints is not None:
        return _convex_clusters(points, viewpoints, config)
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
    points: np.ndarray,
    *,
    table_z: float,
    config: SegmentationConfig = SegmentationConfig(),
    viewpoints: np.ndarray | None = None,
) -> Segmentation:
    """Split a scene cloud into objects (module docstring).

    Args:
        points: (N, 3) the scene cloud, world metres.
        table_z: Height of the table plane.
        config: Settings.
        viewpoints: (N, 3) the camera position each point was seen from (``"regions"``,
            ``"convex"``).

    Raises:
        GraspStudioError: points that are not an (N, 3) array of finite numbers.
    """
    points = _checked(points)
    if viewpoints is not None:
        viewpoints = np.asarray(viewpoints, dtype=np.float64).reshape(-1, 3)
        if len(viewpoints) != len(points):
            raise GraspStudioError(f"{len(viewpoints)} viewpoints for {len(points)} points")
    tick = time.perf_counter()
    keep = above_table(points, table_z=table_z, config=config)
    table_ms = (time.perf_counter() - tick) * 1e3
    tick = time.perf_counter()
    raw = np.full(len(points), -1, dtype=np.int64)
    raw[keep] = cluster_points(
        points[keep], config, None if viewpoints is None else viewpoints[keep]
    )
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


@dataclass
class CellGraph:
    """The occupied cells of the voxel grid and their touching pairs.

    Attributes:
        cell_of: (N,) cell of each point; n: number of cells.
        a, b: (E,) the two cells of each touching pair (26-neighbourhood, each pair once).
        joined: (E,) the pair's normals are within ``crease_deg``, or its joint is convex within
            ``concave_tolerance`` (the ``"convex"`` test).
        strong: (E,) within ``region_deg`` and convex within ``region_tolerance``.
    """

    cell_of: np.ndarray
    n: int
    a: np.ndarray
    b: np.ndarray
    joined: np.ndarray
    strong: np.ndarray


def _cell_graph(
    points: np.ndarray, viewpoints: np.ndarray, config: SegmentationConfig
) -> CellGraph:
    """The cells, their touching pairs and the tests on each pair.

    Each occupied cell gets the mean of its points and a normal: the least-variance direction
    of the points in its 3×3×3 block of cells, turned towards the cameras that saw them.
    """
    cells = np.floor((points - points.min(axis=0)) / config.voxel).astype(np.int64) + 1
    shape = tuple(int(v) for v in cells.max(axis=0) + 2)
    flat = np.ravel_multi_index(cells.T, shape)
    occupied, cell_of = np.unique(flat, return_inverse=True)
    n = len(occupied)
    centred = points - points.mean(axis=0)
    # Moments per cell (count, sums, second moments), summed over each cell's 3×3×3 block.
    outer = np.einsum("ni,nj->nij", centred, centred).reshape(-1, 9)
    channels = np.column_stack([np.ones(len(points)), centred, outer])
    per_cell = np.stack(
        [np.bincount(cell_of, weights=channels[:, c], minlength=n) for c in range(13)], axis=1
    )
    lookup = np.full(int(np.prod(shape)), -1, dtype=np.int64)
    lookup[occupied] = np.arange(n)
    index = np.column_stack(np.unravel_index(occupied, shape))
    moments = per_cell.copy()
    sources, targets = [], []
    for offset in _FORWARD:
        other = lookup[np.ravel_multi_index((index + offset).T, shape)]
        has = other >= 0
        sources.append(np.flatnonzero(has))
        targets.append(other[has])
    a, b = np.concatenate(sources), np.concatenate(targets)
    # Each cell's 3×3×3 block: itself and its occupied neighbours, both ways along each pair.
    ends = np.concatenate([a, b])
    starts = np.concatenate([b, a])
    moments += np.stack(
        [np.bincount(ends, weights=per_cell[starts, c], minlength=n) for c in range(13)], axis=1
    )
    count = moments[:, 0:1]
    mean = moments[:, 1:4] / count
    covariance = moments[:, 4:13].reshape(-1, 3, 3) / count[:, :, None]
    covariance -= np.einsum("ni,nj->nij", mean, mean)
    _, vectors = np.linalg.eigh(covariance)
    normals = vectors[:, :, 0]
    cell_mean = per_cell[:, 1:4] / per_cell[:, 0:1]
    view = (
        np.stack(
            [
                np.bincount(cell_of, weights=viewpoints[:, d] - points.mean(axis=0)[d], minlength=n)
                for d in range(3)
            ],
            axis=1,
        )
        / per_cell[:, 0:1]
    )
    flip = np.einsum("ij,ij->i", normals, view - cell_mean) < 0
    normals[flip] *= -1.0
    cosine = np.einsum("ij,ij->i", normals[a], normals[b])
    step = cell_mean[a] - cell_mean[b]
    length = np.maximum(np.linalg.norm(step, axis=1), 1e-9)
    convexity = np.einsum("ij,ij->i", normals[a] - normals[b], step) / length
    joined = (cosine >= np.cos(np.radians(config.crease_deg))) | (
        convexity >= -config.concave_tolerance
    )
    strong = (cosine >= np.cos(np.radians(config.region_deg))) & (
        convexity >= -config.region_tolerance
    )
    return CellGraph(cell_of, n, a, b, joined, strong)


def _components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) connected component of each of ``n`` nodes under the edges ``a``–``b``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    return np.asarray(connected_components(graph, directed=False)[1], dtype=np.int64)


def _convex_clusters(
    points: np.ndarray, viewpoints: np.ndarray, config: SegmentationConfig
) -> np.ndarray:
    """Cells of the voxel grid joined to a touching cell unless the two meet in a crease.

    Two touching cells join when their normals are within ``crease_deg`` or their joint is
    convex (``(n_a - n_b)·(x_a - x_b) ≥ -concave_tolerance · |x_a - x_b|``): one object's faces
    meet in convex edges, two objects that touch meet in a concave crease.
    """
    g = _cell_graph(points, viewpoints, config)
    return _components(g.n, g.a[g.joined], g.b[g.joined])[g.cell_of]


def _boundaries(
    group: np.ndarray, g: CellGraph
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every pair of touching groups: ``(first, second, touching cell pairs, joined ones)``."""
    ga, gb = group[g.a], group[g.b]
    across = ga != gb
    low, high = np.minimum(ga[across], gb[across]), np.maximum(ga[across], gb[across])
    keys, inverse = np.unique(low * g.n + high, return_inverse=True)
    total = np.bincount(inverse, minlength=len(keys))
    joined = np.bincount(inverse, weights=g.joined[across].astype(np.float64), minlength=len(keys))
    return keys // g.n, keys % g.n, total, joined


def _absorb_small(
    group: np.ndarray, g: CellGraph, small: int, *, joined_only: bool = True
) -> np.ndarray:
    """Groups of fewer than ``small`` cells join the one neighbour they share the most cell
    pairs with (``joined_only``: pairs that pass the ``"convex"`` test; one neighbour only: a
    small patch between two objects bridges neither)."""
    size = np.bincount(group, minlength=g.n)
    first, second, total, joined = _boundaries(group, g)
    shared = joined if joined_only else total.astype(np.float64)
    own = np.concatenate([first, second])
    other = np.concatenate([second, first])
    weight = np.concatenate([shared, shared])
    pick = (size[own] < small) & (weight > 0)
    own, other, weight = own[pick], other[pick], weight[pick]
    # Per small group its best neighbour: most shared pairs, then the larger, then the lower id.
    order = np.lexsort((other, -size[other], -weight, own))
    own, other = own[order], other[order]
    best = np.r_[True, own[1:] != own[:-1]] if len(own) else np.zeros(0, dtype=bool)
    return _components(g.n, own[best], other[best])[group]


def _region_clusters(
    points: np.ndarray, viewpoints: np.ndarray, config: SegmentationConfig
) -> np.ndarray:
    """Smooth convex regions merged where most of their boundary is convex (LCCP-like).

    1. Regions: cells joined by *strong* pairs only (normals within ``region_deg`` and convex
       within ``region_tolerance``): patches of one surface.
    2. Regions of fewer than ``small_region`` cells join their best neighbour.
    3. Two regions merge when at least ``boundary_vote`` of the touching cell pairs between
       them pass the ``"convex"`` test (and at least ``min_boundary`` pairs touch). The vote
       is over the whole boundary, so a few convex-looking pairs along the crease between two
       objects no longer join them, as one chain of pairs does in ``"convex"``.
    4. Segments of fewer than ``small_segment`` cells join the neighbour they touch most, by
       any pairs: a piece of an object behind a concave crease (a handle, a glimpse of a
       face) would otherwise stand beside its object as an obstacle.
    """
    g = _cell_graph(points, viewpoints, config)
    return merged_regions(g, config)[g.cell_of]


def merged_regions(g: CellGraph, config: SegmentationConfig) -> np.ndarray:
    """(n,) segment of each cell of ``g`` (steps 1–4 of :func:`_region_clusters`)."""
    region = _components(g.n, g.a[g.strong], g.b[g.strong])
    region = _absorb_small(region, g, config.small_region)
    first, second, total, joined = _boundaries(region, g)
    merge = (joined >= config.boundary_vote * total) & (total >= config.min_boundary)
    segment = _components(g.n, first[merge], second[merge])[region]
    return _absorb_small(segment, g, config.small_segment, joined_only=False)
