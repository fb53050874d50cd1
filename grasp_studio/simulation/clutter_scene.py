"""Cluttered tables: N objects on one table, as a pile or packed side by side (VGN's layouts).

* ``pile``: each object, turned at random, is dropped from ``drop_height`` into a box of walls
  around the table centre and left to settle; the walls are then removed and the pile settles.
* ``packed``: each object stands upright (its resting frame) at a random yaw and a random spot,
  and is kept only where it is at least ``packed_gap`` from every object placed before it
  (``packed_attempts`` spots tried per object).

Objects are scaled by a seeded factor of ``scale_range`` (VGN: pile 0.8-1.0, packed
0.7-0.9); an object's mass is its ``masses.csv`` row beside the mesh files when there is one,
else the trials' mass rule. Objects that end outside the workspace square, or off the table,
are removed. Everything follows from the seed: the same seed gives the same scene.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
import trimesh

from grasp_studio.errors import GraspStudioError
from grasp_studio.simulation.scene import CollisionModel, ObjectBody, add_object

if TYPE_CHECKING:
    from pybullet_utils.bullet_client import BulletClient

    from grasp_studio.objects import GraspObject
    from grasp_studio.simulation.scene import PhysicsConfig

Layout = Literal["pile", "packed"]
LAYOUTS: tuple[str, ...] = ("pile", "packed")
MASSES_FILE = "masses.csv"


@dataclass(frozen=True)
class SceneConfig:
    """How a cluttered scene is built.

    Attributes:
        layout: ``"pile"`` or ``"packed"`` (module docstring).
        n_objects: Objects placed (drawn without repetition where the source has enough).
        workspace: Side (m) of the square around the table centre that holds the scene;
            objects that end outside it are removed (VGN: 0.30).
        box_half_side: Pile: inner half side (m) of the box the objects are dropped into.
        box_height: Pile: height of the box walls (m).
        drop_height: Pile: height (m) above the table of the dropped object's centre.
        settle_s: Simulated seconds an object is left to fall and settle (pile, per object).
        final_settle_s: Simulated seconds the scene settles at the end (pile: box removed).
        max_settle_s: Then at most this many more, until every object is at rest.
        packed_attempts: Packed: random spots tried per object.
        packed_gap: Packed: the least distance (m) between two placed objects.
        packed_half_side: Packed: half side (m) of the square the objects' centres are drawn in.
        scale_range: Seeded uniform scale of each object; None: the layout's VGN range.
    """

    layout: Layout = "pile"
    n_objects: int = 5
    workspace: float = 0.30
    box_half_side: float = 0.10
    box_height: float = 0.16
    drop_height: float = 0.20
    settle_s: float = 0.6
    final_settle_s: float = 1.0
    max_settle_s: float = 4.0
    packed_attempts: int = 12
    packed_gap: float = 0.004
    packed_half_side: float = 0.09
    scale_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise GraspStudioError(f"layout must be pile or packed, got {self.layout!r}")
        if self.n_objects < 1:
            raise GraspStudioError(f"objects per scene must be at least 1, got {self.n_objects}")
        low, high = self.resolved_scale_range()
        if not 0.0 < low <= high:
            raise GraspStudioError(f"scale range must satisfy 0 < low <= high, got {low}, {high}")

    def resolved_scale_range(self) -> tuple[float, float]:
        """``scale_range`` or the layout's VGN range."""
        if self.scale_range is not None:
            return self.scale_range
        return (0.8, 1.0) if self.layout == "pile" else (0.7, 0.9)


@dataclass
class SceneObject:
    """One object of a scene.

    Attributes:
        obj: The object, scaled as placed (its mesh is in its resting frame).
        body: Its PyBullet body.
        index: Its index in the object source.
        scale: The factor it was scaled by.
    """

    obj: GraspObject
    body: ObjectBody
    index: int
    scale: float


@dataclass
class ClutterScene:
    """A built scene: the objects standing on the table of a PyBullet world.

    Attributes:
        objects: The objects on the table (removed ones are dropped from this list).
        config: How it was built.
        seed: Its seed.
        n_dropped: Objects placed but removed while the scene was built (fell out of the
            workspace, or found no free spot in a packed scene).
    """

    objects: list[SceneObject]
    config: SceneConfig
    seed: int
    n_dropped: int = 0
    collision_cache: dict[str, CollisionModel] = field(default_factory=dict, repr=False)

    def poses(self, client: BulletClient) -> np.ndarray:
        """(K, 7) resting-frame pose of every object (xyz + wxyz)."""
        return np.array([o.body.mesh_pose(client) for o in self.objects]).reshape(-1, 7)

    def body_ids(self) -> list[int]:
        """PyBullet body id of every object."""
        return [o.body.body_id for o in self.objects]


