"""Cluttered tables: scenes, segmentation, the scene check, a clearing round, the CLI."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grasp_studio.grasp import FRANKA_LIKE
from grasp_studio.objects import generate_object
from grasp_studio.planner import PlannerConfig, plan_grasp
from grasp_studio.planner.scene_clearance import (
    FINGERS_HIT_NEIGHBOUR,
    SceneCheckConfig,
    choose_clear_of_scene,
    obstacle_points,
    scene_reason,
)
from grasp_studio.segmentation import SegmentationConfig, segment_scene, segments_from_ids
from grasp_studio.simulation.clutter_round import (
    ROUND_ENDS,
    ClutterConfig,
    clutter_trial_config,
    run_round,
)
from grasp_studio.simulation.clutter_scene import SceneConfig, build_scene
from grasp_studio.simulation.execute import World
from grasp_studio.simulation.outcome import FAILURE_MODES

from .conftest import REPO_ROOT, RESUNET_CHECKPOINT

OBJECTS = [generate_object(c, s) for c, s in (("mug", 0), ("mug", 1), ("knife", 0), ("mug", 2))]


def _built(layout: str, seed: int, n: int = 3) -> tuple[World, object, np.ndarray]:
    trial = clutter_trial_config(record_replay=False)
    world = World(trial)
    scene = build_scene(
        world.client,
        OBJECTS,
        seed=seed,
        config=SceneConfig(layout=layout, n_objects=n),  # type: ignore[arg-type]
        physics=trial.physics,
    )
    return world, scene, scene.poses(world.client)  # type: ignore[attr-defined]


@pytest.mark.parametrize("layout", ["pile", "packed"])
def test_a_seeded_scene_is_identical_twice(layout: str) -> None:
    poses = []
    for _ in range(2):
        world, scene, pose = _built(layout, seed=7)
        poses.append((pose, [o.obj.name for o in scene.objects]))  # type: ignore[attr-defined]
        world.close()
    assert poses[0][1] == poses[1][1] and len(poses[0][1]) >= 2
    assert np.array_equal(poses[0][0], poses[1][0])
    world, _, other = _built(layout, seed=8)
    world.close()
    assert other.shape != poses[0][0].shape or not np.allclose(other, poses[0][0])


def test_packed_objects_do_not_overlap_and_stand_upright() -> None:
    world, scene, poses = _built("packed", seed=3, n=4)
    try:
        bodies = scene.body_ids()  # type: ignore[attr-defined]
        assert len(bodies) >= 3
        for a, b in itertools.combinations(bodies, 2):
            # No contact, and nothing within 1 mm (the placement keeps a gap).
            assert world.client.getClosestPoints(a, b, 0.001) == ()
        # Upright: the resting frame's z axis still points up (wxyz, a turn about z only).
        _, x, y, _ = poses[:, 3:7].T
        assert np.all(1.0 - 2.0 * (x**2 + y**2) > 0.99)
    finally:
        world.close()


def test_a_pile_settles_on_the_table() -> None:
    from grasp_studio.rotations import wxyz_to_matrix

    world, scene, poses = _built("pile", seed=5, n=4)
    try:
        client = world.client
        lowest = []
        for item, pose in zip(scene.objects, poses, strict=True):  # type: ignore[attr-defined]
            linear, angular = client.getBaseVelocity(item.body.body_id)
            assert np.linalg.norm(linear) < 0.01 and np.linalg.norm(angular) < 0.1
            vertices = item.obj.mesh.vertices @ wxyz_to_matrix(pose[3:7]).T + pose[:3]
            # On the table (a few mm of contact softness), below where it was dropped from.
            assert vertices[:, 2].min() > -0.004
            assert vertices[:, 2].max() < SceneConfig().drop_height
            lowest.append(vertices[:, 2].min())
        # Some object rests on the table itself, not every one on another.
        assert min(lowest) < 0.004
    finally:
        world.close()


def _box_surface(centre: tuple[float, float, float], half: float, n: int = 1500) -> np.ndarray:
    """Points on the five visible faces of a cube standing on the table (no bottom)."""
    rng = np.random.default_rng(int(1000 * centre[0]) % 97)
    points = rng.uniform(-half, half, (n, 3))
    face = rng.integers(0, 5, n)
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    axis[face == 4] = 2
    sign[face == 4] = 1.0
    points[np.arange(n), axis] = sign * half
    return points + np.array(centre) + np.array([0.0, 0.0, half])


def _seen_from(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """A camera per point, in front of its face (as the cameras that see a face stand)."""
    return points + 0.3 * normals + np.array([0.0, 0.0, 0.2])


def _cube_normals(
    points: np.ndarray, centre: tuple[float, float, float], half: float
) -> np.ndarray:
    """Outward normals of :func:`_box_surface`'s points: the axis they lie furthest along."""
    offset = points - (np.array(centre) + np.array([0.0, 0.0, half]))
    axis = np.argmax(np.abs(offset), axis=1)
    normals = np.zeros_like(points)
    normals[np.arange(len(points)), axis] = np.sign(offset[np.arange(len(points)), axis])
    return normals


