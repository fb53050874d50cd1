"""Grasp outcomes to learn from: one seeded scene, many candidate grasps, each executed in it.

A scene is one placement of one object, as trial ``seed`` makes it (:func:`place_object`):
the object settles, the cameras perceive it (with the scene's density and noise), and the
improved planner checks **every** path of every fan (``all_paths_checked``, no clearance
drop). The candidates executed, :attr:`CollectConfig.candidates` per scene, are:

* the improved planner's own choice (the lowest-scoring path that clears), first;
* paths drawn at random among those that passed every check, the clearance check included;
* paths that passed the object checks but not the clearance check (``not_clear``);
* perturbations of passing paths (``perturbed``): the grasp point moved across and along the
  fingers, the depth changed, the gripper rolled about its approach, the opening changed.

Each one starts from the same settled world: PyBullet's ``saveState`` right after the
settle, ``restoreState`` (with the previous gripper removed) before each execution, and the
trial's own shake stream, so a candidate ends as a fresh trial of that seed executing that
grasp would (a test holds it to that). What is kept per scene: the perceived object (the
planner's cleaned points and its graspable part), every candidate grasp with its provenance,
and its outcome with the failure mode (:data:`FAILURE_MODES`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import Grasp, GripperSpec
from grasp_studio.planner import (
    FEASIBLE,
    GraspPlan,
    PlannerConfig,
    all_paths_checked,
    clearance_reason,
)
from grasp_studio.simulation.execute import World, execute
from grasp_studio.simulation.outcome import FAILURE_MODES
from grasp_studio.simulation.trial import perceive, place_object
from grasp_studio.simulation.trial_config import TrialConfig

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject
    from grasp_studio.predict import Predictor
    from grasp_studio.simulation.scene import CollisionModel

# Where each executed candidate came from (index = code stored per candidate).
CANDIDATE_KINDS: tuple[str, ...] = ("improved_choice", "clear", "not_clear", "perturbed")
IMPROVED_CHOICE, CLEAR, NOT_CLEAR, PERTURBED = range(4)


@dataclass(frozen=True)
class CollectConfig:
    """What a collection run executes per scene, and how it perceives.

    Attributes:
        candidates: Grasps executed per scene (the improved planner's choice among them).
        scenes_per_object: Placements (seeds) per object.
        seed: Base seed: scene ``k`` of object ``i`` uses ``seed + i · scenes_per_object + k``.
        density: Fraction of the perceived points kept.
        noise: Gaussian noise σ in voxels of the 32³ grid.
        degraded: Fraction of scenes (seeded) perceived with a density drawn from
            [``min_density``, 1] and a noise from [0, ``max_noise``] instead.
        min_density: Lowest density of a degraded scene.
        max_noise: Highest noise of a degraded scene.
        perception: ``"cameras"`` or ``"complete"``.
        not_clear: Fraction of candidates drawn among paths the clearance check rejects.
        perturbed: Fraction of candidates that are perturbed passing paths.
        shift: Largest move (m) of a perturbed grasp point across the fingers (y), half that
            along the finger plane normal (x).
        depth_shift: Largest change (m) of a perturbed grasp's depth.
        roll_deg: Largest roll (degrees) of a perturbed grasp about its approach.
        opening_shift: Largest change (m) of a perturbed grasp's opening.
    """

    candidates: int = 16
    scenes_per_object: int = 2
    seed: int = 0
    density: float = 1.0
    noise: float = 0.0
    degraded: float = 0.3
    min_density: float = 0.5
    max_noise: float = 0.9
    perception: Literal["cameras", "complete"] = "cameras"
    not_clear: float = 0.125
    perturbed: float = 0.25
    shift: float = 0.015
    depth_shift: float = 0.015
    roll_deg: float = 25.0
    opening_shift: float = 0.015

    def __post_init__(self) -> None:
        if self.candidates < 1 or self.scenes_per_object < 1:
            raise GraspStudioError("candidates and scenes per object must be at least 1")
        if min(self.not_clear, self.perturbed) < 0.0 or self.not_clear + self.perturbed > 1.0:
            raise GraspStudioError("not_clear and perturbed are fractions that sum to at most 1")
        if not 0.0 <= self.degraded <= 1.0:
            raise GraspStudioError(f"degraded must lie in [0, 1], got {self.degraded}")
        if not 0.0 < self.min_density <= 1.0 or self.max_noise < 0.0:
            raise GraspStudioError("min_density must lie in (0, 1] and max_noise be >= 0")
        TrialConfig(perception=self.perception, density=self.density, noise=self.noise)

    def scene_seed(self, object_index: int, scene: int) -> int:
        """The trial seed of scene ``scene`` of object ``object_index``."""
        return self.seed + object_index * self.scenes_per_object + scene

    def trial_config(self, seed: int) -> TrialConfig:
        """The trial settings of the scene with this seed (its perception drawn from it)."""
        rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
        density, noise = self.density, self.noise
        if rng.random() < self.degraded:
            density = float(rng.uniform(self.min_density, 1.0))
            noise = float(rng.uniform(0.0, self.max_noise))
        return TrialConfig(
            perception=self.perception,
            density=density,
            noise=noise,
            record_replay=False,
            planner=PlannerConfig(method="improved"),
        )


@dataclass(frozen=True)
class CandidateSet:
    """The grasps a scene executes, with where each came from.

    Attributes:
        grasps: The grasps, in execution order.
        kinds: (K,) code into :data:`CANDIDATE_KINDS`.
        paths: (K, 2) the (candidate, path) of the plan each grasp is (or was perturbed from).
        clear: (K,) whether the grasp passes the clearance check.
        perturbation: (K, 5) the perturbation: shift along x and y, depth change (m), roll
            (rad), opening change (m); zeros for unperturbed grasps.
    """

    grasps: list[Grasp]
    kinds: np.ndarray
    paths: np.ndarray
    clear: np.ndarray
    perturbation: np.ndarray


def choose_candidates(
    plan: GraspPlan, config: CollectConfig, rng: np.random.Generator
) -> CandidateSet:
    """The candidates of one scene (module docstring) from a plan with every path checked."""
    gripper = plan.gripper
    passed = np.argwhere(
        (plan.reasons == FEASIBLE) & np.isfinite(plan.depths) & np.isfinite(plan.widths)
    )
    grasps = [plan.path_grasp(int(c), int(p)) for c, p in passed]
    clear = np.array(
        [clearance_reason(g, plan.voxel_points, plan.voxel_size, gripper) is None for g in grasps],
        dtype=bool,
    )
    scores = plan.scores[passed[:, 0], passed[:, 1]] if len(passed) else np.zeros(0)
    chosen: list[tuple[int, int]] = []  # (row of passed, kind)
    clear_rows = np.flatnonzero(clear)
    if len(clear_rows):
        chosen.append((int(clear_rows[np.argmin(scores[clear_rows])]), IMPROVED_CHOICE))
    n_not_clear = round(config.not_clear * config.candidates)
    n_perturbed = round(config.perturbed * config.candidates) if len(clear_rows) else 0
    n_clear = config.candidates - len(chosen) - n_not_clear - n_perturbed
    taken = {row for row, _ in chosen}
    pool = [int(r) for r in clear_rows if int(r) not in taken]
    for row in _draw(pool, n_clear, rng):
        chosen.append((row, CLEAR))
    for row in _draw([int(r) for r in np.flatnonzero(~clear)], n_not_clear, rng):
        chosen.append((row, NOT_CLEAR))
    # Too few paths of a kind: the perturbations make up the count.
    if len(clear_rows):
        n_perturbed = config.candidates - len(chosen)
    rows = [row for row, _ in chosen]
    kinds = [kind for _, kind in chosen]
    out_grasps = [grasps[row] for row in rows]
    out_clear = [bool(clear[row]) for row in rows]
    perturbations = [np.zeros(5) for _ in rows]
    for _ in range(n_perturbed):
        row = int(rng.choice(clear_rows))
        grasp, numbers = perturb(grasps[row], config, gripper, rng)
        rows.append(row)
        kinds.append(PERTURBED)
        out_grasps.append(grasp)
        out_clear.append(
            clearance_reason(grasp, plan.voxel_points, plan.voxel_size, gripper) is None
        )
        perturbations.append(numbers)
    perturbation = np.array(perturbations, dtype=np.float64).reshape(-1, 5)
    return CandidateSet(
        grasps=out_grasps,
        kinds=np.asarray(kinds, dtype=np.uint8),
        paths=passed[rows].reshape(-1, 2).astype(np.int64) if rows else np.zeros((0, 2), np.int64),
        clear=np.asarray(out_clear, dtype=bool),
        perturbation=perturbation,
    )


def _draw(pool: list[int], count: int, rng: np.random.Generator) -> list[int]:
    if count <= 0 or not pool:
        return []
    picks = rng.choice(len(pool), size=min(count, len(pool)), replace=False)
    return [pool[int(i)] for i in picks]


def perturb(
    grasp: Grasp, config: CollectConfig, gripper: GripperSpec, rng: np.random.Generator
) -> tuple[Grasp, np.ndarray]:
    """A seeded perturbation of ``grasp`` and its numbers (see :class:`CandidateSet`)."""
    rotation = grasp.rotation()
    dx = rng.uniform(-0.5, 0.5) * config.shift
    dy = rng.uniform(-1.0, 1.0) * config.shift
    dz = rng.uniform(-1.0, 1.0) * config.depth_shift
    roll = math.radians(rng.uniform(-1.0, 1.0) * config.roll_deg)
    width = float(
        np.clip(
            grasp.width + rng.uniform(-0.5, 1.0) * config.opening_shift, 0.01, gripper.max_opening
        )
    )
    position = grasp.position + rotation @ np.array([dx, dy, dz])
    x_axis, y_axis = rotation[:, 0], rotation[:, 1]
    closing = math.cos(roll) * y_axis - math.sin(roll) * x_axis
    moved = Grasp(position=position, approach=grasp.approach.copy(), closing=closing, width=width)
    return moved, np.array([dx, dy, dz, roll, width - grasp.width])


@dataclass
class SceneOutcomes:
    """One scene's record (a line of the index) and arrays (its npz shard)."""

    record: dict[str, Any]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


def shake_stream(seed: int) -> np.random.Generator:
    """The shake generator of trial ``seed`` (:func:`~grasp_studio.simulation.run_trial`'s)."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])


def _perception_stream(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[1])


def restore(world: World, state: int) -> None:
    """Back to the saved world ``state``: the last candidate's gripper removed, bodies reset."""
    if world.gripper is not None:
        world.client.removeConstraint(world.gripper.constraint)
        world.client.removeBody(world.gripper.body_id)
        world.gripper = None
    world.client.restoreState(stateId=state)


def collect_scene(
    obj: GraspObject,
    predictor: Predictor,
    seed: int,
    config: CollectConfig,
    *,
    mass: float | None = None,
    collision_cache: dict[str, CollisionModel] | None = None,
) -> SceneOutcomes:
    """Place, perceive and plan one scene, then execute its candidates from the saved world."""
    from grasp_studio.pipeline import PipelineConfig, run_pipeline

    trial = config.trial_config(seed)
    world = World(trial)
    record: dict[str, Any] = {
        "object_name": obj.name,
        "category": obj.category,
        "seed": seed,
        "density": trial.density,
        "noise": trial.noise,
    }
    try:
        placement = place_object(world, obj, seed, trial, collision_cache, mass)
        assert world.body is not None
        record["placement"] = placement
        record["mass"] = world.body.mass
        state = world.client.saveState()
        points = perceive(world, obj, trial, seed, _perception_stream(seed))
        plan = None
        if len(points):
            chain = PipelineConfig(
                threshold=trial.threshold,
                planner=all_paths_checked(trial.planner),
                gripper=trial.gripper,
                best_guess_fraction=trial.best_guess_fraction,
                denoise=trial.denoise,
            )
            pipeline = run_pipeline(
                points, predictor, table_z=trial.table_z, config=chain, seed=seed
            )
            plan = pipeline.plan
            record["graspable_source"] = pipeline.graspable_source
            record["plan_error"] = None if pipeline.error is None else pipeline.error.reason
        if plan is None:
            record.update(n_candidates=0, n_success=0)
            return SceneOutcomes(record)
        candidates = choose_candidates(
            plan, config, np.random.default_rng(np.random.SeedSequence([seed, 11]))
        )
        failures = np.zeros(len(candidates.grasps), dtype=np.uint8)
        for j, grasp in enumerate(candidates.grasps):
            restore(world, state)
            failure, _ = execute(world, grasp, trial, shake_stream(seed))
            failures[j] = 0 if failure is None else FAILURE_MODES.index(failure) + 1
    finally:
        world.close()
    success = failures == 0
    record.update(
        n_candidates=len(candidates.grasps),
        n_success=int(success.sum()),
        n_passed_paths=int(((plan.reasons == FEASIBLE) & np.isfinite(plan.depths)).sum()),
        improved_choice_success=(
            bool(success[0]) if len(success) and candidates.kinds[0] == IMPROVED_CHOICE else None
        ),
    )
    grasps = candidates.grasps
    arrays = {
        "object_points": plan.object_points.astype(np.float32),
        "graspable_points": plan.graspable_points.astype(np.float32),
        "table_z": np.array(plan.table_z),
        "voxel_size": np.array(plan.voxel_size),
        "position": np.array([g.position for g in grasps]),
        "approach": np.array([g.approach for g in grasps]),
        "closing": np.array([g.closing for g in grasps]),
        "width": np.array([g.width for g in grasps]),
        "kind": candidates.kinds,
        "path": candidates.paths,
        "paper_score": plan.scores[candidates.paths[:, 0], candidates.paths[:, 1]],
        "clear": candidates.clear,
        "perturbation": candidates.perturbation,
        "success": success,
        "failure": failures,
    }
    return SceneOutcomes(record, arrays)
