"""Noisy clouds → clean ones, before they are voxelized: the table crop, outliers, the surface.

Why: Gaussian noise of σ ≈ one voxel (the paper's strongest level, ``--noise 0.9``) does not
mainly scatter stray points. It thickens every surface into a fuzzy layer about 4σ deep
(2–5 cm on a 20–40 cm object), so that the grid holds up to four times the voxels of the clean
cloud, every part looks several centimetres wider than it is, and points lie in the fingers'
way wherever they would close. Points below the table and isolated speckle voxels are few
(measured on the dataset's test models: 0.1–3 % of the points, fewer than 10 voxels).

The stages, each optional (:class:`DenoiseConfig`):

1. **Table crop.** Points more than ``table_margin`` below the table plane cannot be the
   object's: dropped.
2. **Statistical outliers.** A point whose mean distance to its ``outlier_neighbours``
   nearest neighbours exceeds the cloud's mean of that distance by ``outlier_std_ratio``
   standard deviations is dropped (scipy's ``cKDTree``; PCL's ``StatisticalOutlierRemoval``).
3. **Surface projection.** Each point is moved onto the plane fitted (PCA) to its
   ``surface_neighbours`` nearest neighbours: a one-step moving-least-squares smoothing that
   pulls the fuzzy layer back onto the surface. The displacement is capped at
   ``max_shift`` so that corners and thin parts are not dragged far.

Pure: arrays in, a :class:`DenoiseResult` out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from grasp_studio.errors import GraspStudioError


@dataclass(frozen=True)
class DenoiseConfig:
    """Settings of :func:`denoise_points` (0 turns a stage off).

    Attributes:
        table_margin: Points more than this (m) below the table are dropped; None: keep them.
        outlier_neighbours: Neighbours of the statistical outlier test; 0: off.
        outlier_std_ratio: Standard deviations above the mean neighbour distance to drop.
        surface_neighbours: Neighbours of the surface projection; 0: off.
        max_shift: Largest move (m) of a point by the surface projection.
    """

    table_margin: float | None = 0.002
    outlier_neighbours: int = 8
    outlier_std_ratio: float = 2.0
    surface_neighbours: int = 16
    max_shift: float = 0.02

    def validate(self) -> None:
        """Raise :class:`GraspStudioError` for settings that cannot work."""
        if self.outlier_neighbours < 0 or self.surface_neighbours < 0:
            raise GraspStudioError("denoise neighbour counts must be at least 0")
        if not self.outlier_std_ratio > 0 or not self.max_shift >= 0:
            raise GraspStudioError("outlier_std_ratio must be positive and max_shift ≥ 0")


NO_DENOISE = DenoiseConfig(
    table_margin=None, outlier_neighbours=0, surface_neighbours=0, max_shift=0.0
)


@dataclass
class DenoiseResult:
    """What :func:`denoise_points` kept and moved.

    Attributes:
        points: (m, 3) the cleaned points.
        source_index: (m,) row of the input each cleaned point came from.
        below_table: Points dropped by the table crop.
        outliers: Points dropped by the statistical test.
        mean_shift: Mean move (m) of the surface projection (0 when off).
    """

    points: np.ndarray
    source_index: np.ndarray
    below_table: int
    outliers: int
    mean_shift: float

    def summary(self) -> dict[str, float | int]:
        """JSON-friendly counts."""
        return {
            "n_kept": len(self.points),
            "below_table": self.below_table,
            "outliers": self.outliers,
            "mean_shift_m": self.mean_shift,
        }


def _query(tree: cKDTree, points: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest tree points of each of ``points`` (on every core: each query is
    independent, so the answer is the same as on one)."""
    distances, index = tree.query(points, k=k, workers=-1)
    return distances.reshape(len(points), k), index.reshape(len(points), k)


def _inliers_from(distances: np.ndarray, std_ratio: float) -> np.ndarray:
    """The statistical test on (n, 1 + neighbours) sorted neighbour distances (self first)."""
    mean = distances[:, 1:].mean(axis=1)
    return mean <= mean.mean() + std_ratio * mean.std()


def _sum_rows(values: np.ndarray) -> np.ndarray:
    """Σ of the rows of a (k, n) array, added in row order."""
    total = values[0].copy()
    for row in values[1:]:
        total += row
    return total


def _project(points: np.ndarray, neighbour: np.ndarray, max_shift: float) -> np.ndarray:
    """Each point moved onto the PCA plane of its rows ``neighbour`` (n, k) (capped move).

    Computed per coordinate on (k, n) arrays, summed over k one neighbour after the other: the
    same arithmetic, bit for bit, as the mean and ``einsum`` covariance of the (n, k, 3)
    patches (whose sums run in that order), and several times faster. (``sum(axis=0)`` on the
    (k, n) arrays may add in another order.)
    """
    k = neighbour.shape[1]
    across = neighbour.T
    centred, centres = [], []
    for axis in range(3):
        values = points[:, axis][across]  # (k, n)
        centre = _sum_rows(values) / k
        centres.append(centre)
        centred.append(values - centre)
    covariance = np.empty((len(points), 3, 3))
    for i in range(3):
        for j in range(i, 3):
            products = centred[i] * centred[j]
            covariance[:, i, j] = covariance[:, j, i] = _sum_rows(products) / k
    normals = np.linalg.eigh(covariance)[1][:, :, 0]  # the smallest eigenvalue's vector
    offset = np.einsum("ni,ni->n", points - np.stack(centres, axis=1), normals)
    offset = np.clip(offset, -max_shift, max_shift)
    return points - offset[:, None] * normals


