"""What the robot sees: simulated depth cameras, or the complete surface (the paper's setting).

Both return the object's points in world coordinates (metres). The robustness knobs of the
paper's Fig. 9 are applied afterwards by :func:`degrade_points`:

* ``density``: the fraction of points kept (1.0 … 0.5), a seeded random subset;
* ``noise``: Gaussian noise σ **in voxel units of the 32³ grid**, i.e. σ_metres = σ ·
  (longest side of the observed points) / 32. The paper's objects live in grid coordinates
  (its point clouds are scaled to the 32³ grid before voxelization), so its σ = 0.3/0.6/0.9
  are most plausibly fractions of a voxel; this unit also makes one σ mean the same for a
  10 cm mug and a 40 cm guitar. ``--noise 0.3`` therefore reproduces the paper's first level.
  The unit is 1/32 of the longest side, while the grid's voxel edge is 1/31 of it (the longest
  side spans indices 0..31, :func:`grasp_studio.voxelize.grid_transform_for`): a noise voxel is
  3 % smaller than a grid voxel. Kept so that the published sweep results stay reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from grasp_studio.voxelize import GRID_RESOLUTION

if TYPE_CHECKING:
    from pybullet_utils.bullet_client import BulletClient


@dataclass(frozen=True)
class CameraRig:
    """Depth cameras on a circle around the workspace, looking at its centre.

    Attributes:
        n_views: Number of cameras, evenly spread in azimuth (the first at azimuth 0).
        width: Image width in pixels.
        height: Image height in pixels.
        fov_deg: Vertical field of view in degrees.
        distance: Distance from the look-at point (m).
        elevation_deg: Camera elevation above the table plane (degrees).
        target_height: Height of the look-at point above the table (m).
        near: Near clipping plane (m).
        far: Far clipping plane (m).
    """

    n_views: int = 4
    width: int = 160
    height: int = 120
    fov_deg: float = 40.0
    distance: float = 0.6
    elevation_deg: float = 50.0
    target_height: float = 0.06
    near: float = 0.05
    far: float = 2.0


@dataclass(frozen=True)
class RenderedView:
    """Where one camera of :func:`render_object_points` stood and what it contributed.

    Returned to the caller only: trials use the points and keep no views.

    Attributes:
        eye: (3,) camera position.
        target: (3,) look-at point.
        n_points: Object points this view contributed.
    """

    eye: np.ndarray
    target: np.ndarray
    n_points: int


def render_object_points(
    client: BulletClient, object_id: int, rig: CameraRig, *, table_z: float
) -> tuple[np.ndarray, list[RenderedView]]:
    """Render every camera with the CPU renderer and back-project the object's pixels.

    The segmentation mask keeps only pixels of ``object_id``; depth is turned into world points
    by inverting the camera's projection and view matrices.

    Returns:
        ``(points (N, 3) world, views)``.
    """
    points, _, views = render_points(client, rig, table_z=table_z, body_ids=(object_id,))
    return points, views


def render_points(
    client: BulletClient,
    rig: CameraRig,
    *,
    table_z: float,
    body_ids: tuple[int, ...] | None = None,
) -> tuple[np.ndarray, np.ndarray, list[RenderedView]]:
    """Render every camera and back-project the pixels of ``body_ids`` (None: of every body).

    Returns:
        ``(points (N, 3) world, body id of each point (N,), views)``: the body ids are the
        simulator's own segmentation, which only the ``true`` segmentation ablation reads.
    """
    target = np.array([0.0, 0.0, table_z + rig.target_height])
    projection = client.computeProjectionMatrixFOV(
        rig.fov_deg, rig.width / rig.height, rig.near, rig.far
    )
    projection_matrix = np.asarray(projection).reshape(4, 4, order="F")
    # Pixel centres in normalised device coordinates (y points up in NDC, down in images).
    columns = (np.arange(rig.width) + 0.5) / rig.width * 2.0 - 1.0
    rows = 1.0 - (np.arange(rig.height) + 0.5) / rig.height * 2.0
    ndc_x, ndc_y = np.meshgrid(columns, rows)
    elevation = np.radians(rig.elevation_deg)
    all_points, all_ids, views = [], [], []
    for k in range(rig.n_views):
        azimuth = 2.0 * np.pi * k / rig.n_views
        eye = target + rig.distance * np.array(
            [
                np.cos(elevation) * np.cos(azimuth),
                np.cos(elevation) * np.sin(azimuth),
                np.sin(elevation),
            ]
        )
        view = client.computeViewMatrix(eye.tolist(), target.tolist(), [0, 0, 1])
        _, _, _, depth, segmentation = client.getCameraImage(
            rig.width,
            rig.height,
            view,
            projection,
            renderer=client.ER_TINY_RENDERER,
        )
        labels = np.asarray(segmentation).reshape(rig.height, rig.width)
        # Without link flags the mask holds body ids; -1 is the background.
        mask = labels >= 0 if body_ids is None else np.isin(labels, body_ids)
        depth_buffer = np.asarray(depth, dtype=np.float64).reshape(rig.height, rig.width)[mask]
        ndc = np.column_stack(
            [ndc_x[mask], ndc_y[mask], 2.0 * depth_buffer - 1.0, np.ones(mask.sum())]
        )
        inverse = np.linalg.inv(projection_matrix @ np.asarray(view).reshape(4, 4, order="F"))
        homogeneous = ndc @ inverse.T
        points = homogeneous[:, :3] / homogeneous[:, 3:4]
        all_points.append(points)
        all_ids.append(labels[mask])
        views.append(RenderedView(eye=eye, target=target, n_points=len(points)))
    if not all_points:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64), views
    return np.concatenate(all_points), np.concatenate(all_ids).astype(np.int64), views


def degrade_points(
    points: np.ndarray, *, density: float, noise: float, rng: np.random.Generator
) -> np.ndarray:
    """Apply the paper's robustness knobs (module docstring): keep a fraction, add noise.

    Args:
        points: (N, 3) world points.
        density: Fraction of points kept, in (0, 1].
        noise: Gaussian σ in units of 1/32 of the points' longest side, about a voxel of the
            32³ grid (module docstring; 0 for none).
        rng: Seeded generator.
    """
    return degrade_points_indexed(points, density=density, noise=noise, rng=rng)[0]


def degrade_points_indexed(
    points: np.ndarray,
    *,
    density: float,
    noise: float,
    rng: np.random.Generator,
    resolution: int = GRID_RESOLUTION,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`degrade_points`, also saying which input row each kept point came from.

    The studio needs the rows: painted labels follow their points through the knobs.

    Returns:
        ``(points (M, 3), source_index (M,))``.
    """
    source = np.arange(len(points))
    if density < 1.0 and len(points):
        keep = max(1, round(density * len(points)))
        source = np.sort(rng.choice(len(points), keep, replace=False))
    kept = points[source]
    if noise > 0.0 and len(kept):
        # longest / resolution, not the grid's longest / (resolution - 1): module docstring.
        longest = float((kept.max(axis=0) - kept.min(axis=0)).max())
        kept = kept + rng.normal(0.0, noise * longest / resolution, size=kept.shape)
    return kept, source
