"""The studio's state classes, driven directly (no server, no browser)."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import Grasp
from grasp_studio.objects import generate_object, load_labels
from grasp_studio.simulation import Replay, degrade_points
from grasp_studio.studio.colors import histogram_image, score_range
from grasp_studio.studio.drawing import fan_length, fan_lines, gripper_parts
from grasp_studio.studio.jobs import compute_pipeline, grasp_in_placement
from grasp_studio.studio.label_state import LabelState
from grasp_studio.studio.network_registry import CachingPredictor, NetworkRegistry
from grasp_studio.studio.replay_cursor import ReplayCursor
from grasp_studio.studio.runner import LatestOnlyRunner
from grasp_studio.studio.selection import (
    CameraView,
    StrokeSelector,
    project_points,
)
from grasp_studio.studio.session import (
    PipelineRequest,
    StudioSession,
    perturb_points,
    transfer_labels,
)

REPO = Path(__file__).resolve().parents[1]
RESUNET = REPO / "checkpoints" / "resunet.safetensors"


def sphere_points(n: int = 4000, radius: float = 0.05, seed: int = 0) -> np.ndarray:
    """Points on a sphere centred at (0, 0, radius)."""
    direction = np.random.default_rng(seed).normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return direction * radius + np.array([0.0, 0.0, radius])


# --- selection --------------------------------------------------------------------------


def test_projection_centre_and_axes() -> None:
    view = CameraView.looking_at(np.array([0.0, -1.0, 0.0]), np.zeros(3), width=640, height=480)
    uv, depth = project_points(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.1]]), view)
    assert np.allclose(uv[0], (0.5, 0.5))
    assert depth[0] == pytest.approx(1.0)
    assert uv[1, 0] > 0.5  # +x is to the right for a camera on -y looking at +y
    assert uv[2, 1] < 0.5  # +z (up) is towards the top of the screen


def test_occlusion_keeps_only_the_near_hemisphere() -> None:
    points = sphere_points(20_000)
    eye = np.array([0.0, -0.5, 0.05])
    view = CameraView.looking_at(eye, np.array([0.0, 0.0, 0.05]))
    aware = StrokeSelector.from_view(points, view, occlusion_aware=True)
    through = StrokeSelector.from_view(points, view, occlusion_aware=False)
    hit_aware = aware.brush((0.5, 0.5), 40)
    hit_through = through.brush((0.5, 0.5), 40)
    # Through the whole sphere: front and back caps; visible only: the front cap.
    assert len(hit_through) > 1.6 * len(hit_aware) > 0
    assert (points[hit_aware, 1] < 0).all()
    assert (points[hit_through, 1] > 0).any()
    # Nearly all of the front half counts as visible, almost none of the back half.
    front = points[:, 1] < -0.02
    back = points[:, 1] > 0.02
    assert aware.selectable[front].mean() > 0.9
    assert aware.selectable[back].mean() < 0.05


def test_brush_segment_and_box() -> None:
    points = sphere_points(5000)
    view = CameraView.looking_at(np.array([0.0, -0.5, 0.05]), np.array([0.0, 0.0, 0.05]))
    selector = StrokeSelector.from_view(points, view)
    start, end = (0.45, 0.5), (0.55, 0.5)
    swept = set(selector.segment(start, end, 10))
    assert set(selector.brush(start, 10)) <= swept and set(selector.brush(end, 10)) <= swept
    assert len(swept) > len(selector.brush(start, 10))
    boxed = selector.box((0.6, 0.6), (0.4, 0.4))  # corners in any order
    pixels = selector.pixels[boxed]
    assert len(boxed) > 0 and (pixels >= 0.4 * np.array([800, 600]) - 1e-9).all()
    assert len(selector.box((0.0, 0.0), (0.01, 0.01))) == 0


# --- labels -----------------------------------------------------------------------------


def test_stroke_undo_redo() -> None:
    labels = LabelState(np.zeros(10, dtype=bool))
    labels.begin_stroke()
    labels.paint(np.array([1, 2]), True)
    labels.paint(np.array([2, 3]), True)  # one stroke, several updates
    labels.end_stroke()
    labels.apply(np.array([3, 4]), False)
    assert labels.labels.nonzero()[0].tolist() == [1, 2]
    assert labels.undo() is not None
    assert labels.labels.nonzero()[0].tolist() == [1, 2, 3]
    assert labels.undo() is not None
    assert not labels.labels.any()
    assert labels.undo() is None and labels.can_redo
    labels.redo()
    assert labels.labels.nonzero()[0].tolist() == [1, 2, 3]
    labels.invert()
    assert labels.labels.nonzero()[0].tolist() == [0, 4, 5, 6, 7, 8, 9]
    assert not labels.can_redo  # a new stroke drops the redo branch
    labels.undo()
    assert labels.labels.nonzero()[0].tolist() == [1, 2, 3]


def test_stroke_that_changes_nothing_is_not_an_undo_step() -> None:
    labels = LabelState(np.ones(5, dtype=bool))
    assert labels.apply(np.array([0, 1]), True) is None
    assert not labels.can_undo and not labels.dirty


def test_replace_checks_the_shape() -> None:
    with pytest.raises(GraspStudioError, match="shape"):
        LabelState(np.zeros(4, dtype=bool)).replace(np.zeros(5, dtype=bool))


# --- session: sampling, saving, loading -------------------------------------------------


@pytest.fixture
def mug_session(tmp_path: Path) -> StudioSession:
    session = StudioSession(labels_dir=tmp_path / "labels", point_count=4000)
    session.set_object(generate_object("mug", 0))
    return session


def test_perturbation_matches_the_simulator_knobs() -> None:
    points = sphere_points(3000)
    ours, source = perturb_points(points, density=0.6, noise_voxels=0.5, seed=4)
    theirs = degrade_points(points, density=0.6, noise=0.5, rng=np.random.default_rng(4))
    assert np.allclose(ours, theirs)
    assert len(source) == 1800 and np.all(np.diff(source) > 0)
    clean, _ = perturb_points(points, density=0.6, noise_voxels=0.0, seed=4)
    assert np.allclose(clean, points[source])
    with pytest.raises(GraspStudioError):
        perturb_points(points, density=0.0, noise_voxels=0.0)


def test_labels_follow_their_points_through_density(mug_session: StudioSession) -> None:
    session = mug_session
    assert session.labels.labels.any()  # the generated mug's handle is labelled
    session.set_sampling(density=0.5)
    assert len(session.input_points) == 2000
    assert np.array_equal(session.input_labels, session.labels.labels[session.source_index])


def test_save_keeps_a_backup_and_load_round_trips(mug_session: StudioSession) -> None:
    session = mug_session
    path, backup = session.save_labels()
    assert backup is None and path.parent == session.labels_dir  # generated: no object folder
    first = path.read_bytes()
    session.labels.apply(np.arange(100), True)
    path, backup = session.save_labels()
    assert backup is not None and backup.read_bytes() == first
    saved = load_labels(path)
    assert np.array_equal(saved.labels, session.labels.labels)
    assert not list(path.parent.glob("*.tmp"))
    session.labels.apply(np.arange(len(session.labels)), False)
    session.load_labels(path)
    assert np.array_equal(session.labels.labels, saved.labels)
    assert session.labels.undo() is not None  # loading was one undo step
    assert not session.labels.labels.any()


def test_label_names_cannot_escape(mug_session: StudioSession) -> None:
    for name in ("../evil", "a/b", "..", "x\\y", ".hidden"):
        with pytest.raises(GraspStudioError):
            mug_session.label_path(name)
    name = mug_session.require_object().name
    assert mug_session.label_path("alice").name == f"{name}-alice.labels.npz"


def test_protected_folder_saves_to_the_labels_dir(tmp_path: Path) -> None:
    folder = tmp_path / "objects"
    folder.mkdir()
    mesh_path = folder / "mug.obj"
    generate_object("mug", 1).mesh.export(mesh_path)
    from grasp_studio.objects import load_object

    free = StudioSession(labels_dir=tmp_path / "labels", point_count=3000)
    free.set_object(load_object(mesh_path), mesh_path)
    assert free.label_path() == folder / "mug.labels.npz"
    protected = StudioSession(
        labels_dir=tmp_path / "labels", point_count=3000, read_only_dirs=(folder,)
    )
    protected.set_object(load_object(mesh_path), mesh_path)
    path, _ = protected.save_labels()
    assert path == tmp_path / "labels" / "mug.labels.npz"
    assert not (folder / "mug.labels.npz").exists()


def test_read_only_check_uses_writability(tmp_path: Path, monkeypatch) -> None:
    folder = tmp_path / "objects"
    folder.mkdir()
    mesh_path = folder / "mug.obj"
    generate_object("mug", 1).mesh.export(mesh_path)
    from grasp_studio.objects import load_object
    from grasp_studio.studio import session as session_module

    session = StudioSession(labels_dir=tmp_path / "labels", point_count=3000)
    session.set_object(load_object(mesh_path), mesh_path)
    monkeypatch.setattr(session_module, "writable_folder", lambda path: path != folder)
    path, _ = session.save_labels()
    assert path == tmp_path / "labels" / "mug.labels.npz"
    # Reopening the object finds the labels in the labels folder.
    session.labels.apply(np.arange(len(session.labels)), True)
    session.save_labels()
    again = StudioSession(labels_dir=tmp_path / "labels", point_count=3000)
    again.set_object(load_object(mesh_path), mesh_path)
    assert again.labels.labels.all()


def test_autosave_only_when_changed_and_restorable(mug_session: StudioSession) -> None:
    session = mug_session
    assert session.autosave() is None and session.newer_autosave() is None
    session.labels.apply(np.arange(len(session.labels)), True)
    path = session.autosave()
    assert path is not None and path.is_file() and path != session.label_path()
    assert session.autosave() is None
    # Reopening the object: the unsaved work is offered back.
    session.set_object(session.require_object())
    assert not session.labels.labels.all() and session.newer_autosave() == path
    session.load_labels(session.newer_autosave())
    assert session.labels.labels.all()
    time.sleep(0.01)  # a later save makes the autosave stale
    session.save_labels()
    assert session.newer_autosave() is None


def test_download_bytes_are_a_label_file(mug_session: StudioSession, tmp_path: Path) -> None:
    target = tmp_path / "down.labels.npz"
    target.write_bytes(mug_session.labels_file_bytes())
    assert np.array_equal(load_labels(target).labels, mug_session.labels.labels)


def test_export_dataset_layout(mug_session: StudioSession, tmp_path: Path) -> None:
    from grasp_studio.dataset import load_dataset

    models, labels = mug_session.export_dataset(tmp_path / "export")
    dataset = load_dataset(tmp_path / "export")
    assert models.name == "mug_point_cloud_models.npy" and labels.is_file()
    assert dataset.graspable.any() and (dataset.graspable <= dataset.occupancy).all()


def test_transfer_labels_and_iou() -> None:
    points = sphere_points(500)
    labels = points[:, 0] > 0
    assert np.array_equal(transfer_labels(points, labels, points + 1e-6), labels)


def test_agreement_is_the_iou_of_painted_and_predicted_voxels(
    mug_session: StudioSession,
) -> None:
    from types import SimpleNamespace

    from grasp_studio.voxelize import voxelize_points

    session = mug_session
    grid = voxelize_points(session.input_points)
    session.labels.apply(np.arange(len(session.labels)), False)
    session.result = SimpleNamespace(grid=grid, graspable_voxels=np.zeros((32,) * 3, bool))
    assert session.agreement() is None  # nothing painted, nothing predicted
    session.labels.apply(np.flatnonzero(session.base_points[:, 2] > 0.06), True)
    painted = session.painted_voxels()
    assert painted.any()
    session.result.graspable_voxels = painted
    assert session.agreement() == pytest.approx(1.0)
    extra = np.argwhere(grid.occupancy & ~painted)[: int(painted.sum())]
    doubled = painted.copy()
    doubled[tuple(extra.T)] = True
    session.result.graspable_voxels = doubled
    assert session.agreement() == pytest.approx(0.5)


# --- workers, networks, replay ----------------------------------------------------------


def test_latest_only_runner_skips_superseded_jobs() -> None:
    done: list[int] = []
    gate = threading.Event()
    with ThreadPoolExecutor(max_workers=2) as executor:
        runner = LatestOnlyRunner(executor)

        def job(k: int) -> int:
            if k == 0:
                gate.wait(5)
            return k

        for k in range(5):
            runner.submit(lambda k=k: job(k), done.append, lambda error: None)
        assert runner.busy
        gate.set()
        assert runner.wait_idle(5)
    assert done == [0, 4]


def test_latest_only_runner_reports_errors() -> None:
    errors: list[Exception] = []
    with ThreadPoolExecutor(max_workers=1) as executor:
        runner = LatestOnlyRunner(executor)
        runner.submit(lambda: 1 / 0, lambda result: None, errors.append)
        assert runner.wait_idle(5)
    assert isinstance(errors[0], ZeroDivisionError)


def test_latest_only_runner_survives_a_failing_callback() -> None:
    done: list[int] = []
    errors: list[Exception] = []

    def draw(result: int) -> None:
        if result == 0:
            raise RuntimeError("drawing failed")
        done.append(result)

    with ThreadPoolExecutor(max_workers=1) as executor:
        runner = LatestOnlyRunner(executor)
        runner.submit(lambda: 0, draw, errors.append)
        assert runner.wait_idle(5)  # not stuck as busy
        runner.submit(lambda: 1, draw, errors.append)
        assert runner.wait_idle(5)
    assert done == [1]  # the next submission ran
    assert [str(error) for error in errors] == ["drawing failed"]  # reported, not lost


def test_latest_only_runner_survives_a_failing_error_handler(capsys) -> None:
    def report(error: Exception) -> None:
        raise RuntimeError("reporting failed")

    done: list[int] = []
    with ThreadPoolExecutor(max_workers=1) as executor:
        runner = LatestOnlyRunner(executor)
        runner.submit(lambda: 1 / 0, done.append, report)
        assert runner.wait_idle(5)
        runner.submit(lambda: 2, done.append, report)
        assert runner.wait_idle(5)
    assert done == [2]
    assert "reporting failed" in capsys.readouterr().err  # kept on the console


def test_registry_lists_only_existing_checkpoints(tmp_path: Path) -> None:
    registry = NetworkRegistry.from_folder(tmp_path)
    assert registry.available() == []
    with pytest.raises(GraspStudioError, match="does not exist"):
        registry.get("U-Net")
    with pytest.raises(GraspStudioError, match="unknown network"):
        registry.get("nope")
    (tmp_path / "unet.safetensors").write_bytes(b"not a checkpoint")
    assert registry.available() == ["U-Net"]
    with pytest.raises(GraspStudioError):
        registry.get("U-Net")


def test_caching_predictor_runs_the_network_once_per_grid() -> None:
    if not RESUNET.is_file():
        pytest.skip("no trained checkpoint")
    predictor = NetworkRegistry({"Res-U-Net": RESUNET}).get("Res-U-Net")
    assert isinstance(predictor, CachingPredictor)
    grid = np.zeros((32, 32, 32), dtype=bool)
    grid[10:20, 10:20, 0:25] = True
    first = predictor.predict(grid)
    assert not predictor.last_answer_cached()
    second = predictor.predict(grid.copy())
    assert second is first and predictor.misses == 1 and predictor.hits == 1
    assert predictor.last_answer_cached()
    # Another thread has asked nothing yet: this thread's hit is not reported to it.
    seen_elsewhere: list[bool] = []
    worker = threading.Thread(target=lambda: seen_elsewhere.append(predictor.last_answer_cached()))
    worker.start()
    worker.join()
    assert seen_elsewhere == [False]
    assert first.shape == (32, 32, 32) and np.isfinite(first).all()


def test_planning_on_painted_labels_plans_once(monkeypatch: pytest.MonkeyPatch) -> None:
    if not RESUNET.is_file():
        pytest.skip("no trained checkpoint")
    import grasp_studio.planner.on_labels as on_labels

    plans: list[int] = []
    plan_grasp = on_labels.plan_grasp

    def counted(*args: object, **kwargs: object) -> object:
        plans.append(1)
        return plan_grasp(*args, **kwargs)

    monkeypatch.setattr(on_labels, "plan_grasp", counted)
    points, labels = generate_object("mug", 0).sample_points(6000, seed=0)
    assert labels is not None
    request = PipelineRequest(1, points, "Res-U-Net", 0.5, 0, 0, plan_labels=labels)
    registry = NetworkRegistry({"Res-U-Net": RESUNET})
    result = compute_pipeline(request, registry, 0.0)
    assert len(plans) == 1 and result.graspable_source == "labels"
    assert result.plan is not None and result.timings["plan_ms"] > 0
    assert result.network_probabilities.shape == (32, 32, 32)  # the prediction still shown
    # Without painted labels: planned once on the prediction.
    plans.clear()
    compute_pipeline(PipelineRequest(2, points, "Res-U-Net", 0.5, 0, 0), registry, 0.0)
    assert len(plans) == 1


def make_replay(frames: int = 31) -> Replay:
    times = np.linspace(0.0, 3.0, frames)
    gripper = np.zeros((frames, 7))
    gripper[:, 3] = 1.0
    gripper[:, 2] = np.linspace(0.3, 0.1, frames)
    gripper[:5] = np.nan  # before the gripper appears
    objects = np.zeros((frames, 7))
    objects[:, 3] = 1.0
    return Replay(
        times=times,
        gripper_poses=gripper,
        finger_openings=np.full(frames, 0.08),
        object_poses=objects,
        object_name="mug",
        object_source="generated:mug:0",
        table_z=0.0,
        phases=[("settle", 0.0), ("approach", 0.5), ("lift", 2.0)],
    )


def test_replay_cursor_plays_scrubs_and_stops() -> None:
    cursor = ReplayCursor(make_replay())
    assert cursor.gripper_pose() is None and cursor.phase() == "settle"
    assert not cursor.advance(1.0)  # paused
    cursor.play()
    assert cursor.advance(1.0) and cursor.frame == 10
    assert cursor.phase() == "approach" and cursor.gripper_pose() is not None
    cursor.speed = 0.01
    before = cursor.frame
    cursor.advance(0.03)  # slower than one frame per tick still moves
    assert cursor.frame == before + 1
    cursor.speed = 10.0
    cursor.advance(5.0)
    assert cursor.frame == cursor.n_frames - 1 and not cursor.playing
    cursor.play()  # at the end: starts over
    assert cursor.frame == 0 and cursor.playing
    cursor.seek_frame(1000)
    assert cursor.frame == cursor.n_frames - 1


def test_grasp_in_placement_moves_with_the_object() -> None:
    grasp = Grasp.from_directions(
        np.array([0.05, 0.0, 0.02]), np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]), 0.04
    )
    moved = grasp_in_placement(grasp, {"x": 0.1, "y": -0.05, "yaw": np.pi / 2}, 0.0)
    assert np.allclose(moved.position, [0.1, 0.0, 0.02])
    assert np.allclose(moved.closing, [-1.0, 0.0, 0.0])
    assert np.allclose(moved.approach, grasp.approach)


# --- drawing helpers ---------------------------------------------------------------------


def test_fan_lines_fitted_top_faint_and_removed() -> None:
    directions = np.random.default_rng(0).normal(size=(8, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    scores = np.array([5.0, 1.0, 4.0, 0.5, 3.0, 2.0, 0.1, 0.2])
    table_ok = np.array([True] * 6 + [False] * 2)
    feasible = np.array([True, True, False, True, True, True, True, True])
    target = np.array([0.0, 0.0, 0.05])
    lines = fan_lines(
        target, directions, scores, table_ok, feasible, length=0.03, top=2, score_range=(0, 5)
    )
    # Top: the two lowest scores among feasible, table-kept paths (3 and 1), best first.
    assert np.allclose(lines.top[:, 0], target - 0.03 * directions[[3, 1]])
    assert lines.faint.shape == (4, 2, 3) and lines.removed.shape == (2, 2, 3)
    assert np.allclose(np.linalg.norm(lines.faint[:, 0] - lines.faint[:, 1], axis=1), 0.03)
    assert np.allclose(lines.faint[:, 1], target)
    assert lines.faint_colors.astype(int).sum() > lines.top_colors.astype(int).sum() * 2
    assert score_range(np.r_[np.arange(100.0), 1e9])[1] < 1e3  # an outlier is clipped
    # Drawn length: half the object, never longer than the planner's approach distance.
    mug = np.random.default_rng(1).uniform(0.0, 0.1, size=(100, 3))
    assert fan_length(mug, 0.15) == pytest.approx(0.5 * np.ptp(mug, axis=0).max())
    assert fan_length(mug * 10, 0.15) == 0.15


def test_histogram_and_gripper_parts() -> None:
    image = histogram_image(np.array([0.1, 0.1, 0.9]), value_range=(0.0, 1.0), bins=4)
    assert image.shape == (72, 256, 3) and (image != 255).any()
    assert (histogram_image(np.zeros(0), value_range=(0, 1)) == 255).all()
    parts = gripper_parts(0.06)
    left, right = parts["finger_left"][1], parts["finger_right"][1]
    assert left[1] - right[1] == pytest.approx(0.06 + 0.01)  # pads 6 cm apart
    assert parts["palm"][1][2] < left[2] < 0
