"""The studio's viser wiring in-process: a real ViserServer on a free port, synthetic clients.

Client-originated events are replaced by direct calls of the thin view methods the callbacks
forward to (the real browser path is covered by tests/test_browser_studio.py).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from viser._gui_handles import UploadedFile

from grasp_studio.checkpoints import CheckpointInfo, save_checkpoint
from grasp_studio.networks import build_network
from grasp_studio.objects import GraspObject, generate_object
from grasp_studio.planner import GRIPPER_HITS_TABLE, START_BELOW_TABLE
from grasp_studio.simulation import FAILURE_MODES, Replay
from grasp_studio.studio import plan_view, playback
from grasp_studio.studio.label_state import backups
from grasp_studio.studio.network_registry import NetworkRegistry
from grasp_studio.studio.selection import project_points
from grasp_studio.studio.server import Studio, StudioConfig
from grasp_studio.studio.view import ClientView
from tests.studio_client import front_camera, offline_client

REPO = Path(__file__).resolve().parents[1]


def make_checkpoint(path: Path, architecture: str, seed: int) -> Path:
    """A small untrained network: enough to exercise the wiring, fast on a CPU."""
    torch.manual_seed(seed)
    model = build_network(architecture, base_width=4, levels=2)
    return save_checkpoint(path, model, CheckpointInfo(architecture, base_width=4, levels=2))


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    folder = tmp_path_factory.mktemp("studio")
    registry = NetworkRegistry(
        {
            "Res-U-Net": make_checkpoint(folder / "resunet.safetensors", "resunet", 0),
            "U-Net": make_checkpoint(folder / "unet.safetensors", "unet", 1),
            "Encoder-decoder": folder / "missing.safetensors",
        }
    )
    config = StudioConfig(
        objects_dir=folder / "objects",
        checkpoint_dir=folder,
        labels_dir=folder / "labels",
        port=0,
        point_count=6000,
    )
    studio = Studio(config, registry=registry)
    yield studio
    studio.stop()


@pytest.fixture
def view(studio: Studio) -> Iterator[ClientView]:
    client_id = max(studio.views, default=100) + 1
    view = ClientView(studio, offline_client(studio.server, client_id))
    studio.views[client_id] = view
    view.start()
    assert view.wait_applied(view.session.generation)
    yield view
    view.close()
    studio.views.pop(client_id, None)


def test_binds_localhost_by_default(studio: Studio) -> None:
    assert StudioConfig(objects_dir=Path("."), checkpoint_dir=Path(".")).host == "127.0.0.1"
    assert studio.server.get_host() == "127.0.0.1"
    assert studio.url.startswith("http://127.0.0.1:") and studio.server.get_port() > 0


def test_first_object_is_drawn_with_its_labels(view: ClientView) -> None:
    session = view.session
    assert session.object is not None and session.object.category == "mug"
    points = view.client.scene.get_handle_by_name("/object/points")
    assert points is not None and len(points.points) == len(session.input_points)
    graspable = (points.colors == np.array([232, 112, 42])).all(axis=1)
    assert np.array_equal(graspable, session.input_labels)
    assert session.result is not None and session.result.probabilities.shape == (32, 32, 32)
    assert "predict" in view.gui.timings.content


def test_tabs_have_their_own_sessions(studio: Studio, view: ClientView) -> None:
    other = ClientView(studio, offline_client(studio.server, 900))
    other.start()
    try:
        other.select_entry(studio.catalogue[2])
        assert other.session.object is not view.session.object
        assert view.session.object.category == "mug"
        assert other.client.scene.get_handle_by_name("/object/points") is not (
            view.client.scene.get_handle_by_name("/object/points")
        )
    finally:
        other.close()


def test_brush_stroke_paints_recolours_and_undoes(view: ClientView) -> None:
    session = view.session
    camera = front_camera()
    before = session.labels.labels.copy()
    view.gui.brush_class.value = "Graspable"
    # Aim at the middle of the mug body (not graspable in the generated labels).
    body = session.input_points[~session.input_labels].mean(axis=0)
    uv, _ = project_points(body[None], camera)
    start = tuple(uv[0])
    view.painter.brush_event("start", start, start, view=camera)
    view.painter.brush_event("update", start, (start[0] + 0.05, start[1]))
    view.painter.brush_event("end", start, (start[0] + 0.05, start[1]))
    painted = session.labels.labels & ~before
    assert painted.sum() > 20
    # Only the side facing the camera (y < centre) is painted.
    assert (session.base_points[painted, 1] < body[1] + 0.01).all()
    colors = view.client.scene.get_handle_by_name("/object/points").colors
    assert (colors[np.isin(session.source_index, np.flatnonzero(painted))] == [232, 112, 42]).all()
    view.painter.undo()
    assert np.array_equal(session.labels.labels, before)
    view.painter.redo()
    assert session.labels.labels.sum() == before.sum() + painted.sum()


def test_erase_binding_and_box_select(view: ClientView) -> None:
    session = view.session
    camera = front_camera()
    view.gui.brush_class.value = "Graspable"
    view.painter.box_select(camera, (0.0, 0.0), (1.0, 1.0))
    visible = session.labels.labels.copy()
    assert 0.2 < visible.mean() < 0.8  # everything facing the camera, nothing behind
    view.painter.brush_event("start", (0.5, 0.5), (0.5, 0.5), view=camera, value=False)
    view.painter.brush_event("end", (0.5, 0.5), (0.5, 0.5))
    assert session.labels.labels.sum() < visible.sum()
    view.painter.clear()
    assert not session.labels.labels.any()
    view.gui.invert.value = True  # a GUI button, as the browser would press it
    assert session.labels.labels.all()


def test_threshold_replans_from_the_cache(studio: Studio, view: ClientView) -> None:
    predictor = studio.registry.get(view.session.network)
    misses = predictor.misses
    view.gui.threshold.value = 0.3
    assert view.wait_applied(view.session.generation)
    assert view.session.result.threshold == pytest.approx(0.3)
    assert predictor.misses == misses  # the same grid: the network did not run again
    assert view.session.result.prediction_cached
    assert "(cached)" in view.gui.timings.content


def test_network_switch_updates_the_overlay(view: ClientView) -> None:
    view.gui.threshold.value = 0.5
    assert view.wait_applied(view.session.generation)
    first = view.session.result
    view.gui.network.value = "U-Net"
    assert view.wait_applied(view.session.generation)
    second = view.session.result
    assert first.architecture == "resunet" and second.architecture == "unet"
    assert not np.allclose(first.probabilities, second.probabilities)
    view.gui.network.value = "Res-U-Net"
    assert view.wait_applied(view.session.generation)


def test_missing_network_is_reported_not_fatal(view: ClientView) -> None:
    assert "Encoder-decoder" not in view.gui.network.options
    view.set_network("Encoder-decoder")
    assert "No checkpoint" in view.gui.plan_info.content
    view.set_network("Res-U-Net")
    assert view.wait_applied(view.session.generation)


def test_plan_from_labels_draws_fan_axis_and_gripper(view: ClientView) -> None:
    view.gui.plan_from.value = "Painted labels"
    assert view.wait_applied(view.session.generation)
    plan = view.session.result.plan
    assert plan is not None and plan.n_candidates >= 1
    scene = view.client.scene
    table_ok = ~np.isin(plan.reasons, (START_BELOW_TABLE, GRIPPER_HITS_TABLE))

    def drawn(part: str) -> int:
        handles = [scene.get_handle_by_name(f"/plan/fans/{c}/{part}") for c in range(m)]
        return sum(len(h.points) for h in handles if h is not None)

    m = plan.n_candidates
    assert drawn("top") + drawn("faint") == int(table_ok.sum())  # every path the table left
    assert drawn("removed") == int((~table_ok).sum())
    assert scene.get_handle_by_name("/plan/fans/0/removed").visible is False  # hidden by default
    assert drawn("best") == int((plan.best_paths >= 0).sum())
    assert len(scene.get_handle_by_name("/plan/axis").points) == m + 1
    assert scene.get_handle_by_name("/grasp/gripper/palm") is not None
    view.gui.show_removed.value = True
    assert scene.get_handle_by_name("/plan/fans/0/removed").visible is True
    assert not view.gui.busy.visible
    view.gui.show_removed.value = False
    assert f"m = {plan.n_candidates} cluster" in view.gui.plan_info.content
    # A label change re-plans by itself.
    generation = view.session.generation
    view.painter.clear()
    assert view.session.generation == generation + 1
    assert view.wait_applied(view.session.generation)
    assert view.session.result.plan is None and "No grasp" in view.gui.plan_info.content
    view.gui.plan_from.value = "Predicted voxels"
    assert view.wait_applied(view.session.generation)


def test_plan_view_is_readable(view: ClientView) -> None:
    """Fans fitted to the object, the best few paths bold, the rest faint, one toggle each."""
    view.gui.plan_from.value = "Painted labels"
    view.gui.clusters.value = 2
    assert view.wait_applied(view.session.generation)
    plan, scene = view.session.result.plan, view.client.scene
    assert plan.n_candidates == 2
    extent = float(np.ptp(view.session.input_points, axis=0).max())
    for c in range(2):
        top = scene.get_handle_by_name(f"/plan/fans/{c}/top")
        faint = scene.get_handle_by_name(f"/plan/fans/{c}/faint")
        for lines in (top, faint):
            lengths = np.linalg.norm(lines.points[:, 0] - lines.points[:, 1], axis=1)
            assert lengths.max() <= 0.6 * extent < plan.gripper.approach_distance
            assert np.allclose(lines.points[:, 1], plan.centroids[c], atol=1e-3)
        # The top paths are the lowest-scored ones that passed every check.
        feasible = np.flatnonzero(plan.feasible[c])
        assert 1 <= len(top.points) <= plan_view.TOP_PATHS
        best = np.sort(plan.scores[c, feasible])[: len(top.points)]
        starts = (
            plan.centroids[c]
            - np.linalg.norm(top.points[0, 0] - top.points[0, 1]) * plan.approach_directions
        )
        drawn = [np.argmin(np.linalg.norm(starts - p, axis=1)) for p in top.points[:, 0]]
        assert np.allclose(np.sort(plan.scores[c, drawn]), best)
        assert faint.colors.astype(float).mean() > top.colors.astype(float).mean() + 60
    # One checkbox per fan; unticking hides that fan only, and survives a re-plan.
    assert [t.label for t in view.plan_view.fan_toggles] == [
        f"Fan {c}" + (" (chosen)" if c == plan.chosen_candidate else "") for c in range(2)
    ]
    view.plan_view.fan_toggles[1].value = False
    assert scene.get_handle_by_name("/plan/fans/1").visible is False
    assert scene.get_handle_by_name("/plan/fans/0").visible is True
    view.gui.threshold.value = 0.4
    assert view.wait_applied(view.session.generation)
    assert scene.get_handle_by_name("/plan/fans/1").visible is False
    view.plan_view.fan_toggles[1].value = True
    assert scene.get_handle_by_name("/plan/fans/1").visible is True
    # A display toggle changes visibility, it does not draw the plan again.
    fan = scene.get_handle_by_name("/plan/fans/0/faint")
    view.gui.show_fan.value = False
    assert scene.get_handle_by_name("/plan/fans").visible is False
    assert scene.get_handle_by_name("/plan/fans/0/faint") is fan
    view.gui.show_fan.value = True
    view.gui.threshold.value = 0.5
    view.gui.clusters.value = 0
    view.gui.plan_from.value = "Predicted voxels"
    assert view.wait_applied(view.session.generation)


def test_unchanged_prediction_is_not_sent_again(view: ClientView) -> None:
    view.gui.plan_from.value = "Painted labels"
    assert view.wait_applied(view.session.generation)
    voxels = view.client.scene.get_handle_by_name("/pred/voxels")
    view.gui.clusters.value = 2  # the same prediction, another plan
    assert view.wait_applied(view.session.generation)
    assert view.client.scene.get_handle_by_name("/pred/voxels") is voxels
    view.gui.clusters.value = 0
    view.gui.plan_from.value = "Predicted voxels"
    assert view.wait_applied(view.session.generation)


def test_default_view_frames_the_object_and_its_fans(view: ClientView) -> None:
    """The camera a tab opens with sees the whole object, and every drawn path."""
    from grasp_studio.studio.selection import CameraView

    view.gui.plan_from.value = "Painted labels"
    view.select_entry(view.studio.catalogue[0])  # frames the camera anew
    assert view.wait_applied(view.session.generation)
    camera = CameraView.from_viser(view.client.camera)
    scene = view.client.scene
    paths = [
        scene.get_handle_by_name(f"/plan/fans/{c}/{part}").points.reshape(-1, 3)
        for c in range(view.session.result.plan.n_candidates)
        for part in ("top", "faint")
    ]
    for points in (view.session.input_points, *paths):
        uv, depth = project_points(points, camera)
        assert (depth > 0).all() and (uv >= 0.0).all() and (uv <= 1.0).all()
    view.gui.plan_from.value = "Predicted voxels"
    assert view.wait_applied(view.session.generation)


def test_density_and_noise_resample(view: ClientView) -> None:
    view.gui.density.value = 0.5
    assert view.wait_applied(view.session.generation)
    assert len(view.session.input_points) == 3000
    # The chain plans on the cloud after cleaning, which may drop a few outliers.
    assert 0.9 * 3000 < len(view.session.result.points) <= 3000
    view.gui.noise.value = 0.6
    assert view.wait_applied(view.session.generation)
    offset = view.session.input_points - view.session.base_points[view.session.source_index]
    assert 0.0 < np.abs(offset).mean() < 0.01
    view.gui.density.value = 1.0
    view.gui.noise.value = 0.0
    assert view.wait_applied(view.session.generation)


def upload(view: ClientView, name: str, content: bytes) -> None:
    """What viser's on_upload hands the callback."""
    event = SimpleNamespace(target=SimpleNamespace(value=UploadedFile(name, content)))
    view.guard_upload(view.upload_object, event, "Upload refused")


