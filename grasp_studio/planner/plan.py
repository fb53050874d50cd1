"""Graspable points → one 6-DOF grasp: :func:`plan_grasp`, the paper's Section IV and the
improved method, stage by stage (each timed, each result kept in :class:`GraspPlan`).

The rules, and what the improved method adds, are in ``docs/planner.md``.
"""

from __future__ import annotations

import functools
import math
import time
from typing import Any

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import FRANKA_LIKE, GripperSpec
from grasp_studio.planner.clearance import clearance_reason
from grasp_studio.planner.clusters import cluster_count, cluster_points, snap_to_part
from grasp_studio.planner.config import PlannerConfig
from grasp_studio.planner.geometry import (
    closing_directions,
    column_mean,
    fibonacci_sphere,
    local_axes,
    part_extent,
    principal_axis,
    voxel_means,
)
from grasp_studio.planner.improved import ObjectChecks, choose_rolls
from grasp_studio.planner.paths import ObjectSamples, PathFans
from grasp_studio.planner.reasons import (
    FEASIBLE,
    GRIPPER_HITS_TABLE,
    NOT_CHECKED,
    REASONS,
    START_BELOW_TABLE,
    PlanningError,
)
from grasp_studio.planner.record import GraspPlan, grasp_of_path
from grasp_studio.planner.scoring import path_angles, path_scores
from grasp_studio.planner.table import lowest_gripper_offset, table_depth_limits
from grasp_studio.voxelize import check_points, grid_transform_for


def plan_grasp(
    object_points: np.ndarray,
    graspable_points: np.ndarray,
    *,
    table_z: float,
    gripper: GripperSpec = FRANKA_LIKE,
    config: PlannerConfig = PlannerConfig(),
    seed: int = 0,
) -> GraspPlan:
    """Plan one 6-DOF grasp of an object on a table (the module docstring states the rules).

    Args:
        object_points: (n, 3) object points in world metres.
        graspable_points: (g, 3) points of the predicted graspable part, world metres.
        table_z: Height of the table plane (world z is up).
        gripper: Gripper geometry.
        config: Planner settings.
        seed: K-means seed.

    Returns:
        The plan with every intermediate and the chosen grasp.

    Raises:
        PlanningError: no graspable points (``reason="no_graspable"``) or no path passes the
            checks (``reason="no_feasible_path"``).
        GraspStudioError: malformed points, non-finite table height, bad settings.
    """
    if config.method == "learned":
        from grasp_studio.planner.learned import plan_learned

        return plan_learned(object_points, graspable_points, table_z, gripper, config, seed)
    # The arrays are small (thousands × 256): a multi-threaded BLAS spends longer waking its
    # threads than computing.
    with _blas_controller().limit(limits=1, user_api="blas"):
        return _plan_grasp(object_points, graspable_points, table_z, gripper, config, seed)


def _plan_grasp(
    object_points: np.ndarray,
    graspable_points: np.ndarray,
    table_z: float,
    gripper: GripperSpec,
    config: PlannerConfig,
    seed: int,
) -> GraspPlan:
    start_time = time.perf_counter()
    timings: dict[str, float] = {}
    object_points, graspable = _check_inputs(object_points, graspable_points, table_z, config)
    tick = time.perf_counter()
    samples = _sample_object(object_points, config)
    tick = _lap(timings, "prepare_ms", tick)
    part_axis, _ = principal_axis(graspable)
    labels, centroids, centres = _cluster(graspable, part_axis, gripper, config, seed, samples)
    tick = _lap(timings, "cluster_ms", tick)
    axes, axis_sources = _candidate_axes(
        graspable, labels, centres, part_axis, samples, gripper, config
    )
    tick = _lap(timings, "pca_ms", tick)
    paths = _table_filter(centres, axes, table_z, gripper, config)
    tick = _lap(timings, "table_ms", tick)
    scores = path_scores(
        samples.score_points,
        samples.score_weights,
        centres,
        paths.outward,
        paths.angles,
        paths.feasible,
        length=gripper.approach_distance,
        unit=samples.voxel_size if config.distance_unit == "voxel" else 1.0,
        epsilon=config.epsilon,
    )
    tick = _lap(timings, "score_ms", tick)
    checks = None
    if config.method == "improved":
        checks = ObjectChecks(samples, centres, scores, paths, gripper, config, table_z)
        checks.settle(config.check_every_candidate)
        tick = _lap(timings, "object_check_ms", tick)
    if checks is not None and config.clearance_check:
        best_paths, best_scores, chosen, dropped = _select_clear(checks)
        tick = _lap(timings, "clearance_ms", tick)
    else:
        best_paths, best_scores, chosen = _select(scores, paths.reasons)
        dropped = np.zeros((0, 2), dtype=np.int64)
    path = int(best_paths[chosen])
    grasp = grasp_of_path(
        centres, paths.approach, paths.closing, paths.depths, paths.widths, chosen, path
    )
    _lap(timings, "select_ms", tick)
    timings["total_ms"] = (time.perf_counter() - start_time) * 1e3
    return GraspPlan(
        object_points=object_points,
        graspable_points=graspable,
        table_z=float(table_z),
        method=config.method,
        samples=samples,
        cluster_labels=labels,
        kmeans_centroids=centroids,
        centroids=centres,
        part_axis=part_axis,
        part_centre=column_mean(graspable),
        candidate_axes=axes,
        axis_sources=axis_sources,
        paths=paths,
        scores=scores,
        best_paths=best_paths,
        best_scores=best_scores,
        chosen_candidate=chosen,
        chosen_path=path,
        grasp=grasp,
        config=config,
        gripper=gripper,
        seed=seed,
        timings=timings,
        dropped=dropped,
    )


