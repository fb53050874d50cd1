"""PyBullet trials: gripper, scene, perception, failure modes, replays, CLI and backends."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from grasp_studio.grasp import Grasp
from grasp_studio.objects import GraspObject, generate_object
from grasp_studio.planner import PlannerConfig
from grasp_studio.simulation import (
    FAILURE_MODES,
    BatchConfig,
    Replay,
    ReplayError,
    TrialConfig,
    degrade_points,
    run_trial,
)
from grasp_studio.simulation.gripper import GripperControl
from grasp_studio.simulation.scene import (
    PhysicsConfig,
    SceneError,
    add_object,
    mesh_hash,
    solid_voxels,
    vhacd_collision_model,
    voxel_collision_model,
)
from grasp_studio.simulation.trial import object_placement
from tests.conftest import ConstantPredictor

REPO_ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = REPO_ROOT / "checkpoints" / "resunet.safetensors"
CENTRED = TrialConfig(placement_radius=0.0)
DOWN = np.array([0.0, 0.0, -1.0])
ALONG_Y = np.array([0.0, 1.0, 0.0])


def box_object(width: float, height: float = 0.06, name: str = "box") -> GraspObject:
    """A box standing on z = 0 in its resting frame."""
    mesh = trimesh.creation.box([width, width, height])
    mesh.apply_translation([0.0, 0.0, height / 2])
    return GraspObject(
        name=name,
        category="box",
        mesh=mesh,
        points=None,
        face_labels=None,
        point_labels=None,
        size=max(width, height),
        source="test",
    )


def top_grasp(x: float, y: float, z: float, width: float = 0.08) -> Grasp:
    return Grasp.from_directions(np.array([x, y, z]), DOWN, ALONG_Y, width)


def handle_grasp(mug: GraspObject, placement: dict[str, float]) -> Grasp:
    """A side grasp of the generated mug's handle (the handle is the +x part), in world frame."""
    handle = mug.mesh.triangles_center[np.asarray(mug.part_names) == "handle"]
    outer_x = handle[:, 0].max()
    middle_z = (handle[:, 2].min() + handle[:, 2].max()) / 2
    local = Grasp.from_directions(
        np.array([outer_x - 0.015, 0.0, middle_z]), np.array([-1.0, 0.0, 0.0]), ALONG_Y, 0.04
    )
    rotation = Rotation.from_euler("z", placement["yaw"]).as_matrix()
    shift = np.array([placement["x"], placement["y"], 0.0])
    return Grasp(
        rotation @ local.position + shift,
        rotation @ local.approach,
        rotation @ local.closing,
        local.width,
    )


@pytest.fixture(scope="module")
def box_trial():
    return run_trial(box_object(0.04), None, seed=0, config=CENTRED, grasp=top_grasp(0, 0, 0.05))


def test_collision_model_keeps_the_mug_handle_hole_and_cup_open() -> None:
    mug = generate_object("mug", 0)
    pitch = mug.size / 64
    occupied, origin = solid_voxels(mug.mesh, pitch)
    handle = mug.mesh.triangles_center[np.asarray(mug.part_names) == "handle"]
    hole_centre = np.array(
        [
            (handle[:, 0].min() + handle[:, 0].max()) / 2,
            0.0,
            (handle[:, 2].min() + handle[:, 2].max()) / 2,
        ]
    )
    cup_inside = np.array([-0.015, 0.0, 0.6 * mug.mesh.bounds[1, 2]])
    for point in (hole_centre, cup_inside):
        i, j, k = np.floor((point - origin) / pitch).astype(int)
        assert not occupied[i, j, k], f"{point} should be free space"
    model = voxel_collision_model(mug.mesh)
    low = model.box_centres - model.box_half_extents
    high = model.box_centres + model.box_half_extents
    assert np.allclose(low.min(axis=0), mug.mesh.bounds[0], atol=2 * model.pitch)
    assert np.allclose(high.max(axis=0), mug.mesh.bounds[1], atol=2 * model.pitch)


