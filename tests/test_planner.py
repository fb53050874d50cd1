"""The grasp planner: fans, table filter, score, PCA, cluster rule, chosen grasp, records."""

from __future__ import annotations

import itertools
import json
import math
import os
import pickle
import stat

import numpy as np
import pytest
import trimesh

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import FRANKA_LIKE, Grasp
from grasp_studio.planner import (
    FEASIBLE,
    GRIPPER_HITS_TABLE,
    START_BELOW_TABLE,
    GraspPlan,
    PlannerConfig,
    PlanningError,
    cluster_count,
    fibonacci_sphere,
    lowest_gripper_offset,
    path_angles,
    path_scores,
    plan_grasp,
    plan_on_labels,
    principal_axis,
)
from grasp_studio.voxelize import sample_mesh_surface

PAPER = PlannerConfig(method="paper")
IMPROVED = PlannerConfig(method="improved")


def rod_points(
    length: float,
    *,
    radius: float = 0.006,
    n: int = 3000,
    seed: int = 0,
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0),
    centre: tuple[float, float, float] = (0.0, 0.0, 0.1),
) -> np.ndarray:
    """Surface points of a cylinder of ``length`` along ``axis`` around ``centre``."""
    mesh = trimesh.creation.cylinder(radius=radius, height=length, sections=24)
    direction = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    mesh.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], direction))
    mesh.apply_translation(centre)
    points, _ = sample_mesh_surface(mesh, n_points=n, seed=seed)
    return points


@pytest.fixture(scope="module")
def mug() -> tuple[np.ndarray, np.ndarray]:
    """A mug-like object on a table at z = 0: a cylinder body and a torus handle at +x.

    Returns (object points, handle mask). The handle ring lies in the x-z plane; at the
    handle's outer bar (x ≈ 0.075) its axis is vertical.
    """
    body = trimesh.creation.cylinder(radius=0.04, height=0.10, sections=48)
    body.apply_translation([0, 0, 0.05])
    handle = trimesh.creation.torus(major_radius=0.03, minor_radius=0.007)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.045, 0, 0.05])
    mesh = trimesh.util.concatenate([body, handle])
    points, faces = sample_mesh_surface(mesh, n_points=20_000, seed=0)
    return points, faces >= len(body.faces)


def box_corners(grasp: Grasp, depth_back: float = 0.0) -> np.ndarray:
    """World corners of the finger and palm boxes of ``grasp``, brute force (no shortcuts)."""
    g = FRANKA_LIKE
    boxes = [
        (
            (-g.finger_width / 2, g.finger_width / 2),
            (grasp.width / 2, grasp.width / 2 + g.finger_thickness),
            (-g.finger_depth, 0.0),
        ),
        (
            (-g.finger_width / 2, g.finger_width / 2),
            (-grasp.width / 2 - g.finger_thickness, -grasp.width / 2),
            (-g.finger_depth, 0.0),
        ),
        (
            (-g.palm_thickness / 2, g.palm_thickness / 2),
            (-g.palm_width / 2, g.palm_width / 2),
            (-g.finger_depth - g.palm_depth, -g.finger_depth),
        ),
    ]
    rotation = grasp.rotation()
    origin = grasp.position - depth_back * grasp.approach
    corners = [
        origin + rotation @ np.array(c)
        for xs, ys, zs in boxes
        for c in itertools.product(xs, ys, zs)
    ]
    return np.array(corners)


# ------------------------------------------------------------------------------------- fans


def test_fibonacci_directions_are_unit_and_near_uniform() -> None:
    directions = fibonacci_sphere(256)
    assert directions.shape == (256, 3)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, atol=1e-12)
    assert np.linalg.norm(directions.mean(axis=0)) < 0.01
    cosines = directions @ directions.T
    np.fill_diagonal(cosines, -1.0)
    nearest = np.arccos(np.clip(cosines.max(axis=1), -1, 1))
    # Near-uniform: every point's nearest neighbour at a similar distance (~ sqrt(4π/N)).
    assert nearest.min() > 0.6 * nearest.max()
    assert abs(nearest.mean() - math.sqrt(4 * math.pi / 256)) < 0.05
    # Each octant holds about an eighth of them.
    octant = (directions > 0) @ np.array([1, 2, 4])
    assert np.bincount(octant, minlength=8).min() >= 256 / 8 - 6


# ------------------------------------------------------------------------------------ score


