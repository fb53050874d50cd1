"""Clearing a cluttered table, one grasp after another (VGN's clutter-removal protocol).

A round: build the seeded scene (:mod:`~grasp_studio.simulation.clutter_scene`), then repeat:

1. **Perceive** the whole table with the trials' cameras.
2. **Decide** (:mod:`~grasp_studio.simulation.clutter_decision`, timed: ``decision_ms``, the
   scene cloud to the chosen grasp): segment the cloud, plan the segments, keep a grasp whose
   gripper clears the rest of the scene.
3. **Execute** it as a trial does (approach, close, lift, hold, shake); a held object is taken
   out (its body removed, as if dropped off the table); objects pushed out of the workspace
   are removed too.

The round ends when the table is clear, when no segment gives a grasp, or after
``max_failures`` failed attempts in a row. Each attempt names its failure mode as a trial does.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from grasp_studio.denoise import DenoiseConfig
from grasp_studio.planner import (
    Method,
    PlannerConfig,
    SceneCheckConfig,
)
from grasp_studio.segmentation import SegmentationConfig
from grasp_studio.simulation.clutter_decision import Decision, SegmentOption, decide
from grasp_studio.simulation.clutter_scene import (
    ClutterScene,
    SceneConfig,
    build_scene,
    remove_outside,
)
from grasp_studio.simulation.execute import World, execute
from grasp_studio.simulation.trial_config import TrialConfig

if TYPE_CHECKING:
    from grasp_studio.grasp import GripperSpec
    from grasp_studio.objects import GraspObject
    from grasp_studio.predict import Predictor
    from grasp_studio.simulation.scene import CollisionModel

Segmenter = Literal["clusters", "true"]
ROUND_ENDS: tuple[str, ...] = ("cleared", "no_grasp", "failures")


def clutter_trial_config(
    method: Method = "improved",
    *,
    denoise: bool = False,
    shake: bool = True,
    record_replay: bool = True,
    table_z: float = 0.0,
) -> TrialConfig:
    """The trials' settings as a round uses them: segments are planned without cleaning (the
    table is already cut away), the planner drops at most 8 paths before its fallback, and it
    checks every candidate, so that the scene check has the next grasps to fall back on."""
    return TrialConfig(
        planner=PlannerConfig(method=method, max_dropped=8, check_every_candidate=True),
        denoise=DenoiseConfig() if denoise else None,
        shake=shake,
        record_replay=record_replay,
        table_z=table_z,
    )


@dataclass(frozen=True)
class ClutterConfig:
    """Everything that shapes a clearing round besides the objects, the network and the seed.

    Attributes:
        scene: How the scene is built.
        trial: The trials' settings used for each grasp (cameras, planner, physics, shake);
            default :func:`clutter_trial_config`.
        segmentation: ``"clusters"`` (the cloud alone) or ``"true"`` (simulator ids).
        segmenter: Table removal and clustering settings.
        scene_check: The scene check of each object's grasps.
        max_failures: Failed attempts in a row that end a round (VGN: 2).
        clearance_cap: Clearance (m) beyond which more clearance does not make a grasp better.
        plan_all: Plan every segment; False (default) plans them highest first and stops at
            the first grasp clear by ``clearance_cap`` (no later one could rank higher).
        defer_below: Segments of fewer points are planned after all the others.
    """

    scene: SceneConfig = field(default_factory=SceneConfig)
    trial: TrialConfig = field(default_factory=clutter_trial_config)
    segmentation: Segmenter = "clusters"
    segmenter: SegmentationConfig = field(default_factory=SegmentationConfig)
    scene_check: SceneCheckConfig = field(default_factory=SceneCheckConfig)
    max_failures: int = 2
    clearance_cap: float = 0.02
    plan_all: bool = False
    defer_below: int = 150


@dataclass
class Attempt:
    """One executed grasp: its decision, the object it aimed at and how it ended."""

    decision: Decision
    target: str
    success: bool
    failure_mode: str | None
    message: str

    def to_dict(self) -> dict[str, Any]:
        d = self.decision
        return {
            "target": self.target,
            "success": self.success,
            "failure_mode": self.failure_mode,
            "message": self.message,
            "why": d.why,
            "n_segments": len(d.options),
            "chosen": d.chosen,
            "options": [o.to_dict() for o in d.options],
            "timings": d.timings,
        }


@dataclass
class RoundResult:
    """A whole round: the scene, every attempt and how it ended.

    Attributes:
        seed: Scene seed; layout: its layout.
        object_names: The objects placed (that stayed on the table once built).
        n_objects: How many; n_removed: how many were grasped and taken out.
        attempts: Every executed attempt, in order.
        end: ``cleared``, ``no_grasp`` or ``failures`` (:data:`ROUND_ENDS`).
        last_decision: The decision that ended a ``no_grasp`` round (else None).
        n_pushed_off: Objects pushed out of the workspace during the round.
        wall_s: Wall-clock seconds.
        replay: The round's replay (None when not recorded).
        objects: The objects as placed (scaled), in the replay's order; only with
            ``keep_decisions`` (the studio draws them).
    """

    seed: int
    layout: str
    object_names: list[str]
    n_objects: int
    n_removed: int
    attempts: list[Attempt]
    end: str
    last_decision: Decision | None = None
    n_pushed_off: int = 0
    wall_s: float = 0.0
    replay: Any = None
    objects: list[Any] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """One line of the clutter log."""
        return {
            "seed": self.seed,
            "layout": self.layout,
            "object_names": self.object_names,
            "n_objects": self.n_objects,
            "n_removed": self.n_removed,
            "n_pushed_off": self.n_pushed_off,
            "end": self.end,
            "attempts": [a.to_dict() for a in self.attempts],
            "no_grasp": None if self.last_decision is None else _no_grasp(self.last_decision),
            "wall_s": self.wall_s,
        }


def _no_grasp(decision: Decision) -> dict[str, Any]:
    return {"options": [o.to_dict() for o in decision.options], "timings": decision.timings}


class SceneWorld(World):
    """A trial's world holding a whole scene: every object's pose is recorded."""

    def __init__(self, config: TrialConfig) -> None:
        super().__init__(config)
        self.scene: ClutterScene | None = None
        self.all_bodies: list[int] = []
        self.scene_poses: list[np.ndarray] = []

    def build(
        self,
        objects: list[GraspObject],
        *,
        seed: int,
        config: SceneConfig,
        collision_cache: dict[str, CollisionModel] | None = None,
    ) -> ClutterScene:
        """Build scene ``seed`` in this world, on the trial's table and physics, and hold it."""
        self.scene = build_scene(
            self.client,
            objects,
            seed=seed,
            config=config,
            physics=self.config.physics,
            table_z=self.config.table_z,
            collision_cache=collision_cache,
        )
        self.all_bodies = self.scene.body_ids()
        return self.scene

    def _record(self) -> None:
        gripper = self.gripper
        poses = np.full((len(self.all_bodies), 7), np.nan)
        assert self.scene is not None
        live = {o.body.body_id: o for o in self.scene.objects}
        for k, body_id in enumerate(self.all_bodies):
            if body_id in live:
                poses[k] = live[body_id].body.mesh_pose(self.client)
        self.scene_poses.append(poses)
        self.recorder.record(
            None if gripper is None else gripper.pose7(),
            math.nan if gripper is None else gripper.opening(),
            np.full(7, np.nan),
        )


