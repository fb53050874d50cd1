"""What the success model sees of a grasp: a local grid in the gripper's frame, and numbers.

**Grid.** A cube of ``side`` metres, ``grid`` cells a side, aligned with the grasp frame of
:mod:`grasp_studio.grasp` (x the finger plane's normal, y the closing direction, z the
approach) and centred between the finger pads (``centre_depth`` back from the fingertips):
it holds the fingers, the part between them, what lies just beyond the fingertips and the
space the palm sweeps. Channels:

0. occupied: the cell holds a perceived object point;
1. graspable: the cell holds a point of the graspable part the planner planned on.

Cells are stored in Morton (Z-) order, channels last: the 2³ blocks of every level of the
network's strided convolutions are then contiguous (:func:`morton_order`).

The object is read from the planner's voxel means (``GraspPlan.voxel_points``, one mean
point per voxel of its 32³ grid: :func:`planner_voxels` computes them from the points) and
the graspable part from its points, both reduced to their mean per metric cell of one grid
cell: a fixed cost per object, whatever the cloud's density.

**Numbers** (:data:`NUMBER_NAMES`), each scaled to about unit range: the opening over the
largest opening; the table's upward normal in the grasp frame (its z component is the
approach's vertical one, −1 straight down) and the height of the grid's centre over the
table, which together place the table plane in the grid; the grasp point's height; the
object's height and longest side; the cloud centroid's offset from the pads' centre along
each axis of the grasp frame; and its horizontal distance.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import FRANKA_LIKE, GripperSpec
from grasp_studio.planner import cross, voxel_means
from grasp_studio.voxelize import grid_transform_for

CHANNELS: tuple[str, ...] = ("occupied", "graspable")
NUMBER_NAMES: tuple[str, ...] = (
    "opening",
    "up_x",
    "up_y",
    "up_z",
    "centre_height",
    "height",
    "object_height",
    "object_size",
    "centroid_x",
    "centroid_y",
    "centroid_z",
    "centroid_distance",
)
# Length scale (m) of the distances among the numbers: a hand-sized object.
_LENGTH = 0.1


@dataclass(frozen=True)
class FeatureConfig:
    """The local grid's shape.

    Attributes:
        grid: Cells per side (16–24).
        side: Edge of the cube (m).
        centre_depth: How far (m) back from the fingertips, along the approach, the cube's
            centre lies (half the finger depth: midway along the pads).
    """

    grid: int = 16
    side: float = 0.12
    centre_depth: float = 0.025

    @property
    def cell(self) -> float:
        """Edge of one cell (m)."""
        return self.side / self.grid


@dataclass(frozen=True)
class ObjectCloud:
    """The perceived object, reduced once per object for :func:`grasp_features`.

    Attributes:
        points: (s, 3) mean object point per metric cell.
        graspable: (t, 3) mean graspable point per metric cell.
        table_z: Table height.
        centroid: (3,) centroid of the object's voxel means.
        top: Highest object point's z.
        size: Longest side of the object's points' bounding box.
    """

    points: np.ndarray
    graspable: np.ndarray
    table_z: float
    centroid: np.ndarray
    top: float
    size: float


def planner_voxels(object_points: np.ndarray) -> np.ndarray:
    """The planner's voxel means of an object's points (``GraspPlan.voxel_points``)."""
    transform = grid_transform_for(object_points)
    return voxel_means(np.asarray(object_points), transform.voxel_size, transform.origin)[0]


def object_cloud(
    voxel_points: np.ndarray,
    graspable_points: np.ndarray,
    table_z: float,
    config: FeatureConfig = FeatureConfig(),
) -> ObjectCloud:
    """Reduce an object (the planner's voxel means) and its graspable part's points for
    :func:`grasp_features`.

    Raises:
        GraspStudioError: no object point.
    """
    points = np.asarray(voxel_points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        raise GraspStudioError("no object point: nothing to describe a grasp by")
    graspable = np.asarray(graspable_points, dtype=np.float64).reshape(-1, 3)
    origin = points.min(axis=0) - config.cell
    if len(graspable):
        origin = np.minimum(origin, graspable.min(axis=0) - config.cell)
    cell = config.cell
    means, _ = voxel_means(points, cell, origin)
    graspable_means = voxel_means(graspable, cell, origin)[0] if len(graspable) else graspable
    extent = points.max(axis=0) - points.min(axis=0)
    return ObjectCloud(
        points=means,
        graspable=graspable_means,
        table_z=float(table_z),
        centroid=points.mean(axis=0),
        top=float(points[:, 2].max()),
        size=float(extent.max()),
    )


@functools.lru_cache(maxsize=4)
def morton_order(grid: int) -> np.ndarray:
    """(G, G, G) the Morton index of each cell (bits of i, j, k interleaved, i highest).

    Raises:
        GraspStudioError: ``grid`` is not a power of two.
    """
    if grid < 2 or grid & (grid - 1):
        raise GraspStudioError(f"the grid must be a power of two, got {grid}")
    bits = grid.bit_length() - 1
    index = np.arange(grid)
    code = np.zeros((grid, grid, grid), dtype=np.int64)
    for b in range(bits):
        bit = (index >> b) & 1
        code |= (bit[:, None, None] << (3 * b + 2)) | (bit[None, :, None] << (3 * b + 1))
        code |= bit[None, None, :] << (3 * b)
    code.setflags(write=False)
    return code


def dense_grids(grids: np.ndarray, grid: int) -> np.ndarray:
    """(K, G³, C) Morton-ordered grids as (K, C, G, G, G) arrays, for display and tests."""
    order = morton_order(grid).reshape(-1)
    return np.ascontiguousarray(np.moveaxis(grids[:, order, :], 2, 1)).reshape(
        len(grids), grids.shape[2], grid, grid, grid
    )


def grasp_rotations(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotations whose columns are each grasp frame's x, y, z."""
    z = np.asarray(approach, dtype=np.float64).reshape(-1, 3)
    y = np.asarray(closing, dtype=np.float64).reshape(-1, 3)
    return np.stack([cross(y, z), y, z], axis=2)


def _occupancy(
    points: np.ndarray, centres: np.ndarray, rotations: np.ndarray, config: FeatureConfig
) -> np.ndarray:
    """(K, G³) which cells (Morton order) of each grasp's cube hold one of ``points``."""
    k, g = len(centres), config.grid
    out = np.zeros((k, g**3), dtype=bool)
    if len(points) == 0 or k == 0:
        return out
    # One product puts every point in every frame: p·R_k − c_k·R_k, then cell indices.
    flat_rotations = rotations.astype(np.float32).transpose(1, 0, 2).reshape(3, 3 * k)
    local = (points.astype(np.float32) @ flat_rotations).reshape(len(points), k, 3)
    shift = np.einsum("kd,kde->ke", centres, rotations).astype(np.float32)
    scale = np.float32(1.0 / config.cell)
    local -= shift[None]
    local *= scale
    local += np.float32(g / 2.0)
    index = local.astype(np.int32)  # truncation: cells below 0 fall in by at most one
    inside = ((local >= 0) & (index < g)).all(axis=2)
    point_of, grasp_of = np.nonzero(inside)
    cells = index[point_of, grasp_of]
    flat = morton_order(g)[cells[:, 0], cells[:, 1], cells[:, 2]] + grasp_of * g**3
    out.reshape(-1)[flat] = True
    return out


def grasp_features(
    cloud: ObjectCloud,
    position: np.ndarray,
    approach: np.ndarray,
    closing: np.ndarray,
    width: np.ndarray,
    *,
    gripper: GripperSpec = FRANKA_LIKE,
    config: FeatureConfig = FeatureConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Grids and numbers of K grasps of one object (module docstring).

    Args:
        cloud: The object (:func:`object_cloud`).
        position: (K, 3) grasp points (fingertip centres).
        approach: (K, 3) unit approach directions.
        closing: (K, 3) unit closing directions.
        width: (K,) openings.
        gripper: Gripper geometry (the opening's scale).
        config: Grid shape.

    Returns:
        ``(grids (K, G³, 2) bool, cells in Morton order, numbers (K, len(NUMBER_NAMES)) float32)``.
    """
    position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    rotations = grasp_rotations(approach, closing)
    k = len(position)
    centres = position - config.centre_depth * rotations[:, :, 2]
    grids = np.stack(
        [
            _occupancy(cloud.points, centres, rotations, config),
            _occupancy(cloud.graspable, centres, rotations, config),
        ],
        axis=2,
    )
    offset = np.einsum("kd,kde->ke", cloud.centroid[None] - centres, rotations)
    horizontal = np.linalg.norm((cloud.centroid - centres)[:, :2], axis=1)
    numbers = np.column_stack(
        [
            np.asarray(width, dtype=np.float64).reshape(-1) / gripper.max_opening,
            rotations[:, 2, :],  # world up in the grasp frame: the table plane's normal
            (centres[:, 2] - cloud.table_z) / _LENGTH,
            (position[:, 2] - cloud.table_z) / _LENGTH,
            np.full(k, (cloud.top - cloud.table_z) / _LENGTH),
            np.full(k, cloud.size / _LENGTH),
            offset / (_LENGTH / 2.0),
            horizontal / (_LENGTH / 2.0),
        ]
    ).astype(np.float32)
    return grids, numbers