def test_score_matches_hand_computation_for_three_points() -> None:
    centre = np.array([[0.0, 0.0, 0.0]])
    outward = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    points = np.array([[0.0, 0.0, 0.5], [0.3, 0.0, 0.2], [0.0, 0.0, -0.4]])
    axis = np.array([[1.0, 0.0, 0.0]])
    angles = path_angles(outward, axis)
    np.testing.assert_allclose(angles, [[math.pi / 2, 0.0]], atol=1e-12)
    scores = path_scores(
        points,
        np.ones(3),
        centre,
        outward,
        angles,
        np.ones((1, 2), bool),
        length=1.0,
        unit=0.1,
        epsilon=0.01,
    )
    # In units of 0.1: path +z: distances 0, 3, 4 (the last to the segment's end, the centre).
    path_z = (math.pi - math.pi / 2) / math.pi * 2 * (min(1, 1 / 0.01) + 1 / 9.01 + 1 / 16.01)
    # Path +x: distances 5 (to the end), 2, 4 (to the end).
    path_x = 2.0 * (1 / 25.01 + 1 / 4.01 + 1 / 16.01)
    np.testing.assert_allclose(scores, [[path_z, path_x]], rtol=1e-5)


def test_unscored_paths_are_nan() -> None:
    outward = fibonacci_sphere(8)
    mask = np.zeros((1, 8), bool)
    mask[0, 3] = True
    scores = path_scores(
        np.zeros((1, 3)) + 0.01,
        np.ones(1),
        np.zeros((1, 3)),
        outward,
        path_angles(outward, np.array([[0, 0, 1.0]])),
        mask,
        length=0.15,
        unit=0.003,
        epsilon=0.01,
    )
    assert np.isfinite(scores[0, 3]) and np.isnan(np.delete(scores[0], 3)).all()


# -------------------------------------------------------------------------------------- PCA


def test_pca_axis_of_a_synthetic_rod() -> None:
    direction = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    points = rod_points(0.15, axis=tuple(direction), seed=3)
    axis, spread = principal_axis(points)
    assert abs(axis @ direction) > 0.999
    assert spread[0] > 5 * spread[1]


# ------------------------------------------------------------------------------ cluster rule


def test_cluster_count_grows_with_the_part_size() -> None:
    counts = [cluster_count(length, FRANKA_LIKE, 8) for length in (0.01, 0.04, 0.1, 0.2, 1.0)]
    assert counts == sorted(counts) and counts[0] == 1 and counts[-1] == 8
    planned = [
        plan_grasp(rod, rod, table_z=0.0, config=PAPER).n_candidates
        for rod in (rod_points(length) for length in (0.03, 0.12, 0.25))
    ]
    assert planned[0] < planned[1] < planned[2]


# ----------------------------------------------------------------------------- table filter


def _clear_of_table(grasp: Grasp, floor: float) -> bool:
    """Brute force: every box corner above ``floor`` at the grasp and at the start pose."""
    lowest = min(
        box_corners(grasp)[:, 2].min(),
        box_corners(grasp, FRANKA_LIKE.approach_distance)[:, 2].min(),
    )
    return lowest >= floor - 1e-9


def test_table_filter_removes_exactly_the_paths_geometry_says() -> None:
    rod = rod_points(0.03, centre=(0.0, 0.0, 0.05))
    plan = plan_grasp(rod, rod, table_z=0.0, config=PAPER)
    assert plan.n_candidates == 1
    start_z = plan.start_points[0, :, 2]
    np.testing.assert_array_equal(plan.reasons[0] == START_BELOW_TABLE, start_z < 0.0)
    # Paper method: full opening, the candidate at half the finger depth or as deep as the
    # table allows. A kept path must have some depth in [0, finger_depth / 2] clear of the table.
    depths = np.linspace(0.0, FRANKA_LIKE.finger_depth / 2, 401)
    for path in np.flatnonzero(start_z >= 0.0):
        approach, closing = plan.approach_directions[path], plan.closing_directions[0, path]
        # Corners are rigid with the origin: their lowest offset does not depend on the depth.
        offset = box_corners(Grasp(np.zeros(3), approach, closing, 0.08))[:, 2].min()
        grasp_z = plan.centroids[0, 2] + depths * approach[2] + offset
        start_z_corner = grasp_z - FRANKA_LIKE.approach_distance * approach[2]
        clear = (np.minimum(grasp_z, start_z_corner) >= 0.002 - 1e-9).any()
        assert (plan.reasons[0, path] == FEASIBLE) == clear, path
    assert 0 < (plan.reasons == GRIPPER_HITS_TABLE).sum() < 256
    assert (plan.reasons == FEASIBLE).sum() > 50