def test_bad_uploads_are_refused_with_a_reason(view: ClientView, monkeypatch) -> None:
    messages: list[str] = []
    monkeypatch.setattr(view, "notify", lambda title, body, **_: messages.append(body))
    current = view.session.object
    upload(view, "broken.obj", b"v 1 2\nf 1 2 3 garbage\n")
    upload(view, "notes.exe", b"MZ")
    upload(view, "empty.ply", b"")
    # Hostile files the readers refuse (faces naming missing vertices, an unknown PCD type):
    # a reason, not "internal error", and nothing kept in uploads/.
    header = "ply\nformat ascii 1.0\nelement vertex 3\n" + "property float {}\n" * 3
    ply = header.format("x", "y", "z") + (
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n"
    )
    upload(view, "lying-faces.ply", ply.encode())
    pcd = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F Q\nCOUNT 1 1 1\nPOINTS 1\nDATA ascii\n0 0 0\n"
    upload(view, "odd-type.pcd", pcd.encode())
    assert len(messages) == 5 and all(messages)
    assert "unsupported format" in messages[1]
    assert "vertices the file does not have" in messages[3] and "TYPE Q" in messages[4]
    assert not any("internal error" in m for m in messages)
    uploads = view.studio.uploads_dir
    assert not uploads.exists() or not [*uploads.glob("lying-faces*"), *uploads.glob("odd*")]
    assert view.session.object is current  # still the old object, studio still up


