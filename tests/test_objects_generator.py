"""Generated objects: determinism, labelled parts, closed parts, dataset-like grids; sample set."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from grasp_studio.objects import (
    DEFAULT_SIZES,
    GENERATED_CATEGORIES,
    KNOWN_CATEGORIES,
    NOVEL_CATEGORIES,
    ObjectLoadError,
    generate_object,
    list_object_files,
    load_object,
    object_grids,
)
from grasp_studio.objects.generator import generate_parts

SAMPLE_OBJECTS = Path(__file__).resolve().parents[1] / "sample_objects"
# Which parts carry the graspable label, per category (the paper's dataset labelling for the
# known categories; where a person holds it for the others).
GRASPABLE_PARTS = {
    "mug": {"handle"},
    "knife": {"handle"},
    "guitar": {"neck"},
    "chair": {"top_rail", "post0_top", "post1_top"},
    "lamp": {"stem"},
    "pan": {"handle"},
    "hammer": {"handle"},
    "bottle": {"neck"},
    "spatula": {"handle"},
    "cup": {"wall"},
    "screwdriver": {"handle"},
}


def test_at_least_five_novel_categories() -> None:
    assert len(NOVEL_CATEGORIES) >= 5
    assert {"pan", "hammer", "bottle", "spatula", "cup"} <= set(NOVEL_CATEGORIES)
    assert not set(NOVEL_CATEGORIES) & set(KNOWN_CATEGORIES)
    assert set(GRASPABLE_PARTS) == set(GENERATED_CATEGORIES)


@pytest.mark.parametrize("category", GENERATED_CATEGORIES)
def test_generator_is_deterministic_and_varies_with_seed(category: str) -> None:
    first, again, other = (
        generate_object(category, 7),
        generate_object(category, 7),
        generate_object(category, 8),
    )
    assert np.array_equal(first.mesh.vertices, again.mesh.vertices)
    assert np.array_equal(first.mesh.faces, again.mesh.faces)
    assert np.array_equal(first.face_labels, again.face_labels)
    assert first.source == f"generated:{category}:7" and first.name == f"{category}-0007"
    assert first.mesh.vertices.shape != other.mesh.vertices.shape or not np.allclose(
        first.mesh.vertices, other.mesh.vertices
    )


@pytest.mark.parametrize("category", GENERATED_CATEGORIES)
def test_generated_object_frame_size_and_labels(category: str) -> None:
    obj = generate_object(category, 3)
    mesh = obj.mesh
    low, high = mesh.bounds
    assert low[2] == pytest.approx(0.0, abs=1e-12)
    assert (low[:2] + high[:2]) == pytest.approx([0.0, 0.0], abs=1e-12)
    assert float(mesh.extents.max()) == pytest.approx(DEFAULT_SIZES[category])
    assert obj.size == DEFAULT_SIZES[category]
    assert len(obj.face_labels) == len(mesh.faces) == len(obj.part_names)
    labelled = {name for name, g in zip(obj.part_names, obj.face_labels, strict=True) if g}
    assert labelled == GRASPABLE_PARTS[category]
    # Every part is a closed solid, so sampling and convex decomposition behave.
    assert all(part.mesh.is_watertight for part in generate_parts(category, 3))
    points, labels = obj.sample_points(seed=1)
    assert points.shape == (2048, 3) and labels.dtype == bool
    assert 0 < labels.sum() < len(labels)


@pytest.mark.parametrize("category", ["mug", "chair", "lamp", "guitar", "pan", "bottle"])
def test_graspable_part_fits_the_hand(category: str) -> None:
    """The graspable part is thinner than ~6 cm in its thinnest direction (8 cm opening)."""
    obj = generate_object(category, 5)
    part = obj.mesh.submesh([np.flatnonzero(obj.face_labels)], append=True)
    # Thinnest extent over a few horizontal directions and z.
    widths = []
    for angle in np.linspace(0, np.pi, 8, endpoint=False):
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        widths.append(np.ptp(part.vertices @ direction))
    widths.append(np.ptp(part.vertices[:, 2]))
    assert min(widths) < 0.06


def test_flat_categories_lie_flat_and_upright_ones_stand() -> None:
    for category in ("knife", "guitar"):
        extents = generate_object(category, 2).mesh.extents
        assert int(np.argmax(extents)) == 1 and extents[2] < 0.25 * extents[1]
    for category in ("mug", "chair", "lamp", "bottle"):
        obj = generate_object(category, 2)
        assert obj.mesh.extents[2] > 0.7 * obj.mesh.extents[:2].max()


def test_generated_mug_grid_looks_like_a_dataset_mug() -> None:
    """Occupied and labelled voxel counts fall in the dataset's range (measured: 120 dataset mugs
    have 1240-1800 occupied voxels, 2-12 % of them graspable; see the object layer's report)."""
    counts, fractions = [], []
    for seed in range(6):
        occupancy, graspable = object_grids(generate_object("mug", seed))
        counts.append(occupancy.sum())
        fractions.append(graspable.sum() / occupancy.sum())
    assert 1240 <= np.median(counts) <= 1800
    assert 0.02 <= np.median(fractions) <= 0.12


def test_bad_generator_arguments_are_refused() -> None:
    with pytest.raises(ObjectLoadError, match="no generator for category 'teapot'"):
        generate_object("teapot", 0)
    with pytest.raises(ObjectLoadError, match="non-negative"):
        generate_object("mug", -1)
    with pytest.raises(ObjectLoadError, match="positive"):
        generate_object("mug", 0, size=0.0)
    assert generate_object("mug", 0, size=0.2).mesh.extents.max() == pytest.approx(0.2)


def test_hundreds_of_distinct_objects() -> None:
    for category, count in (("mug", 200), ("chair", 50)):
        meshes = [generate_object(category, seed).mesh for seed in range(count)]
        assert len({np.round(m.vertices, 6).tobytes() for m in meshes}) == count
        # Not just distinct bytes: the proportions vary visibly (a spread of a few mm at least).
        shapes = np.array([sorted(m.extents) for m in meshes])
        assert (shapes.max(axis=0) - shapes.min(axis=0))[:2].min() > 0.005


def test_committed_sample_objects_load_with_labels() -> None:
    files = [p for p in list_object_files(SAMPLE_OBJECTS) if p.suffix == ".obj"]
    categories = [load_object(p).category for p in files]
    for category in KNOWN_CATEGORIES:
        assert categories.count(category) >= 3
    assert len(set(categories) & set(NOVEL_CATEGORIES)) >= 5
    total = 0
    for path in files:
        obj = load_object(path)
        assert obj.face_labels is not None and len(obj.face_labels) == len(obj.mesh.faces)
        assert obj.face_labels.sum() > 0
        assert obj.size == pytest.approx(DEFAULT_SIZES[obj.category])
        # The committed file is what the generator makes today.
        expected = generate_object(obj.category, int(path.stem.split("-")[1]))
        assert np.array_equal(obj.face_labels, expected.face_labels)
        assert obj.mesh.triangles == pytest.approx(expected.mesh.triangles, abs=1e-6)
        size = path.stat().st_size + path.with_suffix("").with_suffix(".labels.npz").stat().st_size
        assert size < 300_000
        total += size
    assert total < 5_000_000
    readme = (SAMPLE_OBJECTS / "README.md").read_text()
    assert all(f"| {p.stem} |" in readme for p in files)
