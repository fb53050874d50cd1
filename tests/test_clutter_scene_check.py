"""The scene check walks a learned plan's paths in order of predicted success."""

from __future__ import annotations

import dataclasses

import numpy as np

from grasp_studio.grasp import FRANKA_LIKE
from grasp_studio.objects import generate_object
from grasp_studio.planner import PlannerConfig, plan_grasp
from grasp_studio.planner.clearance import clearance_reason
from grasp_studio.planner.reasons import FEASIBLE
from grasp_studio.planner.scene_clearance import choose_clear_of_scene, obstacle_points


def test_a_learned_plan_falls_back_on_its_next_most_likely_grasp() -> None:
    points, labels = generate_object("mug", 0).sample_points(3000, seed=1)
    assert labels is not None
    every = PlannerConfig(check_every_candidate=True)
    plan = plan_grasp(points, points[labels], table_z=0.0, gripper=FRANKA_LIKE, config=every)
    chosen = (plan.chosen_candidate, plan.chosen_path)
    feasible = [tuple(int(v) for v in cp) for cp in np.argwhere(plan.reasons == FEASIBLE)]
    # Of the other feasible paths that clear the object, the one the paper's score ranks last
    # is the one the model likes best after the chosen one.
    clear = [
        cp
        for cp in feasible
        if cp != chosen
        and clearance_reason(plan.path_grasp(*cp), plan.voxel_points, plan.voxel_size, FRANKA_LIKE)
        is None
    ]
    assert len(clear) >= 2
    favourite = max(clear, key=lambda cp: plan.scores[cp])
    success = np.full(plan.reasons.shape, np.nan)
    for rank, cp in enumerate(sorted(feasible, key=lambda cp: plan.scores[cp])):
        success[cp] = 0.1 + 0.001 * rank
    success[chosen] = 0.9
    success[favourite] = 0.8
    learned = dataclasses.replace(plan, method="learned", success=success)
    # A neighbour where the chosen grasp's left finger closes in.
    grasp = plan.grasp
    finger = FRANKA_LIKE.boxes(grasp.width)[1]
    centre = grasp.position + grasp.rotation() @ np.asarray(finger.centre)
    blob = centre + np.random.default_rng(0).normal(0.0, 0.003, (200, 3))
    choice = choose_clear_of_scene(learned, obstacle_points(blob, 0.004))
    assert choice.rejected[0][:2] == chosen
    assert choice.grasp is not None
    # The improved order would try the lowest score next; the learned order tries the favourite.
    tried = [cp[:2] for cp in choice.rejected] + [(choice.candidate, choice.path)]
    assert tried[1] == favourite