def test_upload_a_mesh(view: ClientView, tmp_path: Path) -> None:
    path = tmp_path / "my knife.obj"
    generate_object("knife", 3).mesh.export(path)
    upload(view, path.name, path.read_bytes())
    assert view.session.object.name == "my_knife"
    assert view.gui.object.value == "my knife.obj".replace(" ", "_")  # the dropdown follows
    assert "my_knife.obj" in view.gui.object.options
    first = view.session.object_path
    assert first.parent == view.studio.uploads_dir
    assert first.is_relative_to(view.studio.labels_dir)  # --labels-dir X: nothing outside X
    assert view.wait_applied(view.session.generation)
    upload(view, path.name, path.read_bytes())  # the same file: the same copy
    assert view.session.object_path == first
    generate_object("knife", 4).mesh.export(path)
    upload(view, path.name, path.read_bytes())  # another file, same name: kept apart
    assert view.session.object_path == first.with_name("my_knife-1.obj")
    assert view.gui.object.value == "my_knife-1.obj"
    view.gui.object.value = "my_knife.obj"  # picking the earlier upload opens it again
    assert view.session.object_path == first
    assert view.wait_applied(view.session.generation)


def test_save_labels_names_backups_and_refusals(view: ClientView, monkeypatch) -> None:
    messages: list[tuple[str, str]] = []
    monkeypatch.setattr(view, "notify", lambda title, body, **_: messages.append((title, body)))
    view.gui.label_name.value = "../escape"
    view.gui.save.value = True  # the button: refused with a notification, nothing written
    assert messages[-1][0] == "Save failed" and "not allowed" in messages[-1][1]
    view.gui.label_name.value = "alice"
    view.gui.save.value = True
    path = view.session.label_path("alice")
    assert path.is_file() and messages[-1][0] == "Labels saved"
    view.painter.clear()
    view.gui.save.value = True
    assert len(backups(path)) == 1  # the previous version, kept
    view.painter.undo()
    assert view.session.labels.labels.any()
    view.session.load_labels(path)  # the cleared version
    assert not view.session.labels.labels.any()


