"""The cloud cleaning: strays dropped, noisy surfaces pulled back, clean clouds left alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from grasp_studio.denoise import NO_DENOISE, DenoiseConfig, denoise_points, smallest_eigenvectors
from grasp_studio.errors import GraspStudioError
from grasp_studio.objects import load_object

SAMPLES = Path(__file__).resolve().parents[1] / "sample_objects"
# A 31 cm square: one voxel of its 32³ grid is 1 cm.
SIDE, VOXEL = 0.31, 0.01


def plane(n: int, rng: np.random.Generator, height: float = 0.05) -> np.ndarray:
    return np.column_stack([rng.uniform(0, SIDE, n), rng.uniform(0, SIDE, n), np.full(n, height)])


def test_far_outliers_are_dropped_and_the_surface_kept() -> None:
    rng = np.random.default_rng(1)
    surface = plane(20_000, rng) + rng.normal(0.0, 0.2 * VOXEL, (20_000, 3))
    # Strays at least five voxels off the plane, above it.
    strays = np.column_stack(
        [rng.uniform(0, SIDE, 60), rng.uniform(0, SIDE, 60), rng.uniform(0.1, 0.2, 60)]
    )
    result = denoise_points(np.vstack([surface, strays]), table_z=0.0)
    kept = set(result.source_index.tolist())
    assert not kept & set(range(20_000, 20_060))
    assert result.outliers >= 60 and len(kept) >= 0.99 * 20_000


def test_points_below_the_table_are_cropped() -> None:
    rng = np.random.default_rng(2)
    cloud = np.vstack([plane(5000, rng), plane(50, rng, height=-0.02)])
    result = denoise_points(cloud, table_z=0.0)
    assert result.below_table == 50 and (result.source_index < 5000).all()


@pytest.mark.parametrize("sigma", [0.6, 0.9])
def test_a_noisy_plane_is_pulled_back_to_a_fraction_of_a_voxel(sigma: float) -> None:
    rng = np.random.default_rng(3)
    clean = plane(20_000, rng)
    noisy = clean + rng.normal(0.0, sigma * VOXEL, clean.shape)
    result = denoise_points(noisy, table_z=0.0)
    before = np.sqrt(((noisy[:, 2] - 0.05) ** 2).mean()) / VOXEL
    after = np.sqrt(((result.points[:, 2] - 0.05) ** 2).mean()) / VOXEL
    assert before == pytest.approx(sigma, rel=0.05)
    assert after < 0.3, after
    assert result.noise_voxels > 0.45 and result.mean_shift > 0


@pytest.mark.parametrize("name", ["mug-0000", "lamp-0000", "guitar-0000"])
def test_clean_input_is_left_as_it_is(name: str) -> None:
    points, _ = load_object(SAMPLES / f"{name}.obj", labels=None).sample_points(20_000, seed=0)
    result = denoise_points(points, table_z=0.0)
    assert np.array_equal(result.points, points)
    assert np.array_equal(result.source_index, np.arange(len(points)))
    assert result.outliers == 0 and result.below_table == 0 and result.mean_shift == 0.0


@pytest.mark.parametrize("n", [0, 1, 2, 5, 40])
def test_empty_and_tiny_clouds_work(n: int) -> None:
    points = np.random.default_rng(4).normal(0.0, 0.01, (n, 3)) + np.array([0.0, 0.0, 0.05])
    result = denoise_points(points, table_z=0.0)
    assert result.points.shape[1] == 3 and len(result.points) == len(result.source_index)
    assert len(result.points) <= n and np.isfinite(result.points).all()
    same = np.tile([0.0, 0.0, 0.05], (n, 1))  # every point in one spot: no extent at all
    assert len(denoise_points(same, table_z=0.0).points) == n


def test_the_closed_form_eigen_solver_matches_numpy() -> None:
    rng = np.random.default_rng(5)
    factors = rng.normal(size=(500, 3, 3))
    covariance = factors @ factors.transpose(0, 2, 1)
    covariance[:5] = np.diag([1.0, 2.0, 3.0])  # diagonal, distinct
    covariance[5:10] = np.eye(3)  # all three equal: any unit vector will do
    values, vectors = smallest_eigenvectors(covariance)
    expected_values, expected_vectors = np.linalg.eigh(covariance)
    assert np.allclose(values, expected_values, atol=1e-9)
    assert np.allclose(np.linalg.norm(vectors, axis=1), 1.0)
    residual = np.einsum("kij,kj->ki", covariance, vectors) - values[:, :1] * vectors
    assert np.abs(residual).max() < 1e-8
    assert np.allclose(np.abs((vectors * expected_vectors[:, :, 0]).sum(axis=1))[10:], 1.0)


def test_settings_are_checked_and_no_denoise_changes_nothing() -> None:
    points = np.random.default_rng(6).normal(size=(100, 3))
    untouched = denoise_points(points, table_z=-10.0, config=NO_DENOISE)
    assert np.array_equal(untouched.points, points)
    for bad in (
        DenoiseConfig(outlier_fraction=1.0),
        DenoiseConfig(passes=0),
        DenoiseConfig(max_shift=-1.0),
        DenoiseConfig(planarity=0.0),
    ):
        with pytest.raises(GraspStudioError):
            denoise_points(points, table_z=0.0, config=bad)
