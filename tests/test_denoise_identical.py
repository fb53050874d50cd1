"""The fast cleaning gives the same points, bit for bit, as the straightforward algorithm.

The reference below is the first implementation of :func:`grasp_studio.denoise.denoise_points`
(one kd-tree query per stage, the (n, k, 3) patches' mean and ``einsum`` covariance): the
clouds of ``grasp-studio bench`` and of the trials (noise, density) must come out identical, so
that success rates measured with either hold for both.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from grasp_studio.denoise import DenoiseConfig, DenoiseResult, denoise_points
from grasp_studio.objects import load_object
from grasp_studio.simulation.perception import degrade_points

SAMPLES = Path(__file__).resolve().parents[1] / "sample_objects"


def reference_denoise(points: np.ndarray, table_z: float, config: DenoiseConfig) -> DenoiseResult:
    """The straightforward algorithm (the module docstring's three stages, one after another)."""
    points = np.asarray(points, dtype=np.float64)
    source = np.arange(len(points))
    below = 0
    if config.table_margin is not None:
        above = points[:, 2] >= table_z - config.table_margin
        if above.any():
            below, source = int((~above).sum()), source[above]
    cropped = points[source]
    inliers = np.ones(len(cropped), dtype=bool)
    k = config.outlier_neighbours
    if k >= 1 and len(cropped) > k:
        distances, _ = cKDTree(cropped).query(cropped, k=k + 1)
        mean = distances[:, 1:].mean(axis=1)
        inliers = mean <= mean.mean() + config.outlier_std_ratio * mean.std()
    source = source[inliers]
    kept = points[source]
    cleaned = kept.copy()
    k = config.surface_neighbours
    if k >= 3 and len(kept) > k:
        _, index = cKDTree(kept).query(kept, k=k)
        patches = kept[index]
        centres = patches.mean(axis=1)
        centred = patches - centres[:, None, :]
        covariance = np.einsum("nki,nkj->nij", centred, centred) / k
        normals = np.linalg.eigh(covariance)[1][:, :, 0]
        offset = np.einsum("ni,ni->n", kept - centres, normals)
        offset = np.clip(offset, -config.max_shift, config.max_shift)
        cleaned = kept - offset[:, None] * normals
    shift = float(np.linalg.norm(cleaned - kept, axis=1).mean()) if len(kept) else 0.0
    return DenoiseResult(cleaned, source, below, int((~inliers).sum()), shift)


def _bench_cloud(name: str) -> np.ndarray:
    """A sample object's points as ``grasp-studio bench`` samples them."""
    points, _ = load_object(SAMPLES / f"{name}.obj", labels=None).sample_points(20_000, seed=0)
    return points


def _assert_identical(points: np.ndarray, config: DenoiseConfig = DenoiseConfig()) -> None:
    ours = denoise_points(points, table_z=0.0, config=config)
    theirs = reference_denoise(points, 0.0, config)
    assert ours.points.dtype == theirs.points.dtype
    assert np.array_equal(ours.source_index, theirs.source_index)
    assert np.array_equal(ours.points, theirs.points)
    assert ours.summary() == theirs.summary()


@pytest.mark.parametrize("name", ["mug-0000", "knife-0000"])
def test_bench_clouds_come_out_identical(name: str) -> None:
    _assert_identical(_bench_cloud(name))


@pytest.mark.parametrize(("noise", "density"), [(0.9, 0.5), (0.3, 0.2)])
def test_trial_clouds_come_out_identical(noise: float, density: float) -> None:
    perceived = degrade_points(
        _bench_cloud("lamp-0000"), density=density, noise=noise, rng=np.random.default_rng(3)
    )
    _assert_identical(perceived)


def test_other_settings_and_clustered_strays_come_out_identical() -> None:
    rng = np.random.default_rng(4)
    cloud = rng.normal(0.0, 0.02, (3000, 3)) + np.array([0.0, 0.0, 0.05])
    # A clump of strays: their neighbours are strays too, so many kept points near them need
    # more than one extra query to find enough kept neighbours.
    clump = rng.normal(0.0, 0.002, (60, 3)) + np.array([0.12, 0.0, 0.05])
    points = np.vstack([cloud, clump, rng.uniform(-0.3, 0.3, (30, 3))])
    for config in [
        DenoiseConfig(),
        DenoiseConfig(outlier_neighbours=0),
        DenoiseConfig(surface_neighbours=0),
        DenoiseConfig(outlier_neighbours=20, outlier_std_ratio=0.5, surface_neighbours=40),
        DenoiseConfig(table_margin=None, outlier_neighbours=3, surface_neighbours=3),
    ]:
        _assert_identical(points, config)
    _assert_identical(points[:10], DenoiseConfig(outlier_neighbours=8, surface_neighbours=9))
