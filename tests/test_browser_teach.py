"""Teach in a real browser: page to the next object, paint it, Teach, the new network is chosen;
then the folder's P key pages back.

Playwright drives Debian's headless Chromium (SwiftShader; see tests/browser.py). A tiny
network and two steps keep the teaching short (the learning itself is tested in
tests/test_finetune.py), and a small window keeps SwiftShader's frames cheap.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest
import torch

from grasp_studio.checkpoints import CheckpointInfo, save_checkpoint
from grasp_studio.finetune import FinetuneConfig
from grasp_studio.networks import build_network
from grasp_studio.objects import generate_object, load_labels, save_object
from grasp_studio.studio.network_registry import NetworkRegistry
from grasp_studio.studio.server import Studio, StudioConfig
from tests.browser import (
    PAGE_TIMEOUT_S,
    paint_stroke,
    press,
    require_chromium,
    studio_page,
    wait_for_node,
    wait_until,
)

pytestmark = pytest.mark.browser

VIEWPORT = {"width": 800, "height": 500}
QUICK = dataclasses.replace(
    FinetuneConfig(), steps=2, max_seconds=0.0, batch_size=2, variants=1, threads=1
)


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    require_chromium()
    folder = tmp_path_factory.mktemp("browser-teach")
    for seed in (0, 1):
        save_object(generate_object("bottle", seed), folder / "objects")
    torch.manual_seed(0)
    model = build_network("unet", base_width=4, levels=2).eval()
    parent = save_checkpoint(
        folder / "resunet.safetensors", model, CheckpointInfo("unet", base_width=4, levels=2)
    )
    studio = Studio(
        StudioConfig(
            objects_dir=folder / "objects",
            checkpoint_dir=folder,
            labels_dir=folder / "labels",
            port=0,
            point_count=3000,
        ),
        registry=NetworkRegistry({"Res-U-Net": parent}),
    )
    yield studio
    studio.stop()


def test_next_paint_teach_selects_the_new_network(studio: Studio) -> None:
    with studio_page(studio, **VIEWPORT) as (page, view):
        view.teacher.config = QUICK
        wait_until(lambda: view.session.object is not None, PAGE_TIMEOUT_S, "the first object")
        assert view.gui.object.value == "bottle-0000.obj"
        # Page to the next object.
        press(page, "tab", "Folder")
        press(page, "button", "Next (N)")
        wait_until(lambda: view.gui.object.value == "bottle-0001.obj", 60, "the next object")
        assert view.wait_applied(view.session.generation, PAGE_TIMEOUT_S)
        # The page shows it (its name in the Object choice, its points in the scene).
        page.wait_for_function(
            "(name) => [...document.querySelectorAll('input')].some(el => el.value === name)",
            arg="bottle-0001.obj",
        )
        wait_for_node(page, "/object/points")
        # Paint a stroke across the body.
        session = view.session
        revision = paint_stroke(page, view)
        wait_until(lambda: session.labels.revision > revision, 60, "the stroke on the server")
        painted = session.labels.labels.copy()
        assert painted.any()
        # Teach: the painted labels are saved first; the new network is chosen when done.
        press(page, "tab", "Teach")
        press(page, "button", "Teach from saved labels")
        wait_until(lambda: view.teacher.job is not None, 60, "teaching to start")
        assert view.teacher.job.wait(PAGE_TIMEOUT_S) and view.teacher.job.error is None
        name = view.gui.network.value
        assert name.startswith("resunet-taught-1 · IoU ")
        saved = studio.config.objects_dir / "bottle-0001.labels.npz"
        assert np.array_equal(load_labels(saved).labels, painted)
        assert view.session.network == name
        # The page's Network choice (in the Predict tab) shows it.
        press(page, "tab", "Predict")
        page.wait_for_function(
            "(name) => [...document.querySelectorAll('input')].some(el => el.value === name)",
            arg=name,
        )
        # The folder's keys: P pages back (N forward).
        page.keyboard.press("p")
        wait_until(lambda: view.gui.object.value == "bottle-0000.obj", 60, "P to page back")
