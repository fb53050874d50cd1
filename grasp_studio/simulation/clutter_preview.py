"""A built clutter scene and the first decision of its round, executing nothing: what the
studio's Scene tab shows before a clearing is run (see docs/clutter.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from grasp_studio.simulation.clutter_decision import Decision, decide
from grasp_studio.simulation.clutter_round import ClutterConfig, SceneWorld

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject
    from grasp_studio.predict import Predictor


@dataclass
class ScenePreview:
    """A built scene and its first decision, for the studio.

    Attributes:
        objects: The objects as placed (scaled); poses: (K, 7) their resting-frame poses.
        decision: The first decision, with its points and every segment's pipeline.
        n_dropped: Objects that left the workspace while the scene was built.
    """

    objects: list[GraspObject]
    poses: np.ndarray
    decision: Decision
    n_dropped: int


def preview_scene(
    objects: list[GraspObject],
    predictor: Predictor,
    *,
    seed: int,
    config: ClutterConfig = ClutterConfig(),
) -> ScenePreview:
    """Build scene ``seed`` and make its first decision, executing nothing."""
    world = SceneWorld(config.trial)
    try:
        scene = world.build(objects, seed=seed, config=config.scene)
        decision, _ = decide(world, predictor, config, seed)
        poses = scene.poses(world.client)
    finally:
        world.close()
    return ScenePreview([o.obj for o in scene.objects], poses, decision, scene.n_dropped)