def test_gripper_closes_on_and_lifts_a_box_of_known_size(box_trial) -> None:
    replay = box_trial.replay
    assert box_trial.success, box_trial.message
    assert box_trial.failure_mode is None
    assert 0.036 < replay.finger_openings[-1] < 0.048  # a 4 cm box between the pads
    assert replay.object_poses[-1, 2] > 0.9 * CENTRED.lift_height
    assert [name for name, _ in replay.phases] == [
        "settle",
        "approach",
        "close",
        "lift",
        "hold",
        "shake",
        "judge",
    ]


def test_gripper_misses_an_object_too_wide_for_it() -> None:
    result = run_trial(box_object(0.12), None, seed=0, config=CENTRED, grasp=top_grasp(0, 0, 0.05))
    assert not result.success
    assert result.failure_mode == "collision_on_approach"


def test_the_table_is_never_grasped() -> None:
    obj = box_object(0.04)
    just_above = run_trial(obj, None, seed=0, config=CENTRED, grasp=top_grasp(0.15, 0, 0.002))
    into_table = run_trial(obj, None, seed=0, config=CENTRED, grasp=top_grasp(0.15, 0, -0.005))
    assert just_above.failure_mode == "empty_grasp"
    assert into_table.failure_mode == "collision_on_approach"


def test_yaw_rotated_mug_is_lifted_by_a_given_handle_grasp() -> None:
    mug = generate_object("mug", 1)
    config = TrialConfig(placement_radius=0.05)
    placement = object_placement(3, config)
    assert abs(placement["yaw"]) > 0.3  # the trial really rotates the mug
    result = run_trial(mug, None, seed=3, config=config, grasp=handle_grasp(mug, placement))
    assert result.success, result.message


@pytest.mark.skipif(not CHECKPOINT.is_file(), reason="no trained checkpoint")
def test_yaw_rotated_mug_is_lifted_by_its_handle_end_to_end() -> None:
    from grasp_studio.predict import Predictor

    mug = generate_object("mug", 1)
    result = run_trial(mug, Predictor.from_checkpoint(CHECKPOINT), seed=3, config=TrialConfig())
    assert result.success, result.message
    # The grasp candidate (cluster centroid) lies on the handle, seen in the mug's own frame.
    plan = result.plan_summary
    centroid = np.asarray(plan["candidates"][plan["chosen_candidate"]])
    placement = result.placement
    local = Rotation.from_euler("z", -placement["yaw"]).apply(
        centroid - [placement["x"], placement["y"], 0.0]
    )
    handle = mug.mesh.triangles_center[np.asarray(mug.part_names) == "handle"]
    assert np.all(local > handle.min(axis=0) - 0.01) and np.all(local < handle.max(axis=0) + 0.01)


LEARNED = dataclasses.replace(CENTRED, planner=PlannerConfig(graspable="learned"))


def test_failure_modes_from_constructed_cases() -> None:
    box = box_object(0.04)
    grasp = top_grasp(0, 0, 0.05)
    # A 0.1 kg box needs 2 μ F ≥ m g, F ≥ 0.49 N per pad, to hang still (μ = 1): 0.4 N cannot
    # lift it; 1.2 N holds it at rest but not through the shake's accelerations.
    weak = dataclasses.replace(CENTRED, control=GripperControl(finger_force=0.4))
    loose = dataclasses.replace(CENTRED, control=GripperControl(finger_force=1.2))
    cases = {
        "slipped_during_lift": run_trial(box, None, seed=0, config=weak, grasp=grasp),
        "lost_in_shake": run_trial(box, None, seed=0, config=loose, grasp=grasp),
        "empty_grasp": run_trial(box, None, seed=0, config=CENTRED, grasp=top_grasp(0.15, 0, 0.03)),
        "no_graspable_part": run_trial(box, ConstantPredictor(0.0), seed=0, config=LEARNED),
        # Everything graspable on a box wider than the opening: no path passes the width check.
        "no_feasible_path": run_trial(
            box_object(0.14),
            ConstantPredictor(1.0),
            seed=0,
            config=dataclasses.replace(
                CENTRED, planner=PlannerConfig(method="improved", graspable="learned")
            ),
        ),
    }
    for mode, result in cases.items():
        assert result.failure_mode == mode, (mode, result.failure_mode, result.message)
        assert not result.success
    # network_not_finite: tests/test_broken_network.py.
    assert set(FAILURE_MODES) == {*cases, "collision_on_approach", "network_not_finite"}


