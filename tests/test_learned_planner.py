"""``--planner learned``: the improved planner's checked paths ranked by predicted success."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from grasp_studio.errors import GraspStudioError
from grasp_studio.objects import generate_object
from grasp_studio.planner import FEASIBLE, GraspPlan, PlannerConfig, plan_grasp
from grasp_studio.planner.clearance import clearance_reason
from grasp_studio.planner.learned import shortlist
from grasp_studio.success import SuccessInfo, SuccessNet, save_success_model


@pytest.fixture(scope="module")
def model_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A network with random (seeded) weights: it ranks, whatever its ranking is worth."""
    torch.manual_seed(3)
    net = SuccessNet()
    for parameter in net.parameters():
        torch.nn.init.normal_(parameter, std=0.3)
    return save_success_model(
        tmp_path_factory.mktemp("success") / "s.safetensors", net, SuccessInfo()
    )


@pytest.fixture(scope="module")
def mug() -> tuple[np.ndarray, np.ndarray]:
    points, labels = generate_object("mug", 2).sample_points(seed=0)
    assert labels is not None and labels.any()
    return points, points[labels]


def test_learned_grasp_passed_every_check_and_ranks_first(
    model_path: Path, mug: tuple[np.ndarray, np.ndarray]
) -> None:
    points, graspable = mug
    config = PlannerConfig(method="learned", success_model=str(model_path))
    plan = plan_grasp(points, graspable, table_z=0.0, config=config, seed=1)
    c, p = plan.chosen_candidate, plan.chosen_path
    assert plan.method == "learned"
    # Every geometric check: table and object checks (the improved method's, all paths
    # checked), then the clearance check.
    checked = plan_grasp(
        points,
        graspable,
        table_z=0.0,
        config=dataclasses.replace(
            config, method="improved", check_block=config.n_paths, clearance_check=False
        ),
        seed=1,
    )
    assert checked.reasons[c, p] == FEASIBLE
    assert plan.reasons[c, p] == FEASIBLE
    assert np.isfinite([plan.depths[c, p], plan.widths[c, p]]).all()
    assert clearance_reason(plan.grasp, plan.voxel_points, plan.voxel_size, plan.gripper) is None
    np.testing.assert_allclose(plan.grasp.position, checked.path_grasp(c, p).position)
    # Ranked: every scored path predicted better than the chosen one was dropped (clearance).
    assert plan.success.shape == plan.reasons.shape
    chosen = plan.success[c, p]
    assert np.isfinite(chosen)
    better = np.argwhere(plan.success > chosen)
    dropped = {tuple(pair) for pair in plan.dropped.tolist()}
    assert {tuple(pair) for pair in better.tolist()} <= dropped
    # Scored: the shortlist of each candidate, nothing else.
    scored = {tuple(pair) for pair in np.argwhere(np.isfinite(plan.success)).tolist()}
    assert scored == {
        tuple(pair) for pair in shortlist(checked, config.scored_per_candidate).tolist()
    }
    assert len(scored) > 1 and np.nanstd(plan.success) > 0
    # On the graspable part: the candidate lies on it.
    nearest = np.linalg.norm(graspable - plan.centroids[c], axis=1).min()
    assert nearest < plan.gripper.max_opening / 4
    assert plan.summary()["chosen_success"] == pytest.approx(chosen)


def test_plan_record_keeps_the_predicted_success(
    model_path: Path, mug: tuple[np.ndarray, np.ndarray], tmp_path: Path
) -> None:
    points, graspable = mug
    plan = plan_grasp(
        points,
        graspable,
        table_z=0.0,
        config=PlannerConfig(method="learned", success_model=str(model_path)),
    )
    again = GraspPlan.from_dict(plan.to_dict())
    np.testing.assert_array_equal(again.success, plan.success)
    plan.to_npz(tmp_path / "plan.npz")
    np.testing.assert_array_equal(GraspPlan.from_npz(tmp_path / "plan.npz").success, plan.success)
    improved = plan_grasp(points, graspable, table_z=0.0, config=PlannerConfig())
    assert improved.success.size == 0 and "chosen_success" not in improved.summary()
    assert GraspPlan.from_dict(improved.to_dict()).success.size == 0


def test_missing_success_model_is_a_clear_error(
    mug: tuple[np.ndarray, np.ndarray], tmp_path: Path
) -> None:
    points, graspable = mug
    config = PlannerConfig(method="learned", success_model=str(tmp_path / "none.safetensors"))
    with pytest.raises(GraspStudioError, match="no such success-model"):
        plan_grasp(points, graspable, table_z=0.0, config=config)
