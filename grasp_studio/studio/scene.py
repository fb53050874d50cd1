"""Drawing helpers: colours, the path fan, colour bars, histograms and the gripper.

The ``*_colors`` / ``*_segments`` / ``*_image`` functions are pure numpy (tested directly);
the ``draw_*`` functions put their output into a viser scene (server-wide or one client's).
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import trimesh

from grasp_studio.grasp import FRANKA_LIKE, GripperSpec
from grasp_studio.studio.selection import matrix_to_quaternion

GRASPABLE_COLOR = np.array([232, 112, 42], dtype=np.uint8)  # the dataset viewer's orange
NOT_GRASPABLE_COLOR = np.array([96, 128, 168], dtype=np.uint8)
REMOVED_PATH_COLOR = np.array([226, 226, 226], dtype=np.uint8)
BEST_PATH_COLOR = np.array([230, 20, 60], dtype=np.uint8)
AXIS_COLOR = np.array([20, 20, 20], dtype=np.uint8)
GRIPPER_COLOR = (150, 156, 170)
CLUSTER_COLORS = np.array(
    [
        [31, 119, 180],
        [44, 160, 44],
        [148, 103, 189],
        [23, 190, 207],
        [188, 189, 34],
        [227, 119, 194],
        [140, 86, 75],
        [255, 127, 14],
        [127, 127, 127],
        [214, 39, 40],
    ],
    dtype=np.uint8,
)  # tab10


@cache
def colormap_lut(name: str) -> np.ndarray:
    """A matplotlib colour map as a (256, 3) uint8 lookup table."""
    from matplotlib import colormaps

    return (colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)


def map_colors(values: np.ndarray, name: str, low: float = 0.0, high: float = 1.0) -> np.ndarray:
    """(N,) values → (N, 3) uint8 colours of colour map ``name`` over ``[low, high]``."""
    span = high - low if high > low else 1.0
    index = np.clip((np.asarray(values, dtype=np.float64) - low) / span, 0.0, 1.0) * 255
    return colormap_lut(name)[index.astype(np.int64)]


def label_colors(labels: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours of graspable / not graspable points."""
    return np.where(np.asarray(labels, dtype=bool)[:, None], GRASPABLE_COLOR, NOT_GRASPABLE_COLOR)


