"""Why a path fails (the reason codes of ``GraspPlan.reasons``) and why a plan fails."""

from __future__ import annotations

from typing import Any, Literal

from grasp_studio.errors import GraspStudioError

# Reason codes of GraspPlan.reasons, index = code.
REASONS: tuple[str, ...] = (
    "feasible",
    "start_below_table",
    "gripper_hits_table",
    "part_too_wide",
    "hits_object",
    "not_checked",
    "nothing_between_pads",
    "too_shallow",
    # The clearance check of the chosen grasp against the voxels (planner.clearance): a path
    # that passed every check above and was dropped before it was chosen.
    "fingers_hit_voxels",
    "approach_hits_voxels",
    "nothing_between_fingers",
    "wider_than_opening",
)
(
    FEASIBLE,
    START_BELOW_TABLE,
    GRIPPER_HITS_TABLE,
    PART_TOO_WIDE,
    HITS_OBJECT,
    NOT_CHECKED,
    NOTHING_BETWEEN_PADS,
    TOO_SHALLOW,
    FINGERS_HIT_VOXELS,
    APPROACH_HITS_VOXELS,
    NOTHING_BETWEEN_FINGERS,
    WIDER_THAN_OPENING,
) = range(12)
# The reasons of a path the clearance check dropped.
DROPPED_REASONS: tuple[int, ...] = (
    FINGERS_HIT_VOXELS,
    APPROACH_HITS_VOXELS,
    NOTHING_BETWEEN_FINGERS,
    WIDER_THAN_OPENING,
)


class PlanningError(GraspStudioError):
    """No grasp can be planned; ``reason`` is ``"no_graspable"`` or ``"no_feasible_path"``."""

    def __init__(self, reason: Literal["no_graspable", "no_feasible_path"], message: str):
        super().__init__(message)
        self.reason = reason

    def __reduce__(self) -> tuple[Any, ...]:
        # Survive pickling (trials run in worker processes): rebuild with both arguments.
        return (type(self), (self.reason, str(self)))