@pytest.mark.parametrize("method", ["regions", "convex", "voxels", "dbscan"])
def test_clustering_splits_two_objects_and_keeps_one_whole(method: str) -> None:
    from grasp_studio.voxelize import sample_mesh_surface

    config = SegmentationConfig(method=method)  # type: ignore[arg-type]
    table = np.column_stack(
        [np.random.default_rng(0).uniform(-0.14, 0.14, (2000, 2)), np.zeros(2000)]
    )
    one = _box_surface((-0.05, 0.0, 0.0), 0.025)
    two = _box_surface((0.04, 0.0, 0.0), 0.025)  # 4 cm between their facing sides
    points = np.concatenate([table, one, two])
    normals = np.concatenate(
        [
            np.tile([0.0, 0.0, 1.0], (2000, 1)),
            _cube_normals(one, (-0.05, 0.0, 0.0), 0.025),
            _cube_normals(two, (0.04, 0.0, 0.0), 0.025),
        ]
    )
    seg = segment_scene(points, table_z=0.0, config=config, viewpoints=_seen_from(points, normals))
    assert seg.n_segments == 2
    assert np.all(seg.labels[:2000] == -1)  # the table is removed
    first, second = seg.labels[2000:3500], seg.labels[3500:]
    # Each cube is one segment (its lowest points, within the margin of the table, go with it).
    for cube in (first, second):
        assert len(set(cube[cube >= 0])) == 1 and (cube >= 0).mean() > 0.9
    assert first.max() != second.max()
    # One object alone, a mug with its handle: one segment. "regions" may part the handle and
    # the inside floor, which meet the body in concave creases, as LCCP does; the body stays.
    mesh = OBJECTS[0].mesh
    assert mesh is not None
    mug, faces = sample_mesh_surface(mesh, n_points=4000, seed=0)
    eyes = _seen_from(mug, np.asarray(mesh.face_normals)[faces])
    alone = segment_scene(mug, table_z=-0.01, config=config, viewpoints=eyes)
    if method == "regions":
        assert alone.n_segments <= 3 and (alone.labels == 0).mean() > 0.85
    else:
        assert alone.n_segments == 1 and (alone.labels == 0).mean() > 0.98


def test_true_segmentation_reads_the_ids() -> None:
    points = np.concatenate([_box_surface((-0.05, 0, 0), 0.02), _box_surface((0.05, 0, 0), 0.02)])
    ids = np.repeat([7, 3], 1500)
    seg = segments_from_ids(points, ids, table_z=-0.01)
    assert seg.n_segments == 2 and set(seg.labels) == {0, 1}


