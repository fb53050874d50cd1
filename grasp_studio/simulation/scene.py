"""The table scene: a static table, object bodies with explicit mass and friction.

Collision shapes. PyBullet needs convex pieces for a moving body. Two builders are offered:

* ``"voxels"`` (default): the object's solid is voxelized on a fine grid (64 voxels along the
  longest side), the occupied voxels are merged greedily into boxes and the boxes become one
  compound body. Concave parts keep their shape to one fine voxel (a mug's handle keeps its
  hole, its cup stays open), it takes tens of milliseconds, never fails, and box–box contacts
  are the fastest PyBullet has.
* ``"vhacd"``: pybullet's built-in V-HACD convex decomposition, cached by mesh hash under
  ``~/.cache/grasp_studio/vhacd/``. It takes seconds per new mesh and can bridge thin holes,
  so it is the slower and less reliable choice (see the README's simulation section).

Frames: the object's mesh is in its resting frame (z up, lowest point at z = 0); the body's
base frame is that mesh frame shifted to the solid's centre of mass, so
``mesh_pose = body_pose · T(-centre_of_mass)``.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import sys
import tempfile
import threading
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import trimesh
from scipy import ndimage

from grasp_studio.errors import GraspStudioError
from grasp_studio.rotations import pybullet_to_pose7
from grasp_studio.safe_files import atomic_write, atomic_write_text

if TYPE_CHECKING:
    from pybullet_utils.bullet_client import BulletClient

CollisionMethod = Literal["voxels", "vhacd"]
# Drawn extent of the table top (its collision shape is an infinite plane).
TABLE_HALF_EXTENTS = (0.5, 0.5, 0.02)


_STDOUT_LOCK = threading.Lock()


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence file descriptor 1 while PyBullet's C code prints (``argv[0]=`` on every connect,
    V-HACD's progress), which would corrupt ``--json`` output. Other threads' prints in that
    window are lost too, hence the lock and the short windows."""
    with _STDOUT_LOCK:
        sys.stdout.flush()
        saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
            yield
        finally:
            # C's stdout buffer (full when stdout is a pipe) would print the text later.
            ctypes.CDLL(None).fflush(None)
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)


class SceneError(GraspStudioError):
    """An object cannot be turned into a physics body (no geometry, degenerate mesh)."""


@dataclass(frozen=True)
class PhysicsConfig:
    """Physics settings of a trial.

    Attributes:
        time_step: Simulation step in seconds.
        solver_iterations: Constraint solver iterations per step.
        collision: Collision shape builder, ``"voxels"`` or ``"vhacd"`` (module docstring).
        collision_resolution: Voxels along the object's longest side for ``"voxels"``.
        collision_min_pitch: Smallest voxel edge (m) for ``"voxels"``.
        object_friction: Lateral friction of the object (the fingers use the same value).
        table_friction: Lateral friction of the table top.
        spinning_friction: Torsional friction coefficient of the object. Bullet multiplies the
            two bodies' coefficients: the table has none (an object may turn when pushed), the
            finger pads carry the torsional friction length of a rubber pad
            (:attr:`~grasp_studio.simulation.gripper.GripperControl.pad_torsion`).
        rolling_friction: Rolling friction coefficient of the object (also multiplied).
        mass_per_metre: Object mass is this times its longest side, clipped to
            ``mass_range`` (0.1 kg for a 10 cm mug, 0.3 kg for a 30 cm lamp).
        mass_range: Lowest and highest object mass in kg.
    """

    time_step: float = 1.0 / 240.0
    solver_iterations: int = 50
    collision: CollisionMethod = "voxels"
    collision_resolution: int = 64
    collision_min_pitch: float = 0.0025
    object_friction: float = 1.0
    table_friction: float = 0.6
    spinning_friction: float = 1.0
    rolling_friction: float = 0.0
    mass_per_metre: float = 1.0
    mass_range: tuple[float, float] = (0.1, 0.3)

    def object_mass(self, size: float) -> float:
        """Mass in kg of an object whose longest side is ``size`` metres."""
        low, high = self.mass_range
        return float(np.clip(self.mass_per_metre * size, low, high))