def test_an_unsure_network_still_gets_a_best_guess_grasp() -> None:
    box = box_object(0.04)
    unsure = run_trial(box, ConstantPredictor(0.2), seed=0, config=CENTRED)
    assert unsure.best_guess and unsure.failure_mode != "no_graspable_part"
    assert unsure.to_dict()["best_guess"] is True
    strict = dataclasses.replace(LEARNED, best_guess_fraction=0.0)
    refused = run_trial(box, ConstantPredictor(0.2), seed=0, config=strict)
    assert refused.failure_mode == "no_graspable_part" and not refused.best_guess


def test_same_seed_same_trial(box_trial) -> None:
    again = run_trial(box_object(0.04), None, seed=0, config=CENTRED, grasp=top_grasp(0, 0, 0.05))
    np.testing.assert_array_equal(again.replay.object_poses, box_trial.replay.object_poses)
    np.testing.assert_array_equal(again.points, box_trial.points)


def test_replay_round_trip(box_trial, tmp_path: Path) -> None:
    npz, meta = box_trial.replay.save(tmp_path / "replays" / "box-seed0.npz")
    assert npz.name == "box-seed0.npz" and meta.name == "box-seed0.json"
    loaded = Replay.load(tmp_path / "replays" / "box-seed0")
    for name in ("times", "gripper_poses", "finger_openings", "object_poses"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(box_trial.replay, name))
    assert loaded.metadata() == box_trial.replay.metadata()
    assert loaded.outcome == {"success": True, "failure_mode": None}
    assert np.isnan(loaded.gripper_poses[0]).all()  # no gripper while the object settles
    assert loaded.frame_at(1e9) == len(loaded) - 1
    meta.write_text("{broken")
    with pytest.raises(ReplayError):
        Replay.load(npz)


def test_cameras_see_the_object_where_it_is() -> None:
    mug = generate_object("mug", 0)
    result = run_trial(mug, None, seed=5, config=TrialConfig(), grasp=top_grasp(0.3, 0.3, 0.05))
    placement = result.placement
    assert len(result.points) > 500
    centre = result.points.mean(axis=0)
    assert np.hypot(centre[0] - placement["x"], centre[1] - placement["y"]) < 0.04
    assert (
        result.points[:, 2].min() > -0.003
        and result.points[:, 2].max() < mug.mesh.bounds[1, 2] + 0.003
    )


def test_density_and_noise_knobs() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(0.0, 0.32, size=(10_000, 3))  # longest side 0.32 m: 1 voxel = 1 cm
    assert len(degrade_points(points, density=0.5, noise=0.0, rng=rng)) == 5_000
    noisy = degrade_points(points, density=1.0, noise=0.6, rng=np.random.default_rng(1))
    assert np.std(noisy - points) == pytest.approx(0.006, rel=0.05)


