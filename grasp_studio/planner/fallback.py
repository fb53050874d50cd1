"""The geometric fallback: the parts of an object a parallel gripper can close on, from its voxels.

When the network finds no graspable part (or none the planner can reach), the planner can still
plan on geometry alone, as systems built for unknown objects do (VGN, GPD). A voxel of the
object is *graspable by geometry* when the object's local thickness through it, along some
closing direction, fits the gripper's opening with a clearance on each side:

1. **Solid.** The occupancy of a camera cloud is a shell, and its bottom (on the table) is
   never seen. The shell is closed by a floor layer at the table (when the object rests on it)
   and at its pinholes (a few voxels), and its enclosed inside filled (:func:`solid_occupancy`):
   a closed can becomes solid, an open mug or bowl keeps its hollow, which connects to the outside
   through the opening.
2. **Thickness.** For each of five closing directions (x, y, the two horizontal diagonals, and
   z), the run of solid voxels along that line through the voxel; its length in metres is the
   width the fingers would span (:func:`run_lengths`).
3. **Fits.** A run fits when it plus twice the clearance is at most the opening, and so do
   the runs beside it across a finger pad's width (the largest run within half a pad of the
   voxel, across the closing direction): a pad closes on a strip, not a line, so the corner
   of a wide box, short along a line through its tip, does not fit. The faces at the run's
   ends must also be about parallel (antipodal): the runs of the solid neighbours across the
   closing direction differ from this one by at most a voxel and a half. A vertical run (closing
   along z) also needs room under it for a finger above the table: only a part that
   overhangs the table by a finger's thickness can be pinched from above and below.

The graspable-by-geometry voxels then go through the same planner as a learned part: K-means
clusters, Fibonacci fans, the paper's score and the same checks, so the studio draws a
fallback plan as it draws any plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grasp_studio.grasp import FRANKA_LIKE, GripperSpec
from grasp_studio.planner.config import PlannerConfig
from grasp_studio.planner.on_labels import PlanAttempt, plan_on_labels
from grasp_studio.planner.reasons import PlanningError
from grasp_studio.voxelize import GridTransform, VoxelGrid

# Closing directions, as steps between voxel centres: x, y, the two horizontal diagonals, z.
CLOSING_STEPS: tuple[tuple[int, int, int], ...] = (
    (1, 0, 0),
    (0, 1, 0),
    (1, 1, 0),
    (1, -1, 0),
    (0, 0, 1),
)
# The lowest occupied layer counts as resting on the table within this many voxels of it.
_RESTING_VOXELS = 2.0
# Antipodal test: neighbouring runs differ by at most this many voxels (faces within ~37°).
_PARALLEL_VOXELS = 1.5
# Closings of the shell before its inside is filled.
_CLOSING_ITERATIONS = 2


def solid_occupancy(occupancy: np.ndarray, *, floor: bool) -> np.ndarray:
    """The shell with its enclosed inside filled; with ``floor``, closed at the bottom first.

    Args:
        occupancy: (R, R, R) bool shell.
        floor: Close the bottom (the object rests on a table the cameras cannot see under).

    Returns:
        (R, R, R) bool: the shell and every empty voxel it (with the floor) encloses.
    """
    from scipy import ndimage  # only when the fallback runs: it is slow to import

    shell = np.asarray(occupancy, dtype=bool)
    if not shell.any():
        return shell.copy()
    # Empty voxels around the grid, so that "outside" is connected all around and the
    # closings below do not erode against the array's edge.
    margin = 1 + _CLOSING_ITERATIONS
    padded = np.pad(shell, margin)
    inner = (slice(margin, -margin),) * 3
    if floor:
        lowest = int(np.flatnonzero(padded.any(axis=(0, 1)))[0])
        padded[margin:-margin, margin:-margin, lowest - 1] = True  # the table, under the grid
    # Close small gaps first: a sampled or seen surface has pinholes that would let the
    # outside leak in (two closings bridge gaps of up to about 4 voxels, not a mug's opening).
    closed = ndimage.binary_closing(
        padded, structure=np.ones((3, 3, 3), dtype=bool), iterations=_CLOSING_ITERATIONS
    )
    filled = ndimage.binary_fill_holes(closed)
    if floor:
        filled[:, :, :lowest] = False  # the floor and below were not part of the object
    return filled[inner] | shell


def _shifted(values: np.ndarray, step: tuple[int, int, int]) -> np.ndarray:
    """``values`` at ``index + step`` (0 beyond the grid)."""
    out = np.zeros_like(values)
    source = tuple(slice(max(s, 0), values.shape[a] + min(s, 0)) for a, s in enumerate(step))
    target = tuple(slice(max(-s, 0), values.shape[a] + min(-s, 0)) for a, s in enumerate(step))
    out[target] = values[source]
    return out


def run_lengths(solid: np.ndarray, step: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Per voxel, the solid run along ``step`` through it: (voxels forward incl. itself, backward).

    The run through a solid voxel spans ``forward + backward - 1`` voxels (0 for empty ones).
    """
    solid_int = solid.astype(np.int32)
    backward_step = (-step[0], -step[1], -step[2])
    forward = solid_int.copy()
    backward = solid_int.copy()
    for _ in range(max(solid.shape)):  # a run is at most a grid side long
        forward = solid_int * (1 + _shifted(forward, step))
        backward = solid_int * (1 + _shifted(backward, backward_step))
    return forward, backward


