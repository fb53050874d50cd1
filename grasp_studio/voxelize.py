"""Points → 32³ occupancy grid, by the paper's "shift and resize".

The paper turns each object into a complete point cloud, centres its bounding box and scales it
so that its longest side spans the grid. :func:`voxelize_points` does the same and returns the
:class:`GridTransform` it used, so that voxel indices map back to world coordinates (the planner
needs graspable voxels in metres) and world points map back to the same voxel.

Grid convention: index ``(i, j, k)`` is ``(x, y, z)``; voxel ``(i, j, k)`` covers
``origin + [i, i+1) * voxel_size`` along x (likewise y, z); its centre is
``origin + (i + 0.5) * voxel_size``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from grasp_studio.errors import GraspStudioError

if TYPE_CHECKING:
    import trimesh

GRID_RESOLUTION = 32
# Points per object in the grids the networks learned from: the dataset's grids come from
# sparse point clouds (a dataset mug has ~1550 occupied voxels; 2048 samples of a generated mug
# give ~1600, a dense 20 000-point shell ~4500), and the networks score such grids best.
DATASET_POINTS = 2048
# A hair over one: the far end of the longest side lands on index R-1 (not R-2) despite
# floating-point rounding; indices are clipped to R-1 anyway.
_SPAN_FRACTION = 1.0 + 1e-9


class VoxelizeError(GraspStudioError):
    """Raised for input that cannot be voxelized (empty, non-finite, degenerate)."""


@dataclass(frozen=True)
class GridTransform:
    """Maps between world coordinates (metres, or the file's units) and voxel indices.

    Attributes:
        origin: World position of the grid's minimum corner, shape (3,).
        voxel_size: Edge length of one voxel in world units.
        resolution: Voxels per side.
    """

    origin: np.ndarray
    voxel_size: float
    resolution: int = GRID_RESOLUTION

    def world_to_index(self, points: np.ndarray) -> np.ndarray:
        """Voxel index (int64, (N, 3)) containing each world point, clipped to the grid."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        index = np.floor((points - self.origin) / self.voxel_size).astype(np.int64)
        return np.clip(index, 0, self.resolution - 1)

    def index_to_world(self, index: np.ndarray) -> np.ndarray:
        """World position (float64, (N, 3)) of the centre of each voxel index."""
        index = np.asarray(index, dtype=np.float64).reshape(-1, 3)
        return self.origin + (index + 0.5) * self.voxel_size

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly form."""
        return {
            "origin": [float(v) for v in self.origin],
            "voxel_size": float(self.voxel_size),
            "resolution": int(self.resolution),
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> GridTransform:
        """Inverse of :meth:`to_dict`."""
        return cls(
            origin=np.asarray(data["origin"], dtype=np.float64),
            voxel_size=float(data["voxel_size"]),  # type: ignore[arg-type]
            resolution=int(data["resolution"]),  # type: ignore[call-overload]
        )


@dataclass(frozen=True)
class VoxelGrid:
    """An occupancy grid and the transform that produced it.

    Attributes:
        occupancy: Boolean array (R, R, R), True where at least one point fell.
        transform: World ↔ index mapping.
        point_index: For each input point, its flat voxel index (ravelled (i, j, k)); lets a
            caller carry per-point labels to voxels and voxel predictions back to points.
    """

    occupancy: np.ndarray
    transform: GridTransform
    point_index: np.ndarray


def check_points(points: np.ndarray, *, name: str = "points") -> np.ndarray:
    """Validate an (N, 3) point array and return it as float64.

    Raises:
        VoxelizeError: wrong shape, no points, or non-finite values.
    """
    array = np.asarray(points)
    if array.ndim != 2 or array.shape[1] != 3:
        raise VoxelizeError(f"{name} must have shape (N, 3), got {array.shape}")
    if array.shape[0] == 0:
        raise VoxelizeError(f"{name} is empty: nothing to voxelize")
    if not np.issubdtype(array.dtype, np.number):
        raise VoxelizeError(f"{name} must be numeric, got dtype {array.dtype}")
    array = array.astype(np.float64, copy=False)
    if not np.isfinite(array).all():  # the flat test is far cheaper
        bad = int((~np.isfinite(array).all(axis=1)).sum())
        raise VoxelizeError(f"{name} has {bad} point(s) with NaN or inf")
    return array


def point_bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis min and max of (n, 3) points, column by column (``min(axis=0)`` on an (n, 3)
    array takes numpy's slow path)."""
    columns = [points[:, axis] for axis in range(3)]
    return (
        np.array([c.min() for c in columns]),
        np.array([c.max() for c in columns]),
    )


def grid_transform_for(points: np.ndarray, *, resolution: int = GRID_RESOLUTION) -> GridTransform:
    """The paper's shift-and-resize, in the dataset's exact convention.

    The longest side is scaled to ``resolution - 1`` voxel lengths and spans indices
    ``0 .. resolution-1``; the bounding box is centred at ``resolution/2 - 0.5`` along that
    axis and at ``resolution/2 - 1`` along the others. That is what the published grids show:
    in all 451 models the longest axis spans 0..31 (or 0..30) and every shorter axis has
    ``min + max = 29``, and the last slice of the longest axis holds only the one or two voxels
    of the extreme points, as a ``floor`` of coordinates scaled to ``[0, 31]`` produces. Our
    grids are placed in the grid exactly like the network's training data.

    Raises:
        VoxelizeError: if all points coincide (no extent to scale).
    """
    points = check_points(points)
    low, high = point_bounds(points)
    extent = high - low
    longest = float(extent.max())
    if not longest > 0.0:
        raise VoxelizeError("all points coincide: a single repeated point has no size to scale")
    voxel_size = longest / ((resolution - 1) * _SPAN_FRACTION)
    centre_index = np.full(3, resolution / 2.0 - 1.0)
    centre_index[int(np.argmax(extent))] = resolution / 2.0 - 0.5
    origin = (low + high) / 2.0 - centre_index * voxel_size
    return GridTransform(origin=origin, voxel_size=voxel_size, resolution=resolution)


def voxelize_points(
    points: np.ndarray,
    *,
    resolution: int = GRID_RESOLUTION,
    transform: GridTransform | None = None,
) -> VoxelGrid:
    """Voxelize points into an occupancy grid.

    Args:
        points: (N, 3) finite coordinates.
        resolution: Voxels per side (the paper uses 32).
        transform: Reuse a transform (e.g. to voxelize labels in the object's frame); by default
            the shift-and-resize transform of ``points`` itself.

    Returns:
        The grid, its transform, and each point's flat voxel index.
    """
    points = check_points(points)
    if transform is None:
        transform = grid_transform_for(points, resolution=resolution)  # checks again: cheap
    r = transform.resolution
    # Inline world_to_index: this is the hot path. Truncation equals floor for every value
    # that survives the clip (negatives end at 0 either way), and is twice as fast.
    index = ((points - transform.origin) * (1.0 / transform.voxel_size)).astype(np.int64)
    np.clip(index, 0, r - 1, out=index)
    flat = (index[:, 0] * r + index[:, 1]) * r + index[:, 2]
    occupancy = np.zeros(r * r * r, dtype=bool)
    occupancy[flat] = True
    return VoxelGrid(occupancy=occupancy.reshape(r, r, r), transform=transform, point_index=flat)


def occupied_centres(grid: np.ndarray, transform: GridTransform) -> np.ndarray:
    """World coordinates (N, 3) of the centres of the True voxels of ``grid``."""
    return transform.index_to_world(np.argwhere(np.asarray(grid) > 0.5))


def sample_mesh_surface(
    mesh: trimesh.Trimesh,
    *,
    n_points: int | None = None,
    points_per_voxel: float = 12.0,
    resolution: int = GRID_RESOLUTION,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Sample points evenly over a mesh surface (area-weighted).

    The paper's grids are complete surface shells; sampling densely enough that every surface
    voxel receives points reproduces them. By default the count is set from the surface area so
    that each voxel of a 32³ grid fitted to the mesh gets about ``points_per_voxel`` points.

    Args:
        mesh: A triangle mesh with at least one face of non-zero area.
        n_points: Exact number of samples; overrides ``points_per_voxel``.
        points_per_voxel: Density control: samples per voxel-face area.
        resolution: Grid resolution the density refers to.
        seed: Random seed (sampling is deterministic per seed).

    Returns:
        ``(points (N, 3), face_index (N,))``, the face each sample lies on.
    """
    if len(mesh.faces) == 0 or not mesh.area > 0.0:
        raise VoxelizeError("mesh has no faces with area: nothing to sample")
    if n_points is None:
        voxel = float(mesh.extents.max()) / resolution
        n_points = int(np.clip(points_per_voxel * mesh.area / (voxel * voxel), 1000, 400_000))
    import trimesh

    points, face_index = trimesh.sample.sample_surface(mesh, int(n_points), seed=seed)
    return np.asarray(points, dtype=np.float64), np.asarray(face_index, dtype=np.int64)


def network_input_grid(
    points: np.ndarray,
    grid: VoxelGrid,
    *,
    max_points: int = DATASET_POINTS,
    seed: int = 0,
) -> VoxelGrid:
    """The occupancy the network sees: at most ``max_points`` of ``points``, voxelized in
    ``grid``'s transform.

    A dense cloud fills more voxels than the sparse clouds the networks were trained on (a
    20 000-point mug fills about twice as many), and the prediction suffers (mug IoU 0.88 at
    2 048 points, 0.61 at 20 000). A seeded random subset of dataset size restores the density;
    it shares the full cloud's voxels.

    Args:
        points: (N, 3) finite points, the ones ``grid`` was made from.
        grid: The grid of all the points; returned as it is when no subset is needed.
        max_points: Subset size; 0 or at least N keeps every point.
        seed: Seeds the subset.
    """
    if not 0 < max_points < len(points):
        return grid
    keep = np.random.default_rng(seed).choice(len(points), max_points, replace=False)
    return voxelize_points(np.asarray(points)[keep], transform=grid.transform)


def spread_to_occupied(values: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Carry per-voxel ``values`` known on the ``source`` voxels over to the ``target`` voxels.

    A target voxel keeps its own value if it is a source voxel, and otherwise takes the largest
    value among its 26 neighbours that are source voxels (0 if none). Used to label every voxel
    of a dense cloud from a prediction made on its sparse subset (:func:`network_input_grid`).

    Args:
        values: (R, R, R) values (e.g. probabilities), meaningful on ``source``.
        source: (R, R, R) bool, the voxels the values belong to.
        target: (R, R, R) bool, the voxels to give values to.

    Returns:
        (R, R, R) float32, zero outside ``target``.
    """
    known = np.where(source, values, 0.0).astype(np.float32)
    spread = np.where(source, known, _max_filter3(known))
    return np.where(target, spread, 0.0).astype(np.float32)


def _max_filter3(grid: np.ndarray) -> np.ndarray:
    """The largest of the non-negative values in each voxel's 3×3×3 neighbourhood, one axis
    at a time (a cube's maximum is the maximum of its rows' maxima)."""
    out = grid.copy()
    for axis in range(3):
        before, after = [slice(None)] * 3, [slice(None)] * 3
        before[axis], after[axis] = slice(1, None), slice(None, -1)
        step = out.copy()
        np.maximum(step[tuple(after)], out[tuple(before)], out=step[tuple(after)])
        np.maximum(step[tuple(before)], out[tuple(after)], out=step[tuple(before)])
        out = step
    return out
