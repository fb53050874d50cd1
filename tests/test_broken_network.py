"""A network whose output is not finite is reported as broken, not as "nothing graspable"."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from grasp_studio.checkpoints import METADATA_KEY, CheckpointInfo
from grasp_studio.cli import main
from grasp_studio.networks import build_network
from grasp_studio.objects import GraspObject
from grasp_studio.predict import NonFiniteOutputError, Predictor
from grasp_studio.simulation import FAILURE_MODES, TrialConfig, run_trial
from grasp_studio.simulation.batch import TrialsSummary


@pytest.fixture
def nan_checkpoint(tmp_path: Path) -> Path:
    """A small U-Net checkpoint whose output layer is NaN."""
    model = build_network("unet", base_width=4, levels=2).eval()
    with torch.no_grad():
        model.head.bias.fill_(float("nan"))
    info = CheckpointInfo("unet", base_width=4, levels=2)
    # Written by hand: save_checkpoint refuses non-finite weights, a file from elsewhere may not.
    from safetensors.torch import save_file

    path = tmp_path / "nan.safetensors"
    save_file(model.state_dict(), str(path), {METADATA_KEY: info.to_json()})
    return path


def _box() -> GraspObject:
    mesh = trimesh.creation.box([0.04, 0.04, 0.06])
    mesh.apply_translation([0.0, 0.0, 0.03])
    return GraspObject("box", "box", mesh, None, None, None, 0.06, "test")


@pytest.mark.parametrize("tta", [False, True])
def test_the_predictor_refuses_non_finite_output(nan_checkpoint: Path, tta: bool) -> None:
    predictor = Predictor.from_checkpoint(nan_checkpoint, test_time_augmentation=tta)
    grid = np.zeros((32, 32, 32), dtype=bool)
    grid[10:20, 10:20, 0:10] = True
    with pytest.raises(NonFiniteOutputError, match=r"unet network's output is not finite"):
        predictor.predict(grid)


def test_plan_says_the_network_is_broken(nan_checkpoint: Path, tmp_path: Path, capsys) -> None:
    cloud = tmp_path / "box.npy"
    np.save(cloud, trimesh.creation.box([0.04, 0.04, 0.06]).sample(2000, seed=0))
    with pytest.raises(SystemExit) as caught:
        main(["plan", str(cloud), "--checkpoint", str(nan_checkpoint), "--n-points", "2000"])
    assert caught.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "not finite" in error[0] and "no graspable" not in error[0]


def test_a_trial_has_a_failure_mode_for_a_broken_network(nan_checkpoint: Path) -> None:
    predictor = Predictor.from_checkpoint(nan_checkpoint)
    result = run_trial(
        _box(), predictor, seed=0, config=TrialConfig(placement_radius=0.0, perception="complete")
    )
    assert "network_not_finite" in FAILURE_MODES
    assert result.failure_mode == "network_not_finite" and not result.success
    assert "not finite" in result.message and result.grasp is None
    summary = TrialsSummary(results=[result])
    assert summary.failure_modes()["network_not_finite"] == 1
    assert "network_not_finite 1" in summary.table()


def test_the_studio_reports_a_broken_network(nan_checkpoint: Path, tmp_path: Path) -> None:
    from grasp_studio.studio.network_registry import NetworkRegistry
    from grasp_studio.studio.server import Studio, StudioConfig
    from grasp_studio.studio.view import ClientView
    from tests.studio_client import offline_client

    config = StudioConfig(
        objects_dir=tmp_path / "objects",
        checkpoint_dir=tmp_path,
        labels_dir=tmp_path / "labels",
        port=0,
        point_count=3000,
    )
    studio = Studio(config, registry=NetworkRegistry({"Res-U-Net": nan_checkpoint}))
    try:
        view = ClientView(studio, offline_client(studio.server, 1))
        studio.views[1] = view
        view.start()
        assert view.wait_applied(view.session.generation)
        assert "Prediction failed" in view.gui.plan_info.content
        assert "not finite" in view.gui.plan_info.content
        view.close()
    finally:
        studio.stop()