def _target_of(decision: Decision, ids: np.ndarray, gripper: GripperSpec) -> int:
    """The body the chosen grasp closes on (for judging only): the one with the most scene
    points between the finger pads, else the body most of the segment's points belong to.

    A segment may hold two objects; the grasp then closes on one of them, and the attempt is
    judged on that one, as VGN judges a grasp on whatever it holds.
    """
    option = decision.options[decision.chosen]
    grasp = option.grasp
    assert grasp is not None
    local = (decision.points - grasp.position) @ grasp.rotation()
    between = (
        (np.abs(local[:, 0]) <= gripper.finger_width / 2)
        & (np.abs(local[:, 1]) <= grasp.width / 2)
        & (local[:, 2] >= -gripper.finger_depth)
        & (local[:, 2] <= 0.0)
    )
    for chosen in (between, decision.labels == option.segment):
        candidates = ids[chosen]
        candidates = candidates[candidates >= 0]
        if len(candidates):
            values, counts = np.unique(candidates, return_counts=True)
            return int(values[np.argmax(counts)])
    return -1


def run_round(
    objects: list[GraspObject],
    predictor: Predictor,
    *,
    seed: int,
    config: ClutterConfig = ClutterConfig(),
    collision_cache: dict[str, CollisionModel] | None = None,
    keep_decisions: bool = False,
) -> RoundResult:
    """Build scene ``seed`` of ``objects`` and clear it (module docstring).

    Args:
        objects: The object source (each needs a mesh).
        predictor: The network.
        seed: Seeds the scene, the planner and the shakes.
        config: Round settings.
        collision_cache: Memo of collision models across rounds.
        keep_decisions: Keep each decision's points and pipelines (the studio); else only
            their digests survive in the result.
    """
    from grasp_studio.simulation.clutter_replay import scene_replay

    tick = time.perf_counter()
    trial = config.trial
    world = SceneWorld(trial)
    shake_rng = np.random.default_rng(np.random.SeedSequence([seed, 32]))
    try:
        scene = world.build(
            objects, seed=seed, config=config.scene, collision_cache=collision_cache
        )
        placed = list(scene.objects)
        names = {o.body.body_id: o.obj.name for o in placed}
        attempts: list[Attempt] = []
        failures, removed, pushed_off = 0, 0, 0
        end, last = "cleared", None
        world.recorder.phase("scene")
        world.step(1)
        while scene.objects:
            decision, ids = decide(world, predictor, config, seed + len(attempts))
            if decision.grasp is None:
                end, last = "no_grasp", _light(decision, keep_decisions)
                break
            target_id = _target_of(decision, ids, trial.gripper)
            target = next((o for o in scene.objects if o.body.body_id == target_id), None)
            world.body = (target or scene.objects[0]).body
            world.recorder.phase(f"attempt {len(attempts) + 1}")
            failure, message = execute(world, decision.grasp, trial, shake_rng)
            if target is None:
                failure, message = "empty_grasp", "the chosen segment is no object"
            if world.gripper is not None:
                world.client.removeBody(world.gripper.body_id)
                world.gripper = None
            if failure is None and target is not None:
                world.client.removeBody(target.body.body_id)
                scene.objects.remove(target)
                removed += 1
            world.recorder.phase("settle")
            world.step(world.seconds(0.3))
            pushed_off += len(remove_outside(world.client, scene, trial.table_z))
            attempts.append(
                Attempt(
                    decision=_light(decision, keep_decisions),
                    target=names.get(target_id, "none"),
                    success=failure is None,
                    failure_mode=failure,
                    message=message,
                )
            )
            failures = 0 if failure is None else failures + 1
            if failures >= config.max_failures:
                end = "failures"
                break
        replay = scene_replay(world, placed, attempts) if trial.record_replay else None
    finally:
        world.close()
    return RoundResult(
        seed=seed,
        layout=config.scene.layout,
        object_names=[o.obj.name for o in placed],
        n_objects=len(placed),
        n_removed=removed,
        attempts=attempts,
        end=end,
        last_decision=last,
        n_pushed_off=pushed_off,
        wall_s=time.perf_counter() - tick,
        replay=replay,
        objects=[o.obj for o in placed] if keep_decisions else [],
    )


def _light(decision: Decision, keep: bool) -> Decision:
    """The decision without its heavy parts (points, pipelines) unless they are to be kept."""
    if keep:
        return decision
    options = [
        SegmentOption(**{**o.__dict__, "pipeline": None, "choice": None}) for o in decision.options
    ]
    return Decision(
        np.zeros((0, 3)),
        np.zeros(0, np.int64),
        options,
        decision.chosen,
        decision.why,
        decision.timings,
    )
