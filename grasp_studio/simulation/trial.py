"""One simulated grasp trial: place → perceive → predict and plan → execute → judge.

Sequence (all seeded; one PyBullet client per trial, so trials run in threads or processes):

1. **Place.** The object is put on the table at a random position (within
   ``placement_radius`` of the centre) and yaw, and settles.
2. **Perceive.** Depth cameras (default) or the complete mesh surface; then the density and
   noise knobs (:mod:`grasp_studio.simulation.perception`).
3. **Plan.** :func:`grasp_studio.pipeline.run_pipeline` (voxelize, predict, plan), unless a
   grasp is given (the studio's "run this path").
4. **Execute.** The gripper appears at the pre-grasp (the start of the chosen path,
   ``approach_distance`` back along the approach), moves straight to the grasp pose, closes with
   a force limit, lifts ``lift_height`` straight up, holds, and shakes (seeded tilts and moves).
5. **Judge.** Success: the object is still touching the gripper, clear of the table and lifted
   after the shake. Otherwise the first failed check names the failure mode:

   * ``network_not_finite``: the network's output held NaN or inf (broken weights), which
     would otherwise read as "no graspable part";
   * ``no_graspable_part``: the network predicted no graspable voxel;
   * ``no_feasible_path``: every approach path was rejected by the planner;
   * ``collision_on_approach``: the gripper touched the table before the grasp pose, touched
     anything at the pre-grasp, pushed the object more than ``push_tolerance`` or could not
     reach the grasp pose;
   * ``empty_grasp``: after closing, not both fingers touch the object;
   * ``slipped_during_lift``: the object is not held after the lift and hold;
   * ``lost_in_shake``: the object was held after the lift but not after the shake.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import Grasp
from grasp_studio.pipeline import PipelineConfig, run_pipeline
from grasp_studio.predict import NonFiniteOutputError
from grasp_studio.rotations import wxyz_to_matrix
from grasp_studio.simulation.execute import World, execute
from grasp_studio.simulation.outcome import FAILURE_MODES, TrialResult
from grasp_studio.simulation.perception import degrade_points, render_object_points
from grasp_studio.simulation.replay import Replay
from grasp_studio.simulation.scene import (
    CollisionModel,
    PhysicsConfig,
    SceneError,
    add_object,
    mesh_hash,
    vhacd_collision_model,
    voxel_collision_model,
)
from grasp_studio.simulation.trial_config import TrialConfig

if TYPE_CHECKING:
    from pybullet_utils.bullet_client import BulletClient

    from grasp_studio.objects import GraspObject
    from grasp_studio.predict import Predictor

__all__ = [
    "FAILURE_MODES",
    "TrialConfig",
    "TrialResult",
    "collision_model_for",
    "object_placement",
    "perceive",
    "place_object",
    "run_trial",
]

_DEFAULT_CONFIG = TrialConfig()
_PLANNING_FAILURES = {"no_graspable": "no_graspable_part", "no_feasible_path": "no_feasible_path"}


def object_placement(seed: int, config: TrialConfig) -> dict[str, float]:
    """Where trial ``seed`` puts the object's resting frame: ``x``, ``y`` (m), ``yaw`` (rad)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[0])
    x, y = rng.uniform(-config.placement_radius, config.placement_radius, 2)
    return {"x": float(x), "y": float(y), "yaw": float(rng.uniform(0.0, 2.0 * np.pi))}


def collision_model_for(
    obj: GraspObject,
    physics: PhysicsConfig,
    client: BulletClient,
    cache: dict[str, CollisionModel] | None = None,
) -> CollisionModel:
    """The object's collision model, memoised in ``cache`` by mesh hash and settings.

    Raises:
        SceneError: the object has no mesh.
    """
    if obj.mesh is None:
        raise SceneError(f"{obj.name}: a simulated trial needs a mesh, this object has only points")
    key = (
        f"{mesh_hash(obj.mesh)}-{physics.collision}-{physics.collision_resolution}"
        f"-{physics.collision_min_pitch}"
    )
    if cache is not None and key in cache:
        return cache[key]
    if physics.collision == "vhacd":
        model = vhacd_collision_model(obj.mesh, client)
    else:
        model = voxel_collision_model(
            obj.mesh, resolution=physics.collision_resolution, min_pitch=physics.collision_min_pitch
        )
    if cache is not None:
        cache[key] = model
    return model


def place_object(
    world: World,
    obj: GraspObject,
    seed: int,
    config: TrialConfig,
    collision_cache: dict[str, CollisionModel] | None = None,
    mass: float | None = None,
) -> dict[str, float]:
    """Put ``obj`` where trial ``seed`` places it and let it settle; returns the placement.

    ``mass`` (kg) replaces the size rule's mass (an object set that ships real masses).
    """
    collision = collision_model_for(obj, config.physics, world.client, collision_cache)
    placement = object_placement(seed, config)
    assert obj.mesh is not None
    world.body = add_object(
        world.client,
        obj.mesh,
        collision,
        mass=config.physics.object_mass(obj.size) if mass is None else mass,
        # Dropped from 1 mm above the table: it settles at once.
        position=np.array(
            [placement["x"], placement["y"], config.table_z + 0.001 - collision.bottom]
        ),
        yaw=placement["yaw"],
        physics=config.physics,
    )
    world.recorder.phase("settle")
    world.step(world.seconds(0.15))
    return placement