def _across_steps(step: tuple[int, int, int]) -> list[tuple[int, int, int]]:
    """The two steps perpendicular to ``step``: x and y for a vertical step, else the
    horizontal perpendicular and z."""
    return [(1, 0, 0), (0, 1, 0)] if step[2] else [(-step[1], step[0], 0), (0, 0, 1)]


def _across(step: tuple[int, int, int], reach: int) -> np.ndarray:
    """Footprint of the voxels within ``reach`` steps of the centre across ``step``: the two
    lines through it along :func:`_across_steps`."""
    across = _across_steps(step)
    footprint = np.zeros((2 * reach + 1,) * 3, dtype=bool)
    for direction in across:
        for k in range(-reach, reach + 1):
            footprint[tuple(reach + k * d for d in direction)] = True
    return footprint


def geometric_graspable_voxels(
    occupancy: np.ndarray,
    transform: GridTransform,
    *,
    table_z: float,
    gripper: GripperSpec = FRANKA_LIKE,
    clearance: float = 0.005,
) -> np.ndarray:
    """Occupied voxels whose local thickness along some closing direction fits the opening.

    Args:
        occupancy: (R, R, R) bool occupancy of the object's points.
        transform: The grid's world ↔ voxel transform.
        table_z: Height of the table plane.
        gripper: Gripper geometry (its opening and finger thickness).
        clearance: Margin (m) each finger keeps from the part.

    Returns:
        (R, R, R) bool: the occupied voxels the gripper can close across.
    """
    from scipy import ndimage

    shell = np.asarray(occupancy, dtype=bool)
    fits = np.zeros_like(shell)
    if not shell.any():
        return fits
    voxel = transform.voxel_size
    layers = np.flatnonzero(shell.any(axis=(0, 1)))
    lowest_z = transform.origin[2] + layers[0] * voxel  # bottom face of the lowest layer
    resting = lowest_z - table_z <= _RESTING_VOXELS * voxel
    solid = solid_occupancy(shell, floor=resting)
    widest = gripper.max_opening - 2.0 * clearance
    heights = transform.origin[2] + np.arange(shell.shape[2]) * voxel  # bottom face per layer
    for step in CLOSING_STEPS:
        forward, backward = run_lengths(solid, step)
        span = np.where(solid, (forward + backward - 1) * voxel * math.hypot(*step), 0.0)
        # Across a pad: half the finger width either side, in this direction's across steps.
        reach = max(1, math.ceil(gripper.finger_width / 2 / voxel))
        widest_near = ndimage.maximum_filter(span, footprint=_across(step, reach), mode="constant")
        ok = solid & (widest_near <= widest)
        # Antipodal: beside the voxel (across the closing direction) the run keeps its length.
        tolerance = _PARALLEL_VOXELS * voxel * math.hypot(*step)
        for across in _across_steps(step):
            for side in (across, (-across[0], -across[1], -across[2])):
                beside = _shifted(span, side)
                ok &= (beside == 0.0) | (np.abs(beside - span) <= tolerance)
        if step[2]:
            # The lower finger goes under the run's bottom voxel: it needs room above the table.
            bottom_layer = np.arange(shell.shape[2])[None, None, :] - (backward - 1)
            bottom_z = heights[np.clip(bottom_layer, 0, shell.shape[2] - 1)]
            ok &= bottom_z - table_z >= gripper.finger_thickness + clearance
        fits |= ok
    return fits & shell


