"""Noisy clouds → clean ones, before they are voxelized: the table crop, outliers, the surface.

Three stages, each optional (:class:`DenoiseConfig`), all on cells of one voxel of the 32³
grid the cloud will be voxelized in (see ``docs/planner.md``, Cleaning):

1. **Table crop**: points more than ``table_margin`` below the table are dropped.
2. **Outliers**: a point whose 3×3×3 cells hold fewer than ``outlier_fraction`` of the median
   point's count is a stray, and dropped.
3. **Surface projection**: each point moves onto the plane fitted (PCA, closed form) to the
   points of its 3×3×3 cells, in ``passes`` rounds, by at most ``max_shift`` voxels; skipped
   when the cloud measures clean (the median distance to the planes of planar neighbourhoods
   under ``clean_voxels``).

Pure: arrays in, a :class:`DenoiseResult` out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.voxelize import GRID_RESOLUTION, point_bounds


@dataclass(frozen=True)
class DenoiseConfig:
    """Settings of :func:`denoise_points`.

    Attributes:
        table_margin: Points more than this (m) below the table are dropped; None: keep them.
        outlier_fraction: A point is a stray when its 3×3×3 cells hold fewer points than this
            fraction of the median point's; 0: keep every point.
        project: Move points onto their local plane.
        passes: Projections one after the other (each refits the planes to the moved points:
            a layer thicker than the neighbourhood needs more than one).
        max_shift: Largest move of a point by the projection, in voxels: a part thinner than
            the noise (a blade, a stem) is not dragged onto its neighbours' plane.
        clean_voxels: The projection is skipped when the median point of the planar
            neighbourhoods lies within this many voxels of its local plane (a clean cloud).
        planarity: A neighbourhood counts as planar, for that measure, when its variance
            across the plane is at most this fraction of the next smallest one (edges and
            thin parts would read as noise).
    """

    table_margin: float | None = 0.002
    outlier_fraction: float = 0.1
    project: bool = True
    passes: int = 2
    max_shift: float = 1.0
    clean_voxels: float = 0.45
    planarity: float = 0.5

    def validate(self) -> None:
        """Raise :class:`GraspStudioError` for settings that cannot work."""
        if not 0.0 <= self.outlier_fraction < 1.0:
            raise GraspStudioError("outlier_fraction must lie in [0, 1)")
        if self.passes < 1:
            raise GraspStudioError("passes must be at least 1")
        if not self.max_shift >= 0 or not self.clean_voxels >= 0:
            raise GraspStudioError("max_shift and clean_voxels must be at least 0")
        if not 0.0 < self.planarity <= 1.0:
            raise GraspStudioError("planarity must lie in (0, 1]")


NO_DENOISE = DenoiseConfig(table_margin=None, outlier_fraction=0.0, project=False)


@dataclass
class DenoiseResult:
    """What :func:`denoise_points` kept and moved.

    Attributes:
        points: (m, 3) the cleaned points.
        source_index: (m,) row of the input each cleaned point came from.
        below_table: Points dropped by the table crop.
        outliers: Points dropped as strays.
        mean_shift: Mean move (m) of the surface projection (0 when it did not run).
        noise_voxels: The measured noise: the median point's distance to its local plane, in
            voxels (NaN when not measured).
    """

    points: np.ndarray
    source_index: np.ndarray
    below_table: int
    outliers: int
    mean_shift: float
    noise_voxels: float = math.nan

    def summary(self) -> dict[str, float | int | None]:
        """JSON-friendly counts."""
        return {
            "n_kept": len(self.points),
            "below_table": self.below_table,
            "outliers": self.outliers,
            "mean_shift_m": self.mean_shift,
            "noise_voxels": None if math.isnan(self.noise_voxels) else self.noise_voxels,
        }


@dataclass(frozen=True)
class _Cells:
    """Points binned in cubic cells, on a dense grid padded by ``reach`` empty cells."""

    flat: np.ndarray  # (n,) flat cell of each point
    shape: tuple[int, int, int]
    reach: int

    @classmethod
    def of(cls, local: np.ndarray, reach: int) -> _Cells:
        """Cells of edge 1 of ``local`` points (n, 3), none below 0 on any axis."""
        index = local.astype(np.int64) + reach
        i, j, k = index[:, 0], index[:, 1], index[:, 2]
        span = (int(i.max()) + 1 + reach, int(j.max()) + 1 + reach, int(k.max()) + 1 + reach)
        return cls((i * span[1] + j) * span[2] + k, span, reach)

    @property
    def size(self) -> int:
        return self.shape[0] * self.shape[1] * self.shape[2]

    def neighbourhood_sums(self, values: np.ndarray | None) -> np.ndarray:
        """Per cell (flat), the sum of ``values`` (n,) (None: 1 each) over the points of the
        (2 reach + 1)³ cells around it."""
        grid = np.bincount(self.flat, weights=values, minlength=self.size)
        return _box(grid.reshape(self.shape), self.reach).reshape(-1)


def _box(grid: np.ndarray, reach: int) -> np.ndarray:
    """Box sums of width 2 reach + 1 over the last three axes (cells within ``reach`` of the
    edge are left at 0: they are padding)."""
    width = 2 * reach + 1
    for axis in (-3, -2, -1):
        moved = np.moveaxis(grid, axis, -1)
        summed = np.zeros_like(moved)
        inner = summed[..., reach:-reach]
        for shift in range(width):
            inner += moved[..., shift : moved.shape[-1] - width + 1 + shift]
        grid = np.moveaxis(summed, -1, axis)
    return grid


def smallest_eigenvectors(covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (k, 3), ascending, and the smallest one's unit vector (k, 3), in closed form.

    The trigonometric solution of the characteristic cubic (Smith, 1961) and the largest cross
    product of two rows of ``A − λ I``; symmetric (k, 3, 3) input.
    """
    xx, xy, xz = covariance[:, 0, 0], covariance[:, 0, 1], covariance[:, 0, 2]
    yy, yz, zz = covariance[:, 1, 1], covariance[:, 1, 2], covariance[:, 2, 2]
    q = (xx + yy + zz) / 3.0
    dx, dy, dz = xx - q, yy - q, zz - q
    off = xy * xy + xz * xz + yz * yz
    p = np.sqrt((dx * dx + dy * dy + dz * dz + 2.0 * off) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    # det(A − q I) / p³ / 2, the cosine of three times the angle of the roots.
    det = dx * (dy * dz - yz * yz) - xy * (xy * dz - yz * xz) + xz * (xy * yz - dy * xz)
    phi = np.arccos(np.clip(det / (2.0 * safe**3), -1.0, 1.0)) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * math.pi / 3.0)
    values = np.stack([smallest, 3.0 * q - largest - smallest, largest], axis=1)
    # Rows of A − λ I; the eigenvector is ⟂ to all three: the largest of their cross products.
    a, b, c = xx - smallest, yy - smallest, zz - smallest
    crosses = np.stack(
        [
            np.stack([xy * yz - xz * b, xz * xy - a * yz, a * b - xy * xy], axis=1),
            np.stack([xy * c - xz * yz, xz * xz - a * c, a * yz - xy * xz], axis=1),
            np.stack([b * c - yz * yz, yz * xz - xy * c, xy * yz - b * xz], axis=1),
        ]
    )
    norms = np.einsum("rki,rki->rk", crosses, crosses)
    best = np.argmax(norms, axis=0)
    rows = np.arange(len(q))
    picked, length = crosses[best, rows], np.sqrt(norms[best, rows])
    vectors = np.where(
        length[:, None] > 0, picked / np.where(length > 0, length, 1.0)[:, None], [0.0, 0.0, 1.0]
    )
    return values, vectors