def test_improved_table_filter_keeps_only_clear_grasps() -> None:
    rod = rod_points(0.03, centre=(0.0, 0.0, 0.03))
    plan = plan_grasp(rod, rod, table_z=0.0, config=IMPROVED)
    base = np.cross(plan.candidate_axes[0], plan.approach_directions)
    base /= np.linalg.norm(base, axis=1, keepdims=True)
    depths = np.linspace(0.0, IMPROVED.max_depth_fraction * FRANKA_LIKE.finger_depth, 21)
    narrow = 2 * IMPROVED.object_clearance
    for path in np.flatnonzero(plan.reasons[0] != START_BELOW_TABLE):
        approach = plan.approach_directions[path]
        rolls = np.radians(np.arange(-45, 46, 15))
        closings = [
            math.cos(r) * base[path] + math.sin(r) * np.cross(approach, base[path]) for r in rolls
        ]
        offsets = [
            box_corners(Grasp(np.zeros(3), approach, c, narrow))[:, 2].min() for c in closings
        ]
        grasp_z = plan.centroids[0, 2] + depths[:, None] * approach[2] + np.array(offsets)
        start_z_corner = grasp_z - FRANKA_LIKE.approach_distance * approach[2]
        clear = (np.minimum(grasp_z, start_z_corner) >= 0.002 - 1e-9).any()
        if not clear:
            assert plan.reasons[0, path] == GRIPPER_HITS_TABLE, path
    feasible = np.flatnonzero(plan.reasons[0] == FEASIBLE)
    assert len(feasible) > 0
    for path in feasible:
        grasp = Grasp(
            plan.centroids[0] + plan.depths[0, path] * plan.approach_directions[path],
            plan.approach_directions[path],
            plan.closing_directions[0, path],
            plan.widths[0, path],
        )
        assert _clear_of_table(grasp, 0.002 - 1e-6), path


def test_gripper_boxes_are_the_fingers_and_palm_of_the_grasp_frame() -> None:
    grasp = Grasp(np.zeros(3), np.array([0.0, 0, 1]), np.array([0.0, 1, 0]), 0.06)
    corners = np.concatenate([box.corners() for box in FRANKA_LIKE.boxes(0.06)])
    expected = box_corners(grasp)
    np.testing.assert_allclose(np.sort(corners, axis=0), np.sort(expected, axis=0), atol=1e-15)
    palm, left, right = FRANKA_LIKE.boxes(0.06)
    assert (palm.name, left.name, right.name) == ("palm", "finger_left", "finger_right")
    assert left.lower[1] - right.upper[1] == pytest.approx(0.06)  # the pads 6 cm apart
    np.testing.assert_allclose(left.half_size, np.array(left.size) / 2)
    np.testing.assert_allclose(left.centre, (np.array(left.lower) + left.upper) / 2)


def test_lowest_gripper_offset_matches_the_box_corners() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        approach = rng.normal(size=3)
        grasp = Grasp.from_directions(
            np.zeros(3), approach, rng.normal(size=3), rng.uniform(0, 0.08)
        )
        expected = box_corners(grasp)[:, 2].min()
        got = lowest_gripper_offset(
            FRANKA_LIKE, grasp.width, grasp.closing[None], grasp.approach[None]
        )
        np.testing.assert_allclose(got, [expected], atol=1e-12)


# ----------------------------------------------------------------------------- chosen grasp


@pytest.mark.parametrize("config", [PAPER, IMPROVED], ids=["paper", "improved"])
def test_mug_grasp_lies_on_the_handle_and_approaches_across_it(mug, config: PlannerConfig) -> None:
    points, handle = mug
    plan = plan_grasp(points, points[handle], table_z=0.0, config=config)
    grasp = plan.grasp
    candidate = plan.centroids[plan.chosen_candidate]
    # The candidate lies on the handle: within a tube radius of a handle point, off the body.
    assert np.linalg.norm(points[handle] - candidate, axis=1).min() < 0.012
    assert np.hypot(candidate[0], candidate[1]) > 0.04
    axis = plan.candidate_axes[plan.chosen_candidate]
    assert abs(grasp.approach @ axis) < math.cos(math.radians(45))  # across the handle
    assert abs(grasp.closing @ axis) < 1e-6  # fingers close across the axis
    assert abs(grasp.closing @ grasp.approach) < 1e-9
    assert 0 < grasp.width <= FRANKA_LIKE.max_opening
    # Candidate between the pads: behind the fingertips, in front of the palm.
    depth = (grasp.position - candidate) @ grasp.approach
    assert 0.0 <= depth <= FRANKA_LIKE.finger_depth
    assert box_corners(grasp)[:, 2].min() >= 0.0


