"""A planned object's grasps against the whole scene: the neighbours and the table.

The planner plans on one object's points. In a cluttered scene its grasp must also keep the
gripper off every other object: :func:`choose_clear_of_scene` walks the plan's feasible paths
in the planner's own order (its chosen path first, then from the lowest score up; for the
learned method from the highest predicted success down) and keeps the first whose gripper
clears the rest of the scene. Per path, in order, the first failure is its reason:

1. the planner's own clearance check against the object's voxels, for paths other than the one
   it chose (the improved method's ``clearance_check``, and always for the learned method;
   its reason names as in the planner);
2. ``fingers_hit_neighbour``: at the grasp pose the fingers or the palm overlap an obstacle;
3. ``approach_hits_neighbour``: the gripper's boxes swept back to the pre-grasp overlap one;
4. ``gripper_hits_table``: a corner of the boxes at the grasp or the pre-grasp lies below the
   table plane.

Obstacles are the scene points outside the object, as balls of ``radius`` around the mean
point of each occupied cell of edge ``cell`` (box against ball is exact). The kept path's
clearance (the least distance from its swept boxes to an obstacle ball) is reported: a
scene's grasps are compared by it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasp_studio.grasp import Grasp, GripperBox, GripperSpec
from grasp_studio.planner.clearance import clearance_reason
from grasp_studio.planner.geometry import voxel_means
from grasp_studio.planner.reasons import FEASIBLE, REASONS
from grasp_studio.planner.record import GraspPlan

FINGERS_HIT_NEIGHBOUR = "fingers_hit_neighbour"
APPROACH_HITS_NEIGHBOUR = "approach_hits_neighbour"
SCENE_HITS_TABLE = "gripper_hits_table"
SCENE_REASONS: tuple[str, ...] = (FINGERS_HIT_NEIGHBOUR, APPROACH_HITS_NEIGHBOUR, SCENE_HITS_TABLE)


@dataclass(frozen=True)
class SceneCheckConfig:
    """Settings of the scene check.

    Attributes:
        cell: Edge (m) of the cells whose mean points stand for the obstacles.
        radius: Radius (m) of the ball around each obstacle point.
        max_paths: The most paths checked per object before it counts as blocked.
        table_tolerance: How far (m) below the table plane a box corner may reach (the
            planner's own table filter already keeps its margin above it).
    """

    cell: float = 0.004
    radius: float = 0.004
    max_paths: int = 256
    table_tolerance: float = 0.001


@dataclass
class SceneChoice:
    """What the scene check kept of one object's plan.

    Attributes:
        grasp: The first path's grasp that clears the scene, or None.
        candidate: Its candidate (-1 if none); path: its path (-1 if none).
        clearance: Least distance (m) from its swept gripper to an obstacle (inf: none).
        rejected: ``(candidate, path, reason)`` of every path tried before, in order.
    """

    grasp: Grasp | None
    candidate: int = -1
    path: int = -1
    clearance: float = float("inf")
    rejected: list[tuple[int, int, str]] = field(default_factory=list)

    def rejected_counts(self) -> dict[str, int]:
        """How many paths each reason rejected."""
        counts: dict[str, int] = {}
        for _, _, reason in self.rejected:
            counts[reason] = counts.get(reason, 0) + 1
        return counts


def obstacle_points(points: np.ndarray, cell: float) -> np.ndarray:
    """(c, 3) mean point of every occupied cell of edge ``cell`` (the obstacles' stand-ins)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return points
    means, _ = voxel_means(points, cell, points.min(axis=0))
    return means


def _distances(box: GripperBox, local: np.ndarray) -> np.ndarray:
    """(c,) distance from each point (grasp frame) to ``box`` (0 inside)."""
    nearest = np.clip(local, box.lower, box.upper)
    return np.sqrt(np.einsum("ij,ij->i", local - nearest, local - nearest))


def _swept(box: GripperBox, back: float) -> GripperBox:
    return GripperBox(
        name=box.name,
        lower=(box.lower[0], box.lower[1], box.lower[2] - back),
        upper=box.upper,
        opening_side=box.opening_side,
    )


def scene_reason(
    grasp: Grasp,
    obstacles: np.ndarray,
    *,
    table_z: float,
    gripper: GripperSpec,
    config: SceneCheckConfig = SceneCheckConfig(),
) -> tuple[str | None, float]:
    """Why ``grasp``'s gripper does not clear the scene (or None), and its clearance (m).

    Args:
        grasp: World-frame grasp; ``grasp.width`` is the opening.
        obstacles: (c, 3) obstacle points (:func:`obstacle_points`), world metres.
        table_z: Height of the table plane.
        gripper: The gripper's geometry.
        config: Ball radius and table tolerance.
    """
    rotation = grasp.rotation()
    boxes = gripper.boxes(float(grasp.width))
    back = gripper.approach_distance
    swept = [_swept(box, back) for box in boxes]
    clearance = float("inf")
    if len(obstacles):
        local = (np.asarray(obstacles, dtype=np.float64) - grasp.position) @ rotation
        at_grasp = min(float(_distances(box, local).min()) for box in boxes)
        if at_grasp <= config.radius:
            return FINGERS_HIT_NEIGHBOUR, at_grasp - config.radius
        clearance = min(float(_distances(box, local).min()) for box in swept) - config.radius
        if clearance <= 0.0:
            return APPROACH_HITS_NEIGHBOUR, clearance
    corners = np.concatenate([box.corners() for box in swept])
    lowest = float((corners @ rotation.T + grasp.position)[:, 2].min())
    if lowest < table_z - config.table_tolerance:
        return SCENE_HITS_TABLE, clearance
    return None, clearance


def choose_clear_of_scene(
    plan: GraspPlan,
    obstacles: np.ndarray,
    *,
    config: SceneCheckConfig = SceneCheckConfig(),
) -> SceneChoice:
    """The plan's best grasp that clears the scene (module docstring), or why none does.

    Args:
        plan: One object's plan (its table height and gripper are used).
        obstacles: (c, 3) obstacle points of the rest of the scene.
        config: Scene check settings.
    """
    feasible = np.argwhere((plan.reasons == FEASIBLE) & np.isfinite(plan.scores))
    order = np.argsort(plan.scores[feasible[:, 0], feasible[:, 1]], kind="stable")
    if plan.method == "learned" and plan.success.size:
        # The learned method's order: predicted success, highest first.
        predicted = plan.success[feasible[:, 0], feasible[:, 1]]
        order = np.argsort(-np.nan_to_num(predicted, nan=-1.0), kind="stable")
    # The planner's choice first: it passed the planner's clearance check already.
    ranked = [(plan.chosen_candidate, plan.chosen_path)] + [
        (int(c), int(p))
        for c, p in feasible[order]
        if (c, p) != (plan.chosen_candidate, plan.chosen_path)
    ]
    # The learned method clearance-checks only the paths up to its choice.
    own_check = plan.method == "learned" or (
        plan.method == "improved" and plan.config.clearance_check
    )
    rejected: list[tuple[int, int, str]] = []
    for candidate, path in ranked[: config.max_paths]:
        grasp = plan.path_grasp(candidate, path)
        if own_check and (candidate, path) != (plan.chosen_candidate, plan.chosen_path):
            code = clearance_reason(grasp, plan.voxel_points, plan.voxel_size, plan.gripper)
            if code is not None:
                rejected.append((candidate, path, REASONS[code]))
                continue
        reason, clearance = scene_reason(
            grasp, obstacles, table_z=plan.table_z, gripper=plan.gripper, config=config
        )
        if reason is None:
            return SceneChoice(grasp, candidate, path, clearance, rejected)
        rejected.append((candidate, path, reason))
    return SceneChoice(None, rejected=rejected)
