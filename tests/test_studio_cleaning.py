"""The studio reuses a cloud's cleaning while only knobs change, with the same plan."""

from __future__ import annotations

import numpy as np

from grasp_studio.pipeline import run_pipeline
from grasp_studio.studio.jobs import CleaningCache
from tests.conftest import ConstantPredictor


def _cloud(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    box = rng.uniform([-0.03, -0.02, 0.0], [0.03, 0.02, 0.1], (3000, 3))
    box[np.arange(3000), rng.integers(0, 2, 3000)] = rng.choice([-1, 1], 3000) * 0.02
    return box


def test_the_same_cloud_is_cleaned_once_and_plans_the_same() -> None:
    cache = CleaningCache(capacity=2)
    points = _cloud(0)
    first = cache.clean(points, 0.0)
    assert cache.clean(points.copy(), 0.0) is first  # by content, not by array
    assert cache.clean(points, 0.01) is not first  # another table is another cleaning
    kept = run_pipeline(points, ConstantPredictor(0.9), table_z=0.0, cleaned=first)  # type: ignore[arg-type]
    fresh = run_pipeline(points, ConstantPredictor(0.9), table_z=0.0)  # type: ignore[arg-type]
    assert np.array_equal(kept.points, fresh.points)
    assert kept.plan is not None and fresh.plan is not None
    assert np.array_equal(kept.plan.grasp.position, fresh.plan.grasp.position)


def test_the_cache_keeps_only_the_last_clouds() -> None:
    cache = CleaningCache(capacity=2)
    first = cache.clean(_cloud(1), 0.0)
    cache.clean(_cloud(2), 0.0)
    cache.clean(_cloud(3), 0.0)
    assert cache.clean(_cloud(1), 0.0) is not first
