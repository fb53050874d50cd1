"""The learned planner: the improved planner's checked paths, ranked by predicted success.

1. The improved method runs with every table-feasible path of every candidate
   object-checked and no clearance drop (:func:`all_paths_checked`): its whole candidate
   set, on the same graspable part (or the same fallback) as ever.
2. Of each candidate (cluster), the ``scored_per_candidate`` lowest-scoring paths that
   passed are scored by the success model (:mod:`grasp_studio.success`): the paper's score
   still shortlists, the model ranks.
3. In order of predicted success, the first grasp that passes the clearance check
   (:mod:`~grasp_studio.planner.clearance`) is chosen; those that fail are dropped with
   their reason, as the improved method drops them (``max_dropped`` at most). Should none
   of the scored ones clear, the other checked paths follow by the paper's score, as the
   improved method would try them.

The model never moves a grasp: every grasp it can choose is one the improved method
checked, table, object and clearance checks included.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from grasp_studio.grasp import GripperSpec
from grasp_studio.planner.clearance import clearance_reason
from grasp_studio.planner.config import PlannerConfig
from grasp_studio.planner.reasons import FEASIBLE, NOT_CHECKED, REASONS, PlanningError
from grasp_studio.planner.record import GraspPlan

SHIPPED_SUCCESS_MODEL = "success.safetensors"


def success_model_path(config: PlannerConfig) -> Path:
    """The success checkpoint a learned plan uses (``success_model`` or the shipped one)."""
    if config.success_model is not None:
        return Path(config.success_model)
    from grasp_studio.resources import checkpoints_dir

    return checkpoints_dir() / SHIPPED_SUCCESS_MODEL


def all_paths_checked(config: PlannerConfig) -> PlannerConfig:
    """``config`` with every table-feasible path of every candidate object-checked and none
    dropped for clearance: the improved planner's whole candidate set, not only the paths
    that could beat its first passing one."""
    return dataclasses.replace(
        config,
        method="improved",
        check_block=config.n_paths,
        check_every_candidate=True,
        clearance_check=False,
    )


def shortlist(plan: GraspPlan, per_candidate: int) -> np.ndarray:
    """(K, 2) the (candidate, path) pairs the model scores: per candidate the lowest-scoring
    paths that passed every object check."""
    passed = (plan.reasons == FEASIBLE) & np.isfinite(plan.depths) & np.isfinite(plan.widths)
    rows: list[tuple[int, int]] = []
    for candidate in range(plan.n_candidates):
        paths = np.flatnonzero(passed[candidate])
        order = np.argsort(plan.scores[candidate, paths], kind="stable")[:per_candidate]
        rows.extend((candidate, int(p)) for p in paths[order])
    return np.array(rows, dtype=np.int64).reshape(-1, 2)


def plan_learned(
    object_points: np.ndarray,
    graspable_points: np.ndarray,
    table_z: float,
    gripper: GripperSpec,
    config: PlannerConfig,
    seed: int,
) -> GraspPlan:
    """Plan as the module docstring says; the plan keeps every scored path's P(success).

    Raises:
        PlanningError: no checked path, or none of the scored ones clears.
        GraspStudioError: bad inputs or settings, or no readable success model.
    """
    from grasp_studio.planner.plan import plan_grasp
    from grasp_studio.success import cached_success_model, object_cloud

    config.validate()
    path = success_model_path(config)
    model = cached_success_model(str(path), path.stat().st_mtime_ns if path.is_file() else 0)
    checked = all_paths_checked(config)
    plan = plan_grasp(
        object_points,
        graspable_points,
        table_z=table_z,
        gripper=gripper,
        config=checked,
        seed=seed,
    )
    tick = time.perf_counter()
    pairs = shortlist(plan, config.scored_per_candidate)
    candidates, paths = pairs[:, 0], pairs[:, 1]
    cloud = object_cloud(plan.voxel_points, plan.graspable_points, table_z, model.info.features)
    positions = (
        plan.centroids[candidates]
        + plan.depths[candidates, paths, None] * (plan.approach_directions[paths])
    )
    predicted = model.predict(
        cloud,
        positions,
        plan.approach_directions[paths],
        plan.closing_directions[candidates, paths],
        plan.widths[candidates, paths],
        gripper,
    )
    success = np.full(plan.reasons.shape, np.nan)
    success[candidates, paths] = predicted
    reasons = plan.reasons.copy()
    # Paths the shortlist left out stay checked but unranked: chosen only when no scored
    # path clears, by the paper's score.
    scored = np.zeros(reasons.shape, dtype=bool)
    scored[candidates, paths] = True
    unranked = np.argwhere((reasons == FEASIBLE) & ~scored)
    reasons[(reasons == FEASIBLE) & ~scored] = NOT_CHECKED
    order = [(int(c), int(p)) for c, p in pairs[np.argsort(-predicted, kind="stable")]]
    by_score = np.argsort(plan.scores[unranked[:, 0], unranked[:, 1]], kind="stable")
    order += [(int(c), int(p)) for c, p in unranked[by_score]]
    dropped: list[tuple[int, int]] = []
    chosen: tuple[int, int] | None = None
    for c, p in order:
        reason = clearance_reason(
            plan.path_grasp(c, p), plan.voxel_points, plan.voxel_size, gripper
        )
        if reason is None:
            chosen = (c, p)
            reasons[c, p] = FEASIBLE
            break
        reasons[c, p] = reason
        dropped.append((c, p))
        if len(dropped) >= config.max_dropped:
            break
    if chosen is None:
        failed = sorted({REASONS[reasons[c, p]] for c, p in dropped}) or ["no path passed"]
        raise PlanningError(
            "no_feasible_path",
            f"no checked grasp clears the object ({', '.join(failed)})",
        )
    ranked = np.where(reasons == FEASIBLE, np.nan_to_num(success, nan=-1.0), -np.inf)
    best_paths = np.where(np.isfinite(ranked).any(axis=1), np.argmax(ranked, axis=1), -1)
    best_paths = best_paths.astype(np.int64)
    best_paths[chosen[0]] = chosen[1]
    best_scores = np.array(
        [plan.scores[c, p] if p >= 0 else np.nan for c, p in enumerate(best_paths)]
    )
    timings = dict(plan.timings)
    timings["success_ms"] = (time.perf_counter() - tick) * 1e3
    timings["total_ms"] = timings.get("total_ms", 0.0) + timings["success_ms"]
    return dataclasses.replace(
        plan,
        method="learned",
        config=config,
        paths=dataclasses.replace(plan.paths, reasons=reasons),
        best_paths=best_paths,
        best_scores=best_scores,
        chosen_candidate=chosen[0],
        chosen_path=chosen[1],
        grasp=plan.path_grasp(*chosen),
        dropped=np.array(dropped, dtype=np.int64).reshape(-1, 2),
        success=success,
        timings=timings,
    )