def read_masses(folder: Path) -> dict[str, float]:
    """``name → kg`` from ``folder/masses.csv`` (columns ``name,mass_kg``); {} without one.

    Raises:
        GraspStudioError: the file exists but a row is not a name and a positive mass.
    """
    path = folder / MASSES_FILE
    if not path.is_file():
        return {}
    masses: dict[str, float] = {}
    with path.open(encoding="utf-8", newline="") as handle:
        for number, row in enumerate(csv.DictReader(handle), start=2):
            try:
                mass = float(row["mass_kg"])
                name = str(row["name"])
            except (KeyError, TypeError, ValueError):
                raise GraspStudioError(f"{path}: line {number} is not name,mass_kg") from None
            if not (math.isfinite(mass) and mass > 0.0):
                raise GraspStudioError(f"{path}: line {number}: mass must be positive")
            masses[name] = mass
    return masses


def object_mass(obj: GraspObject, physics: PhysicsConfig, masses: dict[str, float]) -> float:
    """The object's mass: its ``masses.csv`` row, else the trials' mass rule."""
    return masses.get(obj.name, physics.object_mass(obj.size))


def scaled_object(obj: GraspObject, scale: float) -> GraspObject:
    """A copy of ``obj`` with its mesh (or points) scaled about its resting-frame origin."""
    if scale == 1.0:
        return obj
    mesh = None
    if obj.mesh is not None:
        mesh = trimesh.Trimesh(
            vertices=np.asarray(obj.mesh.vertices) * scale, faces=obj.mesh.faces, process=False
        )
    points = None if obj.points is None else obj.points * scale
    return replace(obj, mesh=mesh, points=points, size=obj.size * scale)


def choose_objects(n_source: int, n_objects: int, rng: np.random.Generator) -> list[int]:
    """Indices of the scene's objects: without repetition while the source has enough."""
    chosen: list[int] = []
    while len(chosen) < n_objects:
        take = min(n_source, n_objects - len(chosen))
        chosen.extend(int(i) for i in rng.permutation(n_source)[:take])
    return chosen


def random_quaternion(rng: np.random.Generator) -> list[float]:
    """A uniformly random rotation, as PyBullet's xyzw quaternion."""
    q = rng.normal(size=4)
    return (q / np.linalg.norm(q)).tolist()


def _add_walls(client: BulletClient, config: SceneConfig, table_z: float) -> list[int]:
    """Four static walls around the table centre: the pile's box (no floor: the table)."""
    thickness = 0.01
    half, height = config.box_half_side, config.box_height
    walls = []
    for axis in (0, 1):
        for side in (-1.0, 1.0):
            extents = [thickness / 2, half + thickness, height / 2]
            if axis == 1:
                extents = [half + thickness, thickness / 2, height / 2]
            position = [0.0, 0.0, table_z + height / 2]
            position[axis] = side * (half + thickness / 2)
            shape = client.createCollisionShape(client.GEOM_BOX, halfExtents=extents)
            walls.append(client.createMultiBody(0.0, shape, -1, position))
    return walls


def _step(client: BulletClient, seconds: float, time_step: float) -> None:
    for _ in range(max(1, round(seconds / time_step))):
        client.stepSimulation()


def _inside(client: BulletClient, body: ObjectBody, config: SceneConfig, table_z: float) -> bool:
    """The object's centre of mass lies over the workspace square and above the table."""
    position = np.asarray(client.getBasePositionAndOrientation(body.body_id)[0])
    half = config.workspace / 2
    return bool(np.all(np.abs(position[:2]) <= half) and position[2] > table_z)


def build_scene(
    client: BulletClient,
    objects: list[GraspObject],
    *,
    seed: int,
    config: SceneConfig,
    physics: PhysicsConfig,
    table_z: float = 0.0,
    collision_cache: dict[str, CollisionModel] | None = None,
) -> ClutterScene:
    """Build a seeded scene of ``config.n_objects`` of ``objects`` in ``client``'s world.

    The world already holds its table (a plane at ``table_z``).

    Raises:
        GraspStudioError: no objects, or an object without a mesh.
    """
    from grasp_studio.simulation.trial import collision_model_for

    if not objects:
        raise GraspStudioError("no objects to build a scene of")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 31]))
    cache = {} if collision_cache is None else collision_cache
    scene = ClutterScene(objects=[], config=config, seed=seed, collision_cache=cache)
    masses_by_folder: dict[Path, dict[str, float]] = {}
    walls = _add_walls(client, config, table_z) if config.layout == "pile" else []
    low, high = config.resolved_scale_range()
    for index in choose_objects(len(objects), config.n_objects, rng):
        source = objects[index]
        scale = float(rng.uniform(low, high))
        obj = scaled_object(source, scale)
        folder = Path(source.source).parent
        if folder not in masses_by_folder:
            masses_by_folder[folder] = read_masses(folder) if folder.is_dir() else {}
        mass = object_mass(source, physics, masses_by_folder[folder])
        collision = collision_model_for(obj, physics, client, cache)
        assert obj.mesh is not None  # collision_model_for refuses objects without a mesh
        body: ObjectBody | None
        if config.layout == "pile":
            body = _drop(client, obj, collision, mass, rng, config, physics, table_z)
        else:
            body = _place_packed(client, obj, collision, mass, rng, config, physics, table_z)
        if body is None:
            scene.n_dropped += 1
            continue
        scene.objects.append(SceneObject(obj=obj, body=body, index=index, scale=scale))
    for wall in walls:
        client.removeBody(wall)
    _step(client, config.final_settle_s, physics.time_step)
    settle(client, scene.body_ids(), config.max_settle_s, physics.time_step)
    remove_outside(client, scene, table_z)
    return scene