def _planes(
    local: np.ndarray, planarity: float, reach: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per point the plane of its cell's neighbourhood, computed once per occupied cell:
    (mean (n, 3), normal (n, 3), variance across (n,), planar (n,), enough points to fit
    (n,))."""
    # Moved points may lie below the first cell: count cells from the whole cells below them.
    origin = np.minimum(np.floor(point_bounds(local)[0]), 0.0)
    local = local - origin
    cells = _Cells.of(local, reach)
    x, y, z = local[:, 0], local[:, 1], local[:, 2]
    # Per cell: the count, the sums of x, y, z and of their six products; then the same over
    # each cell's neighbourhood, all ten in one box filter.
    weights = (None, x, y, z, x * x, x * y, x * z, y * y, y * z, z * z)
    moments = np.stack([np.bincount(cells.flat, weights=w, minlength=cells.size) for w in weights])
    occupied = np.flatnonzero(moments[0])
    row = np.zeros(cells.size, dtype=np.int64)
    row[occupied] = np.arange(len(occupied))
    sums = _box(moments.reshape(len(weights), *cells.shape), reach).reshape(len(weights), -1)
    sums = sums[:, occupied]
    count = sums[0]
    mean = sums[1:4].T / count[:, None]
    covariance = np.empty((len(occupied), 3, 3))
    for index, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        second = sums[4 + index] / count
        covariance[:, i, j] = covariance[:, j, i] = second - mean[:, i] * mean[:, j]
    values, normals = smallest_eigenvectors(covariance)
    across = np.maximum(values[:, 0], 0.0)
    fitted = count >= 6
    planar = fitted & (across <= planarity * values[:, 1])
    at = row[cells.flat]
    return mean[at] + origin, normals[at], across[at], planar[at], fitted[at]


def _project(local: np.ndarray, config: DenoiseConfig) -> tuple[np.ndarray, float]:
    """(moved points (n, 3) in voxels, measured noise in voxels) of the surface projection."""
    limit = config.max_shift
    moved, noise = local, math.nan
    for _ in range(config.passes):
        mean, normals, across, planar, fitted = _planes(moved, config.planarity)
        if math.isnan(noise):
            noise = float(np.median(np.sqrt(across[planar]))) if planar.any() else 0.0
            if noise < config.clean_voxels:
                return local, noise  # measured clean: nothing to pull back
        offset = np.einsum("ni,ni->n", moved - mean, normals)
        offset = np.where(fitted, offset, 0.0)
        # The cap holds for the passes together: no point strays far from where it was seen.
        moved = moved - offset[:, None] * normals
        shift = moved - local
        length = np.sqrt(np.einsum("ni,ni->n", shift, shift))
        too_far = length > limit
        if too_far.any():
            moved[too_far] = local[too_far] + shift[too_far] * (limit / length[too_far, None])
    return moved, noise


def denoise_points(
    points: np.ndarray, *, table_z: float, config: DenoiseConfig = DenoiseConfig()
) -> DenoiseResult:
    """Crop below the table, drop the strays, project onto the local surface.

    Args:
        points: (n, 3) world points (finite).
        table_z: Height of the table plane.
        config: Which stages run, and their settings.

    Returns:
        The cleaned points and what each stage did. A cloud the stages would empty is
        returned as it is (nothing to clean it against).
    """
    config.validate()
    points = np.asarray(points, dtype=np.float64)
    source = np.arange(len(points))
    below = 0
    if config.table_margin is not None:
        above = points[:, 2] >= table_z - config.table_margin
        if above.any():
            below = int((~above).sum())
            source = source[above]
    kept = points[source]
    if len(kept) < 2:
        return DenoiseResult(kept.copy(), source, below, 0, 0.0)
    low, high = point_bounds(kept)
    extent = float((high - low).max())
    if not extent > 0:
        return DenoiseResult(kept.copy(), source, below, 0, 0.0)
    # Cells of one voxel of the 32³ grid fitted to these points (grasp_studio.voxelize).
    voxel = extent / (GRID_RESOLUTION - 1)
    local = (kept - low) * (1.0 / voxel)
    outliers = 0
    if config.outlier_fraction > 0:
        cells = _Cells.of(local, 1)
        neighbours = cells.neighbourhood_sums(None)[cells.flat]
        inliers = neighbours >= config.outlier_fraction * np.median(neighbours)
        outliers = int(len(inliers) - np.count_nonzero(inliers))
        if outliers:
            source, kept, local = source[inliers], kept[inliers], local[inliers]
    if not config.project:
        return DenoiseResult(kept.copy(), source, below, outliers, 0.0)
    moved, noise = _project(local, config)
    if moved is local:
        return DenoiseResult(kept.copy(), source, below, outliers, 0.0, noise)
    cleaned = moved * voxel + low
    moves = cleaned - kept
    shift = float(np.sqrt(np.einsum("ni,ni->n", moves, moves)).mean())
    return DenoiseResult(cleaned, source, below, outliers, shift, noise)