@dataclass(frozen=True)
class CollisionModel:
    """An object's collision geometry in its resting frame.

    Attributes:
        box_centres: (B, 3) centres of the merged boxes (``"voxels"``), empty for V-HACD.
        box_half_extents: (B, 3) half extents of the boxes.
        centre_of_mass: (3,) centre of mass of the solid (uniform density).
        inertia_per_kg: (3, 3) inertia tensor about the centre of mass for 1 kg.
        pitch: Fine voxel edge in metres.
        hull_file: The V-HACD ``.obj`` (convex pieces), or None for boxes.
    """

    box_centres: np.ndarray
    box_half_extents: np.ndarray
    centre_of_mass: np.ndarray
    inertia_per_kg: np.ndarray
    pitch: float
    hull_file: Path | None = None

    @property
    def bottom(self) -> float:
        """Lowest z of the collision geometry in the resting frame (0 for V-HACD hulls)."""
        if len(self.box_centres) == 0:
            return 0.0
        return float((self.box_centres[:, 2] - self.box_half_extents[:, 2]).min())


def solid_voxels(
    mesh: trimesh.Trimesh, pitch: float, *, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Occupied voxels of a mesh's solid: surface voxels plus enclosed cavities filled.

    Dense surface sampling (about four samples per voxel face) marks every surface voxel; holes
    that do not reach the grid border are filled, so walls become solid while open cavities (a
    mug's inside, a handle's hole) stay empty.

    Returns:
        ``(occupied (X, Y, Z) bool, origin (3,))``: voxel ``(i, j, k)`` covers
        ``origin + [i, i+1) · pitch`` (likewise for j, k).
    """
    if len(mesh.faces) == 0 or not mesh.area > 0.0:
        raise SceneError("mesh has no faces with area: no collision shape can be built")
    # At least ceil(4 · area / pitch²) uniform samples on every face (faster than
    # trimesh.sample, and no face is skipped however small).
    triangles = np.asarray(mesh.triangles, dtype=np.float64)
    counts = np.ceil(np.asarray(mesh.area_faces) * (4.0 / (pitch * pitch))).astype(np.int64)
    face = np.repeat(np.arange(len(triangles)), np.minimum(counts, 50_000))
    r1, r2 = np.random.default_rng(seed).random((2, len(face)))
    root = np.sqrt(r1)
    weights = np.column_stack([1.0 - root, root * (1.0 - r2), root * r2])
    points = np.einsum("nk,nkd->nd", weights, triangles[face])
    points = np.concatenate([points, mesh.vertices])
    # One empty voxel of margin on every side keeps open cavities connected to the border;
    # the extra half voxel centres the grid on the surface, so a face is padded by at most half
    # a voxel on either side instead of up to a whole voxel on one.
    origin = points.min(axis=0) - 1.5 * pitch
    index = np.floor((points - origin) / pitch).astype(np.int64)
    shape = index.max(axis=0) + 2
    occupied = np.zeros(shape, dtype=bool)
    occupied[index[:, 0], index[:, 1], index[:, 2]] = True
    return ndimage.binary_fill_holes(occupied), origin


def merge_voxels_into_boxes(occupied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cover the True voxels exactly by axis-aligned boxes, greedily: z runs, then y, then x.

    Returns:
        ``(low (B, 3), high (B, 3))`` integer voxel bounds, ``high`` exclusive.
    """
    padded = np.pad(np.asarray(occupied, dtype=bool), ((0, 0), (0, 0), (1, 1))).astype(np.int8)
    step = np.diff(padded, axis=2)
    starts = np.argwhere(step == 1)  # (x, y, first z), row-major order
    ends = np.argwhere(step == -1)  # the same runs in the same order, (x, y, last z + 1)
    low, high = starts, ends + np.array([1, 1, 0])
    for axis in (1, 0):
        low, high = _merge_neighbours(low, high, axis)
    return low, high


def _merge_neighbours(
    low: np.ndarray, high: np.ndarray, axis: int
) -> tuple[np.ndarray, np.ndarray]:
    """Merge boxes that touch along ``axis`` and have the same extent on the two other axes."""
    others = [a for a in range(3) if a != axis]
    keys = [low[:, axis], *(high[:, a] for a in others), *(low[:, a] for a in others)]
    order = np.lexsort(keys)
    merged_low: list[list[int]] = []
    merged_high: list[list[int]] = []
    for box_low, box_high in zip(low[order].tolist(), high[order].tolist(), strict=True):
        last_low = merged_low[-1] if merged_low else None
        if (
            last_low is not None
            and merged_high[-1][axis] == box_low[axis]
            and all(last_low[a] == box_low[a] and merged_high[-1][a] == box_high[a] for a in others)
        ):
            merged_high[-1][axis] = box_high[axis]
        else:
            merged_low.append(box_low)
            merged_high.append(box_high)
    return np.asarray(merged_low, dtype=np.int64).reshape(-1, 3), np.asarray(
        merged_high, dtype=np.int64
    ).reshape(-1, 3)


def box_inertia(centres: np.ndarray, half_extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass and inertia tensor per kg of a union of disjoint uniform-density boxes."""
    volumes = np.prod(2.0 * half_extents, axis=1)
    weights = volumes / volumes.sum()
    centre = weights @ centres
    size_sq = (2.0 * half_extents) ** 2
    own = (
        np.stack(
            [
                size_sq[:, 1] + size_sq[:, 2],
                size_sq[:, 0] + size_sq[:, 2],
                size_sq[:, 0] + size_sq[:, 1],
            ],
            axis=1,
        )
        / 12.0
    )
    offsets = centres - centre
    # Parallel-axis theorem, summed over the boxes: Σ w (I_own + |d|² E − d dᵀ).
    inertia = np.diag(weights @ own) + (weights @ (offsets**2).sum(axis=1)) * np.eye(3)
    inertia -= (offsets * weights[:, None]).T @ offsets
    return centre, inertia


def voxel_collision_model(
    mesh: trimesh.Trimesh, *, resolution: int = 64, min_pitch: float = 0.0025
) -> CollisionModel:
    """Merged-box collision model of a mesh (see the module docstring).

    Args:
        mesh: The mesh (resting frame, metres).
        resolution: Voxels along the longest side.
        min_pitch: Smallest voxel edge (m): finer than this buys no grasp fidelity and
            multiplies the boxes (and the contacts with the table).
    """
    pitch = max(float(mesh.extents.max()) / resolution, min_pitch)
    occupied, origin = solid_voxels(mesh, pitch)
    low, high = merge_voxels_into_boxes(occupied)
    centres = origin + (low + high) * (pitch / 2.0)
    half_extents = (high - low) * (pitch / 2.0)
    centre, inertia = box_inertia(centres, half_extents)
    return CollisionModel(centres, half_extents, centre, inertia, pitch)


def mesh_hash(mesh: trimesh.Trimesh) -> str:
    """Content hash of a mesh's vertices and faces (cache key)."""
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return digest.hexdigest()[:24]


def default_cache_dir() -> Path:
    """``$GRASP_STUDIO_CACHE`` or ``~/.cache/grasp_studio``."""
    return Path(os.environ.get("GRASP_STUDIO_CACHE", Path.home() / ".cache" / "grasp_studio"))


def _read_pieces(hull_file: Path) -> trimesh.Trimesh | None:
    """The cached convex pieces, or None if there is no usable entry."""
    if not hull_file.is_file():
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pieces = trimesh.load(hull_file, force="mesh", process=False)
    except Exception:  # trimesh raises many types for a damaged file
        return None
    if (
        not isinstance(pieces, trimesh.Trimesh)
        or len(pieces.faces) == 0
        or not np.isfinite(pieces.vertices).all()
        or not pieces.area > 0
    ):
        return None
    return pieces


def _decompose(mesh: trimesh.Trimesh, client: BulletClient, hull_file: Path) -> None:
    """Run V-HACD on ``mesh`` into the cache entry ``hull_file`` (replaced atomically)."""
    folder = hull_file.parent
    folder.mkdir(parents=True, exist_ok=True)
    # Input and log in a folder of this call's own: processes filling the cache at once
    # must not read, or delete, each other's half-written files.
    with tempfile.TemporaryDirectory(dir=folder, prefix=f".{hull_file.stem}.") as scratch:
        source = Path(scratch) / "source.obj"
        source.write_text(trimesh.exchange.obj.export_obj(mesh), encoding="utf-8")

        def decompose(output: Path) -> None:
            with quiet_stdout():
                client.vhacd(
                    str(source), str(output), str(Path(scratch) / "vhacd.log"), resolution=200_000
                )
            # V-HACD reports no failure: an empty output must not become the cache entry.
            if not output.is_file() or output.stat().st_size == 0:
                raise SceneError(
                    f"V-HACD wrote no convex pieces for mesh {hull_file.stem}: use voxels collision"
                )

        atomic_write(hull_file, decompose)


def vhacd_collision_model(
    mesh: trimesh.Trimesh, client: BulletClient, *, cache_dir: Path | None = None
) -> CollisionModel:
    """V-HACD convex pieces of a mesh, cached by mesh hash (``<cache>/vhacd/<hash>.obj``).

    Raises:
        SceneError: V-HACD wrote no pieces for the mesh.
    """
    folder = (cache_dir or default_cache_dir()) / "vhacd"
    key = mesh_hash(mesh)
    hull_file = folder / f"{key}.obj"
    pieces = _read_pieces(hull_file)
    if pieces is None:  # not built yet, or a damaged entry (cut short, edited): rebuilt
        _decompose(mesh, client, hull_file)
        pieces = _read_pieces(hull_file)
    if pieces is None:
        raise SceneError(f"{hull_file}: the convex pieces do not read back as one mesh")
    # Mass properties from the original solid where it is watertight, else from the hulls.
    solid = mesh if mesh.is_watertight else pieces
    centre = np.asarray(solid.center_mass, dtype=np.float64)
    inertia = np.asarray(solid.moment_inertia, dtype=np.float64) / max(solid.mass, 1e-12)
    empty = np.zeros((0, 3))
    return CollisionModel(empty, empty, centre, inertia, 0.0, hull_file=hull_file)


@dataclass
class ObjectBody:
    """An object in a PyBullet world.

    Attributes:
        body_id: PyBullet body id.
        collision: Its collision model (resting frame).
        mass: Mass in kg.
    """

    body_id: int
    collision: CollisionModel
    mass: float

    def mesh_pose(self, client: BulletClient) -> np.ndarray:
        """Pose (7,) xyz + quaternion wxyz of the object's resting (mesh) frame."""
        position, orientation = client.getBasePositionAndOrientation(self.body_id)
        rotation = np.asarray(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        origin = np.asarray(position) - rotation @ self.collision.centre_of_mass
        return pybullet_to_pose7(origin, orientation)


def _box_urdf(model: CollisionModel, mass: float, visual_file: Path) -> str:
    """One-link URDF: a compound of boxes (PyBullet's shape arrays stop at 16 children) and the
    mesh as its visual, which the cameras render."""
    inertia = model.inertia_per_kg * mass
    offset = -model.centre_of_mass
    lines = [
        '<robot name="object"><link name="base">',
        "<inertial><origin xyz='0 0 0'/>",
        f"<mass value='{mass:.6g}'/>",
        f"<inertia ixx='{inertia[0, 0]:.6g}' iyy='{inertia[1, 1]:.6g}' izz='{inertia[2, 2]:.6g}'"
        f" ixy='{inertia[0, 1]:.6g}' ixz='{inertia[0, 2]:.6g}' iyz='{inertia[1, 2]:.6g}'/>",
        "</inertial>",
        f"<visual><origin xyz='{offset[0]:.6f} {offset[1]:.6f} {offset[2]:.6f}'/>"
        f"<geometry><mesh filename='{visual_file}'/></geometry></visual>",
    ]
    # Tinyxml in pybullet rejects very long lines: one collision element per line.
    for centre, half in zip(
        model.box_centres - model.centre_of_mass, model.box_half_extents, strict=True
    ):
        lines.append(
            f"<collision><origin xyz='{centre[0]:.6f} {centre[1]:.6f} {centre[2]:.6f}'/>"
            f"<geometry><box size='{2 * half[0]:.6f} {2 * half[1]:.6f} {2 * half[2]:.6f}'/>"
            "</geometry></collision>"
        )
    lines.append("</link></robot>")
    return "\n".join(lines)


def add_table(client: BulletClient, *, table_z: float, friction: float) -> int:
    """The table: a static plane ``z = table_z`` (plane contacts are half the cost of a box's)."""
    shape = client.createCollisionShape(client.GEOM_PLANE)
    visual = client.createVisualShape(
        client.GEOM_BOX,
        halfExtents=TABLE_HALF_EXTENTS,
        rgbaColor=[0.4, 0.3, 0.2, 1],
        visualFramePosition=[0.0, 0.0, -TABLE_HALF_EXTENTS[2]],
    )
    table = client.createMultiBody(0.0, shape, visual, [0.0, 0.0, table_z])
    client.changeDynamics(table, -1, lateralFriction=friction)
    return table


def add_object(
    client: BulletClient,
    mesh: trimesh.Trimesh,
    collision: CollisionModel,
    *,
    mass: float,
    position: np.ndarray,
    yaw: float,
    physics: PhysicsConfig,
    cache_dir: Path | None = None,
) -> ObjectBody:
    """Add an object body whose resting frame sits at ``position`` rotated by ``yaw`` about z.

    The body's visual shape is the mesh itself (what the cameras render); its collision shape
    is the collision model.
    """
    orientation = client.getQuaternionFromEuler([0.0, 0.0, yaw])
    rotation = np.asarray(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    base_position = np.asarray(position, dtype=np.float64) + rotation @ collision.centre_of_mass
    folder = (cache_dir or default_cache_dir()) / "collision"
    key = mesh_hash(mesh)
    visual_file = folder / f"{key}.obj"
    if not visual_file.exists():
        atomic_write_text(visual_file, trimesh.exchange.obj.export_obj(mesh, include_normals=False))
    if collision.hull_file is None:
        # Keyed by the URDF's own text: any change of boxes, inertia or mass (another
        # collision_resolution or min_pitch) gets a file of its own, never a stale one.
        text = _box_urdf(collision, mass, visual_file)
        digest = hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
        urdf = folder / f"{key}-{digest}.urdf"
        if not urdf.exists():
            atomic_write_text(urdf, text)
        # Maximal coordinates: a plain rigid body, much faster than a one-link multibody.
        body = client.loadURDF(
            str(urdf), base_position.tolist(), orientation, useMaximalCoordinates=True
        )
    else:
        shape = client.createCollisionShape(
            client.GEOM_MESH,
            fileName=str(collision.hull_file),
            collisionFramePosition=(-collision.centre_of_mass).tolist(),
        )
        # From the mesh file, as for the boxes' URDF: a visual shape given as vertex arrays
        # is not drawn by the cameras' renderer, and the object would be invisible.
        visual = client.createVisualShape(
            client.GEOM_MESH,
            fileName=str(visual_file),
            visualFramePosition=(-collision.centre_of_mass).tolist(),
        )
        # Not in maximal coordinates: there, pybullet turns the inertia set below into NaN
        # poses at the first step (the object vanished from every camera).
        body = client.createMultiBody(
            mass, shape, visual, base_position.tolist(), orientation, useMaximalCoordinates=False
        )
        inertia = np.diag(collision.inertia_per_kg) * mass
        client.changeDynamics(body, -1, localInertiaDiagonal=inertia.tolist())
    client.changeDynamics(
        body,
        -1,
        lateralFriction=physics.object_friction,
        spinningFriction=physics.spinning_friction,
        rollingFriction=physics.rolling_friction,
    )
    return ObjectBody(body_id=body, collision=collision, mass=mass)