def test_run_grasp_replays_a_moving_gripper(view: ClientView) -> None:
    view.gui.plan_from.value = "Painted labels"
    assert view.wait_applied(view.session.generation)
    assert view.session.result.plan is not None
    view.gui.run.value = True
    assert view.playback.runner.wait_idle(120)
    cursor = view.session.replay
    assert cursor is not None and cursor.n_frames > 10
    trial = view.session.trial
    replay = trial.replay
    assert cursor.replay is replay and replay.object_name == view.session.object.name
    assert replay.outcome == {"success": trial.success, "failure_mode": trial.failure_mode}
    # The panel states this trial's own outcome and length.
    if trial.success:
        expected = "**Success** · "
    else:
        assert trial.failure_mode in FAILURE_MODES
        expected = f"**Failure** — {trial.failure_mode} · "
    assert view.gui.outcome.content.startswith(f"{expected}{len(replay)} frames")
    with view.lock:
        cursor.playing = False  # hold the playback thread
    frame = view.playback.nodes["gripper"]["frame"]
    visible = np.flatnonzero(np.isfinite(replay.gripper_poses).all(axis=1))
    view.playback.seek(visible[0])
    first = np.array(frame.position)
    view.playback.seek(visible[-1])
    last = np.array(frame.position)
    assert np.linalg.norm(last - first) > 0.02
    assert view.gui.timeline.value == visible[-1]
    # The replayed object follows the recorded poses; a held object was lifted.
    held = view.playback.nodes["object"]
    assert np.allclose(held.position, replay.object_poses[visible[-1], :3], atol=1e-6)
    if trial.success:
        assert np.ptp(replay.object_poses[:, 2]) > 0.05  # the lift is 10 cm
    assert view.session.trial_outcomes == [trial.success]
    view.gui.plan_from.value = "Predicted voxels"
    assert view.wait_applied(view.session.generation)


