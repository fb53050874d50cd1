"""Scene nodes of the studio: the object, voxels, path fans and the gripper.

The ``draw_*`` functions put their output into a viser scene (server-wide or one client's);
:func:`fan_lines`, :func:`fan_length` and :func:`camera_pose` are pure numpy (tested directly).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from grasp_studio.grasp import FRANKA_LIKE, GripperSpec
from grasp_studio.rotations import matrix_to_wxyz
from grasp_studio.studio.colors import label_colors, map_colors
from grasp_studio.studio.session import StudioSession

GRIPPER_COLOR = (150, 156, 170)
# Default camera: distance in object extents (plus 5 cm), and the look-at point's shift to the
# right in extents (the object appears left of the side panel).
CAMERA_DISTANCE = 1.8
CAMERA_SHIFT = 0.35
# Drawn path length as a fraction of the object's largest extent, and its floor (metres).
FAN_LENGTH_FRACTION = 0.5
MIN_FAN_LENGTH = 0.02
# The paths that do not stand out are blended this far toward the (light) background.
FAINT_MIX = 0.8
FAINT_BACKGROUND = np.array([236, 236, 236], dtype=np.float64)


@dataclass(frozen=True)
class FanLines:
    """Line segments of one candidate's fan, split by how they are drawn.

    Attributes:
        top: (K, 2, 3) the best few paths (lowest score among those that passed every check).
        top_colors: (K, 2, 3) uint8 score colours of ``top``.
        faint: (F, 2, 3) the other paths the table left.
        faint_colors: (F, 2, 3) uint8 score colours blended toward the background.
        removed: (R, 2, 3) paths the table filter removed.
    """

    top: np.ndarray
    top_colors: np.ndarray
    faint: np.ndarray
    faint_colors: np.ndarray
    removed: np.ndarray


def fan_length(points: np.ndarray, approach_distance: float) -> float:
    """How long the studio draws approach paths: about half the object's largest extent.

    The planner's paths start ``approach_distance`` away (15 cm for the Franka-like hand),
    longer than most objects: drawn at full length, a fan of 256 hides the object.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    extent = float(np.ptp(points, axis=0).max()) if len(points) else approach_distance
    return float(np.clip(FAN_LENGTH_FRACTION * extent, MIN_FAN_LENGTH, approach_distance))


def fan_lines(
    target: np.ndarray,
    directions: np.ndarray,
    scores: np.ndarray,
    table_ok: np.ndarray,
    feasible: np.ndarray,
    *,
    length: float,
    top: int,
    score_range: tuple[float, float],
    colormap: str = "viridis",
) -> FanLines:
    """The paths of one fan, each drawn ``length`` long ending at the grasp point.

    Args:
        target: (3,) the grasp point the paths lead to.
        directions: (P, 3) unit direction of travel of each path (start → grasp point).
        scores: (P,) score per path (low is better).
        table_ok: (P,) bool, False for paths the table filter removed.
        feasible: (P,) bool, True for paths that passed every check.
        length: Drawn length of each path (see :func:`fan_length`).
        top: How many of the best feasible paths stand out.
        score_range: Scores mapped to the two ends of the colour map (clipped beyond).
        colormap: Colour map of the scores.
    """
    target = np.asarray(target, dtype=np.float64)
    starts = target - length * np.asarray(directions, dtype=np.float64)
    segments = np.stack([starts, np.broadcast_to(target, starts.shape)], axis=1)
    # Unscored paths (a check before the score failed) sort and colour as the worst.
    scores = np.nan_to_num(np.asarray(scores, dtype=np.float64), nan=np.inf)
    table_ok = np.asarray(table_ok, dtype=bool)
    usable = np.flatnonzero(table_ok & np.asarray(feasible, dtype=bool))
    best = usable[np.argsort(scores[usable], kind="stable")[:top]]
    is_top = np.zeros(len(scores), dtype=bool)
    is_top[best] = True
    rest = table_ok & ~is_top
    colors = map_colors(np.minimum(scores, score_range[1]), colormap, *score_range)
    faint = (colors * (1.0 - FAINT_MIX) + FAINT_BACKGROUND * FAINT_MIX).astype(np.uint8)
    return FanLines(
        top=segments[best],
        top_colors=np.repeat(colors[best][:, None, :], 2, axis=1),
        faint=segments[rest],
        faint_colors=np.repeat(faint[rest][:, None, :], 2, axis=1),
        removed=segments[~table_ok],
    )


def gripper_parts(
    opening: float, spec: GripperSpec = FRANKA_LIKE
) -> dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """Boxes of the gripper in the grasp frame: name → (dimensions xyz, centre xyz).

    The boxes of :meth:`GripperSpec.boxes` (fingertips at the origin, pads at ±opening/2
    along y, the palm behind them), and a stem drawn behind the palm.
    """
    boxes = spec.boxes(max(float(opening), 0.0))
    parts = {box.name: (box.size, box.centre) for box in boxes}
    stem_length = 0.04
    palm_back = boxes[0].lower[2]
    parts["stem"] = ((0.012, 0.012, stem_length), (0.0, 0.0, palm_back - stem_length / 2.0))
    return parts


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
        handle.wxyz = tuple(matrix_to_wxyz(pose[:3, :3]))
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


def camera_pose(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and look-at point that frame ``points`` (a view from the front right).

    The object sits a little left of the middle: the side panel covers the page's right.
    """
    low, high = points.min(axis=0), points.max(axis=0)
    centre = (low + high) / 2.0
    extent = float((high - low).max())
    direction = np.array([0.72, -0.62, 0.52])
    direction /= np.linalg.norm(direction)
    right = np.cross(-direction, np.array([0.0, 0.0, 1.0]))
    target = centre + CAMERA_SHIFT * extent * right / np.linalg.norm(right)
    return target + (CAMERA_DISTANCE * extent + 0.05) * direction, target


def draw_object(scene: Any, session: StudioSession, *, point_size: float) -> dict[str, Any]:
    """The session's object: mesh, points coloured by label, and the invisible brush proxy.

    Returns:
        Handles by name: ``mesh``, ``proxy``, ``points``.
    """
    obj = session.require_object()
    if obj.mesh is not None:
        vertices, faces = obj.mesh.vertices, obj.mesh.faces
    else:
        hull = trimesh.convex.convex_hull(session.base_points)
        vertices, faces = hull.vertices, hull.faces
    return {
        "mesh": scene.add_mesh_simple(
            "/object/mesh",
            vertices,
            faces,
            color=(205, 208, 214),
            opacity=0.55,
            visible=obj.mesh is not None,
        ),
        # Receives the brush drags: point clouds are not pickable, a transparent mesh is.
        "proxy": scene.add_mesh_simple(
            "/object/proxy", vertices, faces, opacity=0.0, cast_shadow=False, receive_shadow=False
        ),
        "points": scene.add_point_cloud(
            "/object/points",
            session.input_points,
            label_colors(session.input_labels),
            point_size=point_size,
            point_shape="circle",
            precision="float32",
        ),
    }
