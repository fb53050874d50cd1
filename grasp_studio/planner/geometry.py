"""Point-set geometry of the planner: Fibonacci fans, PCA axes, cell means, closing lines."""

from __future__ import annotations

import math

import numpy as np

from grasp_studio.voxelize import point_bounds

# Where a candidate's main axis came from (GraspPlan.axis_sources), index = code.
AXIS_SOURCES: tuple[str, ...] = ("part", "cluster", "object_near", "object")


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` near-uniform unit vectors (N, 3) on the sphere (Fibonacci lattice)."""
    index = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * index + 1.0) / n
    radius = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    golden_angle = math.pi * (3.0 - math.sqrt(5.0))
    theta = golden_angle * index
    return np.column_stack([radius * np.cos(theta), radius * np.sin(theta), z])


def principal_axis(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PCA of ``points``: (unit axis of largest variance, standard deviations, descending).

    The axis sign is fixed (largest component positive) so that results are reproducible.
    """
    points = np.asarray(points, dtype=np.float64)
    centred = points - column_mean(points)
    covariance = centred.T @ centred / max(len(points), 1)
    variances, vectors = np.linalg.eigh(covariance)
    axis = vectors[:, -1]
    if axis[np.argmax(np.abs(axis))] < 0:
        axis = -axis
    return axis, np.sqrt(np.clip(variances[::-1], 0.0, None))


def local_axes(
    graspable: np.ndarray,
    labels: np.ndarray,
    candidates: np.ndarray,
    object_points: np.ndarray,
    *,
    radius: float,
    min_elongation: float,
    min_points: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate, the axis of the first elongated set (see ``PlannerConfig.axis_source``).

    Returns:
        ``(axes (m, 3), sources (m,))``, sources indexing :data:`AXIS_SOURCES`.
    """

    def elongated(points: np.ndarray) -> np.ndarray | None:
        if len(points) < min_points:
            return None
        axis, spread = principal_axis(points)
        return axis if spread[0] >= min_elongation * max(spread[1], 1e-12) else None

    part = elongated(graspable)
    whole = principal_axis(object_points)[0]
    axes = np.empty((len(candidates), 3))
    sources = np.empty(len(candidates), dtype=np.uint8)
    for k, candidate in enumerate(candidates):  # m ≤ max_clusters
        axis, source = elongated(graspable[labels == k]), 1
        if axis is None:
            axis, source = part, 0
        if axis is None:
            close = squared_norms(object_points - candidate) <= radius * radius
            axis, source = elongated(object_points[close]), 2
        if axis is None:
            axis, source = whole, 3
        axes[k], sources[k] = axis, source
    return axes, sources


def part_extent(points: np.ndarray, axis: np.ndarray) -> float:
    """Extent (m) of ``points`` along ``axis``, between the 5th and 95th percentiles."""
    projection = np.asarray(points, dtype=np.float64) @ axis
    low, high = np.percentile(projection, [5.0, 95.0])
    return float(high - low)


def _cell_index(points: np.ndarray, cell: float, origin: np.ndarray) -> tuple[np.ndarray, int]:
    """Flat index of each point's cubic cell (cells counted from ``origin``), and cell count."""
    index = ((points - origin) * (1.0 / cell)).astype(np.int64)
    span = point_bounds(index)[1] + 1
    return (index[:, 0] * span[1] + index[:, 1]) * span[2] + index[:, 2], int(span.prod())


def voxel_means(
    points: np.ndarray, cell: float, origin: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean point and total weight of each occupied cubic cell.

    Args:
        points: (n, 3) points, none below ``origin`` on any axis.
        cell: Cell edge.
        origin: Corner the cells are counted from.
        weights: (n,) weight of each point (default 1).

    Returns:
        ``(means (s, 3), weights (s,))``.
    """
    flat, size = _cell_index(points, cell, origin)
    totals = np.bincount(flat, weights=weights, minlength=size)
    occupied = np.flatnonzero(totals)
    weighted = points if weights is None else points * weights[:, None]
    sums = np.stack(
        [np.bincount(flat, weights=weighted[:, d], minlength=size)[occupied] for d in range(3)], 1
    )
    return sums / totals[occupied, None], totals[occupied]


def column_mean(points: np.ndarray) -> np.ndarray:
    """Mean of the rows of (n, d) points (a product: ``mean(axis=0)`` of an (n, 3) array takes
    numpy's slow path)."""
    return np.ones(len(points)) @ points / max(len(points), 1)


def squared_norms(vectors: np.ndarray) -> np.ndarray:
    """|v|² of each row of (n, d) vectors."""
    return np.einsum("ij,ij->i", vectors, vectors)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross costs more in set-up on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def closing_directions(approach: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Unit closing directions (m, N, 3): ∥ axis × approach (fingers close across the axis).

    Where approach and axis are (nearly) parallel any perpendicular will do; one is picked
    deterministically.
    """
    across = cross(axes[:, None, :], approach[None, :, :])
    norm = np.linalg.norm(across, axis=-1, keepdims=True)
    fallback = np.cross(
        approach, np.where(np.abs(approach[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    )
    fallback /= np.linalg.norm(fallback, axis=-1, keepdims=True)
    return np.where(norm > 1e-6, across / np.maximum(norm, 1e-12), fallback[None])