@pytest.mark.skipif(not CHECKPOINT.is_file(), reason="no trained checkpoint")
def test_trials_json_schema_on_two_objects(tmp_path: Path) -> None:
    from grasp_studio.cli import main

    folder = tmp_path / "objects"
    folder.mkdir()
    box_object(0.04).mesh.export(folder / "small_box.obj")
    trimesh.creation.cylinder(radius=0.02, height=0.12).export(folder / "rod.obj")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        main(
            [
                "trials",
                "--objects",
                str(folder),
                "--json",
                "--checkpoint",
                str(CHECKPOINT),
                "--perception",
                "complete",
                "--out",
                str(tmp_path / "out"),
            ]
        )
    summary = json.loads(stdout.getvalue())
    assert set(summary) >= {"success_rate", "per_category", "failure_modes", "n_trials"}
    assert summary["n_trials"] == 2 and 0.0 <= summary["success_rate"] <= 1.0
    assert all(set(row) == {"success", "total"} for row in summary["per_category"].values())
    assert sum(row["total"] for row in summary["per_category"].values()) == 2
    assert set(summary["failure_modes"]) == set(FAILURE_MODES)
    assert set(summary["best_guess"]) == {"success", "total"}
    lines = (tmp_path / "out" / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 2 and {json.loads(line)["object_name"] for line in lines} == {
        "small_box",
        "rod",
    }


@pytest.mark.skipif(not CHECKPOINT.is_file(), reason="no trained checkpoint")
def test_ray_and_local_backends_agree(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    import shutil

    from grasp_studio.simulation import BatchConfig, run_trials

    # A private copy: the training job rewrites the shipped checkpoint while tests run.
    checkpoint = Path(shutil.copy(CHECKPOINT, tmp_path / "resunet.safetensors"))
    objects = [generate_object("mug", 0), generate_object("knife", 0)]
    config = TrialConfig(perception="complete", shake=False)
    local = run_trials(objects, checkpoint, config, BatchConfig(seed=7))
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_trials(objects, checkpoint, config, BatchConfig(seed=7, backend="ray"))
    finally:
        ray.shutdown()
    assert [r.seed for r in remote.results] == [r.seed for r in local.results] == [7, 8]
    for a, b in zip(local.results, remote.results, strict=True):
        assert (a.success, a.failure_mode, a.placement) == (b.success, b.failure_mode, b.placement)
        assert (a.grasp is None) == (b.grasp is None)
        if a.grasp is not None:
            np.testing.assert_allclose(a.grasp.position, b.grasp.position)
    assert local.to_dict()["n_trials"] == 2


# --- caches and files ---------------------------------------------------------------------


class FakeVhacdClient:
    """Stand-in for a BulletClient's ``vhacd``: writes ``output_text`` (empty: V-HACD failing)."""

    def __init__(self, output_text: str) -> None:
        self.output_text = output_text
        self.sources: list[str] = []

    def vhacd(self, source: str, output: str, log: str, **_: object) -> None:
        assert Path(source).is_file()
        self.sources.append(source)
        Path(output).write_text(self.output_text)


def test_vhacd_cache_uses_private_inputs_and_refuses_empty_output(tmp_path: Path) -> None:
    mesh = box_object(0.04).mesh
    folder = tmp_path / "vhacd"
    with pytest.raises(SceneError, match="no convex pieces"):
        vhacd_collision_model(mesh, FakeVhacdClient(""), cache_dir=tmp_path)  # type: ignore[arg-type]
    assert list(folder.iterdir()) == []  # no empty cache entry, no leftovers
    client = FakeVhacdClient(trimesh.exchange.obj.export_obj(mesh))
    model = vhacd_collision_model(mesh, client, cache_dir=tmp_path)  # type: ignore[arg-type]
    assert model.hull_file == folder / f"{mesh_hash(mesh)}.obj"
    assert [p.name for p in folder.iterdir()] == [model.hull_file.name]
    model.hull_file.unlink()
    vhacd_collision_model(mesh, client, cache_dir=tmp_path)  # type: ignore[arg-type]
    vhacd_collision_model(mesh, client, cache_dir=tmp_path)  # type: ignore[arg-type]  # cached
    # One source file per call, never a path shared by concurrent processes.
    assert len(client.sources) == len(set(client.sources)) == 2
    assert [p.name for p in folder.iterdir()] == [model.hull_file.name]


def test_box_urdf_cache_key_covers_the_geometry(tmp_path: Path) -> None:
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

    obj = box_object(0.04)
    coarse = voxel_collision_model(obj.mesh, resolution=8, min_pitch=0.0)
    # Same mesh, mass and box count, other boxes (as another resolution or min_pitch gives).
    smaller = dataclasses.replace(coarse, box_half_extents=coarse.box_half_extents * 0.5)
    client = BulletClient(pybullet.DIRECT)
    try:
        for model in (coarse, smaller, coarse):
            add_object(
                client,
                obj.mesh,
                model,
                mass=0.1,
                position=np.zeros(3),
                yaw=0.0,
                physics=PhysicsConfig(),
                cache_dir=tmp_path,
            )
    finally:
        client.disconnect()
    urdfs = list((tmp_path / "collision").glob("*.urdf"))
    assert len(urdfs) == 2  # one file per geometry, reused for the same geometry
    written = sorted(re.findall(r"box size='([^']*)'", u.read_text()) for u in urdfs)
    expected = sorted(
        [" ".join(f"{2 * h:.6f}" for h in half) for half in model.box_half_extents]
        for model in (coarse, smaller)
    )
    assert written == expected


def test_a_corrupt_checkpoint_is_refused_before_any_worker_starts(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from grasp_studio.checkpoints import CheckpointError, CheckpointInfo, save_checkpoint
    from grasp_studio.networks import build_network
    from grasp_studio.simulation import batch, task_pool

    def no_pool(*args: object, **kwargs: object) -> None:
        raise AssertionError("a worker pool was started for a corrupt checkpoint")

    monkeypatch.setattr(task_pool, "ProcessPoolExecutor", no_pool)
    objects = [box_object(0.04)]
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00" * 100)
    with pytest.raises(CheckpointError, match="garbage"):
        batch.run_trials(objects, garbage, batch=BatchConfig(workers=2))
    with pytest.raises(CheckpointError, match="garbage"):  # in this process, as before
        batch.run_trials(objects, garbage)
    # A readable header with truncated weights passes the header check but not the load.
    model = build_network("unet", base_width=4, levels=2)
    good = save_checkpoint(tmp_path / "net.safetensors", model, CheckpointInfo("unet", 4, 2))
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        batch.run_trials(objects, truncated, batch=BatchConfig(workers=2))
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        batch.run_trials(objects, tmp_path / "absent.safetensors", batch=BatchConfig(workers=2))


def test_sweep_plot_is_written_atomically_with_umask_permissions(tmp_path: Path) -> None:
    from grasp_studio.commands.sweep import plot_sweep

    rows: dict[str, list[dict[str, object]]] = {
        "density": [{"value": 1.0, "success_rate": 0.9}, {"value": 0.5, "success_rate": 0.8}],
        "noise": [{"value": 0.0, "success_rate": 0.9}, {"value": 0.9, "success_rate": 0.7}],
    }
    path = tmp_path / "sweep.png"
    previous = os.umask(0o022)
    try:
        plot_sweep(rows, path)
    finally:
        os.umask(previous)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # not mkstemp's 0600
    assert [p.name for p in tmp_path.iterdir()] == ["sweep.png"]


def test_trials_split_takes_the_checkpoint_test_models() -> None:
    from grasp_studio.checkpoints import read_checkpoint_info
    from grasp_studio.commands.batch import ObjectSource
    from grasp_studio.errors import GraspStudioError

    data_zip = Path("/work/shared/data/pc-3d-grasp-ds/pc-3d-grasp-ds-dev.zip")
    checkpoint = Path("checkpoints/resunet.safetensors")
    with pytest.raises(GraspStudioError, match="dataset layout"):
        ObjectSource("generated:1", split="test").load(checkpoint)
    if not data_zip.is_file():
        pytest.skip(f"{data_zip} not present")
    objects = ObjectSource(str(data_zip), split="test").load(checkpoint)
    assert len(objects) == len(read_checkpoint_info(checkpoint).split["test"])
    assert len({o.name for o in objects}) == len(objects)


@pytest.mark.parametrize(
    "shape",
    [
        box_object(0.05, name="box"),
        GraspObject(
            name="cylinder",
            category=None,
            mesh=trimesh.creation.cylinder(radius=0.025, height=0.09, sections=32)
            .copy()
            .apply_translation([0.0, 0.0, 0.045]),
            points=None,
            face_labels=None,
            point_labels=None,
            size=0.09,
            source="test",
        ),
    ],
    ids=lambda shape: shape.name,
)
def test_a_shape_without_a_learned_part_is_grasped_by_the_fallback(shape: GraspObject) -> None:
    result = run_trial(shape, ConstantPredictor(0.0), seed=0, config=CENTRED)
    assert result.success, (result.failure_mode, result.message)
    assert result.graspable_source == "fallback"
    assert result.to_dict()["graspable_source"] == "fallback"
    assert result.pipeline.learned_error.reason == "no_graspable"
