"""One decision of a clearing round: the scene cloud to the chosen grasp (see docs/clutter.md).

Split the cloud into segments (:mod:`grasp_studio.segmentation`; ``segmentation="true"`` reads
the simulator's ids instead, an ablation); per segment voxelize, predict and plan
(:func:`~grasp_studio.pipeline.run_pipeline`), then keep the plan's best grasp whose gripper
clears the rest of the scene (:mod:`~grasp_studio.planner.scene_clearance`). Segments are
planned highest first, those under ``defer_below`` points last; of their grasps the one with
the most clearance wins, clearances beyond ``clearance_cap`` counting as equal (then the higher
object wins), so planning stops at the first grasp clear by the cap (``plan_all`` plans every
segment). Only when no segment gave a grasp are the blocked ones, and those without a feasible
path, planned again with every path checked."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from grasp_studio.pipeline import PipelineConfig, run_pipeline
from grasp_studio.planner import (
    PlannerConfig,
    choose_clear_of_scene,
    obstacle_points,
    plan_on_voxels,
)
from grasp_studio.predict import NonFiniteOutputError
from grasp_studio.segmentation import segment_scene, segments_from_ids
from grasp_studio.simulation.perception import render_points

BLOCKED = "blocked_by_scene"
# The segments a decision without a grasp plans once more (_widened).
RETRIED = (BLOCKED, "no_feasible_path")

if TYPE_CHECKING:
    from grasp_studio.grasp import Grasp
    from grasp_studio.predict import Predictor
    from grasp_studio.simulation.clutter_round import ClutterConfig, SceneWorld


@dataclass
class SegmentOption:
    """One segment's outcome in one decision.

    Attributes:
        segment: Segment number; n_points: its points.
        grasp: Its grasp that clears the scene, or None.
        clearance: That grasp's clearance (m).
        reason: Why it has no grasp (the planner's error or ``blocked_by_scene``), else "".
        rejected: Paths the scene check rejected, by reason.
        source: What the plan stood on (``learned``, ``fallback``, ``geometry``).
        top_z: Highest point of the segment.
        pipeline: The pipeline record (kept for the studio; dropped from logs).
        choice: The scene check's record (kept for the studio).
    """

    segment: int
    n_points: int
    grasp: Grasp | None
    clearance: float
    reason: str
    rejected: dict[str, int]
    source: str
    top_z: float
    pipeline: Any = None
    choice: Any = None

    def rank(self, cap: float) -> tuple[float, float]:
        """Sort key, best first (module docstring)."""
        return (-min(self.clearance, cap), -self.top_z)

    def to_dict(self) -> dict[str, Any]:
        return {
            "segment": self.segment,
            "n_points": self.n_points,
            "grasp": None if self.grasp is None else self.grasp.to_dict(),
            "clearance": None if not math.isfinite(self.clearance) else self.clearance,
            "reason": self.reason,
            "rejected": self.rejected,
            "source": self.source,
            "top_z": self.top_z,
        }


@dataclass
class Decision:
    """One perception → grasp decision of a round.

    Attributes:
        points: (N, 3) the scene cloud; labels: (N,) its segments (-1: table, noise).
        options: Every segment's option; chosen: index of the chosen one (-1: none).
        why: One line on why it was chosen.
        timings: ``render_ms``, ``segment_ms``, ``plan_ms`` (all segments planned),
            ``decision_ms`` (segment and plan, wall clock) and ``decision_cpu_ms`` (the same in
            this process's CPU time: a shared machine's wall clock also counts waiting).
    """

    points: np.ndarray
    labels: np.ndarray
    options: list[SegmentOption]
    chosen: int
    why: str
    timings: dict[str, float]

    @property
    def grasp(self) -> Grasp | None:
        return None if self.chosen < 0 else self.options[self.chosen].grasp


def decide(
    world: SceneWorld,
    predictor: Predictor,
    config: ClutterConfig,
    seed: int,
) -> tuple[Decision, np.ndarray]:
    """Perceive the scene and choose its grasp; also returns the points' true body ids."""
    trial = config.trial
    tick = time.perf_counter()
    points, ids, views = render_points(world.client, trial.cameras, table_z=trial.table_z)
    ids = np.where(ids == world.table, -1, ids)
    # Where each point was seen from: the convex clustering turns its normals to the cameras.
    viewpoints = np.repeat([v.eye for v in views], [v.n_points for v in views], axis=0)
    render_ms = (time.perf_counter() - tick) * 1e3
    start, cpu_start = time.perf_counter(), time.process_time()
    if config.segmentation == "true":
        segmentation = segments_from_ids(
            points, ids, table_z=trial.table_z, config=config.segmenter
        )
    else:
        segmentation = segment_scene(
            points, table_z=trial.table_z, config=config.segmenter, viewpoints=viewpoints
        )
    segment_ms = (time.perf_counter() - start) * 1e3
    labels = segmentation.labels
    options: list[SegmentOption] = []
    order = _segment_order(points, labels, segmentation.n_segments, config.defer_below)
    for k in order:
        options.append(_plan_segment(points, labels, k, predictor, config, seed))
        if config.plan_all and options[-1].reason == BLOCKED:
            options[-1] = _widened(options[-1], points, labels, config, seed)
        if not config.plan_all and options[-1].clearance >= config.clearance_cap:
            break  # clear by the cap: no other segment can rank higher on clearance
    if not config.plan_all and all(o.grasp is None for o in options):
        # No segment gave a grasp: plan the blocked ones and those without a feasible path
        # once more, every path checked.
        for i, option in enumerate(options):
            if option.reason in RETRIED and option.pipeline is not None:
                options[i] = _widened(option, points, labels, config, seed)
                if options[i].clearance >= config.clearance_cap:
                    break
    graspable = [i for i, o in enumerate(options) if o.grasp is not None]
    chosen = min(graspable, key=lambda i: options[i].rank(config.clearance_cap), default=-1)
    decision_ms = (time.perf_counter() - start) * 1e3
    decision_cpu_ms = (time.process_time() - cpu_start) * 1e3
    why = _why(options, chosen)
    timings = {
        "render_ms": render_ms,
        "segment_ms": segment_ms,
        "plan_ms": decision_ms - segment_ms,
        "decision_ms": decision_ms,
        "decision_cpu_ms": decision_cpu_ms,
    }
    return Decision(points, labels, options, chosen, why, timings), ids


def _segment_order(points: np.ndarray, labels: np.ndarray, n: int, defer_below: int) -> list[int]:
    """Segments by their highest point, highest first (on a pile the top objects are free);
    segments of fewer than ``defer_below`` points (a piece of an object, a glimpse of one
    under others) after all the rest."""
    tops = [float(points[labels == k, 2].max()) for k in range(n)]
    small = np.bincount(labels[labels >= 0], minlength=n) < defer_below
    return sorted(range(n), key=lambda k: (bool(small[k]), -tops[k]))


def _obstacles(
    points: np.ndarray, labels: np.ndarray, segment: int, config: ClutterConfig
) -> np.ndarray:
    """Everything not in ``segment`` and not the table (noise included), as obstacle points."""
    table = config.trial.table_z + config.segmenter.table_margin
    others = points[(labels != segment) & (points[:, 2] > table)]
    return obstacle_points(others, config.scene_check.cell)


def _plan_segment(
    points: np.ndarray,
    labels: np.ndarray,
    segment: int,
    predictor: Predictor,
    config: ClutterConfig,
    seed: int,
) -> SegmentOption:
    trial = config.trial
    inside = labels == segment
    target = points[inside]
    top_z = float(target[:, 2].max())
    n_points = int(inside.sum())

    def failed(reason: str, source: str, pipeline: Any) -> SegmentOption:
        return SegmentOption(
            segment=segment,
            n_points=n_points,
            top_z=top_z,
            grasp=None,
            clearance=-math.inf,
            reason=reason,
            rejected={},
            source=source,
            pipeline=pipeline,
        )

    try:
        chain = PipelineConfig(
            threshold=trial.threshold,
            planner=trial.planner,
            gripper=trial.gripper,
            best_guess_fraction=trial.best_guess_fraction,
            denoise=trial.denoise,
        )
        pipeline = run_pipeline(target, predictor, table_z=trial.table_z, config=chain, seed=seed)
    except NonFiniteOutputError as error:
        return failed(str(error), "learned", None)
    if pipeline.plan is None:
        reason = "no_graspable_part" if pipeline.error is None else pipeline.error.reason
        return failed(reason, pipeline.graspable_source, pipeline)
    obstacles = _obstacles(points, labels, segment, config)
    choice = choose_clear_of_scene(pipeline.plan, obstacles, config=config.scene_check)
    return SegmentOption(
        segment=segment,
        n_points=n_points,
        top_z=top_z,
        grasp=choice.grasp,
        clearance=choice.clearance if choice.grasp is not None else -math.inf,
        reason="" if choice.grasp is not None else BLOCKED,
        rejected=choice.rejected_counts(),
        source=pipeline.graspable_source,
        pipeline=pipeline,
        choice=choice,
    )


def _widened(
    option: SegmentOption,
    points: np.ndarray,
    labels: np.ndarray,
    config: ClutterConfig,
    seed: int,
) -> SegmentOption:
    """A segment planned again with every path checked and the planner's own drop limit.

    The improved planner checks paths in blocks and stops at the first block that passes, and
    a round's planner gives up after ``max_dropped`` paths fail its clearance check: when the
    scene blocked every path checked, or none was feasible, the other paths may still serve.
    """
    planner = config.trial.planner
    if planner.method == "paper":
        return option
    wider = replace(planner, check_block=planner.n_paths, max_dropped=PlannerConfig().max_dropped)
    if wider == planner:
        return option
    trial, pipeline = config.trial, option.pipeline
    replanned = plan_on_voxels(
        pipeline.points,
        pipeline.grid,
        pipeline.graspable_voxels,
        table_z=trial.table_z,
        gripper=trial.gripper,
        config=wider,
        seed=seed,
    )
    if replanned.attempt.plan is None:
        return option
    obstacles = _obstacles(points, labels, option.segment, config)
    choice = choose_clear_of_scene(replanned.attempt.plan, obstacles, config=config.scene_check)
    if option.choice is not None:
        choice.rejected = option.choice.rejected + choice.rejected
    return replace(
        option,
        grasp=choice.grasp,
        clearance=choice.clearance if choice.grasp is not None else -math.inf,
        reason="" if choice.grasp is not None else BLOCKED,
        rejected=choice.rejected_counts(),
        choice=choice,
    )


def _why(options: list[SegmentOption], chosen: int) -> str:
    if chosen < 0:
        reasons = ", ".join(f"segment {o.segment}: {o.reason}" for o in options)
        return f"no segment gives a grasp ({reasons or 'nothing seen on the table'})"
    o = options[chosen]
    rejected = sum(o.rejected.values())
    detail = ", ".join(f"{k} {v}" for k, v in o.rejected.items())
    clearance = "nothing near" if not math.isfinite(o.clearance) else f"{o.clearance * 100:.1f} cm"
    return (
        f"segment {o.segment} of {len(options)} ({o.n_points} points, {o.source} part): "
        f"clearance to the rest of the scene {clearance}; {rejected} path(s) rejected first"
        + (f" ({detail})" if detail else "")
    )
