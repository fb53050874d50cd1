"""The clearance check of a grasp against the object's voxels, and the planner dropping paths."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_studio.grasp import FRANKA_LIKE, Grasp
from grasp_studio.planner import (
    APPROACH_HITS_VOXELS,
    FEASIBLE,
    FINGERS_HIT_VOXELS,
    NOTHING_BETWEEN_FINGERS,
    REASONS,
    WIDER_THAN_OPENING,
    GraspPlan,
    PlannerConfig,
    plan_grasp,
)
from grasp_studio.planner import plan as plan_module
from grasp_studio.planner.clearance import clearance_reason

VOXEL = 0.004


def block_voxels(size: tuple[float, float, float], centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Voxel centres filling an axis-aligned block of ``size`` (m) around ``centre``."""
    axes = [np.arange(-s / 2 + VOXEL / 2, s / 2, VOXEL) for s in size]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid + np.asarray(centre)


def top_grasp(width: float, position=(0.0, 0.0, 0.0)) -> Grasp:
    """A grasp from above (approach −z) closing along x."""
    return Grasp.from_directions(np.asarray(position), np.array([0, 0, -1.0]), [1, 0, 0], width)


def test_fingers_that_would_hit_the_object_are_the_reason() -> None:
    # A 6 cm wide block, the fingers opened to 4 cm around its centre: they land inside it.
    block = block_voxels((0.06, 0.02, 0.02))
    assert clearance_reason(top_grasp(0.04), block, VOXEL, FRANKA_LIKE) == FINGERS_HIT_VOXELS
    assert REASONS[FINGERS_HIT_VOXELS] == "fingers_hit_voxels"


def test_an_opening_that_fits_the_block_clears_it() -> None:
    block = block_voxels((0.04, 0.02, 0.02))
    # The grasp point 1 cm below the top: the fingertips reach into the block's sides.
    assert clearance_reason(top_grasp(0.055), block, VOXEL, FRANKA_LIKE) is None


def test_an_object_in_the_approach_is_the_reason() -> None:
    # The part between the fingers is free, but a plate sits 12 cm above it, in the palm's way
    # (and the fingers'): the gripper would meet it on the way down.
    part = block_voxels((0.02, 0.02, 0.02))
    plate = block_voxels((0.12, 0.12, 0.008), centre=(0.0, 0.0, 0.12))
    voxels = np.vstack([part, plate])
    assert clearance_reason(top_grasp(0.05), voxels, VOXEL, FRANKA_LIKE) == APPROACH_HITS_VOXELS


def test_nothing_between_the_fingers_is_the_reason() -> None:
    block = block_voxels((0.02, 0.02, 0.02), centre=(0.0, 0.2, 0.0))
    assert clearance_reason(top_grasp(0.05), block, VOXEL, FRANKA_LIKE) == NOTHING_BETWEEN_FINGERS


def test_an_opening_wider_than_the_gripper_is_the_reason() -> None:
    block = block_voxels((0.02, 0.02, 0.02))
    assert clearance_reason(top_grasp(0.09), block, VOXEL, FRANKA_LIKE) == WIDER_THAN_OPENING


def test_a_rotated_grasp_is_checked_in_its_own_frame() -> None:
    # The same block and fingers as the hitting case, the whole scene turned by 30° about z.
    turn = np.array(
        [[np.cos(0.5), -np.sin(0.5), 0.0], [np.sin(0.5), np.cos(0.5), 0.0], [0.0, 0.0, 1.0]]
    )
    block = block_voxels((0.06, 0.02, 0.02)) @ turn.T
    grasp = Grasp.from_directions(np.zeros(3), np.array([0, 0, -1.0]), turn[:, 0], 0.04)
    assert clearance_reason(grasp, block, VOXEL, FRANKA_LIKE) == FINGERS_HIT_VOXELS
    wide = Grasp.from_directions(np.zeros(3), np.array([0, 0, -1.0]), turn[:, 1], 0.04)
    assert clearance_reason(wide, block, VOXEL, FRANKA_LIKE) is None


@pytest.fixture(scope="module")
def box_points() -> np.ndarray:
    """Surface points of a 3 × 3 × 6 cm box standing on a table at z = 0."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (6000, 3))
    face = rng.integers(0, 3, len(points))
    points[np.arange(len(points)), face] = np.sign(points[np.arange(len(points)), face])
    return points * np.array([0.015, 0.015, 0.03]) + np.array([0.0, 0.0, 0.03])


def test_a_dropped_path_is_recorded_with_its_reason_and_the_next_one_is_chosen(
    box_points: np.ndarray, monkeypatch: pytest.MonkeyPatch
) -> None:
    clear = plan_grasp(box_points, box_points, table_z=0.0, seed=0)
    assert len(clear.dropped) == 0
    # Make the check refuse the first three grasps it is shown, as fingers hitting voxels.
    shown: list[Grasp] = []
    real = plan_module.clearance_reason

    def refuse_three(grasp: Grasp, *args: object) -> int | None:
        shown.append(grasp)
        return FINGERS_HIT_VOXELS if len(shown) <= 3 else real(grasp, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(plan_module, "clearance_reason", refuse_three)
    plan = plan_grasp(box_points, box_points, table_z=0.0, seed=0)
    assert plan.dropped.shape == (3, 2)
    for c, p in plan.dropped:
        assert plan.reasons[c, p] == FINGERS_HIT_VOXELS
        assert not plan.feasible[c, p]
        assert np.isfinite(plan.depths[c, p])  # its grasp can still be drawn
    assert (plan.chosen_candidate, plan.chosen_path) not in {tuple(d) for d in plan.dropped}
    assert plan.reasons[plan.chosen_candidate, plan.chosen_path] == FEASIBLE
    assert np.allclose(shown[0].position, clear.grasp.position)
    summary = plan.summary()
    assert [d["reason"] for d in summary["dropped"]] == ["fingers_hit_voxels"] * 3
    assert summary["reasons"]["fingers_hit_voxels"] == 3
    again = GraspPlan.from_dict(plan.to_dict())
    assert np.array_equal(again.dropped, plan.dropped)


def test_the_paper_planner_is_not_checked(
    box_points: np.ndarray, monkeypatch: pytest.MonkeyPatch
) -> None:
    def refuse(*_args: object) -> int:
        raise AssertionError("the paper's planner must not run the clearance check")

    monkeypatch.setattr(plan_module, "clearance_reason", refuse)
    plan = plan_grasp(box_points, box_points, table_z=0.0, config=PlannerConfig(method="paper"))
    assert plan.dropped.shape == (0, 2)
    off = PlannerConfig(clearance_check=False)
    assert plan_grasp(box_points, box_points, table_z=0.0, config=off).dropped.shape == (0, 2)


def test_a_plan_without_a_clear_path_names_the_drops(
    box_points: np.ndarray, monkeypatch: pytest.MonkeyPatch
) -> None:
    from grasp_studio.planner import PlanningError

    monkeypatch.setattr(plan_module, "clearance_reason", lambda *_a: APPROACH_HITS_VOXELS)
    with pytest.raises(PlanningError, match="approach_hits_voxels 5") as raised:
        plan_grasp(box_points, box_points, table_z=0.0, config=PlannerConfig(max_dropped=5))
    assert raised.value.reason == "no_feasible_path"


def test_plans_written_before_the_check_still_load(box_points: np.ndarray) -> None:
    data = plan_grasp(box_points, box_points, table_z=0.0).to_dict()
    del data["dropped"]
    assert GraspPlan.from_dict(data).dropped.shape == (0, 2)