@dataclass(frozen=True)
class SourcedAttempt:
    """A plan attempt and what it was planned on.

    Attributes:
        attempt: The plan (or the error that stopped it).
        source: ``"learned"``, ``"fallback"`` (the learned part gave no grasp, geometry did or
            was tried) or ``"geometry"``.
        voxels: (R, R, R) bool, the graspable voxels planned on.
        learned_error: Why the learned part gave no grasp, when the fallback was tried.
    """

    attempt: PlanAttempt
    source: str
    voxels: np.ndarray
    learned_error: PlanningError | None = None


def plan_on_voxels(
    points: np.ndarray,
    grid: VoxelGrid,
    learned_voxels: np.ndarray,
    *,
    table_z: float,
    gripper: GripperSpec = FRANKA_LIKE,
    config: PlannerConfig = PlannerConfig(),
    seed: int = 0,
) -> SourcedAttempt:
    """Plan on the learned graspable voxels, on geometry, or on geometry when learned fails.

    ``config.resolved_graspable()`` decides: ``"learned"`` plans on ``learned_voxels`` only;
    ``"geometry"`` on :func:`geometric_graspable_voxels` only; ``"learned+fallback"`` on the
    learned voxels first and, when they give no grasp (no graspable voxel, or no feasible
    path), on geometry (unless geometry finds no part either: then the learned failure is
    reported). Either way the same planner runs (clusters, fans, score, checks).

    Args:
        points: (n, 3) object points, world metres.
        grid: Their occupancy grid (``grid.point_index`` maps points to voxels).
        learned_voxels: (R, R, R) bool, the network's graspable voxels.
        table_z: Height of the table plane.
        gripper: Gripper geometry.
        config: Planner settings.
        seed: K-means seed.
    """
    source = config.resolved_graspable()

    def attempt_on(voxels: np.ndarray) -> PlanAttempt:
        mask = voxels.reshape(-1)[grid.point_index]
        return plan_on_labels(
            points, mask, table_z=table_z, gripper=gripper, config=config, seed=seed
        )

    if source != "geometry":
        learned = attempt_on(learned_voxels)
        if learned.plan is not None or source == "learned":
            return SourcedAttempt(attempt=learned, source="learned", voxels=learned_voxels)
    geometric = geometric_graspable_voxels(
        grid.occupancy,
        grid.transform,
        table_z=table_z,
        gripper=gripper,
        clearance=config.object_clearance,
    )
    if source == "learned+fallback" and not geometric.any():
        # Geometry offers nothing to close on either: the learned part's failure stands.
        return SourcedAttempt(attempt=learned, source="learned", voxels=learned_voxels)
    attempt = attempt_on(geometric)
    if source == "geometry":
        return SourcedAttempt(attempt=attempt, source="geometry", voxels=geometric)
    return SourcedAttempt(
        attempt=attempt, source="fallback", voxels=geometric, learned_error=learned.error
    )