def test_improved_grasp_keeps_the_gripper_out_of_the_object(mug) -> None:
    points, handle = mug
    plan = plan_grasp(points, points[handle], table_z=0.0, config=IMPROVED)
    grasp = plan.grasp
    local = (points - grasp.position) @ grasp.rotation()
    g = FRANKA_LIKE
    in_finger = (
        (np.abs(local[:, 0]) <= g.finger_width / 2)
        & (
            np.abs(np.abs(local[:, 1]) - grasp.width / 2 - g.finger_thickness / 2)
            <= g.finger_thickness / 2
        )
        & (local[:, 2] >= -g.finger_depth)
        & (local[:, 2] <= 0)
    )
    in_palm = (
        (np.abs(local[:, 0]) <= g.palm_thickness / 2)
        & (np.abs(local[:, 1]) <= g.palm_width / 2)
        & (local[:, 2] <= -g.finger_depth)
        & (local[:, 2] >= -g.finger_depth - g.palm_depth)
    )
    assert not in_finger.any() and not in_palm.any()
    between = (
        (np.abs(local[:, 0]) <= g.finger_width / 2)
        & (np.abs(local[:, 1]) < grasp.width / 2)
        & (local[:, 2] >= -g.finger_depth)
        & (local[:, 2] <= 0)
    )
    assert between.sum() > 20  # the handle is between the pads
    # The part between the pads is narrower than the opening, and the opening fits the hand.
    assert 2 * np.abs(local[between, 1]).max() < grasp.width <= g.max_opening


def test_planning_is_deterministic(mug) -> None:
    points, handle = mug
    first = plan_grasp(points, points[handle], table_z=0.0, seed=5)
    second = plan_grasp(points, points[handle], table_z=0.0, seed=5)
    np.testing.assert_array_equal(first.scores, second.scores)
    assert first.grasp.to_dict() == second.grasp.to_dict()


def test_any_checked_path_gives_its_grasp(mug) -> None:
    points, handle = mug
    plan = plan_grasp(points, points[handle], table_z=0.0)
    chosen = plan.path_grasp(plan.chosen_candidate, plan.chosen_path)
    assert chosen.to_dict() == plan.grasp.to_dict()
    for candidate, path in enumerate(plan.best_paths):
        if path >= 0:  # each candidate's best path is a grasp at its depth along the approach
            grasp = plan.path_grasp(candidate, int(path))
            offset = grasp.position - plan.centroids[candidate]
            assert np.allclose(offset, plan.depths[candidate, path] * grasp.approach)
    unchecked = np.argwhere(~np.isfinite(plan.depths))
    assert len(unchecked)
    with pytest.raises(GraspStudioError, match="has no grasp"):
        plan.path_grasp(*map(int, unchecked[0]))
    with pytest.raises(GraspStudioError, match="no path"):
        plan.path_grasp(0, -1)


def test_voxel_mean_scoring_picks_nearly_the_same_path(mug) -> None:
    points, handle = mug
    fine = plan_grasp(
        points,
        points[handle],
        table_z=0.0,
        config=PlannerConfig(method="paper", score_cell_voxels=None),
    )
    coarse = plan_grasp(points, points[handle], table_z=0.0, config=PAPER)
    angle = math.degrees(math.acos(np.clip(fine.grasp.approach @ coarse.grasp.approach, -1, 1)))
    assert angle < 25.0  # 256 paths are ~13° apart


# ---------------------------------------------------------------------------------- errors


def test_no_graspable_points_is_a_planning_error() -> None:
    with pytest.raises(PlanningError) as caught:
        plan_grasp(rod_points(0.1), np.zeros((0, 3)), table_z=0.0)
    assert caught.value.reason == "no_graspable"