def test_a_grasp_whose_fingers_hit_a_neighbour_is_rejected_with_its_reason() -> None:
    points, labels = OBJECTS[0].sample_points(3000, seed=1)
    assert labels is not None
    every = PlannerConfig(check_every_candidate=True)  # as rounds plan: the next grasps known
    plan = plan_grasp(points, points[labels], table_z=0.0, gripper=FRANKA_LIKE, config=every)
    grasp = plan.grasp
    # A neighbour standing where the left finger closes in: a small blob around the pad.
    finger = FRANKA_LIKE.boxes(grasp.width)[1]
    centre = grasp.position + grasp.rotation() @ np.asarray(finger.centre)
    blob = centre + np.random.default_rng(0).normal(0.0, 0.003, (200, 3))
    obstacles = obstacle_points(blob, 0.004)
    reason, _ = scene_reason(grasp, obstacles, table_z=0.0, gripper=FRANKA_LIKE)
    assert reason == FINGERS_HIT_NEIGHBOUR
    choice = choose_clear_of_scene(plan, obstacles, config=SceneCheckConfig())
    assert choice.rejected[0][:2] == (plan.chosen_candidate, plan.chosen_path)
    assert choice.rejected[0][2] == FINGERS_HIT_NEIGHBOUR
    assert choice.grasp is not None and (choice.candidate, choice.path) != (
        plan.chosen_candidate,
        plan.chosen_path,
    )
    # The grasp kept clears the neighbour; with nothing around, the planner's own choice.
    assert scene_reason(choice.grasp, obstacles, table_z=0.0, gripper=FRANKA_LIKE)[0] is None
    free = choose_clear_of_scene(plan, np.zeros((0, 3)))
    assert free.rejected == [] and (free.candidate, free.path) == (
        plan.chosen_candidate,
        plan.chosen_path,
    )


@pytest.fixture(scope="module")
def predictor():  # type: ignore[no-untyped-def]
    from grasp_studio.predict import Predictor

    return Predictor.from_checkpoint(RESUNET_CHECKPOINT)


def test_a_round_of_two_objects_runs_end_to_end(predictor) -> None:  # type: ignore[no-untyped-def]
    config = ClutterConfig(scene=SceneConfig(layout="packed", n_objects=2))
    result = run_round(OBJECTS[:2], predictor, seed=1, config=config)
    assert result.n_objects == 2 and result.end in ROUND_ENDS
    assert result.attempts or result.end == "no_grasp"
    successes = sum(a.success for a in result.attempts)
    assert result.n_removed == successes
    for attempt in result.attempts:
        assert attempt.success == (attempt.failure_mode is None)
        assert attempt.failure_mode is None or attempt.failure_mode in FAILURE_MODES
        assert attempt.decision.timings["decision_ms"] > 0.0
        assert attempt.decision.why
    if result.end == "cleared":
        assert result.n_removed + result.n_pushed_off == 2
    replay = result.replay
    assert replay is not None and replay.object_poses.shape == (len(replay), 2, 7)
    assert len(replay.attempt_starts()) == len(result.attempts)
    # A successful grasp takes its object out: NaN poses at the end of the replay.
    assert int(np.isnan(replay.object_poses[-1, :, 0]).sum()) >= result.n_removed
    json.dumps(result.to_dict())


def test_clutter_command_streams_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "grasp_studio",
        "clutter",
        "--objects",
        "generated:1",
        "--layout",
        "packed",
        "--objects-per-scene",
        "2",
        "--scenes",
        "1",
        "--out",
        str(out),
        "--json",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    first = subprocess.run(command, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    summary = json.loads(first.stdout.strip().splitlines()[-1])
    for key in ("grasp_success_rate", "declutter_rate", "n_scenes", "n_attempts", "failure_modes"):
        assert key in summary
    assert summary["n_scenes"] == 1 and summary["median_decision_ms"] is not None
    assert len((out / "trials.jsonl").read_text().splitlines()) == 1
    # Resumed: the round is in the log, nothing runs again, the same figures come out.
    again = subprocess.run(
        [*command, "--resume"], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    assert again.returncode == 0, again.stderr
    resumed = json.loads(again.stdout.strip().splitlines()[-1])
    assert resumed["grasp_success_rate"] == summary["grasp_success_rate"]
    assert len((out / "trials.jsonl").read_text().splitlines()) == 1
    # Other settings are refused on resume, with one error line.
    other = subprocess.run(
        [*command, "--resume", "--planner", "paper"], capture_output=True, text=True, env=env
    )
    assert other.returncode == 2 and other.stderr.startswith("error: --resume")
