"""The paper's voxel models as meshes (voxel boxes or a marching-cubes surface), with face labels.

Any model of a file in the dataset layout becomes a :class:`GraspObject` that the studio can
show and the simulator can drop on its table.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
from scipy import ndimage

from grasp_studio.dataset import MODELS_SUFFIX, GraspDataset, read_dataset_categories
from grasp_studio.objects.records import (
    GraspObject,
    ObjectLoadError,
    physical_size,
    resting_offset,
)


def _binary_grid(array: np.ndarray, what: str) -> np.ndarray:
    grid = np.asarray(array)
    if grid.ndim != 3 or len(set(grid.shape)) != 1:
        raise ObjectLoadError(f"{what} must be a cubic (R, R, R) grid, got shape {grid.shape}")
    if grid.dtype != bool:
        if not np.issubdtype(grid.dtype, np.number) or not np.isfinite(grid).all():
            raise ObjectLoadError(f"{what} must hold finite numbers (0/1)")
        grid = grid > 0.5
    return grid


# Exposed voxel faces are pulled this far (in voxels) into their own voxel, so that points
# sampled on them voxelize back into that voxel and not into its empty neighbour (a voxel box's
# surface lies exactly on the grid lines otherwise).
_BOX_INSET = 0.02
# Unit-square corners of the face on each side of a voxel, wound so that normals point out:
# (axis, side) → 4 corners.
_FACE_CORNERS = {
    (axis, side): np.roll(
        np.array([[side, 0, 0], [side, 1, 0], [side, 1, 1], [side, 0, 1]], dtype=np.float64)[
            :: (1 if side else -1)
        ],
        axis,
        axis=1,
    )
    for axis in range(3)
    for side in (0, 1)
}


def _match_dataset_framing(corners: np.ndarray, voxels: np.ndarray, resolution: int) -> None:
    """Move the first/last voxel layers (in place) so the paper's shift-and-resize re-frames them.

    The dataset's voxelizer (:func:`grasp_studio.voxelize.grid_transform_for`) puts the far end
    of the longest side exactly at the start of the last voxel, so that voxel holds only the
    extreme points: that layer is flattened onto its start plane. It centres every shorter
    side at index ``R/2 - 1`` and clips what falls below 0 (min + max = R - 3 otherwise): a
    clipped side gets its end layers stretched so that its box is centred there again. Without this,
    sampling the boxes and voxelizing shifts such grids by half a voxel.
    """
    low, high = voxels.min(axis=0), voxels.max(axis=0)
    longest = int(np.argmax(high - low))
    centre_sum = resolution - 2  # lo + hi of a shorter side's box, centred at index R/2 - 1
    for axis in range(3):
        first, last = int(low[axis]), int(high[axis])
        if last == first:
            continue
        if axis == longest:
            if last != resolution - 1:
                continue
            new_low, new_high = float(first), float(last)
        elif first + last == centre_sum - 1:
            continue
        elif first == 0 and first + last > centre_sum - 1:
            new_high = last + 0.5
            new_low = centre_sum - new_high
        elif last == resolution - 1 and first + last < centre_sum - 1:
            new_low = first + 0.5
            new_high = centre_sum - new_low
        else:
            continue
        values = corners[..., axis]
        in_first = values < first + 1
        in_last = values > last
        values[in_first] = new_low + (values[in_first] - first) * (first + 1 - new_low)
        values[in_last] = last + (values[in_last] - last) * (new_high - last)


def _voxel_box_mesh(occupied: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The exposed faces of every occupied voxel, each inset by :data:`_BOX_INSET`.

    Returns:
        The mesh (grid units: voxel (i, j, k) spans [i, i+1) etc.) and, per face, the index
        (into ``np.argwhere(occupied)``) of the voxel it belongs to.
    """
    padded = np.pad(occupied, 1)
    voxels = np.argwhere(occupied)
    quads, owners = [], []
    for (axis, side), corners in _FACE_CORNERS.items():
        step = np.zeros(3, dtype=np.int64)
        step[axis] = 1 if side else -1
        neighbour = voxels + 1 + step
        exposed = ~padded[neighbour[:, 0], neighbour[:, 1], neighbour[:, 2]]
        inset = 0.5 + (corners - 0.5) * (1.0 - 2.0 * _BOX_INSET)
        quads.append(voxels[exposed][:, None, :] + inset[None])
        owners.append(np.flatnonzero(exposed))
    corners = np.concatenate(quads)  # (Q, 4, 3)
    owner = np.concatenate(owners)
    _match_dataset_framing(corners, voxels, occupied.shape[0])
    base = 4 * np.arange(len(corners))[:, None]
    faces = np.concatenate([base + np.array([0, 1, 2]), base + np.array([0, 2, 3])])
    mesh = trimesh.Trimesh(vertices=corners.reshape(-1, 3), faces=faces, process=False)
    return mesh, np.concatenate([owner, owner])


