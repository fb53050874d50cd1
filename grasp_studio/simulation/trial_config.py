"""The settings of a simulated grasp trial (:class:`TrialConfig`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from grasp_studio.denoise import DenoiseConfig
from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import FRANKA_LIKE, GripperSpec
from grasp_studio.pipeline import BEST_GUESS_FRACTION
from grasp_studio.planner import PlannerConfig
from grasp_studio.simulation.gripper import GripperControl
from grasp_studio.simulation.perception import CameraRig
from grasp_studio.simulation.scene import PhysicsConfig


@dataclass(frozen=True)
class TrialConfig:
    """Everything that shapes a trial besides the object, the network and the seed.

    Attributes:
        perception: ``"cameras"`` (simulated depth cameras, default) or ``"complete"`` (points
            sampled from the whole mesh surface, the paper's setting).
        density: Fraction of the perceived points kept (paper: 1.0 … 0.5).
        noise: Gaussian noise σ in voxel units of the 32³ grid (paper: 0.3, 0.6, 0.9); see
            :mod:`grasp_studio.simulation.perception`.
        planner: Planner settings (``method="paper"`` or ``"improved"``).
        threshold: Probability above which a voxel is graspable.
        best_guess_fraction: When no voxel reaches ``threshold``, plan on the network's best
            guess (see :func:`grasp_studio.pipeline.select_graspable_voxels`); 0: off.
        denoise: Cleaning of the perceived points before voxelizing
            (:mod:`grasp_studio.denoise`); None: none.
        lift_height: How far the gripper lifts the object (m).
        shake: Whether to shake after the lift.
        shake_moves: Number of seeded shake moves.
        shake_angle_deg: Largest tilt of a shake move.
        shake_offset: Largest displacement of a shake move (m, per axis).
        replay_hz: Replay sampling rate.
        record_replay: Whether to keep a replay.
        gui: Open PyBullet's GUI instead of DIRECT (one GUI per process).
        table_z: Height of the table top.
        placement_radius: The object's resting-frame origin is placed uniformly in a square of
            this half side around the table centre (m).
        approach_speed: Gripper speed along the approach path (m/s).
        lift_speed: Lift speed (m/s).
        push_tolerance: How far the object may be pushed during the approach (m).
        cameras: Camera rig for ``perception="cameras"``.
        physics: Physics settings (time step, friction, mass rule, collision shapes).
        gripper: Gripper dimensions (the planner plans for the same).
        control: Gripper forces and speeds.
    """

    perception: Literal["cameras", "complete"] = "cameras"
    density: float = 1.0
    noise: float = 0.0
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    threshold: float = 0.5
    best_guess_fraction: float = BEST_GUESS_FRACTION
    denoise: DenoiseConfig | None = field(default_factory=DenoiseConfig)
    lift_height: float = 0.10
    shake: bool = True
    shake_moves: int = 4
    shake_angle_deg: float = 15.0
    shake_offset: float = 0.03
    replay_hz: float = 60.0
    record_replay: bool = True
    gui: bool = False
    table_z: float = 0.0
    placement_radius: float = 0.08
    approach_speed: float = 0.4
    lift_speed: float = 0.25
    push_tolerance: float = 0.04
    cameras: CameraRig = field(default_factory=CameraRig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    gripper: GripperSpec = FRANKA_LIKE
    control: GripperControl = field(default_factory=GripperControl)

    def __post_init__(self) -> None:
        if not 0.0 < self.density <= 1.0:
            raise GraspStudioError(f"density must lie in (0, 1], got {self.density}")
        if not (math.isfinite(self.noise) and self.noise >= 0.0):
            raise GraspStudioError(f"noise must be a non-negative number, got {self.noise}")
        if self.perception not in ("cameras", "complete"):
            raise GraspStudioError(
                f"perception must be cameras or complete, got {self.perception!r}"
            )
        if self.lift_height <= 0.0:
            raise GraspStudioError(f"lift height must be positive, got {self.lift_height}")
