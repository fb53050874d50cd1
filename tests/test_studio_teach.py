"""Teach, accept-prediction and the folder workflow in-process: a real server, offline tabs."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from grasp_studio.checkpoints import CheckpointInfo, read_checkpoint_info, save_checkpoint
from grasp_studio.dataset import load_dataset
from grasp_studio.finetune import FinetuneConfig
from grasp_studio.networks import build_network
from grasp_studio.objects import generate_object, load_labels, save_object
from grasp_studio.studio import StudioError
from grasp_studio.studio.folder import MANIFEST
from grasp_studio.studio.label_state import backups
from grasp_studio.studio.network_registry import NetworkRegistry
from grasp_studio.studio.server import Studio, StudioConfig
from grasp_studio.studio.teach import prediction_labels
from grasp_studio.studio.view import ClientView
from tests.studio_client import offline_client

# A tiny network and two steps: the wiring, not the learning (tests/test_finetune.py).
QUICK = FinetuneConfig(steps=2, max_seconds=0.0, batch_size=2, variants=1, threads=1)


def tiny_checkpoint(path: Path, *, bias: float | None = None) -> Path:
    """A small untrained U-Net; with ``bias`` its head predicts that logit's class everywhere."""
    torch.manual_seed(0)
    model = build_network("unet", base_width=4, levels=2).eval()
    if bias is not None:
        with torch.no_grad():
            model.head.weight.zero_()
            model.head.bias.fill_(bias)
    return save_checkpoint(path, model, CheckpointInfo("unet", base_width=4, levels=2))


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    # One studio for the module (a server and its warm-up are the slow part); the tests run
    # in order and the folder's labels change as they go, as in a labelling session.
    tmp_path = tmp_path_factory.mktemp("teach")
    objects = tmp_path / "objects"
    # Two labelled bottles and an unlabelled cup: the folder a person works through.
    for category, seed, labelled in (("bottle", 0, True), ("bottle", 1, True), ("cup", 0, False)):
        obj = generate_object(category, seed)
        save_object(obj if labelled else dataclasses.replace(obj, face_labels=None), objects)
    registry = NetworkRegistry(
        {
            "Res-U-Net": tiny_checkpoint(tmp_path / "resunet.safetensors"),
            "U-Net": tiny_checkpoint(tmp_path / "unet.safetensors", bias=4.0),
        }
    )
    config = StudioConfig(
        objects_dir=objects,
        checkpoint_dir=tmp_path,
        labels_dir=tmp_path / "labels",
        port=0,
        point_count=3000,
    )
    studio = Studio(config, registry=registry)
    yield studio
    studio.stop()


@pytest.fixture
def view(studio: Studio) -> Iterator[ClientView]:
    view = ClientView(studio, offline_client(studio.server, 101))
    studio.views[101] = view
    view.teacher.config = QUICK
    view.start()
    assert view.wait_applied(view.session.generation, 300)
    yield view
    view.close()
    studio.views.pop(101, None)


def test_teach_reports_progress_and_lists_the_new_network(view: ClientView) -> None:
    job = view.teacher.teach()
    assert view.gui.teach.disabled and not view.gui.teach_cancel.disabled
    assert job.wait(300) and job.error is None
    assert job.progress is not None and job.progress.fraction == 1.0
    result = job.result
    assert result is not None and result.checkpoint is not None and result.steps == QUICK.steps
    # The two saved bottles (the cup is unlabelled): beside the objects, the folder is writable.
    assert result.n_objects == 2
    name = view.gui.network.value
    assert name.startswith("resunet-taught-1 · IoU ") and name in view.gui.network.options
    assert view.session.network == name
    assert view.studio.registry.checkpoints[name] == result.checkpoint
    assert result.checkpoint.parent == view.studio.labels_dir / "networks"
    assert (
        read_checkpoint_info(result.checkpoint).training["parent"].endswith("resunet.safetensors")
    )
    assert not view.gui.teach_progress.visible and not view.gui.teach.disabled
    assert "→" in view.gui.teach_info.content
    # The new network predicts for the tab.
    assert view.wait_applied(view.session.generation, 300)
    assert view.session.result.architecture == "unet"
    # A tab opened later lists it too.
    other = ClientView(view.studio, offline_client(view.studio.server, 102))
    try:
        assert name in other.gui.network.options
    finally:
        other.close()