def _smooth_mesh(occupied: np.ndarray) -> trimesh.Trimesh:
    """A closed marching-cubes surface of the grid after bridging one-voxel sampling gaps."""
    from skimage.measure import marching_cubes

    cross = ndimage.generate_binary_structure(3, 1)
    closed = ndimage.binary_closing(np.pad(occupied, 2), structure=cross)[2:-2, 2:-2, 2:-2]
    padded = np.pad(closed | occupied, 1).astype(np.float32)
    vertices, faces, _, _ = marching_cubes(padded, level=0.5, allow_degenerate=False)
    # Padded index p is voxel p - 1 and voxel i spans [i, i + 1): its centre is at i + 0.5.
    return trimesh.Trimesh(vertices=vertices - 0.5, faces=faces[:, ::-1], process=True)


def grid_to_object(
    occupancy: np.ndarray,
    graspable: np.ndarray | None,
    *,
    category: str | None,
    size: float | None = None,
    name: str = "",
    source: str = "grid",
    method: Literal["boxes", "smooth"] = "boxes",
) -> GraspObject:
    """Turn an occupancy grid (and its graspable grid) into a labelled mesh object.

    Methods:

    * ``"boxes"`` (default): the exposed faces of the occupied voxels, each face labelled by
      its voxel. Sampling it densely and voxelizing with the paper's shift-and-resize gives
      back the original grid (over the 451 dataset models: occupancy IoU mean 0.986, median
      0.998; labels mean 0.982), so a dataset model in the simulator shows the network the
      input it was evaluated on. The dataset grids come from sparse point clouds, so the boxes
      of one model need not be connected.
    * ``"smooth"``: a closed marching-cubes surface after a morphological closing that bridges
      one-voxel gaps; faces take the label of the nearest occupied voxel. Nicer to look at, but
      it re-voxelizes thicker than the original grid (occupancy IoU mean 0.49).

    The mesh is scaled so that its longest side is the category's size
    (:func:`physical_size`; voxel units are not metres, so an unknown category gets the
    default size) and put in the resting frame. Grid axes (i, j, k) are (x, y, z).

    Args:
        occupancy: (R, R, R) 0/1 or bool grid.
        graspable: (R, R, R) 0/1 or bool grid (inside ``occupancy``), or None if unlabelled.
        category: Category name (sets the default size) or None.
        size: Longest side in metres; overrides the default.
        name: Display name.
        source: Provenance string stored in the record.
        method: ``"boxes"`` or ``"smooth"``.

    Raises:
        ObjectLoadError: wrong shape, non-binary values or an empty grid.
    """
    occupied = _binary_grid(occupancy, "occupancy")
    if not occupied.any():
        raise ObjectLoadError(f"{name or 'grid'}: the occupancy grid is empty")
    labelled = None
    if graspable is not None:
        labelled = _binary_grid(graspable, "graspable")
        if labelled.shape != occupied.shape:
            raise ObjectLoadError(
                f"graspable grid shape {labelled.shape} differs from occupancy {occupied.shape}"
            )
    if method == "boxes":
        mesh, owner = _voxel_box_mesh(occupied)
        face_voxels = np.argwhere(occupied)[owner].T
    elif method == "smooth":
        mesh = _smooth_mesh(occupied)
        # Nearest occupied voxel of every grid cell, then the cell each face centre lies in.
        _, nearest = ndimage.distance_transform_edt(~occupied, return_indices=True)
        cell = np.clip(np.floor(mesh.triangles_center).astype(np.int64), 0, occupied.shape[0] - 1)
        face_voxels = nearest[:, cell[:, 0], cell[:, 1], cell[:, 2]]
    else:
        raise ObjectLoadError(f"unknown grid mesh method {method!r}; choose boxes or smooth")
    face_labels = None if labelled is None else labelled[tuple(face_voxels)]
    # Voxel units are not metres: an unknown category gets the default size, never "its own".
    object_size = physical_size(category, math.nan, override=size)
    vertices = mesh.vertices * (object_size / float(mesh.extents.max()))
    mesh.vertices = vertices + resting_offset(vertices)
    return GraspObject(
        name=name or (category or "grid"),
        category=category,
        mesh=mesh,
        points=None,
        face_labels=face_labels,
        point_labels=None,
        size=object_size,
        source=source,
        sample_count=None,  # dense: every box face gets points, so the grid comes back whole
    )


