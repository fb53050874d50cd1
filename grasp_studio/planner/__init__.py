"""The grasp planner: graspable points → one 6-DOF grasp (the paper's Section IV, improved).

Modules, in pipeline order:

* :mod:`~grasp_studio.planner.config`: :class:`PlannerConfig`, every knob;
* :mod:`~grasp_studio.planner.geometry`: Fibonacci fans, PCA axes, per-cell means;
* :mod:`~grasp_studio.planner.clusters`: the K-means size rule, K-means, snapping;
* :mod:`~grasp_studio.planner.table`: the table filter (the gripper's lowest point, depths);
* :mod:`~grasp_studio.planner.scoring`: the paper's path score;
* :mod:`~grasp_studio.planner.paths`: the working records, :class:`ObjectSamples` and
  :class:`PathFans`;
* :mod:`~grasp_studio.planner.improved`: the improved method's roll search and object checks;
* :mod:`~grasp_studio.planner.clearance`: the chosen grasp's open gripper against the voxels;
* :mod:`~grasp_studio.planner.fallback`: the parts a gripper can close on, by geometry alone;
* :mod:`~grasp_studio.planner.reasons`: why a path or a plan fails;
* :mod:`~grasp_studio.planner.record`: :class:`GraspPlan` and its JSON / npz files;
* :mod:`~grasp_studio.planner.plan`: :func:`plan_grasp`, the stages in order (its docstring
  states the rules);
* :mod:`~grasp_studio.planner.on_labels`: :func:`plan_on_labels`, planning on given
  per-point graspable labels (what the chain, the studio and the trials call).
"""

from grasp_studio.planner.clearance import clearance_reason
from grasp_studio.planner.clusters import cluster_count, cluster_points, snap_to_part
from grasp_studio.planner.config import (
    GRASPABLE_SOURCES,
    AxisSource,
    DistanceUnit,
    GraspableSource,
    Method,
    PlannerConfig,
)
from grasp_studio.planner.fallback import (
    SourcedAttempt,
    geometric_graspable_voxels,
    plan_on_voxels,
)
from grasp_studio.planner.geometry import (
    AXIS_SOURCES,
    closing_directions,
    cross,
    fibonacci_sphere,
    local_axes,
    part_extent,
    principal_axis,
    voxel_means,
)
from grasp_studio.planner.improved import ObjectChecks
from grasp_studio.planner.learned import all_paths_checked, plan_learned, success_model_path
from grasp_studio.planner.on_labels import PlanAttempt, plan_on_labels
from grasp_studio.planner.paths import ObjectSamples, PathFans
from grasp_studio.planner.plan import plan_grasp
from grasp_studio.planner.reasons import (
    APPROACH_HITS_VOXELS,
    DROPPED_REASONS,
    FEASIBLE,
    FINGERS_HIT_VOXELS,
    GRIPPER_HITS_TABLE,
    HITS_OBJECT,
    NOT_CHECKED,
    NOTHING_BETWEEN_FINGERS,
    NOTHING_BETWEEN_PADS,
    PART_TOO_WIDE,
    REASONS,
    START_BELOW_TABLE,
    TOO_SHALLOW,
    WIDER_THAN_OPENING,
    PlanningError,
)
from grasp_studio.planner.record import GraspPlan
from grasp_studio.planner.scene_clearance import (
    SceneCheckConfig,
    SceneChoice,
    choose_clear_of_scene,
    obstacle_points,
    scene_reason,
)
from grasp_studio.planner.scoring import path_angles, path_scores
from grasp_studio.planner.table import lowest_gripper_offset, table_depth_limits

__all__ = [
    "APPROACH_HITS_VOXELS",
    "AXIS_SOURCES",
    "DROPPED_REASONS",
    "FEASIBLE",
    "FINGERS_HIT_VOXELS",
    "GRASPABLE_SOURCES",
    "GRIPPER_HITS_TABLE",
    "HITS_OBJECT",
    "NOTHING_BETWEEN_FINGERS",
    "NOTHING_BETWEEN_PADS",
    "NOT_CHECKED",
    "PART_TOO_WIDE",
    "REASONS",
    "START_BELOW_TABLE",
    "TOO_SHALLOW",
    "WIDER_THAN_OPENING",
    "AxisSource",
    "DistanceUnit",
    "GraspPlan",
    "GraspableSource",
    "Method",
    "ObjectChecks",
    "ObjectSamples",
    "PathFans",
    "PlanAttempt",
    "PlannerConfig",
    "PlanningError",
    "SceneCheckConfig",
    "SceneChoice",
    "SourcedAttempt",
    "all_paths_checked",
    "choose_clear_of_scene",
    "clearance_reason",
    "closing_directions",
    "cluster_count",
    "cluster_points",
    "cross",
    "fibonacci_sphere",
    "geometric_graspable_voxels",
    "local_axes",
    "lowest_gripper_offset",
    "obstacle_points",
    "part_extent",
    "path_angles",
    "path_scores",
    "plan_grasp",
    "plan_learned",
    "plan_on_labels",
    "plan_on_voxels",
    "principal_axis",
    "scene_reason",
    "snap_to_part",
    "success_model_path",
    "table_depth_limits",
    "voxel_means",
]