def test_cancel_writes_no_network(view: ClientView) -> None:
    networks = view.studio.labels_dir / "networks"
    before = sorted(networks.glob("*")) if networks.is_dir() else []
    view.teacher.config = dataclasses.replace(QUICK, steps=10_000)
    job = view.teacher.teach()
    job.on_progress = lambda report: report.phase == "training" and job.cancel()
    assert job.wait(300) and job.result is not None
    assert job.result.cancelled and job.result.checkpoint is None
    assert job.result.steps < 10_000
    assert (sorted(networks.glob("*")) if networks.is_dir() else []) == before
    assert "Cancelled" in view.gui.teach_info.content and not view.gui.teach.disabled


def test_accept_prediction_as_labels_is_one_undo_step(view: ClientView) -> None:
    view.gui.network.value = "U-Net"  # its head says "graspable" everywhere
    assert view.wait_applied(view.session.generation, 300)
    before = view.session.labels.labels.copy()
    expected = prediction_labels(view.session)
    # Every point of an occupied, predicted voxel; cleaning the cloud may leave a few outliers
    # outside every voxel the network saw.
    assert expected.mean() > 0.9
    view.teacher.accept_prediction()
    assert np.array_equal(view.session.labels.labels, expected)
    colors = view.client.scene.get_handle_by_name("/object/points").colors
    assert (colors[expected] == [232, 112, 42]).all()
    view.painter.undo()
    assert np.array_equal(view.session.labels.labels, before)


def test_next_previous_save_changed_labels_and_track_status(view: ClientView) -> None:
    folder = view.folder
    first = view.gui.object.value
    assert first == "bottle-0000.obj"
    assert view.gui.folder_progress.content == "**2 of 3 labelled**"
    painted = np.arange(0, 3000, 3)
    view.session.labels.apply(painted, True)
    folder.step(1)  # saves the changed labels, opens bottle-0001
    assert view.gui.object.value == "bottle-0001.obj"
    saved = load_labels(view.studio.config.objects_dir / "bottle-0000.labels.npz")
    assert saved.labels[painted].all()
    assert len(backups(view.studio.config.objects_dir / "bottle-0000.labels.npz")) == 1
    folder.step(1)
    assert view.gui.object.value == "cup-0000.obj"
    assert "○ **cup-0000.obj** · unlabelled" in view.gui.folder_list.content
    folder.step(1)  # the last object: stays
    assert view.gui.object.value == "cup-0000.obj"
    view.session.labels.apply(np.arange(100), True)
    folder.step(-1)
    assert view.gui.folder_progress.content == "**3 of 3 labelled**"
    folder.step(-1)
    assert view.gui.object.value == "bottle-0000.obj"
    assert view.session.labels.labels[painted].all()  # the saved labels came back
    # Nothing changed: nothing written again.
    mtime = (view.studio.config.objects_dir / "bottle-0000.labels.npz").stat().st_mtime_ns
    folder.step(1)
    assert (view.studio.config.objects_dir / "bottle-0000.labels.npz").stat().st_mtime_ns == mtime


def test_export_every_labelled_object_in_one_step(view: ClientView) -> None:
    view.folder.export()
    out = view.studio.labels_dir / "export" / "objects"
    data = load_dataset(out)
    # One pair per category (the cup was labelled in the test before).
    assert data.categories == ("bottle", "bottle", "cup")
    assert data.graspable.any(axis=(1, 2, 3)).all()
    manifest = json.loads((out / MANIFEST).read_text())
    assert len(manifest) == 3
    assert view.gui.folder_progress.content == "**3 of 3 labelled · 3 exported**"
    assert "✔ **bottle-0000.obj** · exported" in view.gui.folder_list.content
    # Changed labels are labelled again, not exported.
    view.session.labels.apply(np.arange(50), True)
    view.label_files.save()
    assert "● **bottle-0000.obj** · labelled" in view.gui.folder_list.content
    assert view.gui.folder_progress.content == "**3 of 3 labelled · 2 exported**"


def test_teach_needs_saved_labels(studio: Studio) -> None:
    view = ClientView(studio, offline_client(studio.server, 103))
    for path in studio.config.objects_dir.glob("*.labels.npz"):
        path.unlink()
    try:
        with pytest.raises(StudioError, match="no saved labels"):
            view.teacher.teach()
    finally:
        view.close()
