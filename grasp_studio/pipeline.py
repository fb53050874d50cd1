"""The chain from points to a grasp: denoise → voxelize → predict → plan, each stage timed.

Used by the ``plan`` and ``bench`` commands, the simulator and the studio. Pure: arrays and a
loaded :class:`~grasp_studio.predict.Predictor` in, a :class:`PipelineResult` out.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grasp_studio.denoise import DenoiseConfig, DenoiseResult, denoise_points
from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import FRANKA_LIKE, Grasp, GripperSpec
from grasp_studio.planner import (
    GraspPlan,
    PlanAttempt,
    PlannerConfig,
    PlanningError,
    SourcedAttempt,
    plan_on_voxels,
)
from grasp_studio.predict import DEFAULT_THRESHOLD, GridPredictor
from grasp_studio.voxelize import (
    DATASET_POINTS,
    VoxelGrid,
    check_points,
    network_input_grid,
    spread_to_occupied,
    voxelize_points,
)

BEST_GUESS_FRACTION = 0.5
# Below this the network has no opinion worth grasping on: keep "no graspable part".
BEST_GUESS_FLOOR = 0.05


def _require_unit_interval(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise GraspStudioError(f"{name} must lie in [0, 1], got {value}")


def select_graspable_voxels(
    probabilities: np.ndarray,
    occupancy: np.ndarray,
    *,
    threshold: float,
    best_guess_fraction: float = BEST_GUESS_FRACTION,
) -> tuple[np.ndarray, float]:
    """Occupied voxels predicted graspable, and the probability cut that chose them.

    Normally the cut is ``threshold``. When no occupied voxel reaches it but the network's
    highest occupied probability is at least :data:`BEST_GUESS_FLOOR`, the cut becomes
    ``best_guess_fraction`` times that highest probability: the network's best guess (a
    grasp planned on it can still succeed; "no graspable part" cannot). 0 turns it off.

    Raises:
        GraspStudioError: a threshold or fraction outside [0, 1].
    """
    _require_unit_interval("threshold", threshold)
    _require_unit_interval("best-guess fraction", best_guess_fraction)
    occupied = np.asarray(occupancy, dtype=bool)
    selected = (probabilities >= threshold) & occupied
    if selected.any() or best_guess_fraction == 0.0 or not occupied.any():
        return selected, threshold
    highest = float(probabilities[occupied].max())
    if highest < BEST_GUESS_FLOOR:
        return selected, threshold
    cut = best_guess_fraction * highest
    return (probabilities >= cut) & occupied, cut


@dataclass
class PipelineResult:
    """Everything one pass of the chain produced.

    Attributes:
        points: (n, 3) object points, world metres, as cleaned by ``denoise`` (these are
            voxelized and planned on).
        grid: The occupancy grid of all the points and its transform (voxel ↔ world).
        network_grid: The network's input: a dataset-density subset of the points in the same
            transform (see :func:`~grasp_studio.voxelize.network_input_grid`); equal to
            ``grid`` for clouds of at most that many points.
        network_probabilities: (32, 32, 32) the network's output on ``network_grid``.
        probabilities: (32, 32, 32) graspable probability per voxel of ``grid``: the
            network's, carried to voxels only the full cloud fills from their neighbours.
        graspable_voxels: (32, 32, 32) bool: the voxels planned on: occupied with
            probability ≥ ``cut``, or those the geometric fallback chose
            (``graspable_source``).
        graspable_point_mask: (n,) bool: points lying in a graspable voxel.
        threshold: Probability threshold asked for.
        cut: Probability cut applied: ``threshold``, or lower for a best guess (see
            :func:`select_graspable_voxels`).
        table_z: Table height given to the planner.
        architecture: Network that predicted.
        plan: The grasp plan, or None when planning failed (or was not asked for).
        error: The :class:`PlanningError` when planning failed (``error.reason`` says why).
        timings: Wall-clock milliseconds: ``denoise_ms``, ``voxelize_ms``, ``predict_ms``,
            ``plan_ms``, ``total_ms``.
        cpu_timings: The same stages in CPU time of this process (all its threads): on a
            shared, busy machine the wall clock also counts time spent waiting for a core.
        prediction_cached: The predictor answered from its cache (the network did not run);
            set by callers that put a cache in front of the network, such as the studio.
        denoise: What the cleaning stage dropped and moved (None: not run).
        graspable_source: What the plan stood on: ``"learned"`` (the network's voxels),
            ``"fallback"`` (they gave no grasp; the geometric fallback was planned on) or
            ``"geometry"`` (geometry only), see :mod:`grasp_studio.planner.fallback`; or
            ``"labels"``: given labels, planned on by the caller (the studio's painted ones).
        learned_voxels: (32, 32, 32) bool, the network's graspable voxels (equal to
            ``graspable_voxels`` unless geometry was planned on).
        learned_error: Why the learned voxels gave no grasp, when the fallback was tried.
    """

    points: np.ndarray
    grid: VoxelGrid
    network_grid: VoxelGrid
    network_probabilities: np.ndarray
    probabilities: np.ndarray
    graspable_voxels: np.ndarray
    graspable_point_mask: np.ndarray
    threshold: float
    cut: float
    table_z: float
    architecture: str
    plan: GraspPlan | None
    error: PlanningError | None
    timings: dict[str, float] = field(default_factory=dict)
    cpu_timings: dict[str, float] = field(default_factory=dict)
    prediction_cached: bool = False
    denoise: DenoiseResult | None = None
    graspable_source: str = "learned"
    learned_voxels: np.ndarray | None = None
    learned_error: PlanningError | None = None

    @property
    def grasp(self) -> Grasp | None:
        """The chosen grasp, or None when planning failed."""
        return None if self.plan is None else self.plan.grasp

    @property
    def best_guess(self) -> bool:
        """Whether no voxel reached the threshold and the network's best guess was used."""
        return self.cut < self.threshold

    @property
    def graspable_points(self) -> np.ndarray:
        """(g, 3) object points in graspable voxels."""
        return self.points[self.graspable_point_mask]

    def summary(self) -> dict[str, Any]:
        """JSON-friendly digest: the grasp (or the error), counts and timings."""
        data: dict[str, Any] = {
            "architecture": self.architecture,
            "threshold": self.threshold,
            "cut": self.cut,
            "best_guess": self.best_guess,
            "graspable_source": self.graspable_source,
            "table_z": self.table_z,
            "n_points": len(self.points),
            "n_occupied_voxels": int(self.grid.occupancy.sum()),
            "n_network_voxels": int(self.network_grid.occupancy.sum()),
            "n_graspable_voxels": int(self.graspable_voxels.sum()),
            "n_graspable_points": int(self.graspable_point_mask.sum()),
            "grid": self.grid.transform.to_dict(),
            "timings": dict(self.timings),
            "cpu_timings": dict(self.cpu_timings),
        }
        if self.plan is not None:
            data["plan"] = self.plan.summary()
        if self.error is not None:
            data["error"] = {"reason": self.error.reason, "message": str(self.error)}
        if self.learned_error is not None:
            data["learned_error"] = {
                "reason": self.learned_error.reason,
                "message": str(self.learned_error),
            }
        if self.denoise is not None:
            data["denoise"] = self.denoise.summary()
        return data


@dataclass(frozen=True)
class PipelineConfig:
    """The chain's settings (:func:`run_pipeline`).

    Attributes:
        threshold: Probability at or above which a voxel counts as graspable.
        planner: Planner settings.
        gripper: Gripper geometry.
        network_points: The network sees at most this many of the points (the density it was
            trained on); 0: all of them.
        best_guess_fraction: When no voxel reaches ``threshold``, plan on those within this
            fraction of the highest probability (see :func:`select_graspable_voxels`); 0: off.
        denoise: Cleaning before voxelizing (:mod:`grasp_studio.denoise`); None: none.
    """

    threshold: float = DEFAULT_THRESHOLD
    planner: PlannerConfig = PlannerConfig()
    gripper: GripperSpec = FRANKA_LIKE
    network_points: int = DATASET_POINTS
    best_guess_fraction: float = BEST_GUESS_FRACTION
    denoise: DenoiseConfig | None = DenoiseConfig()

    def validate(self) -> None:
        """Raise :class:`GraspStudioError` for settings that cannot work."""
        _require_unit_interval("threshold", self.threshold)
        _require_unit_interval("best-guess fraction", self.best_guess_fraction)


def run_pipeline(
    points: np.ndarray,
    predictor: GridPredictor,
    *,
    table_z: float,
    config: PipelineConfig = PipelineConfig(),
    seed: int = 0,
    plan: bool = True,
    cleaned: DenoiseResult | None = None,
) -> PipelineResult:
    """Points → cleaned points → occupancy grid → graspable voxels → grasp plan.

    The graspable part handed to the planner is the object points lying in voxels that are
    occupied and predicted graspable (finer than the voxel centres); when they give no grasp,
    the planner's geometric fallback (``config.planner.graspable``, see
    :func:`~grasp_studio.planner.plan_on_voxels`).

    Args:
        points: (n, 3) object points in world metres.
        predictor: A loaded network.
        table_z: Height of the table the object stands on.
        config: The chain's settings.
        seed: Planner (K-means) seed; also seeds the network's point subset.
        plan: False stops after the prediction (``plan`` and ``error`` None, ``plan_ms`` 0):
            for a caller that plans on labels of its own instead.
        cleaned: ``config.denoise``'s result on these same ``points``, kept by the caller
            from an earlier run (the studio keeps it while only knobs change); None: clean
            here.

    Returns:
        The result; a failed plan is reported in ``result.error``, not raised.

    Raises:
        GraspStudioError: malformed points, or a threshold or fraction outside [0, 1].
    """
    config.validate()
    threshold, denoise = config.threshold, config.denoise
    clocks = [(time.perf_counter(), time.process_time())]
    if denoise is None:
        cleaned = None
    elif cleaned is None:
        cleaned = denoise_points(check_points(points), table_z=table_z, config=denoise)
    if cleaned is not None:
        points = cleaned.points
    clocks.append((time.perf_counter(), time.process_time()))
    grid = voxelize_points(points)
    network_grid = network_input_grid(points, grid, max_points=config.network_points, seed=seed)
    clocks.append((time.perf_counter(), time.process_time()))
    network_probabilities = predictor.predict(network_grid.occupancy)
    probabilities = (
        network_probabilities
        if network_grid is grid  # the network saw every point: nothing to carry over
        else spread_to_occupied(network_probabilities, network_grid.occupancy, grid.occupancy)
    )
    clocks.append((time.perf_counter(), time.process_time()))
    graspable_voxels, cut = select_graspable_voxels(
        probabilities,
        grid.occupancy,
        threshold=threshold,
        best_guess_fraction=config.best_guess_fraction,
    )
    object_points = np.asarray(points, dtype=np.float64)
    if plan:
        sourced = plan_on_voxels(
            object_points,
            grid,
            graspable_voxels,
            table_z=table_z,
            gripper=config.gripper,
            config=config.planner,
            seed=seed,
        )
    else:
        sourced = SourcedAttempt(PlanAttempt(None, None, 0.0), "learned", graspable_voxels)
    attempt = sourced.attempt
    point_mask = sourced.voxels.reshape(-1)[grid.point_index]
    clocks.append((time.perf_counter(), time.process_time()))
    wall, cpu = zip(*clocks, strict=True)
    return PipelineResult(
        points=object_points,
        grid=grid,
        network_grid=network_grid,
        network_probabilities=network_probabilities,
        probabilities=probabilities,
        graspable_voxels=sourced.voxels,
        graspable_point_mask=point_mask,
        threshold=threshold,
        cut=cut,
        table_z=float(table_z),
        architecture=predictor.architecture,
        plan=attempt.plan,
        error=attempt.error,
        timings=_stage_ms(wall),
        cpu_timings=_stage_ms(cpu),
        denoise=cleaned,
        graspable_source=sourced.source,
        learned_voxels=graspable_voxels,
        learned_error=sourced.learned_error,
    )


def _stage_ms(ticks: tuple[float, ...]) -> dict[str, float]:
    """Stage durations in ms from the clock read before denoise, voxelize, predict, plan and
    after."""
    return {
        "denoise_ms": (ticks[1] - ticks[0]) * 1e3,
        "voxelize_ms": (ticks[2] - ticks[1]) * 1e3,
        "predict_ms": (ticks[3] - ticks[2]) * 1e3,
        "plan_ms": (ticks[4] - ticks[3]) * 1e3,
        "total_ms": (ticks[4] - ticks[0]) * 1e3,
    }
