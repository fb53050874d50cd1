"""The studio in a real browser: Playwright driving Debian's headless Chromium (SwiftShader).

One studio and one page for the whole module (starting Chromium and loading the page is the
slow part); the tests run in order: connect and render, paint, switch network, run a grasp,
then a screenshot of the plan. ``GRASP_STUDIO_SCREENSHOT=docs/studio.png python -m pytest
tests/test_browser_studio.py`` writes it as the README's image; without it the screenshot goes
to a temporary folder, so a test run leaves the tree clean.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from grasp_studio.checkpoints import CheckpointInfo, save_checkpoint
from grasp_studio.networks import build_network
from grasp_studio.simulation import FAILURE_MODES
from grasp_studio.studio.colors import NOT_GRASPABLE_COLOR
from grasp_studio.studio.drawing import camera_pose
from grasp_studio.studio.network_registry import NetworkRegistry
from grasp_studio.studio.server import Studio, StudioConfig
from grasp_studio.studio.view import ClientView
from tests.browser import (
    PAGE_TIMEOUT_S,
    canvas_pixels,
    close_toasts,
    paint_stroke,
    press,
    require_chromium,
    studio_page,
    wait_for_node,
    wait_until,
)

pytestmark = pytest.mark.browser

REPO = Path(__file__).resolve().parents[1]
CHECKPOINTS = REPO / "checkpoints"
VIEWPORT = {"width": 1100, "height": 700}


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    if not (CHECKPOINTS / "resunet.safetensors").is_file():
        pytest.skip("no trained checkpoint at checkpoints/resunet.safetensors")
    require_chromium()
    folder = tmp_path_factory.mktemp("browser")
    unet = CHECKPOINTS / "unet.safetensors"
    if not unet.is_file():  # not trained yet: an untrained U-Net still predicts differently
        torch.manual_seed(1)
        model = build_network("unet", base_width=4, levels=2)
        unet = save_checkpoint(
            folder / "unet.safetensors", model, CheckpointInfo("unet", base_width=4, levels=2)
        )
    registry = NetworkRegistry({"Res-U-Net": CHECKPOINTS / "resunet.safetensors", "U-Net": unet})
    config = StudioConfig(
        objects_dir=REPO / "sample_objects",
        checkpoint_dir=CHECKPOINTS,
        labels_dir=folder / "labels",
        port=0,
        point_count=8_000,
    )
    studio = Studio(config, registry=registry)
    yield studio
    studio.stop()


@pytest.fixture(scope="module")
def browser(studio: Studio) -> Iterator[tuple[Any, ClientView]]:
    with studio_page(studio, **VIEWPORT) as (page, view):
        yield page, view


def test_page_connects_and_the_object_renders(browser: tuple[Any, ClientView]) -> None:
    page, view = browser
    wait_for_node(page, "/object/points")
    assert view.session.object is not None and view.session.object.category == "mug"
    assert view.wait_applied(view.session.generation, PAGE_TIMEOUT_S)
    close_toasts(page)
    shown = canvas_pixels(page).astype(np.int32)
    body = np.abs(shown - NOT_GRASPABLE_COLOR.astype(np.int32)).sum(axis=-1) < 70
    assert body.sum() > 300, "too few pixels of the object's (not graspable) points"
    # Hiding the object's mesh and points changes what the page draws.
    view.gui.show_points.value = view.gui.show_mesh.value = False
    changed = np.zeros(0)
    deadline = time.monotonic() + 20
    while changed.sum() < 1000 and time.monotonic() < deadline:
        changed = np.abs(canvas_pixels(page).astype(np.int32) - shown).sum(axis=-1) > 60
    view.gui.show_points.value = view.gui.show_mesh.value = True
    assert changed.sum() >= 1000, f"only {changed.sum()} pixels changed"


def test_brush_stroke_changes_labels_on_the_server(browser: tuple[Any, ClientView]) -> None:
    page, view = browser
    session = view.session
    before = session.labels.labels.copy()
    revision = paint_stroke(page, view)
    wait_until(lambda: session.labels.revision > revision, 60, "the stroke to reach the server")
    painted = session.labels.labels & ~before
    assert painted.sum() > 10
    assert not (before & ~session.labels.labels).any()  # the graspable brush only adds
    # Ctrl+Z in the page undoes the stroke.
    page.keyboard.press("Control+z")
    wait_until(lambda: np.array_equal(session.labels.labels, before), 60, "undo")


def test_network_switch_updates_the_overlay(browser: tuple[Any, ClientView]) -> None:
    page, view = browser
    first = view.session.result
    press(page, "tab", "Predict")
    page.get_by_label("Network").click()
    page.get_by_role("option", name="U-Net", exact=True).click()
    wait_until(lambda: view.session.network == "U-Net", 60, "the network switch")
    assert view.wait_applied(view.session.generation, PAGE_TIMEOUT_S)
    second = view.session.result
    assert first.architecture != second.architecture
    # Two trained networks may agree on every voxel of a mug at 0.5; their outputs still differ.
    assert not np.array_equal(first.network_probabilities, second.network_probabilities)
    if second.graspable_voxels.any():
        wait_for_node(page, "/pred/voxels")
    page.get_by_label("Network").click()
    page.get_by_role("option", name="Res-U-Net", exact=True).click()
    wait_until(lambda: view.session.network == "Res-U-Net", 60, "switching back")
    assert view.wait_applied(view.session.generation, PAGE_TIMEOUT_S)


GRIPPER_POSITION = """() => {
    const node = window.__viserMutable.nodeRefFromName['/replay/gripper'];
    return node ? [node.position.x, node.position.y, node.position.z] : null;
}"""


def test_run_grasp_ends_with_a_moving_replay(browser: tuple[Any, ClientView]) -> None:
    page, view = browser
    if view.session.result.plan is None:  # the network found nothing: plan on the labels
        view.gui.plan_from.value = "Painted labels"
        assert view.wait_applied(view.session.generation, PAGE_TIMEOUT_S)
    assert view.session.result.plan is not None
    view.gui.speed.value = "0.5×"  # more rendered frames per replay second
    press(page, "tab", "Replay")
    press(page, "button", "Run grasp")
    wait_until(lambda: view.session.replay is not None, PAGE_TIMEOUT_S, "the trial")
    # Sample the page until it shows the gripper moving: under load the page can lag behind
    # the server, so stopping when the server's replay ends could miss every update.
    positions: list[list[float]] = []
    moved = 0.0
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and moved <= 0.02:
        position = page.evaluate(GRIPPER_POSITION)
        if position is not None:
            positions.append(position)
            moved = float(np.ptp(np.array(positions), axis=0).max())
        time.sleep(0.2)
    assert moved > 0.02, f"gripper moved {moved:.3f} m in the page"
    with view.lock:  # show_trial writes the trial, its replay and the panel under the lock
        trial, outcome = view.session.trial, view.gui.outcome.content
    replay = trial.replay
    assert len(replay) > 10 and replay.object_name == view.session.object.name
    assert replay.outcome == {"success": trial.success, "failure_mode": trial.failure_mode}
    if trial.success:
        expected = "**Success** · "
        assert np.ptp(replay.object_poses[:, 2]) > 0.05  # a held object was lifted (10 cm)
    else:
        assert trial.failure_mode in FAILURE_MODES
        expected = f"**Failure** — {trial.failure_mode} · "
    assert outcome.startswith(f"{expected}{len(replay)} frames"), outcome


def changed_pixels(page: object, before: np.ndarray, *, at_least: int, timeout: float) -> int:
    """Pixels of the canvas that differ from ``before``, sampled until ``at_least`` do."""
    changed = 0
    deadline = time.monotonic() + timeout
    while changed < at_least and time.monotonic() < deadline:
        difference = np.abs(canvas_pixels(page).astype(np.int32) - before).sum(axis=-1)
        changed = int((difference > 60).sum())
    return changed


def test_readme_screenshot(browser: tuple[Any, ClientView], tmp_path: Path) -> None:
    """The plan in the tab's default camera view: the object and its predicted voxels show
    through the fans (hiding either changes many pixels)."""
    page, view = browser
    view.gui.show_replay.value = False  # back to the plan: overlay, clusters, fans, gripper
    view.gui.speed.value = "1×"
    assert view.session.result.plan is not None
    eye, target = camera_pose(view.session.base_points)
    view.client.camera.position, view.client.camera.look_at = tuple(eye), tuple(target)
    press(page, "tab", "Predict")
    close_toasts(page)
    time.sleep(1.5)  # let SwiftShader draw a few frames of the restored scene
    toggles = [("points", view.gui.show_points)]
    if view.session.result.graspable_voxels.any():
        toggles.append(("predicted voxels", view.gui.show_prediction))
    for what, toggle in toggles:
        shown = canvas_pixels(page).astype(np.int32)
        toggle.value = False
        changed = changed_pixels(page, shown, at_least=800, timeout=20)
        toggle.value = True
        assert changed >= 800, f"hiding the {what} changed only {changed} pixels"
    time.sleep(1.5)
    screenshot = Path(os.environ.get("GRASP_STUDIO_SCREENSHOT", tmp_path / "studio.png"))
    screenshot.parent.mkdir(parents=True, exist_ok=True)
    temporary = screenshot.with_suffix(".tmp.png")  # a failed run keeps the old image whole
    page.screenshot(path=str(temporary))
    temporary.replace(screenshot)
    pixels = canvas_pixels(page)
    assert screenshot.stat().st_size > 50_000
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 1000  # not a blank page


def test_object_dropdown_follows_an_upload(browser: tuple[Any, ClientView], tmp_path: Path) -> None:
    from grasp_studio.objects import generate_object

    page, view = browser
    path = tmp_path / "upload knife.obj"
    generate_object("knife", 5).mesh.export(path)
    press(page, "tab", "Object")
    page.locator("input[type=file]").first.set_input_files(str(path))
    wait_until(lambda: view.session.object.name == "upload_knife", 60, "the upload to open")
    dropdown = page.get_by_label("Object", exact=True)
    page.wait_for_function(
        "(el) => el.value === 'upload_knife.obj'", arg=dropdown.element_handle(), timeout=30_000
    )
