"""Grasp candidates: the K-means size rule, seeded K-means, snapping centroids onto the part."""

from __future__ import annotations

import math

import numpy as np

from grasp_studio.grasp import GripperSpec
from grasp_studio.planner.geometry import column_mean, squared_norms, voxel_means
from grasp_studio.voxelize import point_bounds


def cluster_count(extent: float, gripper: GripperSpec, max_clusters: int) -> int:
    """The size rule: one candidate per half opening along the part, in [1, max_clusters]."""
    spacing = gripper.max_opening / 2.0
    return int(np.clip(math.ceil(extent / spacing - 1e-9), 1, max_clusters))


def cluster_points(
    points: np.ndarray,
    n_clusters: int,
    *,
    seed: int,
    n_init: int = 1,
    max_iter: int = 100,
    cell: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """K-means → (labels (g,), centroids (m, 3)); seeded, deterministic.

    Greedy k-means++ seeding (:func:`kmeans_plusplus`, as scikit-learn's) and Lloyd's
    iterations, in numpy: the problem is small (m ≤ 8 clusters of a few hundred cells), where
    a general K-means library spends far longer in set-up than in the arithmetic. Of
    ``n_init`` seeded restarts the lowest inertia wins.

    Args:
        points: (g, 3) points.
        n_clusters: Clusters wanted; empty ones are dropped, so fewer distinct points than
            ``n_clusters`` yield fewer clusters.
        seed: Seed of the k-means++ initialisation.
        n_init: Restarts.
        max_iter: Lloyd iterations at most.
        cell: If given, cluster the per-cell means of the points (weighted by their counts)
            instead of every point, then label every point by its nearest centroid; with cells
            of one voxel this is the same clustering at the grid's resolution, and far cheaper.
    """
    if n_clusters <= 1 or len(points) <= 1:
        return np.zeros(len(points), dtype=np.int64), column_mean(points)[None]
    if cell is not None:
        samples, weights = voxel_means(points, cell, point_bounds(points)[0])
    else:
        samples, weights = points, np.ones(len(points))
    n_clusters = min(n_clusters, len(samples))
    best: tuple[float, np.ndarray] | None = None
    for attempt in range(max(n_init, 1)):
        centres = kmeans_plusplus(
            samples, weights, n_clusters, np.random.default_rng(seed + attempt)
        )
        for _ in range(max_iter):  # iterations, each vectorised over points and clusters
            labels = _nearest(samples, centres)
            totals = np.bincount(labels, weights=weights, minlength=n_clusters)
            sums = np.stack(
                [
                    np.bincount(labels, weights=weights * samples[:, d], minlength=n_clusters)
                    for d in range(3)
                ],
                1,
            )
            updated = np.where(
                totals[:, None] > 0, sums / np.maximum(totals, 1e-300)[:, None], centres
            )
            if np.array_equal(updated, centres):
                break
            centres = updated
        inertia = float(weights @ squared_norms(samples - centres[labels]))
        if best is None or inertia < best[0]:
            best = (inertia, centres)
    assert best is not None
    labels = _nearest(points, best[1])
    used, labels = np.unique(labels, return_inverse=True)
    counts = np.bincount(labels, minlength=len(used))
    sums = np.stack(
        [np.bincount(labels, weights=points[:, d], minlength=len(used)) for d in range(3)], 1
    )
    return labels.astype(np.int64), sums / counts[:, None]


def kmeans_plusplus(
    samples: np.ndarray, weights: np.ndarray, n_clusters: int, rng: np.random.Generator
) -> np.ndarray:
    """Greedy k-means++ seeds (Arthur & Vassilvitskii; scikit-learn's variant): (m, 3).

    Each next centre is the best, by the weighted potential it leaves, of ``2 + ln m``
    candidates drawn with probability ∝ weight × squared distance to the nearest centre.
    """
    n = len(samples)
    trials = 2 + int(math.log(n_clusters))
    centres = np.empty((n_clusters, samples.shape[1]))
    first = int(rng.choice(n, p=weights / weights.sum()))
    centres[0] = samples[first]
    closest = squared_norms(samples - samples[first])
    potential = float(weights @ closest)
    for c in range(1, n_clusters):
        draws = rng.random(trials) * potential
        picked = np.minimum(np.searchsorted(np.cumsum(weights * closest), draws), n - 1)
        distances = ((samples[None, :, :] - samples[picked][:, None, :]) ** 2).sum(axis=2)
        np.minimum(closest[None, :], distances, out=distances)
        potentials = distances @ weights
        best = int(np.argmin(potentials))
        centres[c] = samples[picked[best]]
        closest, potential = distances[best], float(potentials[best])
    return centres


def _nearest(points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of the nearest centre of each point (|p − c|² less the constant |p|²)."""
    return ((centres * centres).sum(axis=1) - 2.0 * points @ centres.T).argmin(axis=1)


def snap_to_part(
    points: np.ndarray, labels: np.ndarray, centroids: np.ndarray, *, radius: float
) -> np.ndarray:
    """Per cluster, the mean of its points within ``radius`` of its point nearest the centroid.

    For a surface sample of a tube this lands near the tube's axis, on the part, where the
    centroid of a curved cluster may lie off it.
    """
    snapped = centroids.copy()
    for k, centroid in enumerate(centroids):  # m ≤ max_clusters
        members = points[labels == k]
        nearest = members[np.argmin(squared_norms(members - centroid))]
        snapped[k] = column_mean(members[squared_norms(members - nearest) <= radius * radius])
    return snapped
