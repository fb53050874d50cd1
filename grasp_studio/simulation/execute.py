"""Executing a grasp in PyBullet: the trial's world (stepping, recording, the judge's checks),
the approach, the close, the lift and the shake."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from grasp_studio.grasp import Grasp
from grasp_studio.simulation.gripper import Gripper, in_contact
from grasp_studio.simulation.replay import ReplayRecorder
from grasp_studio.simulation.scene import ObjectBody, add_table, quiet_stdout
from grasp_studio.simulation.trial_config import TrialConfig


class World:
    """One PyBullet world of a trial: stepping, recording, and the checks the judge uses."""

    def __init__(self, config: TrialConfig) -> None:
        import pybullet
        from pybullet_utils.bullet_client import BulletClient

        self.config = config
        with quiet_stdout():
            self.client = BulletClient(pybullet.GUI if config.gui else pybullet.DIRECT)
        self.client.setGravity(0.0, 0.0, -9.81)
        self.client.setPhysicsEngineParameter(
            fixedTimeStep=config.physics.time_step,
            numSolverIterations=config.physics.solver_iterations,
            deterministicOverlappingPairs=1,
        )
        self.table = add_table(
            self.client, table_z=config.table_z, friction=config.physics.table_friction
        )
        self.recorder = ReplayRecorder(config.replay_hz, config.physics.time_step)
        self.body: ObjectBody | None = None
        self.gripper: Gripper | None = None

    def close(self) -> None:
        self.client.disconnect()

    def object_position(self) -> np.ndarray:
        assert self.body is not None
        return np.asarray(self.client.getBasePositionAndOrientation(self.body.body_id)[0])

    def step(self, n: int = 1, *, abort: Callable[[], bool] | None = None) -> bool:
        """Step ``n`` times, recording frames; return True early when ``abort`` says so."""
        for _ in range(n):
            self.client.stepSimulation()
            if self.config.record_replay and self.recorder.due():
                self._record()
            self.recorder.advance()
            if abort is not None and abort():
                return True
        return False

    def _record(self) -> None:
        assert self.body is not None
        gripper = self.gripper
        self.recorder.record(
            None if gripper is None else gripper.pose7(),
            math.nan if gripper is None else gripper.opening(),
            self.body.mesh_pose(self.client),
        )

    def move(
        self,
        start: np.ndarray,
        end: np.ndarray,
        speed: float,
        *,
        abort: Callable[[], bool] | None = None,
    ) -> bool:
        """Pull the gripper in a straight line (slerping its rotation) from ``start`` to ``end``."""
        assert self.gripper is not None
        distance = float(np.linalg.norm(end[:3, 3] - start[:3, 3]))
        angle = float(Rotation.from_matrix(end[:3, :3] @ start[:3, :3].T).magnitude())
        # Rotations at the gripper's scale: 1 rad ≈ 10 cm of pad travel.
        duration = max(distance, 0.1 * angle) / speed
        n = max(1, math.ceil(duration / self.config.physics.time_step))
        fractions = np.arange(1, n + 1) / n
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([start[:3, :3], end[:3, :3]])))
        quaternions = slerp(fractions).as_quat()  # xyzw, PyBullet's order
        positions = (1 - fractions)[:, None] * start[:3, 3] + fractions[:, None] * end[:3, 3]
        for position, quaternion in zip(positions.tolist(), quaternions.tolist(), strict=True):
            self.gripper.set_target(position, quaternion)
            if self.step(abort=abort):
                return True
        return False

    def seconds(self, duration: float) -> int:
        return max(1, round(duration / self.config.physics.time_step))

    def held(self, lifted_from_z: float) -> bool:
        """The object touches the gripper, not the table, and rose at least half the lift."""
        assert self.body is not None and self.gripper is not None
        rose = self.object_position()[2] - lifted_from_z >= 0.5 * self.config.lift_height
        on_table = in_contact(self.client.getContactPoints(self.body.body_id, self.table))
        return rose and not on_table and self.gripper.touches(self.body.body_id)


def _closed(gripper: Gripper, steps: int) -> Callable[[], bool]:
    """An abort test for closing: the opening stayed put for ``steps`` steps, or the fingers
    met (then they are held at zero: PyBullet's limits do not stop velocity-driven fingers)."""
    history: list[float] = []

    def check() -> bool:
        history.append(gripper.opening())
        if history[-1] <= 0.0:
            gripper.set_opening(0.0)
            return True
        return len(history) > steps and abs(history[-1] - history[-1 - steps]) < 2e-4

    return check


def _shake_poses(
    pose: np.ndarray, rng: np.random.Generator, config: TrialConfig
) -> list[np.ndarray]:
    """Seeded shake targets: tilts about random horizontal axes through the grasp point, moves."""
    poses = []
    for _ in range(config.shake_moves):
        heading = rng.uniform(0.0, 2.0 * np.pi)
        axis = np.array([np.cos(heading), np.sin(heading), 0.0])
        tilt = Rotation.from_rotvec(
            axis * np.radians(config.shake_angle_deg) * rng.choice([-1.0, 1.0])
        )
        shaken = pose.copy()
        shaken[:3, :3] = tilt.as_matrix() @ pose[:3, :3]
        shaken[:3, 3] = pose[:3, 3] + rng.uniform(-config.shake_offset, config.shake_offset, 3)
        poses.append(shaken)
    return poses


def execute(
    world: World, grasp: Grasp, config: TrialConfig, rng: np.random.Generator
) -> tuple[str | None, str]:
    """Run the grasp in ``world``; returns ``(failure_mode or None, message)``."""
    assert world.body is not None
    client, spec = world.client, config.gripper
    object_id = world.body.body_id
    grasp_pose = grasp.pose()
    pregrasp = grasp_pose.copy()
    pregrasp[:3, 3] = grasp.pregrasp_position(spec.approach_distance)
    opening = float(np.clip(grasp.width, 0.0, spec.max_opening))
    world.gripper = gripper = Gripper(
        client, pregrasp, opening=opening, spec=spec, control=config.control
    )
    client.performCollisionDetection()
    for body, what in ((world.table, "table"), (object_id, "object")):
        if gripper.touches(body):
            return "collision_on_approach", f"the gripper touches the {what} at the pre-grasp pose"
    start = world.object_position()

    def approach_failed() -> bool:
        return gripper.touches(world.table) or bool(
            np.linalg.norm(world.object_position() - start) > config.push_tolerance
        )

    world.recorder.phase("approach")
    # The palm lags its target by a few mm: keep checking while it catches up.
    if world.move(pregrasp, grasp_pose, config.approach_speed, abort=approach_failed) or world.step(
        world.seconds(0.08), abort=approach_failed
    ):
        if gripper.touches(world.table):
            return "collision_on_approach", "the gripper hit the table on the approach"
        return "collision_on_approach", "the gripper pushed the object away on the approach"
    reach_error = float(np.linalg.norm(gripper.pose()[:3, 3] - grasp.position))
    if reach_error > 0.005:
        return (
            "collision_on_approach",
            f"the gripper stopped {reach_error * 100:.1f} cm short of the grasp",
        )

    world.recorder.phase("close")
    gripper.close()
    world.step(world.seconds(0.5), abort=_closed(gripper, world.seconds(0.05)))
    if not all(gripper.finger_contacts(object_id)):
        return (
            "empty_grasp",
            f"the fingers closed to {gripper.opening() * 1000:.1f} mm without a hold",
        )

    world.recorder.phase("lift")
    lifted_from = world.object_position()[2]
    lifted = grasp_pose.copy()
    lifted[2, 3] += config.lift_height
    world.move(gripper.pose(), lifted, config.lift_speed)
    world.recorder.phase("hold")
    world.step(world.seconds(0.3))
    if not world.held(lifted_from):
        return "slipped_during_lift", "the object was not held after the lift"
    if config.shake:
        world.recorder.phase("shake")
        for shaken in _shake_poses(lifted, rng, config):
            world.move(lifted, shaken, 0.5)
            world.move(shaken, lifted, 0.5)
        world.step(world.seconds(0.3))
        if not world.held(lifted_from):
            return "lost_in_shake", "the object was lost during the shake"
    return None, ""
