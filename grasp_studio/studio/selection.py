"""Screen-space selection maths for the brush and the box: projection and an occlusion test.

Everything here takes explicit camera parameters (:class:`CameraView`), so it runs and is tested
without a browser. The camera follows viser's convention (OpenCV: x right, y down, z forward;
screen coordinates normalised to [0, 1]² with (0, 0) at the top-left).

A stroke projects the points once (:meth:`StrokeSelector.from_view`): the camera cannot move
while the brush holds the drag, so each drag update is a radius test on precomputed pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter

from grasp_studio.rotations import matrix_to_wxyz, wxyz_to_matrix

# Steepest surface (depth change per lateral distance, ~63°) still counted as one surface.
_MAX_SLOPE = 2.0
# The z-buffer cell is this many times the mean on-screen spacing of the points: small enough
# to separate front from back, large enough that no front-surface cell is empty.
_CELL_SPACING_FACTOR = 2.0


@dataclass(frozen=True)
class CameraView:
    """A pinhole camera as the browser reports it.

    Attributes:
        position: Camera centre in world coordinates (3,).
        wxyz: Camera-to-world rotation as a quaternion (OpenCV axes).
        fov: Vertical field of view in radians.
        width: Image width in pixels.
        height: Image height in pixels.
    """

    position: np.ndarray
    wxyz: np.ndarray
    fov: float
    width: int
    height: int

    @property
    def aspect(self) -> float:
        """Width over height."""
        return self.width / self.height

    @classmethod
    def from_viser(cls, camera: object) -> CameraView:
        """Copy the parameters of a ``viser.CameraHandle`` (read once, not per point)."""
        return cls(
            position=np.asarray(camera.position, dtype=np.float64),  # type: ignore[attr-defined]
            wxyz=np.asarray(camera.wxyz, dtype=np.float64),  # type: ignore[attr-defined]
            fov=float(camera.fov),  # type: ignore[attr-defined]
            width=int(camera.image_width),  # type: ignore[attr-defined]
            height=int(camera.image_height),  # type: ignore[attr-defined]
        )

    @classmethod
    def looking_at(
        cls,
        position: np.ndarray,
        target: np.ndarray,
        *,
        up: tuple[float, float, float] = (0.0, 0.0, 1.0),
        fov: float = 0.9,
        width: int = 800,
        height: int = 600,
    ) -> CameraView:
        """A camera at ``position`` looking at ``target`` with ``up`` pointing up on screen."""
        forward = np.asarray(target, float) - np.asarray(position, float)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        rotation = np.column_stack([right, down, forward])
        return cls(np.asarray(position, float), matrix_to_wxyz(rotation), fov, width, height)


def project_points(points: np.ndarray, view: CameraView) -> tuple[np.ndarray, np.ndarray]:
    """Project world points to normalised screen coordinates.

    Args:
        points: (N, 3) world coordinates.
        view: The camera.

    Returns:
        ``(uv (N, 2) in [0, 1]² for points in view, depth (N,))``; depth ≤ 0 is behind the
        camera (its uv is meaningless).
    """
    camera_points = (np.asarray(points, dtype=np.float64) - view.position) @ wxyz_to_matrix(
        view.wxyz
    )
    depth = camera_points[:, 2]
    safe_depth = np.where(depth > 1e-9, depth, 1e-9)
    scale = np.tan(view.fov / 2.0)
    uv = np.empty((len(depth), 2))
    uv[:, 0] = (camera_points[:, 0] / safe_depth / (scale * view.aspect) + 1.0) / 2.0
    uv[:, 1] = (camera_points[:, 1] / safe_depth / scale + 1.0) / 2.0
    return uv, depth


def visible_mask(pixels: np.ndarray, depth: np.ndarray, pixel_size: float) -> np.ndarray:
    """Which projected points lie on the visible surface, by a coarse z-buffer.

    The screen is cut into square cells about twice the mean on-screen point spacing; the
    nearest depth of each cell's 3×3 neighbourhood is the surface there. A point is visible if
    it lies less than the depth a surface tilted by up to :data:`_MAX_SLOPE` can span across
    that neighbourhood behind it: the near surface stays whole, the far side of the object
    (at least its thickness further away) drops out.

    Args:
        pixels: (N, 2) screen positions in pixels.
        depth: (N,) camera depth; points with depth ≤ 0 are never visible.
        pixel_size: Width in world units of one pixel at depth 1 (``2 tan(fov/2) / height``).

    Returns:
        (N,) bool.
    """
    in_front = depth > 0
    visible = np.zeros(len(depth), dtype=bool)
    if not in_front.any():
        return visible
    front_pixels, front_depth = pixels[in_front], depth[in_front]
    low, high = front_pixels.min(axis=0), front_pixels.max(axis=0)
    extent = np.maximum(high - low, 1.0)
    # About half of a closed surface faces the camera: spacing of those points on screen.
    spacing = np.sqrt(extent[0] * extent[1] / max(len(front_depth) / 2.0, 1.0))
    cell = max(_CELL_SPACING_FACTOR * spacing, 1.0)
    cells = np.floor((front_pixels - low) / cell).astype(np.int64)
    shape = (int(cells[:, 1].max()) + 1, int(cells[:, 0].max()) + 1)
    flat = cells[:, 1] * shape[1] + cells[:, 0]
    nearest = np.full(shape[0] * shape[1], np.inf)
    np.minimum.at(nearest, flat, front_depth)
    # A cell that caught no front point would let the back show through: take the nearest
    # depth of the 3×3 neighbourhood.
    nearest = minimum_filter(nearest.reshape(shape), size=3, mode="nearest").ravel()
    window = 3.0 * cell * pixel_size * front_depth  # neighbourhood width in world units
    visible[in_front] = front_depth <= nearest[flat] + _MAX_SLOPE * window
    return visible


@dataclass(frozen=True)
class StrokeSelector:
    """The points of one stroke projected once: brush and box tests are then cheap.

    Attributes:
        pixels: (N, 2) screen positions in pixels.
        selectable: (N,) bool, in front of the camera and (if occlusion-aware) visible.
        width: Image width in pixels.
        height: Image height in pixels.
    """

    pixels: np.ndarray
    selectable: np.ndarray
    width: int
    height: int

    @classmethod
    def from_view(
        cls, points: np.ndarray, view: CameraView, *, occlusion_aware: bool = True
    ) -> StrokeSelector:
        """Project ``points`` for ``view``; with ``occlusion_aware`` hidden points are excluded."""
        uv, depth = project_points(points, view)
        pixels = uv * np.array([view.width, view.height], dtype=np.float64)
        pixel_size = 2.0 * np.tan(view.fov / 2.0) / view.height
        selectable = visible_mask(pixels, depth, pixel_size) if occlusion_aware else depth > 0
        return cls(pixels=pixels, selectable=selectable, width=view.width, height=view.height)

    def brush(self, screen_pos: tuple[float, float], radius_px: float) -> np.ndarray:
        """Indices of the selectable points within ``radius_px`` of ``screen_pos`` (normalised)."""
        centre = np.array(screen_pos, dtype=np.float64) * (self.width, self.height)
        offset = self.pixels - centre
        inside = (offset[:, 0] ** 2 + offset[:, 1] ** 2) <= radius_px * radius_px
        return np.flatnonzero(inside & self.selectable)

    def segment(
        self, start: tuple[float, float], end: tuple[float, float], radius_px: float
    ) -> np.ndarray:
        """Indices within ``radius_px`` of the segment ``start → end`` (no gaps in a fast drag)."""
        scale = np.array([self.width, self.height], dtype=np.float64)
        a, b = np.asarray(start) * scale, np.asarray(end) * scale
        direction = b - a
        length_sq = float(direction @ direction)
        if length_sq < 1e-12:
            return self.brush(end, radius_px)
        t = np.clip(((self.pixels - a) @ direction) / length_sq, 0.0, 1.0)
        offset = self.pixels - (a + t[:, None] * direction)
        inside = (offset[:, 0] ** 2 + offset[:, 1] ** 2) <= radius_px * radius_px
        return np.flatnonzero(inside & self.selectable)

    def box(self, screen_min: tuple[float, float], screen_max: tuple[float, float]) -> np.ndarray:
        """Indices of the selectable points inside the screen rectangle (normalised corners)."""
        scale = np.array([self.width, self.height], dtype=np.float64)
        low = np.minimum(screen_min, screen_max) * scale
        high = np.maximum(screen_min, screen_max) * scale
        inside = np.all((self.pixels >= low) & (self.pixels <= high), axis=1)
        return np.flatnonzero(inside & self.selectable)
