"""The last check before a grasp is chosen: the open gripper against the object's voxels.

The improved method's object checks (:mod:`~grasp_studio.planner.improved`) test the object's
points against each path's finger and palm slabs. This check tests the grasp they propose as
the gripper will be: the three boxes of :meth:`GripperSpec.boxes` at the planned opening,
posed by the grasp, against the object's occupied voxels, each the ball inscribed in a voxel
(diameter one voxel edge) centred on the voxel's mean point, where the seen surface lies
inside it. In order, the first failure names the reason:

1. ``fingers_hit_voxels``: at the grasp pose a finger (or the palm) overlaps a voxel;
2. ``approach_hits_voxels``: the boxes swept back along the approach to the pre-grasp
   (``approach_distance``) overlap a voxel: the gripper would meet the object on its way in;
3. ``nothing_between_fingers``: no voxel lies between the finger pads (an empty grasp);
4. ``wider_than_opening``: the voxels between the pads span more than the opening (or the
   opening exceeds the gripper's).

Balls, not the voxels' cubes: a cube seen from a grasp frame turned against the grid reaches
up to √3 half edges out at its corners, so a thin part (a lamp's stem, one voxel across) would
block every slanted grasp whose pads sit a clearance beside it. A ball reaches half an edge
in every direction; box against ball is exact (the distance to the box's nearest point).
"""

from __future__ import annotations

import numpy as np

from grasp_studio.grasp import Grasp, GripperBox, GripperSpec
from grasp_studio.planner.reasons import (
    APPROACH_HITS_VOXELS,
    FINGERS_HIT_VOXELS,
    NOTHING_BETWEEN_FINGERS,
    WIDER_THAN_OPENING,
)


def clearance_reason(
    grasp: Grasp,
    voxel_points: np.ndarray,
    voxel_size: float,
    gripper: GripperSpec,
) -> int | None:
    """Why the open gripper of ``grasp`` does not clear the object's voxels, or None.

    Args:
        grasp: The proposed grasp (world frame); ``grasp.width`` is the opening.
        voxel_points: (c, 3) mean object point of each occupied voxel, world metres.
        voxel_size: Voxel edge (m); each voxel is a cube of this edge around its point.
        gripper: The gripper's geometry.

    Returns:
        A reason code of :data:`~grasp_studio.planner.reasons.REASONS`, or None if it clears.
    """
    rotation = grasp.rotation()
    local = (np.asarray(voxel_points, dtype=np.float64) - grasp.position) @ rotation
    radius = voxel_size / 2.0
    opening = float(grasp.width)
    boxes = gripper.boxes(opening)
    back = gripper.approach_distance
    for box in boxes:
        if _overlaps(box, local, radius).any():
            return FINGERS_HIT_VOXELS
    for box in boxes:
        swept = GripperBox(
            name=box.name,
            lower=(box.lower[0], box.lower[1], box.lower[2] - back),
            upper=box.upper,
            opening_side=box.opening_side,
        )
        if _overlaps(swept, local, radius).any():
            return APPROACH_HITS_VOXELS
    pads = GripperBox(
        name="between_pads",
        lower=(-gripper.finger_width / 2, -opening / 2, -gripper.finger_depth),
        upper=(gripper.finger_width / 2, opening / 2, 0.0),
        opening_side=0,
    )
    between = _overlaps(pads, local, radius)
    if not between.any():
        return NOTHING_BETWEEN_FINGERS
    y = local[between, 1]
    span = float((y + radius).max() - (y - radius).min())
    if opening > gripper.max_opening or span > opening:
        return WIDER_THAN_OPENING
    return None


def _overlaps(box: GripperBox, local: np.ndarray, radius: float) -> np.ndarray:
    """(c,) which voxel balls (centres in the grasp frame) overlap ``box``."""
    nearest = np.clip(local, box.lower, box.upper)
    return np.einsum("ij,ij->i", local - nearest, local - nearest) <= radius * radius