def _check_inputs(
    object_points: np.ndarray,
    graspable_points: np.ndarray,
    table_z: float,
    config: PlannerConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Validated (object points, graspable points) as float64 arrays."""
    config.validate()
    object_points = check_points(object_points, name="object points")
    graspable = np.asarray(graspable_points, dtype=np.float64)
    if graspable.size == 0:
        raise PlanningError(
            "no_graspable", "no graspable point: nothing to grasp (lower the threshold?)"
        )
    graspable = check_points(graspable, name="graspable points")
    if not math.isfinite(table_z):
        raise GraspStudioError(f"table_z must be finite, got {table_z}")
    return object_points, graspable


def _sample_object(object_points: np.ndarray, config: PlannerConfig) -> ObjectSamples:
    """Distance unit and point sets: a voxel of the grid the voxelizer fits to these points.

    The object checks use the object's mean point per voxel; the score sums over coarser
    cells of ``score_cell_voxels`` (or every point).
    """
    transform = grid_transform_for(object_points)
    voxel_size = transform.voxel_size
    voxel_points, counts = voxel_means(object_points, voxel_size, transform.origin)
    if config.score_cell_voxels is not None:
        score_points, score_weights = voxel_means(
            voxel_points, config.score_cell_voxels * voxel_size, transform.origin, weights=counts
        )
    else:
        score_points, score_weights = object_points, np.ones(len(object_points))
    return ObjectSamples(voxel_size, voxel_points, score_points, score_weights)


def _cluster(
    graspable: np.ndarray,
    part_axis: np.ndarray,
    gripper: GripperSpec,
    config: PlannerConfig,
    seed: int,
    samples: ObjectSamples,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K-means of the graspable part: (labels, centroids, candidates, snapped or not)."""
    if config.n_clusters is None:
        n_clusters = cluster_count(part_extent(graspable, part_axis), gripper, config.max_clusters)
    else:
        n_clusters = config.n_clusters
    labels, centroids = cluster_points(
        graspable, n_clusters, seed=seed, n_init=config.kmeans_n_init, cell=samples.voxel_size
    )
    if config.resolved_snap_candidates():
        candidates = snap_to_part(graspable, labels, centroids, radius=gripper.max_opening / 4.0)
    else:
        candidates = centroids
    return labels, centroids, candidates


def _candidate_axes(
    graspable: np.ndarray,
    labels: np.ndarray,
    candidates: np.ndarray,
    part_axis: np.ndarray,
    samples: ObjectSamples,
    gripper: GripperSpec,
    config: PlannerConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The main axis of each candidate and where it came from (see ``axis_source``)."""
    m = len(candidates)
    if config.resolved_axis_source() != "local":
        return np.repeat(part_axis[None], m, axis=0), np.zeros(m, dtype=np.uint8)
    return local_axes(
        graspable,
        labels,
        candidates,
        samples.score_points,
        radius=gripper.max_opening / 2.0,
        min_elongation=config.min_elongation,
        min_points=config.min_axis_points,
    )


def _table_filter(
    centres: np.ndarray,
    axes: np.ndarray,
    table_z: float,
    gripper: GripperSpec,
    config: PlannerConfig,
) -> PathFans:
    """Fans of paths around each candidate, each given a closing direction and depth range.

    The table filter runs first: the paper scores only the remaining paths. The paper's
    method keeps the closing direction ⟂ the axis and the candidate midway along the pads;
    the improved one searches the roll (:func:`choose_rolls`) and leaves the depth to the
    object checks.
    """
    outward = fibonacci_sphere(config.n_paths)
    approach = -outward
    radius = gripper.approach_distance
    start_points = centres[:, None, :] + radius * outward[None, :, :]
    shape = (len(centres), config.n_paths)
    reasons = np.full(shape, FEASIBLE, dtype=np.uint8)
    reasons[start_points[..., 2] < table_z] = START_BELOW_TABLE
    base_closing = closing_directions(approach, axes)
    approach_mn = np.broadcast_to(approach[None], (*shape, 3))
    floor = table_z + config.table_clearance
    centre_z = np.broadcast_to(centres[:, None, 2], shape)
    widths = np.full(shape, np.nan)
    if config.method == "paper":
        closing, rolls = base_closing, np.zeros(shape)
        low, high = table_depth_limits(
            lowest_gripper_offset(gripper, gripper.max_opening, closing, approach_mn),
            approach_mn[..., 2],
            centre_z,
            floor=floor,
            radius=radius,
        )
        # The candidate midway along the finger pads; the fingertips stop short of the table.
        depths = np.minimum(gripper.finger_depth / 2.0, high)
        reasons[(reasons == FEASIBLE) & ((depths < 0.0) | (depths < low))] = GRIPPER_HITS_TABLE
        widths[:] = gripper.max_opening
    else:
        closing, rolls, low, high = choose_rolls(
            base_closing, approach_mn, centre_z, gripper, config, floor, radius
        )
        reasons[(reasons == FEASIBLE) & (low > high)] = GRIPPER_HITS_TABLE
        depths = np.full(shape, np.nan)
    return PathFans(
        approach=approach,
        start_points=start_points,
        angles=path_angles(outward, axes),
        reasons=reasons,
        closing=closing,
        rolls=rolls,
        depth_low=low,
        depth_high=high,
        depths=depths,
        widths=widths,
    )


def _select(scores: np.ndarray, reasons: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Per candidate its lowest-scoring feasible path; the candidate whose best is lowest.

    Returns:
        ``(best path per candidate or -1, its score or NaN, chosen candidate)``.

    Raises:
        PlanningError: no path of any candidate is feasible.
    """
    m = len(scores)
    ranked = np.where(reasons == FEASIBLE, scores, np.inf)
    best_paths = np.argmin(ranked, axis=1)
    best_scores = ranked[np.arange(m), best_paths]
    best_paths = np.where(np.isfinite(best_scores), best_paths, -1)
    if not np.isfinite(best_scores).any():
        counts = np.bincount(reasons.ravel(), minlength=len(REASONS))
        detail = ", ".join(f"{REASONS[c]} {counts[c]}" for c in range(1, len(REASONS)) if counts[c])
        raise PlanningError(
            "no_feasible_path", f"no feasible approach path for {m} candidate(s) ({detail})"
        )
    chosen = int(np.argmin(best_scores))
    return best_paths, np.where(best_paths >= 0, best_scores, np.nan), chosen


def _select_clear(checks: ObjectChecks) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """:func:`_select`, each choice first put to the clearance check.

    A path that fails it is dropped (its reason code replaces ``feasible``), the object checks
    go on where a dropped path leaves unchecked paths scoring lower than the next choice
    (:meth:`ObjectChecks.settle`), and the choice repeats. After ``config.max_dropped`` drops
    the plan gives up.

    Returns:
        ``(best paths, best scores, chosen candidate, dropped (k, 2) candidate and path)``.

    Raises:
        PlanningError: no path is left (``no_feasible_path``).
    """
    paths, reasons = checks.fans, checks.fans.reasons
    dropped: list[tuple[int, int]] = []
    while True:
        best_paths, best_scores, chosen = _select(checks.scores, reasons)
        path = int(best_paths[chosen])
        grasp = grasp_of_path(
            checks.centres, paths.approach, paths.closing, paths.depths, paths.widths, chosen, path
        )
        reason = clearance_reason(
            grasp, checks.samples.voxel_points, checks.samples.voxel_size, checks.gripper
        )
        if reason is None:
            return best_paths, best_scores, chosen, np.array(dropped, np.int64).reshape(-1, 2)
        reasons[chosen, path] = reason
        dropped.append((chosen, path))
        if len(dropped) >= checks.config.max_dropped:
            reasons[reasons == FEASIBLE] = NOT_CHECKED
            continue  # _select raises, naming the dropped paths' reasons
        checks.settle(checks.config.check_every_candidate)


@functools.lru_cache(maxsize=1)
def _blas_controller() -> Any:
    """The process's thread-pool controller (finding the libraries is slow: do it once)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _lap(timings: dict[str, float], name: str, tick: float) -> float:
    now = time.perf_counter()
    timings[name] = (now - tick) * 1e3
    return now