def test_no_feasible_path_is_a_planning_error() -> None:
    rod = rod_points(0.1, centre=(0, 0, 0.0))
    with pytest.raises(PlanningError) as caught:
        plan_grasp(rod, rod, table_z=0.5)  # the table is far above the object
    assert caught.value.reason == "no_feasible_path"
    assert isinstance(caught.value, GraspStudioError)


def test_planning_on_labels_is_planning_on_the_labelled_points(mug) -> None:
    points, handle = mug
    attempt = plan_on_labels(points, handle, table_z=0.0, config=PAPER, seed=3)
    direct = plan_grasp(points, points[handle], table_z=0.0, config=PAPER, seed=3)
    assert attempt.error is None and attempt.plan is not None and attempt.plan_ms > 0
    assert attempt.grasp is not None
    np.testing.assert_array_equal(attempt.grasp.position, direct.grasp.position)
    np.testing.assert_array_equal(attempt.plan.scores, direct.scores)


def test_planning_on_labels_reports_failures_instead_of_raising() -> None:
    rod = rod_points(0.1)
    empty = plan_on_labels(rod, np.zeros(len(rod), dtype=bool), table_z=0.0)
    assert empty.plan is None and empty.grasp is None
    assert empty.error is not None and empty.error.reason == "no_graspable"
    blocked = plan_on_labels(rod, np.ones(len(rod), dtype=bool), table_z=0.5)
    assert blocked.error is not None and blocked.error.reason == "no_feasible_path"


@pytest.mark.parametrize("labels", [np.ones(5, dtype=bool), np.ones(3000, dtype=np.int64)])
def test_planning_on_labels_refuses_labels_that_do_not_fit(labels: np.ndarray) -> None:
    with pytest.raises(GraspStudioError, match="one bool per point"):
        plan_on_labels(rod_points(0.1), labels, table_z=0.0)


def test_planning_error_survives_pickling() -> None:
    restored = pickle.loads(pickle.dumps(PlanningError("no_feasible_path", "nothing fits")))
    assert restored.reason == "no_feasible_path" and str(restored) == "nothing fits"


@pytest.mark.parametrize("bad", [np.full((10, 3), np.nan), np.zeros((10, 2)), np.zeros((0, 3))])
def test_bad_object_points_raise_one_line_errors(bad: np.ndarray) -> None:
    with pytest.raises(GraspStudioError):
        plan_grasp(bad, rod_points(0.1), table_z=0.0)


def test_bad_settings_raise() -> None:
    rod = rod_points(0.1)
    with pytest.raises(GraspStudioError):
        plan_grasp(rod, rod, table_z=float("nan"))
    with pytest.raises(GraspStudioError):
        plan_grasp(rod, rod, table_z=0.0, config=PlannerConfig(n_paths=0))


# ------------------------------------------------------------------------------ round trips


def _assert_same_plan(a: GraspPlan, b: GraspPlan) -> None:
    for name, array in a._arrays().items():
        np.testing.assert_array_equal(array, getattr(b, name), err_msg=name)
        assert array.dtype == getattr(b, name).dtype, name
    assert a.grasp.to_dict() == b.grasp.to_dict()
    assert (a.config, a.gripper, a.table_z, a.method, a.seed) == (
        b.config,
        b.gripper,
        b.table_z,
        b.method,
        b.seed,
    )
    assert a.timings == b.timings and a.chosen_candidate == b.chosen_candidate


def test_json_and_npz_round_trip(mug, tmp_path) -> None:
    points, handle = mug
    plan = plan_grasp(points[::4], points[::4][handle[::4]], table_z=0.0)
    _assert_same_plan(plan, GraspPlan.from_dict(json.loads(json.dumps(plan.to_dict()))))
    path = tmp_path / "plan.npz"
    previous = os.umask(0o022)
    try:
        plan.to_npz(path)
    finally:
        os.umask(previous)
    _assert_same_plan(plan, GraspPlan.from_npz(path))
    assert [p.name for p in tmp_path.iterdir()] == ["plan.npz"]  # no temporary left behind
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # umask permissions, not mkstemp's 0600
    json.dumps(plan.summary())


def test_reading_a_broken_plan_file_is_one_line_error(tmp_path) -> None:
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"not a zip")
    with pytest.raises(GraspStudioError):
        GraspPlan.from_npz(broken)
    with pytest.raises(GraspStudioError):
        GraspPlan.from_npz(tmp_path / "missing.npz")
    with pytest.raises(GraspStudioError):
        GraspPlan.from_dict({"method": "paper"})