def settle(
    client: BulletClient,
    bodies: list[int],
    max_s: float,
    time_step: float,
    *,
    speed: float = 0.005,
    spin: float = 0.05,
) -> bool:
    """Step until every body moves slower than ``speed`` (m/s) and ``spin`` (rad/s), at most
    ``max_s`` simulated seconds; returns whether they came to rest."""
    chunk = max(1, round(0.05 / time_step))
    for _ in range(max(1, round(max_s / (chunk * time_step)))):
        velocities = [client.getBaseVelocity(b) for b in bodies]
        if all(np.linalg.norm(v) < speed and np.linalg.norm(w) < spin for v, w in velocities):
            return True
        for _ in range(chunk):
            client.stepSimulation()
    return False


def remove_outside(client: BulletClient, scene: ClutterScene, table_z: float) -> list[SceneObject]:
    """Remove the objects that left the workspace or the table; returns them."""
    gone = [o for o in scene.objects if not _inside(client, o.body, scene.config, table_z)]
    for item in gone:
        client.removeBody(item.body.body_id)
        scene.objects.remove(item)
        scene.n_dropped += 1
    return gone


def _drop(
    client: BulletClient,
    obj: GraspObject,
    collision: CollisionModel,
    mass: float,
    rng: np.random.Generator,
    config: SceneConfig,
    physics: PhysicsConfig,
    table_z: float,
) -> ObjectBody:
    """Drop one object, turned at random, into the box; it settles before the next."""
    assert obj.mesh is not None
    margin = config.box_half_side / 2
    xy = rng.uniform(-margin, margin, 2)
    body = add_object(
        client,
        obj.mesh,
        collision,
        mass=mass,
        position=np.array([xy[0], xy[1], table_z + config.drop_height]),
        yaw=0.0,
        physics=physics,
    )
    # Turned about its centre of mass, which is where the body's base frame sits.
    position = client.getBasePositionAndOrientation(body.body_id)[0]
    client.resetBasePositionAndOrientation(body.body_id, position, random_quaternion(rng))
    _step(client, config.settle_s, physics.time_step)
    return body


def _place_packed(
    client: BulletClient,
    obj: GraspObject,
    collision: CollisionModel,
    mass: float,
    rng: np.random.Generator,
    config: SceneConfig,
    physics: PhysicsConfig,
    table_z: float,
) -> ObjectBody | None:
    """Stand one object upright at a free random spot, or None when none of the tries is free."""
    assert obj.mesh is not None
    body = None
    for _ in range(config.packed_attempts):
        xy = rng.uniform(-config.packed_half_side, config.packed_half_side, 2)
        yaw = float(rng.uniform(0.0, 2.0 * np.pi))
        position = np.array([xy[0], xy[1], table_z + 0.001 - collision.bottom])
        if body is None:
            body = add_object(
                client, obj.mesh, collision, mass=mass, position=position, yaw=yaw, physics=physics
            )
        else:
            orientation = client.getQuaternionFromEuler([0.0, 0.0, yaw])
            rotation = np.asarray(client.getMatrixFromQuaternion(orientation)).reshape(3, 3)
            centre = position + rotation @ collision.centre_of_mass
            client.resetBasePositionAndOrientation(body.body_id, centre.tolist(), orientation)
        if _clear_of_others(client, body.body_id, config.packed_gap):
            _step(client, 0.1, physics.time_step)
            return body
    if body is not None:
        client.removeBody(body.body_id)
    return None


def _clear_of_others(client: BulletClient, body_id: int, gap: float) -> bool:
    """No other movable body is within ``gap`` of ``body_id`` (the table does not count)."""
    for other in range(client.getNumBodies()):
        other_id = client.getBodyUniqueId(other)
        if other_id == body_id or client.getBodyInfo(other_id) == ():
            continue
        if client.getDynamicsInfo(other_id, -1)[0] == 0.0:  # static: the table
            continue
        if client.getClosestPoints(body_id, other_id, gap):
            return False
    return True
