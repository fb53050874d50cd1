"""The work a tab hands to the worker pool: a pipeline run and a simulator trial.

These only wire the stages (:func:`grasp_studio.pipeline.run_pipeline`, the planner, the
simulator) to a :class:`~grasp_studio.studio.session.PipelineRequest` or the session's knobs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from grasp_studio.grasp import Grasp
from grasp_studio.objects import GraspObject
from grasp_studio.rotations import yaw_matrix
from grasp_studio.studio import StudioError
from grasp_studio.studio.network_registry import NetworkRegistry
from grasp_studio.studio.session import PipelineRequest, StudioSession


def planner_config(clusters: int, method: str = "improved") -> Any:
    """Planner settings for the studio's planner and cluster knobs (0: the size rule)."""
    from grasp_studio.planner import PlannerConfig

    # Every candidate checked: the panel offers each candidate's best grasp.
    return PlannerConfig(
        method=method,  # type: ignore[arg-type]
        n_clusters=clusters if clusters > 0 else None,
        check_every_candidate=True,
    )


class CleaningCache:
    """The last few clouds' cleaning (:func:`grasp_studio.denoise.denoise_points`), by content.

    A threshold, cluster or label change keeps the cloud: its cleaning (most of a refresh's
    time on 30 000 points) is reused instead of run again. Shared by the worker threads.
    """

    def __init__(self, capacity: int = 4) -> None:
        self.capacity = capacity
        self._entries: OrderedDict[tuple[bytes, float], Any] = OrderedDict()
        self._lock = threading.Lock()

    def clean(self, points: np.ndarray, table_z: float) -> Any:
        """The default cleaning of ``points`` on a table at ``table_z``, from the cache if kept."""
        from grasp_studio.denoise import denoise_points
        from grasp_studio.voxelize import check_points

        points = check_points(points)
        key = (hashlib.blake2b(points.tobytes(), digest_size=16).digest(), float(table_z))
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                return self._entries[key]
        cleaned = denoise_points(points, table_z=table_z)
        with self._lock:
            self._entries[key] = cleaned
            while len(self._entries) > self.capacity:
                self._entries.popitem(last=False)
        return cleaned


CLEANING = CleaningCache()


def compute_pipeline(request: PipelineRequest, registry: NetworkRegistry, table_z: float) -> Any:
    """Run :func:`grasp_studio.pipeline.run_pipeline` for a request (on a worker thread).

    With ``request.plan_labels`` the grasp is planned on the painted graspable points instead
    of the predicted ones (the prediction is still shown): what would the planner do with
    perfect labels? The planner runs once either way.

    Returns:
        The :class:`~grasp_studio.pipeline.PipelineResult` (a failed plan is in ``.error``).
    """
    from grasp_studio.pipeline import PipelineConfig, run_pipeline
    from grasp_studio.planner import plan_on_labels

    config = planner_config(request.clusters, request.planner)
    predictor = registry.get(request.network)
    result = run_pipeline(
        request.points,
        predictor,
        table_z=table_z,
        config=PipelineConfig(threshold=request.threshold, planner=config),
        seed=request.seed,
        plan=request.plan_labels is None,
        cleaned=CLEANING.clean(request.points, table_z),
    )
    result = dataclasses.replace(result, prediction_cached=predictor.last_answer_cached())
    if request.plan_labels is None:
        return result
    cpu_start = time.process_time()
    attempt = plan_on_labels(
        request.points, request.plan_labels, table_z=table_z, config=config, seed=request.seed
    )
    cpu_ms = (time.process_time() - cpu_start) * 1e3
    timings = {
        **result.timings,
        "plan_ms": attempt.plan_ms,
        "total_ms": result.timings["total_ms"] + attempt.plan_ms,
    }
    cpu_timings = {
        **result.cpu_timings,
        "plan_ms": cpu_ms,
        "total_ms": result.cpu_timings["total_ms"] + cpu_ms,
    }
    return dataclasses.replace(
        result,
        plan=attempt.plan,
        error=attempt.error,
        graspable_source="labels",
        timings=timings,
        cpu_timings=cpu_timings,
    )


def grasp_in_placement(grasp: Grasp, placement: dict[str, float], table_z: float) -> Grasp:
    """Move a grasp planned in the object's resting frame to where a trial placed the object.

    Args:
        grasp: Grasp in the resting frame (object centred, bottom at the table height).
        placement: ``x``, ``y``, ``yaw`` of the trial (see
            :func:`grasp_studio.simulation.trial.object_placement`).
        table_z: Table height of the trial.
    """
    rotation = yaw_matrix(placement["yaw"])
    offset = np.array([placement["x"], placement["y"], table_z])
    return Grasp(
        position=rotation @ grasp.position + offset,
        approach=rotation @ grasp.approach,
        closing=rotation @ grasp.closing,
        width=grasp.width,
    )


def trial_config(session: StudioSession, table_z: float) -> Any:
    """Trial settings from the session's knobs (complete surface, the paper's setting)."""
    from grasp_studio.simulation import TrialConfig

    return TrialConfig(
        perception="complete",
        density=session.density,
        noise=session.noise_voxels,
        threshold=session.threshold,
        planner=planner_config(session.clusters, session.planner),
        table_z=table_z,
    )


def run_grasp_trial(
    obj: GraspObject,
    predictor: Any,
    *,
    seed: int,
    config: Any,
    grasp: Grasp | None = None,
    progress: Callable[[float], None] | None = None,
) -> Any:
    """One PyBullet trial; a studio grasp (resting frame) is moved to the trial's placement.

    Raises:
        StudioError: the object has no mesh (point clouds cannot be simulated).
    """
    from grasp_studio.simulation import object_placement, run_trial

    if obj.mesh is None:
        raise StudioError(f"{obj.name} is a point cloud: the simulator needs a mesh")
    if grasp is not None:
        grasp = grasp_in_placement(grasp, object_placement(seed, config), config.table_z)
    return run_trial(obj, predictor, seed=seed, config=config, grasp=grasp, progress=progress)