def perceive(
    world: World, obj: GraspObject, config: TrialConfig, seed: int, rng: np.random.Generator
) -> np.ndarray:
    """The object's points as the trial perceives them (cameras or surface, then the knobs)."""
    assert world.body is not None
    if config.perception == "cameras":
        points, _ = render_object_points(
            world.client, world.body.body_id, config.cameras, table_z=config.table_z
        )
    else:
        local, _ = obj.sample_points(seed=seed)
        pose = world.body.mesh_pose(world.client)
        rotation = wxyz_to_matrix(pose[3:7])
        points = local @ rotation.T + pose[:3]
    return degrade_points(points, density=config.density, noise=config.noise, rng=rng)


def run_trial(
    obj: GraspObject,
    predictor: Predictor | None,
    *,
    seed: int,
    config: TrialConfig = _DEFAULT_CONFIG,
    grasp: Grasp | None = None,
    progress: Callable[[float], None] | None = None,
    collision_cache: dict[str, CollisionModel] | None = None,
) -> TrialResult:
    """Run one seeded trial of ``obj`` (see the module docstring for the sequence).

    Args:
        obj: The object (needs a mesh).
        predictor: The network; may be None only when ``grasp`` is given.
        seed: Seeds placement, perception subsampling and noise, K-means and the shake.
        config: Trial settings.
        grasp: Execute this world-frame grasp instead of planning one.
        progress: Called with the fraction done (0 … 1) after each stage.
        collision_cache: Memo of collision models across trials of the same objects.

    Returns:
        The result, with the replay and every intermediate.

    Raises:
        GraspStudioError: the object has no mesh, or neither a predictor nor a grasp is given.
    """
    if predictor is None and grasp is None:
        raise GraspStudioError("run_trial needs a predictor, or a grasp to execute")
    report = progress or (lambda _fraction: None)
    cpu_start = time.process_time()
    tick = time.perf_counter()
    # Independent streams: placement (see object_placement), perception, shake.
    _, perception_rng, shake_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
    )
    world = World(config)
    try:
        placement = place_object(world, obj, seed, config, collision_cache)
        physics_s = time.perf_counter() - tick
        report(0.15)

        tick = time.perf_counter()
        points = perceive(world, obj, config, seed, perception_rng)
        perception_ms = (time.perf_counter() - tick) * 1e3
        report(0.3)

        tick = time.perf_counter()
        pipeline, failure, message = None, None, ""
        if grasp is None and len(points) == 0:
            failure, message = "no_graspable_part", "the cameras saw no point of the object"
        elif grasp is None:
            assert predictor is not None  # checked on entry: no grasp means a predictor
            try:
                pipeline = run_pipeline(
                    points,
                    predictor,
                    table_z=config.table_z,
                    config=PipelineConfig(
                        threshold=config.threshold,
                        best_guess_fraction=config.best_guess_fraction,
                        denoise=config.denoise,
                        planner=config.planner,
                        gripper=config.gripper,
                    ),
                    seed=seed,
                )
            except NonFiniteOutputError as error:
                failure, message = "network_not_finite", str(error)
            if pipeline is not None and pipeline.error is not None:
                failure = _PLANNING_FAILURES[pipeline.error.reason]
                message = str(pipeline.error)
            elif pipeline is not None:
                grasp = pipeline.grasp
        plan_ms = (time.perf_counter() - tick) * 1e3
        report(0.5)

        tick = time.perf_counter()
        if grasp is not None:
            failure, message = execute(world, grasp, config, shake_rng)
        world.recorder.phase("judge")
        physics_s += time.perf_counter() - tick
        report(1.0)
        replay = _replay(world, obj, grasp, pipeline, failure, config)
    finally:
        world.close()
    physics_ms = physics_s * 1e3
    return TrialResult(
        object_name=obj.name,
        category=obj.category,
        seed=seed,
        success=failure is None,
        failure_mode=failure,
        pipeline=pipeline,
        grasp=grasp,
        replay=replay,
        timings={
            "perception_ms": perception_ms,
            "plan_ms": plan_ms,
            "physics_ms": physics_ms,
            "total_ms": perception_ms + plan_ms + physics_ms,
            "cpu_ms": (time.process_time() - cpu_start) * 1e3,
        },
        placement=placement,
        points=points,
        message=message,
        plan_summary=None if pipeline is None or pipeline.plan is None else pipeline.plan.summary(),
        best_guess=pipeline is not None and pipeline.best_guess,
        graspable_source=None if pipeline is None else pipeline.graspable_source,
    )


def _replay(
    world: World,
    obj: GraspObject,
    grasp: Grasp | None,
    pipeline: Any,
    failure: str | None,
    config: TrialConfig,
) -> Replay:
    plan: dict[str, Any] = {}
    if grasp is not None:
        plan = {
            "grasp": grasp.to_dict(),
            "pregrasp": grasp.pregrasp_position(config.gripper.approach_distance).tolist(),
        }
    if pipeline is not None and pipeline.plan is not None:
        plan["planner"] = pipeline.plan.summary()
    return Replay(
        **world.recorder.arrays(),
        object_name=obj.name,
        object_source=obj.source,
        table_z=config.table_z,
        phases=world.recorder.phases,
        plan=plan,
        outcome={"success": failure is None, "failure_mode": failure},
        rate_hz=config.replay_hz,
    )
