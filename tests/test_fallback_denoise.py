"""The geometric fallback (what a gripper can close on) and the cleaning of noisy clouds."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from grasp_studio.errors import GraspStudioError
from grasp_studio.pipeline import PipelineConfig, run_pipeline
from grasp_studio.planner import PlannerConfig, geometric_graspable_voxels, plan_on_voxels
from grasp_studio.planner.fallback import run_lengths, solid_occupancy
from grasp_studio.voxelize import sample_mesh_surface, voxelize_points
from tests.conftest import ConstantPredictor


def surface_points(mesh: trimesh.Trimesh, n: int = 6000, seed: int = 0) -> np.ndarray:
    points, _ = sample_mesh_surface(mesh, n_points=n, seed=seed)
    return points


def standing_box(x: float, y: float, z: float) -> trimesh.Trimesh:
    box = trimesh.creation.box([x, y, z])
    box.apply_translation([0.0, 0.0, z / 2])
    return box


def test_run_lengths_measure_the_solid_through_each_voxel() -> None:
    solid = np.zeros((8, 8, 8), dtype=bool)
    solid[2:7, 3, 3] = True  # a rod of 5 voxels along x
    forward, backward = run_lengths(solid, (1, 0, 0))
    span = forward + backward - 1
    assert (span[2:7, 3, 3] == 5).all() and span[solid].min() == 5
    forward, backward = run_lengths(solid, (0, 1, 0))
    assert ((forward + backward - 1)[solid] == 1).all()


def test_a_closed_shell_is_filled_an_open_cup_is_not() -> None:
    shell = np.zeros((32, 32, 32), dtype=bool)
    shell[4:28, 4:28, 1:24] = True
    hollow = shell.copy()
    hollow[6:26, 6:26, 1:24] = False  # open at the top and, as cameras see it, at the bottom
    can = hollow.copy()
    can[4:28, 4:28, 23] = True  # a lid
    can[4, 10, 12] = False  # a pinhole in the wall
    assert solid_occupancy(can, floor=True)[16, 16, 10]  # lid + table: the inside is enclosed
    assert not solid_occupancy(can, floor=False)[16, 16, 10]  # no table: open at the bottom
    assert not solid_occupancy(hollow, floor=True)[16, 16, 10]  # a cup: open at the top


def test_fallback_finds_thin_parts_and_refuses_wide_blocks() -> None:
    # A 14 cm block with a 3 cm-thick, 4 cm-wide tab sticking out on top.
    block = standing_box(0.14, 0.14, 0.06)
    tab = trimesh.creation.box([0.03, 0.04, 0.06])
    tab.apply_translation([0.0, 0.0, 0.09])
    points = surface_points(trimesh.util.concatenate([block, tab]), 12000)
    grid = voxelize_points(points)
    fits = geometric_graspable_voxels(grid.occupancy, grid.transform, table_z=0.0)
    centres = grid.transform.index_to_world(np.argwhere(fits))
    assert len(centres) > 0
    # Everything that fits is on the tab (above the block), nothing on the wide block.
    assert centres[:, 2].min() > 0.06 - grid.transform.voxel_size
    wide = voxelize_points(surface_points(standing_box(0.14, 0.14, 0.06)))
    assert not geometric_graspable_voxels(wide.occupancy, wide.transform, table_z=0.0).any()


def test_plan_on_voxels_falls_back_only_when_asked() -> None:
    points = surface_points(standing_box(0.04, 0.04, 0.08))
    grid = voxelize_points(points)
    nothing = np.zeros_like(grid.occupancy)
    fallback = plan_on_voxels(points, grid, nothing, table_z=0.0)
    assert fallback.source == "fallback" and fallback.attempt.plan is not None
    assert fallback.learned_error is not None and fallback.learned_error.reason == "no_graspable"
    learned = plan_on_voxels(
        points, grid, nothing, table_z=0.0, config=PlannerConfig(graspable="learned")
    )
    assert learned.source == "learned" and learned.attempt.error.reason == "no_graspable"
    geometry = plan_on_voxels(
        points, grid, grid.occupancy, table_z=0.0, config=PlannerConfig(graspable="geometry")
    )
    assert geometry.source == "geometry" and geometry.attempt.plan is not None
    with pytest.raises(GraspStudioError, match="graspable source"):
        PlannerConfig(graspable="anything").validate()  # type: ignore[arg-type]


def test_five_percent_strays_plan_as_well_as_the_clean_cloud() -> None:
    rng = np.random.default_rng(2)
    clean = surface_points(standing_box(0.05, 0.05, 0.08))
    n_strays = round(0.05 * len(clean))
    below = np.column_stack(
        [
            rng.uniform(-0.04, 0.04, n_strays // 2),
            rng.uniform(-0.04, 0.04, n_strays // 2),
            rng.uniform(-0.03, -0.005, n_strays // 2),
        ]
    )
    # Around the object: in a shell 2-6 cm off its sides and top.
    directions = rng.normal(size=(n_strays - len(below), 3))
    directions[:, 2] = np.abs(directions[:, 2])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    around = np.array([0.0, 0.0, 0.04]) + directions * rng.uniform(0.065, 0.1, (len(directions), 1))
    noisy = np.vstack([clean, below, around])
    network = ConstantPredictor(1.0)  # everything graspable: the geometry decides
    reference = run_pipeline(clean, network, table_z=0.0, config=PipelineConfig(denoise=None))  # type: ignore[arg-type]
    result = run_pipeline(noisy, network, table_z=0.0)  # type: ignore[arg-type]
    assert reference.plan is not None and result.plan is not None, result.error
    assert result.denoise is not None and result.denoise.below_table == len(below)
    assert result.denoise.outliers >= 0.8 * len(around)
    # The same grid and the same grasp: its approach, its point within a voxel, its opening
    # within two (the projection rounds the box's edges a little).
    voxel = reference.grid.transform.voxel_size
    assert result.grid.transform.voxel_size == pytest.approx(voxel, rel=0.1)
    assert float(result.grasp.approach @ reference.grasp.approach) > 0.99
    assert np.linalg.norm(result.grasp.position - reference.grasp.position) < voxel
    assert abs(result.grasp.width - reference.grasp.width) < 2 * voxel