def statistical_inliers(points: np.ndarray, *, neighbours: int, std_ratio: float) -> np.ndarray:
    """(n,) bool: points whose mean distance to their neighbours is not an outlier's."""
    if neighbours < 1 or len(points) <= neighbours:
        return np.ones(len(points), dtype=bool)
    return _inliers_from(_query(cKDTree(points), points, neighbours + 1)[0], std_ratio)


def project_to_surface(points: np.ndarray, *, neighbours: int, max_shift: float) -> np.ndarray:
    """Each point moved onto the PCA plane of its ``neighbours`` nearest points (capped move)."""
    if neighbours < 3 or len(points) <= neighbours:
        return points.copy()
    return _project(points, _query(cKDTree(points), points, neighbours)[1], max_shift)


def _neighbours_among(
    tree: cKDTree, points: np.ndarray, index: np.ndarray, kept: np.ndarray, k: int
) -> np.ndarray:
    """(m, k) the ``k`` nearest kept points of each kept point, as rows of ``points[kept]``.

    ``index`` holds each point's nearest rows of ``points`` (at least ``k``, nearest first): a
    kept point none of whose first ``k`` is dropped has its answer there; the others (about
    a fifth) are asked again for more neighbours, until ``k`` of them are kept. The same rows,
    in the same order, as a tree of the kept points gives (distance ties aside).
    """
    row_of = np.full(len(points), -1, dtype=np.int64)
    row_of[kept] = np.arange(len(kept))
    candidates = row_of[index[kept, :k]]
    short = np.flatnonzero((candidates < 0).any(axis=1))
    wanted = 2 * k
    while len(short):
        wanted = min(wanted, len(points))
        more = row_of[_query(tree, points[kept[short]], wanted)[1]]
        found = more >= 0
        # Every point is asked for at last, so the k kept ones are there.
        complete = (found.sum(axis=1) >= k) | (wanted == len(points))
        done = short[complete]
        # The first k kept neighbours, in distance order (a stable sort keeps the order).
        order = np.argsort(~found[complete], axis=1, kind="stable")[:, :k]
        candidates[done] = np.take_along_axis(more[complete], order, axis=1)
        short, wanted = short[~complete], 2 * wanted
    return candidates


def denoise_points(
    points: np.ndarray, *, table_z: float, config: DenoiseConfig = DenoiseConfig()
) -> DenoiseResult:
    """Crop below the table, drop statistical outliers, project onto the local surface.

    Args:
        points: (n, 3) world points (finite).
        table_z: Height of the table plane.
        config: Which stages run, and their settings.

    Returns:
        The cleaned points and what each stage did. A cloud the stages would empty is
        returned as it is (nothing to clean it against).
    """
    config.validate()
    ratio = config.outlier_std_ratio
    points = np.asarray(points, dtype=np.float64)
    source = np.arange(len(points))
    below = 0
    if config.table_margin is not None:
        above = points[:, 2] >= table_z - config.table_margin
        if above.any():
            below = int((~above).sum())
            source = source[above]
    cropped = points[source]
    # One tree and one query serve both stages: the outlier test's neighbours are the first
    # columns of the projection's, and the projection's among the kept points are mostly
    # there too (see _neighbours_among).
    test = config.outlier_neighbours >= 1 and len(cropped) > config.outlier_neighbours
    wanted = max(
        config.outlier_neighbours + 1 if test else 0,
        config.surface_neighbours if config.surface_neighbours >= 3 else 0,
    )
    tree, index = None, np.empty((len(cropped), 0), dtype=np.int64)
    inliers = np.ones(len(cropped), dtype=bool)
    if wanted and len(cropped) > 1:
        tree = cKDTree(cropped)
        distances, index = _query(tree, cropped, min(wanted, len(cropped)))
        if test:
            inliers = _inliers_from(distances[:, : config.outlier_neighbours + 1], ratio)
    outliers = int((~inliers).sum())
    kept_rows = np.flatnonzero(inliers)
    source = source[kept_rows]
    kept = points[source]
    k = config.surface_neighbours
    if k < 3 or len(kept) <= k:
        cleaned = kept.copy()
    else:
        assert tree is not None
        neighbour = (
            index[:, :k] if outliers == 0 else _neighbours_among(tree, cropped, index, kept_rows, k)
        )
        cleaned = _project(kept, neighbour, config.max_shift)
    shift = float(np.linalg.norm(cleaned - kept, axis=1).mean()) if len(kept) else 0.0
    return DenoiseResult(
        points=cleaned,
        source_index=source,
        below_table=below,
        outliers=outliers,
        mean_shift=shift,
    )