def _dataset_model(
    occupancy: np.ndarray,
    graspable: np.ndarray,
    category: str,
    index: int,
    *,
    size: float | None,
    method: Literal["boxes", "smooth"],
) -> GraspObject:
    """Model ``index`` of ``category``'s file as an object, named ``{category}-{index:04d}``
    with source ``dataset:<file>:<index>``."""
    return grid_to_object(
        occupancy,
        graspable,
        category=category,
        size=size,
        name=f"{category}-{index:04d}",
        source=f"dataset:{category}{MODELS_SUFFIX}:{index}",
        method=method,
    )


def load_dataset_objects(
    path: str | Path,
    *,
    categories: Iterable[str] | None = None,
    indices: Iterable[int] | None = None,
    size: float | None = None,
    method: Literal["boxes", "smooth"] = "boxes",
) -> list[GraspObject]:
    """Models of a file set in the paper's dataset layout, as labelled mesh objects.

    Args:
        path: A dataset zip, a folder, or one ``{category}_point_cloud_models.npy`` (or its
            ``_grasp_affordance.npy`` partner).
        categories: Only these categories (default: all found).
        indices: Only these model indices within each category's file (default: all).
        size: Longest side in metres for every object (default: per category).
        method: Mesh construction, see :func:`grid_to_object`.

    Returns:
        Objects named ``{category}-{index:04d}`` with source ``dataset:<file>:<index>``.

    Raises:
        DatasetError: missing files, unknown category, malformed grids (see
            :func:`~grasp_studio.dataset.read_dataset_categories`).
        ObjectLoadError: an index out of range.
    """
    path = Path(path)
    objects = []
    for category, (occupancy, graspable) in read_dataset_categories(path, categories).items():
        chosen = range(len(occupancy)) if indices is None else list(indices)
        for index in chosen:
            if not 0 <= index < len(occupancy):
                raise ObjectLoadError(
                    f"{category}{MODELS_SUFFIX}: index {index} out of range "
                    f"(0..{len(occupancy) - 1})"
                )
            objects.append(
                _dataset_model(
                    occupancy[index], graspable[index], category, index, size=size, method=method
                )
            )
    return objects


def dataset_split_objects(
    data: GraspDataset,
    indices: Iterable[int],
    *,
    size: float | None = None,
    method: Literal["boxes", "smooth"] = "boxes",
) -> list[GraspObject]:
    """Models of a loaded dataset, chosen by their indices in it (a split's), as objects.

    Objects come category by category (sorted, as the dataset layout is read back), each
    category in the order of ``indices``, and are named by their index in their category's
    file, as :func:`load_dataset_objects` names them.

    Args:
        data: The dataset (:func:`~grasp_studio.dataset.load_dataset`).
        indices: Model indices into ``data`` (e.g. ``Split.test``).
        size: Longest side in metres for every object (default: per category).
        method: Mesh construction, see :func:`grid_to_object`.

    Raises:
        ObjectLoadError: an index out of range.
    """
    chosen = [int(i) for i in indices]
    bad = [i for i in chosen if not 0 <= i < len(data.categories)]
    if bad:
        raise ObjectLoadError(f"model index {bad[0]} out of range (0..{len(data.categories) - 1})")
    first: dict[str, int] = {}
    for index, category in enumerate(data.categories):
        first.setdefault(category, index)
    objects = []
    for category in sorted(first):
        for index in (i for i in chosen if data.categories[i] == category):
            local = index - first[category]
            objects.append(
                _dataset_model(
                    data.occupancy[index],
                    data.graspable[index],
                    category,
                    local,
                    size=size,
                    method=method,
                )
            )
    return objects
