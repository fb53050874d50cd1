"""The Scene tab in-process: a real server, an offline tab, a scene built and a round played."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from grasp_studio.studio.network_registry import NetworkRegistry
from grasp_studio.studio.server import Studio, StudioConfig
from grasp_studio.studio.view import ClientView
from tests.studio_client import offline_client

from .conftest import RESUNET_CHECKPOINT


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    folder = tmp_path_factory.mktemp("scene")
    config = StudioConfig(
        objects_dir=folder / "objects",
        checkpoint_dir=folder,
        labels_dir=folder / "labels",
        port=0,
        point_count=3000,
    )
    studio = Studio(config, registry=NetworkRegistry({"Res-U-Net": RESUNET_CHECKPOINT}))
    yield studio
    studio.stop()


@pytest.fixture
def view(studio: Studio) -> Iterator[ClientView]:
    view = ClientView(studio, offline_client(studio.server, 201))
    studio.views[201] = view
    view.start()
    assert view.wait_applied(view.session.generation, 300)
    yield view
    view.close()
    studio.views.pop(201, None)


def test_scene_tab_builds_a_scene_and_plays_a_round(view: ClientView) -> None:
    panel = view.scene_panel
    g = view.gui
    g.scene_layout.value = "packed"
    g.scene_count.value = 2
    g.scene_seed.value = 1
    panel.build()
    assert panel.runner.wait_idle(300)
    preview = panel.preview
    assert preview is not None and len(preview.objects) == 2
    scene = view.client.scene
    assert scene.get_handle_by_name("/clutter/segments") is not None
    assert "segment" in g.scene_info.content
    if preview.decision.grasp is not None:
        assert scene.get_handle_by_name("/clutter/pick") is not None
        assert preview.decision.why in g.scene_info.content
    # The single object's nodes step aside while the scene is shown.
    assert not scene.get_handle_by_name("/object").visible

    panel.run_clearing()
    assert panel.runner.wait_idle(600)
    result, cursor = panel.result, panel.cursor
    assert result is not None and cursor is not None
    replay = result.replay
    assert g.scene_timeline.max == len(replay) - 1 and not g.scene_play.disabled
    assert len(panel.nodes["objects"]) == result.n_objects == 2
    # Scrub to the end of the first attempt's approach: objects and gripper follow the replay.
    cursor.playing = False
    starts = replay.attempt_starts()
    frame = replay.frame_at(starts[0] + 0.3) if starts else len(replay) // 2
    panel.seek(frame)
    assert cursor.frame == frame and int(g.scene_timeline.value) == frame
    for node, pose in zip(panel.nodes["objects"], replay.object_poses[frame], strict=True):
        if np.isfinite(pose).all():
            assert np.allclose(node.position, pose[:3])
    if starts:
        assert panel.attempt_index() == 0
        assert "grasp 1 of" in g.scene_info.content
        gripper = panel.nodes["gripper"]["frame"]
        assert gripper.visible and np.allclose(gripper.position, replay.gripper_poses[frame, :3])
    # Played to the end: objects taken out are hidden.
    panel.seek(len(replay) - 1)
    hidden = [not node.visible for node in panel.nodes["objects"]]
    assert sum(hidden) >= result.n_removed
    assert f"{result.n_removed} of 2 objects cleared" in g.scene_info.content
