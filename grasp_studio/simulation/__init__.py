"""PyBullet grasp trials: table scene, floating gripper, perception, execution, replays, batches.

PyBullet stays behind this package: nothing outside ``grasp_studio.simulation`` imports it.
"""

from grasp_studio.simulation.perception import CameraRig, degrade_points
from grasp_studio.simulation.replay import Replay, ReplayError
from grasp_studio.simulation.scene import PhysicsConfig, SceneError
from grasp_studio.simulation.trial import FAILURE_MODES, TrialConfig, TrialResult, run_trial

__all__ = [
    "FAILURE_MODES",
    "CameraRig",
    "PhysicsConfig",
    "Replay",
    "ReplayError",
    "SceneError",
    "TrialConfig",
    "TrialResult",
    "degrade_points",
    "run_trial",
]
