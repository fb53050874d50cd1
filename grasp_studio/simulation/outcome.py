"""How a simulated grasp trial ended: the failure modes (see :mod:`grasp_studio.simulation.trial`)
and the :class:`TrialResult` record."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from grasp_studio.grasp import Grasp
from grasp_studio.simulation.replay import Replay

FAILURE_MODES: tuple[str, ...] = (
    "network_not_finite",
    "no_graspable_part",
    "no_feasible_path",
    "collision_on_approach",
    "empty_grasp",
    "slipped_during_lift",
    "lost_in_shake",
)


@dataclass
class TrialResult:
    """What one trial did and how it ended.

    Attributes:
        object_name: Name of the object.
        category: Its category (None if unknown).
        seed: Trial seed.
        success: Whether the object was still held after the slip check.
        failure_mode: One of :data:`FAILURE_MODES`, None on success.
        pipeline: The pipeline's record (grid, probabilities, plan), None if a grasp was given.
        grasp: The executed grasp, None if planning failed.
        replay: The replay record (empty if ``record_replay`` was off).
        timings: Wall-clock ``perception_ms``, ``plan_ms``, ``physics_ms``, ``total_ms``, and
            ``cpu_ms``, the CPU time of the whole trial (this process's threads; on a shared
            machine the wall clock also counts time spent waiting for a core).
        placement: ``x``, ``y``, ``yaw`` of the object on the table.
        points: (N, 3) the perceived points (after density and noise) handed to the pipeline.
        message: One line on why it failed (empty on success).
        plan_summary: The planner's digest (``GraspPlan.summary()``), None without a plan.
        best_guess: Whether the plan stood on the network's best guess (no voxel reached the
            threshold).
        graspable_source: What the plan stood on: ``"learned"``, ``"fallback"`` (the
            geometric fallback after the learned part gave no grasp) or ``"geometry"``; None
            when no pipeline ran (a given grasp).
    """

    object_name: str
    category: str | None
    seed: int
    success: bool
    failure_mode: str | None
    pipeline: Any
    grasp: Grasp | None
    replay: Replay
    timings: dict[str, float]
    placement: dict[str, float]
    points: np.ndarray
    message: str = ""
    plan_summary: dict[str, Any] | None = None
    best_guess: bool = False
    graspable_source: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly digest (no arrays but the grasp); one line of the trials log."""
        return {
            "object_name": self.object_name,
            "category": self.category,
            "seed": self.seed,
            "success": self.success,
            "failure_mode": self.failure_mode,
            "message": self.message,
            "grasp": None if self.grasp is None else self.grasp.to_dict(),
            "plan": self.plan_summary,
            "best_guess": self.best_guess,
            "graspable_source": self.graspable_source,
            "placement": self.placement,
            "n_points": len(self.points),
            "timings": self.timings,
        }

    def to_json(self) -> str:
        """:meth:`to_dict` as one compact line of JSON."""
        return json.dumps(self.to_dict(), separators=(",", ":"))
