"""PyBullet grasp trials: table scene, floating gripper, perception, execution, replays, batches.

PyBullet stays behind this package: nothing outside ``grasp_studio.simulation`` imports it, and
other packages use only the names below (see docs/simulation.md). They are imported on first
use, so that the command line can build its options from :class:`BatchConfig` without PyBullet.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from grasp_studio.lazy import lazy_exports

if TYPE_CHECKING:
    from grasp_studio.simulation.batch import (
        TrialsSummary,
        result_from_record,
        run_trials,
        trial_seeds,
    )
    from grasp_studio.simulation.batch_config import STOP_GRACE_S, Backend, BatchConfig
    from grasp_studio.simulation.clutter_batch import ClutterSummary, check_round_record, run_rounds
    from grasp_studio.simulation.clutter_preview import ScenePreview, preview_scene
    from grasp_studio.simulation.clutter_replay import SceneReplay
    from grasp_studio.simulation.clutter_round import (
        ClutterConfig,
        RoundResult,
        clutter_trial_config,
        run_round,
    )
    from grasp_studio.simulation.clutter_scene import (
        ClutterScene,
        SceneConfig,
        build_scene,
        read_masses,
    )
    from grasp_studio.simulation.collect import CollectConfig, SceneOutcomes
    from grasp_studio.simulation.collect_run import (
        OutcomeStore,
        SceneTask,
        run_collection,
        scene_tasks,
    )
    from grasp_studio.simulation.perception import (
        CameraRig,
        degrade_points,
        degrade_points_indexed,
    )
    from grasp_studio.simulation.replay import Replay, ReplayError
    from grasp_studio.simulation.scene import PhysicsConfig, SceneError
    from grasp_studio.simulation.trial import (
        FAILURE_MODES,
        TrialConfig,
        TrialResult,
        object_placement,
        run_trial,
    )
    from grasp_studio.simulation.trial_log import (
        SETTINGS_FILE,
        TRIALS_FILE,
        TrialLog,
        objects_digest,
    )

# Each public name and the module that defines it.
_HOMES: dict[str, str] = {
    "ClutterConfig": "clutter_round",
    "RoundResult": "clutter_round",
    "ScenePreview": "clutter_preview",
    "clutter_trial_config": "clutter_round",
    "preview_scene": "clutter_preview",
    "run_round": "clutter_round",
    "ClutterScene": "clutter_scene",
    "SceneConfig": "clutter_scene",
    "build_scene": "clutter_scene",
    "read_masses": "clutter_scene",
    "ClutterSummary": "clutter_batch",
    "run_rounds": "clutter_batch",
    "check_round_record": "clutter_batch",
    "SceneReplay": "clutter_replay",
    "TrialsSummary": "batch",
    "result_from_record": "batch",
    "run_trials": "batch",
    "trial_seeds": "batch",
    "STOP_GRACE_S": "batch_config",
    "Backend": "batch_config",
    "BatchConfig": "batch_config",
    "CollectConfig": "collect",
    "SceneOutcomes": "collect",
    "OutcomeStore": "collect_run",
    "SceneTask": "collect_run",
    "run_collection": "collect_run",
    "scene_tasks": "collect_run",
    "CameraRig": "perception",
    "degrade_points": "perception",
    "degrade_points_indexed": "perception",
    "Replay": "replay",
    "ReplayError": "replay",
    "PhysicsConfig": "scene",
    "SceneError": "scene",
    "FAILURE_MODES": "trial",
    "TrialConfig": "trial",
    "TrialResult": "trial",
    "object_placement": "trial",
    "run_trial": "trial",
    "SETTINGS_FILE": "trial_log",
    "TRIALS_FILE": "trial_log",
    "TrialLog": "trial_log",
    "objects_digest": "trial_log",
}

__all__ = [
    "FAILURE_MODES",
    "SETTINGS_FILE",
    "STOP_GRACE_S",
    "TRIALS_FILE",
    "Backend",
    "BatchConfig",
    "CameraRig",
    "ClutterConfig",
    "ClutterScene",
    "ClutterSummary",
    "CollectConfig",
    "OutcomeStore",
    "PhysicsConfig",
    "Replay",
    "ReplayError",
    "RoundResult",
    "SceneConfig",
    "SceneError",
    "SceneOutcomes",
    "ScenePreview",
    "SceneReplay",
    "SceneTask",
    "TrialConfig",
    "TrialLog",
    "TrialResult",
    "TrialsSummary",
    "build_scene",
    "check_round_record",
    "clutter_trial_config",
    "degrade_points",
    "degrade_points_indexed",
    "object_placement",
    "objects_digest",
    "preview_scene",
    "read_masses",
    "result_from_record",
    "run_collection",
    "run_round",
    "run_rounds",
    "run_trial",
    "run_trials",
    "scene_tasks",
    "trial_seeds",
]


__getattr__ = lazy_exports(__name__, _HOMES, globals())


def __dir__() -> list[str]:
    return sorted(__all__)