def still_replay(obj: GraspObject, n: int = 20) -> Replay:
    """A replay of ``n`` frames in which nothing moves."""
    poses = np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (n, 1))
    return Replay(
        times=np.linspace(0.0, 1.0, n),
        gripper_poses=poses,
        finger_openings=np.full(n, 0.08),
        object_poses=poses.copy(),
        object_name=obj.name,
        object_source=obj.source,
        table_z=0.0,
    )


def test_switching_objects_drops_a_running_trial(view: ClientView, monkeypatch) -> None:
    """A trial of the previous object is neither replayed on the new one nor counted."""
    started, release = threading.Event(), threading.Event()

    def slow_trial(obj: GraspObject, predictor: object, **_: object) -> SimpleNamespace:
        started.set()
        assert release.wait(30)
        return SimpleNamespace(
            object_name=obj.name, success=True, failure_mode=None, replay=still_replay(obj)
        )

    monkeypatch.setattr(playback, "run_grasp_trial", slow_trial)
    first = view.session.object
    with view.lock:
        view.playback.run_trials(1)
    assert started.wait(30)
    with view.lock:
        view.select_entry(view.studio.catalogue[1])
    assert view.session.object is not first
    release.set()
    assert view.playback.runner.wait_idle(30)
    assert view.session.trial is None and view.session.replay is None
    assert view.session.trial_outcomes == []
    assert view.client.scene.get_handle_by_name("/replay/object") is None
    assert not view.gui.run.disabled and not view.gui.trial_progress.visible
    # A trial of the new object is replayed as usual.
    with view.lock:
        view.playback.run_trials(1)
    assert view.playback.runner.wait_idle(30)
    assert view.session.trial.object_name == view.session.object.name
    assert view.session.trial_outcomes == [True]
    assert view.wait_applied(view.session.generation)


def test_dropped_grasps_are_drawn_behind_their_checkbox(view: ClientView) -> None:
    import dataclasses

    from grasp_studio.planner import FINGERS_HIT_VOXELS

    result = view.session.result
    plan = result.plan
    assert plan is not None
    # The plan as if the clearance check had dropped two grasps of the chosen candidate.
    c = plan.chosen_candidate
    checked = np.flatnonzero(np.isfinite(plan.depths[c]))[:2]
    reasons = plan.reasons.copy()
    reasons[c, checked] = FINGERS_HIT_VOXELS
    dropped = np.stack([np.full(len(checked), c), checked], axis=1)
    view.session.result = dataclasses.replace(
        result,
        plan=dataclasses.replace(
            plan, paths=dataclasses.replace(plan.paths, reasons=reasons), dropped=dropped
        ),
    )
    view.plan_view.draw()
    scene = view.client.scene
    assert len(scene.get_handle_by_name("/plan/dropped/paths").points) == len(checked)
    assert scene.get_handle_by_name(f"/plan/dropped/gripper_{len(checked) - 1}/palm") is not None
    assert scene.get_handle_by_name("/plan/dropped").visible is False  # hidden by default
    assert f"Dropped {len(checked)} grasp(s)" in view.gui.plan_info.content
    assert f"fingers_hit_voxels {len(checked)}" in view.gui.plan_info.content
    view.gui.show_dropped.value = True
    assert scene.get_handle_by_name("/plan/dropped").visible is True
    view.gui.show_dropped.value = False
    assert scene.get_handle_by_name("/plan/dropped").visible is False