def fan_segments(
    starts: np.ndarray,
    target: np.ndarray,
    scores: np.ndarray,
    feasible: np.ndarray,
    *,
    score_range: tuple[float, float],
    colormap: str = "viridis",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Line segments of one fan: each approach path from its start point to the grasp point.

    Args:
        starts: (P, 3) start point of each path (on the Fibonacci sphere).
        target: (3,) the grasp point they lead to.
        scores: (P,) score per path.
        feasible: (P,) bool, False for paths removed by the planner's checks.
        score_range: Scores mapped to the two ends of the colour map (clipped beyond).
        colormap: Colour map of the scores.

    Returns:
        ``(kept segments (K, 2, 3), their colours (K, 2, 3) uint8, removed segments (R, 2, 3))``.
    """
    starts = np.asarray(starts, dtype=np.float64)
    ends = np.broadcast_to(np.asarray(target, dtype=np.float64), starts.shape)
    segments = np.stack([starts, ends], axis=1)
    feasible = np.asarray(feasible, dtype=bool)
    colors = map_colors(np.asarray(scores)[feasible], colormap, *score_range)
    return segments[feasible], np.repeat(colors[:, None, :], 2, axis=1), segments[~feasible]


def score_range(scores: np.ndarray) -> tuple[float, float]:
    """Colour range of path scores: 2nd to 98th percentile, so outliers do not flatten it."""
    finite = np.asarray(scores, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    if len(finite) == 0:
        return 0.0, 1.0
    low, high = np.percentile(finite, [2.0, 98.0])
    return float(low), float(high if high > low else low + 1e-6)


def colorbar_image(colormap: str, *, width: int = 240, height: int = 14) -> np.ndarray:
    """A horizontal colour bar (H, W, 3) uint8, low values on the left."""
    row = colormap_lut(colormap)[np.linspace(0, 255, width).astype(np.int64)]
    return np.repeat(row[None], height, axis=0)


def histogram_image(
    values: np.ndarray,
    *,
    value_range: tuple[float, float],
    bins: int = 32,
    colormap: str = "viridis",
    width: int = 256,
    height: int = 72,
) -> np.ndarray:
    """A bar histogram (H, W, 3) uint8 on white; each bar coloured by its bin's value."""
    image = np.full((height, width, 3), 255, dtype=np.uint8)
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return image
    low, high = value_range
    counts, _ = np.histogram(values, bins=bins, range=(low, high if high > low else low + 1.0))
    colors = colormap_lut(colormap)[np.linspace(0, 255, bins).astype(np.int64)]
    bar_width = width // bins
    tallest = max(int(counts.max()), 1)
    for index, count in enumerate(counts):
        bar_height = round((height - 2) * count / tallest)
        if bar_height:
            left = index * bar_width
            image[height - bar_height :, left : left + bar_width - 1] = colors[index]
    return image


def gripper_parts(
    opening: float, spec: GripperSpec = FRANKA_LIKE
) -> dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """Boxes of the gripper in the grasp frame: name → (dimensions xyz, centre xyz).

    The grasp frame is :mod:`grasp_studio.grasp`'s: fingertips at the origin, fingers at
    ±opening/2 along y, the palm behind them at ``-finger_depth`` along z.
    """
    half = max(float(opening), 0.0) / 2.0 + spec.finger_thickness / 2.0
    finger = (spec.finger_width, spec.finger_thickness, spec.finger_depth)
    palm_z = -spec.finger_depth - spec.palm_depth / 2.0
    stem_length = 0.04
    return {
        "palm": ((spec.palm_thickness, spec.palm_width, spec.palm_depth), (0.0, 0.0, palm_z)),
        "finger_left": (finger, (0.0, half, -spec.finger_depth / 2.0)),
        "finger_right": (finger, (0.0, -half, -spec.finger_depth / 2.0)),
        "stem": (
            (0.012, 0.012, stem_length),
            (0.0, 0.0, palm_z - spec.palm_depth / 2.0 - stem_length / 2.0),
        ),
    }


def draw_gripper(
    scene: Any,
    name: str,
    opening: float,
    *,
    pose: np.ndarray | None = None,
    spec: GripperSpec = FRANKA_LIKE,
    color: tuple[int, int, int] = GRIPPER_COLOR,
    opacity: float | None = None,
) -> dict[str, Any]:
    """Add the gripper as a frame ``name`` with box children; returns the handles by part.

    Args:
        scene: ``server.scene`` or ``client.scene``.
        name: Scene node name of the gripper frame.
        opening: Distance between the finger pads.
        pose: (7,) xyz + wxyz of the grasp frame, or a 4×4 matrix; identity if None.
        spec: Gripper dimensions.
        color: RGB of the boxes.
        opacity: Box opacity (None: opaque).
    """
    frame = scene.add_frame(name, show_axes=False)
    if pose is not None:
        set_pose(frame, pose)
    handles: dict[str, Any] = {"frame": frame}
    for part, (dimensions, centre) in gripper_parts(opening, spec).items():
        handles[part] = scene.add_box(
            f"{name}/{part}",
            color=color,
            dimensions=dimensions,
            position=centre,
            opacity=opacity,
        )
    return handles


def set_finger_opening(
    handles: dict[str, Any], opening: float, spec: GripperSpec = FRANKA_LIKE
) -> None:
    """Move the finger boxes of a gripper drawn by :func:`draw_gripper`."""
    parts = gripper_parts(opening, spec)
    for part in ("finger_left", "finger_right"):
        handles[part].position = parts[part][1]


def set_pose(handle: Any, pose: np.ndarray) -> None:
    """Set a scene node's pose from (7,) xyz + wxyz or a 4×4 matrix."""
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape == (4, 4):
        handle.position = tuple(pose[:3, 3])
        handle.wxyz = tuple(matrix_to_quaternion(pose[:3, :3]))
    else:
        handle.position = tuple(pose[:3])
        handle.wxyz = tuple(pose[3:7])


def draw_voxels(
    scene: Any,
    name: str,
    centres: np.ndarray,
    voxel_size: float,
    colors: np.ndarray | tuple[int, int, int],
    *,
    opacity: float | None = None,
) -> Any:
    """Voxels as one batched cube mesh (one draw call for thousands of voxels)."""
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    vertices, faces = np.asarray(cube.vertices), np.asarray(cube.faces)
    centres = np.asarray(centres, dtype=np.float32).reshape(-1, 3)
    count = len(centres)
    return scene.add_batched_meshes_simple(
        name,
        vertices * voxel_size * 0.92,
        faces,
        batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), (count, 1)),
        batched_positions=centres,
        batched_colors=np.asarray(colors, dtype=np.uint8),
        opacity=opacity,
        cast_shadow=False,
        receive_shadow=False,
    )
