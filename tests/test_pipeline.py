"""The chain points → voxelize → predict → plan, and the ``plan`` / ``bench`` commands."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest
import trimesh

from grasp_studio.cli import main
from grasp_studio.errors import GraspStudioError
from grasp_studio.pipeline import (
    BEST_GUESS_FLOOR,
    PipelineConfig,
    run_pipeline,
    select_graspable_voxels,
)
from grasp_studio.planner import GraspPlan, PlannerConfig
from grasp_studio.resources import checkpoints_dir, sample_objects_dir
from grasp_studio.voxelize import sample_mesh_surface, voxelize_points

CHECKPOINT = checkpoints_dir() / "resunet.safetensors"
SAMPLE_MUG = sample_objects_dir() / "mug-0000.obj"
needs_checkpoint = pytest.mark.skipif(not CHECKPOINT.is_file(), reason="no trained checkpoint")


@dataclass
class HandlePredictor:
    """Marks the voxels of points with x above a cut as graspable (a known answer)."""

    cut: float
    points: np.ndarray
    architecture: str = "test"
    probability: float = 0.9

    def predict(self, occupancy: np.ndarray) -> np.ndarray:
        grid = voxelize_points(self.points)
        probabilities = np.zeros(occupancy.shape, dtype=np.float32)
        flat = probabilities.reshape(-1)
        flat[grid.point_index[self.points[:, 0] > self.cut]] = self.probability
        return probabilities


@pytest.fixture(scope="module")
def mug_points() -> np.ndarray:
    body = trimesh.creation.cylinder(radius=0.04, height=0.10, sections=48)
    body.apply_translation([0, 0, 0.05])
    handle = trimesh.creation.torus(major_radius=0.03, minor_radius=0.007)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.045, 0, 0.05])
    points, _ = sample_mesh_surface(trimesh.util.concatenate([body, handle]), n_points=8000)
    return points


def test_pipeline_hands_the_predicted_part_to_the_planner(mug_points) -> None:
    predictor = HandlePredictor(cut=0.05, points=mug_points)
    # All points to the network: the exact hand-off (a subset blurs the cut by a voxel).
    # No cleaning either: these are the points the planner must see.
    result = run_pipeline(
        mug_points, predictor, table_z=0.0, config=PipelineConfig(network_points=0, denoise=None)
    )  # type: ignore[arg-type]
    assert result.error is None and result.plan is not None
    for timings in (result.timings, result.cpu_timings):
        assert set(timings) == {"denoise_ms", "voxelize_ms", "predict_ms", "plan_ms", "total_ms"}
        assert timings["total_ms"] >= timings["plan_ms"] > 0
    # Graspable points are the points in predicted, occupied voxels: here all with x > cut,
    # plus the few others sharing their voxels.
    chosen = result.graspable_points
    assert (mug_points[:, 0] > 0.05).sum() <= len(chosen) < (mug_points[:, 0] > 0.04).sum()
    assert chosen[:, 0].min() > 0.05 - result.grid.transform.voxel_size * 1.8
    np.testing.assert_array_equal(result.plan.graspable_points, chosen)
    assert result.grasp is not None and result.grasp.position[0] > 0.04
    json.dumps(result.summary())


def test_network_sees_a_dataset_density_subset(mug_points) -> None:
    seen: list[np.ndarray] = []

    class Recording(HandlePredictor):
        def predict(self, occupancy: np.ndarray) -> np.ndarray:
            seen.append(occupancy)
            return super().predict(occupancy)

    predictor = Recording(cut=0.05, points=mug_points)
    result = run_pipeline(mug_points, predictor, table_z=0.0)  # type: ignore[arg-type]
    assert np.array_equal(seen[-1], result.network_grid.occupancy)
    assert len(result.network_grid.point_index) == 2048 < len(mug_points)
    assert result.network_grid.occupancy.sum() < result.grid.occupancy.sum()
    assert result.summary()["n_network_voxels"] == int(result.network_grid.occupancy.sum())
    whole = run_pipeline(
        mug_points, predictor, table_z=0.0, config=PipelineConfig(network_points=0)
    )  # type: ignore[arg-type]
    assert np.array_equal(whole.network_grid.occupancy, whole.grid.occupancy)


LEARNED_ONLY = PlannerConfig(graspable="learned")


def test_pipeline_reports_planning_failure_instead_of_raising(mug_points) -> None:
    nothing = HandlePredictor(cut=1.0, points=mug_points)
    result = run_pipeline(
        mug_points, nothing, table_z=0.0, config=PipelineConfig(planner=LEARNED_ONLY)
    )  # type: ignore[arg-type]
    assert result.plan is None and result.grasp is None
    assert result.error is not None and result.error.reason == "no_graspable"
    assert result.summary()["error"]["reason"] == "no_graspable"


def test_best_guess_when_nothing_reaches_the_threshold() -> None:
    occupancy = np.zeros((4, 4, 4), dtype=bool)
    occupancy[0] = True
    probabilities = np.zeros((4, 4, 4), dtype=np.float32)
    probabilities[0, 0, :] = [0.3, 0.2, 0.1, 0.05]
    probabilities[3, 3, 3] = 0.95  # empty voxel: never graspable, never the maximum
    selected, cut = select_graspable_voxels(probabilities, occupancy, threshold=0.5)
    assert cut == pytest.approx(0.15)  # half the highest occupied probability
    assert np.argwhere(selected).tolist() == [[0, 0, 0], [0, 0, 1]]
    probabilities[0, 0, 1] = 0.6  # one voxel reaches the threshold: no guessing
    selected, cut = select_graspable_voxels(probabilities, occupancy, threshold=0.5)
    assert cut == 0.5 and np.argwhere(selected).tolist() == [[0, 0, 1]]
    faint = np.where(occupancy, BEST_GUESS_FLOOR / 2, 0.0)
    assert not select_graspable_voxels(faint, occupancy, threshold=0.5)[0].any()
    off = select_graspable_voxels(
        probabilities * 0.5, occupancy, threshold=0.5, best_guess_fraction=0
    )
    assert not off[0].any() and off[1] == 0.5
    with pytest.raises(GraspStudioError, match="fraction"):
        select_graspable_voxels(probabilities, occupancy, threshold=0.5, best_guess_fraction=2)


def test_pipeline_plans_on_a_best_guess_and_says_so(mug_points) -> None:
    unsure = HandlePredictor(cut=0.05, points=mug_points, probability=0.3)
    result = run_pipeline(mug_points, unsure, table_z=0.0, config=PipelineConfig(network_points=0))  # type: ignore[arg-type]
    assert result.best_guess and result.cut == pytest.approx(0.15)
    assert result.plan is not None and result.grasp.position[0] > 0.04  # still the handle
    assert result.summary()["best_guess"] is True
    strict = run_pipeline(
        mug_points,
        unsure,  # type: ignore[arg-type]
        table_z=0.0,
        config=PipelineConfig(planner=LEARNED_ONLY, best_guess_fraction=0.0),
    )
    assert strict.error is not None and strict.error.reason == "no_graspable"
    assert not strict.best_guess


def test_pipeline_rejects_bad_input(mug_points) -> None:
    predictor = HandlePredictor(cut=0.05, points=mug_points)
    with pytest.raises(GraspStudioError):
        run_pipeline(np.full((5, 3), np.nan), predictor, table_z=0.0)  # type: ignore[arg-type]
    with pytest.raises(GraspStudioError):
        run_pipeline(mug_points, predictor, table_z=0.0, config=PipelineConfig(threshold=1.5))  # type: ignore[arg-type]


@needs_checkpoint
def test_pipeline_with_the_trained_network(mug_points) -> None:
    from grasp_studio.predict import Predictor

    predictor = Predictor.from_checkpoint(CHECKPOINT, device="cpu")
    result = run_pipeline(mug_points, predictor, table_z=0.0)
    assert result.probabilities.shape == (32, 32, 32)
    assert not (result.graspable_voxels & ~result.grid.occupancy).any()
    assert (result.plan is None) != (result.error is None)


# -------------------------------------------------------------------------------- commands


@needs_checkpoint
@pytest.mark.skipif(not SAMPLE_MUG.is_file(), reason="no sample objects")
def test_plan_command_on_a_sample_object(tmp_path, capsys) -> None:
    out = tmp_path / "plan.npz"
    main(
        [
            "plan",
            str(SAMPLE_MUG),
            "--json",
            "--method",
            "paper",
            "--n-points",
            "8000",
            "--out",
            str(out),
        ]
    )
    report = json.loads(capsys.readouterr().out)
    stages = {"denoise_ms", "voxelize_ms", "predict_ms", "plan_ms", "total_ms"}
    assert set(report["timings"]) == stages
    plan = GraspPlan.from_npz(out)
    np.testing.assert_allclose(report["plan"]["grasp"]["position"], plan.grasp.position)
    main(["plan", str(SAMPLE_MUG), "--method", "paper", "--n-points", "8000"])
    text = capsys.readouterr().out
    assert "approach" in text and "time (ms)" in text


def test_plan_command_error_exits(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as missing:
        main(["plan", str(tmp_path / "missing.obj")])
    assert missing.value.code == 2
    broken = tmp_path / "broken.npy"
    np.save(broken, np.full((100, 3), np.nan))
    with pytest.raises(SystemExit) as nan_points:
        main(["plan", str(broken)])
    assert nan_points.value.code == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 2 and all(line.startswith("error: ") for line in errors)


@needs_checkpoint
@pytest.mark.skipif(not SAMPLE_MUG.is_file(), reason="no sample objects")
def test_plan_command_with_nothing_graspable_exits_cleanly(monkeypatch, capsys) -> None:
    from grasp_studio.predict import Predictor

    monkeypatch.setattr(Predictor, "predict", lambda self, grid: np.zeros(grid.shape, np.float32))
    with pytest.raises(SystemExit) as caught:
        main(["plan", str(SAMPLE_MUG), "--n-points", "4000", "--graspable", "learned"])
    assert caught.value.code == 2
    assert "no graspable" in capsys.readouterr().err


@needs_checkpoint
def test_bench_json_reports_medians(tmp_path, capsys) -> None:
    checkpoints = tmp_path / "checkpoints"
    checkpoints.mkdir()
    (checkpoints / "resunet.safetensors").symlink_to(CHECKPOINT)
    objects = tmp_path / "objects"
    objects.mkdir()
    trimesh.creation.box(extents=(0.1, 0.03, 0.02)).export(objects / "knife-0000.obj")
    main(
        [
            "bench",
            "--json",
            "--checkpoints",
            str(checkpoints),
            "--objects",
            str(objects),
            "--repeats",
            "1",
            "--warmup",
            "0",
            "--n-points",
            "3000",
        ]
    )
    report = json.loads(capsys.readouterr().out)
    for key in ("voxelize_ms", "predict_ms", "plan_ms", "total_ms"):
        assert report[key] > 0 and report["per_network"]["resunet"][key] == report[key]
        assert report["cpu_ms"][key] == report["per_network_cpu_ms"]["resunet"][key]
    assert report["paper_ms"]["total_ms"] == 1600.0
    assert report["objects"] == ["knife-0000"]
    assert report["precision"] == "fp32" and isinstance(report["cpu"]["model"], str)
    assert {"amx", "avx512_bf16", "native_bf16"} <= set(report["cpu"])


def test_no_learned_part_falls_back_to_geometry_and_says_so(mug_points) -> None:
    nothing = HandlePredictor(cut=1.0, points=mug_points)
    result = run_pipeline(mug_points, nothing, table_z=0.0)  # type: ignore[arg-type]
    assert result.plan is not None and result.graspable_source == "fallback"
    assert result.learned_error is not None and result.learned_error.reason == "no_graspable"
    assert not result.learned_voxels.any() and result.graspable_voxels.any()
    summary = result.summary()
    assert summary["graspable_source"] == "fallback"
    assert summary["learned_error"]["reason"] == "no_graspable"
    # The paper's planner plans on the learned part only, as the paper does.
    paper = run_pipeline(
        mug_points,
        nothing,
        table_z=0.0,
        config=PipelineConfig(planner=PlannerConfig(method="paper")),
    )  # type: ignore[arg-type]
    assert paper.error is not None and paper.graspable_source == "learned"


def test_geometry_only_ignores_the_network(mug_points) -> None:
    handle = HandlePredictor(cut=0.05, points=mug_points)
    geometry = run_pipeline(
        mug_points,
        handle,  # type: ignore[arg-type]
        table_z=0.0,
        config=PipelineConfig(planner=PlannerConfig(graspable="geometry")),
    )
    assert geometry.plan is not None and geometry.graspable_source == "geometry"
    assert not np.array_equal(geometry.graspable_voxels, geometry.learned_voxels)
