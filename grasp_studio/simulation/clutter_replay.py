"""The replay of a clearing round: every object's pose and the gripper, sampled at a fixed rate.

Poses are those of :mod:`grasp_studio.simulation.replay` (xyz + wxyz; objects in their resting
frame, as scaled in the scene); an object taken out has NaN poses from then on.
:meth:`SceneReplay.save` writes ``<stem>.npz`` and ``<stem>.json`` atomically.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from grasp_studio.safe_files import atomic_write_bytes
from grasp_studio.simulation.replay import ReplayError

if TYPE_CHECKING:
    from grasp_studio.simulation.clutter_round import Attempt, SceneWorld
    from grasp_studio.simulation.clutter_scene import SceneObject

_ARRAYS = ("times", "gripper_poses", "finger_openings", "object_poses")


@dataclass
class SceneReplay:
    """Sampled poses of a round.

    Attributes:
        times: (T,) simulated seconds.
        gripper_poses: (T, 7) grasp-frame poses (NaN while there is no gripper).
        finger_openings: (T,) pad distance (NaN while there is no gripper).
        object_poses: (T, K, 7) every object's resting-frame pose (NaN once taken out).
        object_names: (K,) names; object_sources: where each came from; object_scales: the
            factor each was scaled by in the scene.
        table_z: Table height.
        phases: ``(name, start time)``: ``attempt k`` starts each attempt, then the trial's
            phases (approach, close, lift, hold, shake), ``settle`` after it.
        attempts: Each attempt's digest (:meth:`Attempt.to_dict`).
        rate_hz: Sampling rate.
    """

    times: np.ndarray
    gripper_poses: np.ndarray
    finger_openings: np.ndarray
    object_poses: np.ndarray
    object_names: list[str]
    object_sources: list[str]
    object_scales: list[float]
    table_z: float
    phases: list[tuple[str, float]] = field(default_factory=list)
    attempts: list[dict[str, Any]] = field(default_factory=list)
    rate_hz: float = 60.0

    def __len__(self) -> int:
        return len(self.times)

    def frame_at(self, t: float) -> int:
        """Index of the last frame at or before ``t`` (clipped)."""
        index = np.searchsorted(self.times, t, side="right") - 1
        return int(np.clip(index, 0, max(len(self) - 1, 0)))

    def attempt_starts(self) -> list[float]:
        """Start time of each attempt."""
        return [t for name, t in self.phases if name.startswith("attempt ")]

    def metadata(self) -> dict[str, Any]:
        return {
            "object_names": self.object_names,
            "object_sources": self.object_sources,
            "object_scales": self.object_scales,
            "table_z": self.table_z,
            "phases": [[name, float(t)] for name, t in self.phases],
            "attempts": self.attempts,
            "rate_hz": self.rate_hz,
        }

    def save(self, stem: str | Path) -> tuple[Path, Path]:
        """Write ``<stem>.npz`` and ``<stem>.json``."""
        stem = Path(stem)
        stem.parent.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **{name: getattr(self, name) for name in _ARRAYS})
        npz = atomic_write_bytes(stem.with_name(stem.name + ".npz"), buffer.getvalue())
        text = json.dumps(self.metadata(), indent=1).encode()
        return npz, atomic_write_bytes(stem.with_name(stem.name + ".json"), text)

    @classmethod
    def load(cls, stem: str | Path) -> SceneReplay:
        """Read a replay written by :meth:`save`.

        Raises:
            ReplayError: a file is missing or broken, or the arrays disagree.
        """
        stem = Path(stem)
        try:
            with np.load(stem.with_name(stem.name + ".npz"), allow_pickle=False) as data:
                arrays = {name: np.asarray(data[name], dtype=np.float64) for name in _ARRAYS}
            meta = json.loads(stem.with_name(stem.name + ".json").read_text(encoding="utf-8"))
            replay = cls(
                **arrays,
                object_names=[str(n) for n in meta["object_names"]],
                object_sources=[str(s) for s in meta["object_sources"]],
                object_scales=[float(s) for s in meta["object_scales"]],
                table_z=float(meta["table_z"]),
                phases=[(str(n), float(t)) for n, t in meta["phases"]],
                attempts=list(meta["attempts"]),
                rate_hz=float(meta["rate_hz"]),
            )
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise ReplayError(f"{stem}: cannot read scene replay ({error})") from None
        n, k = len(replay.times), len(replay.object_names)
        if replay.object_poses.shape != (n, k, 7) or replay.gripper_poses.shape != (n, 7):
            raise ReplayError(f"{stem}: scene replay arrays disagree in shape")
        return replay


def scene_replay(
    world: SceneWorld, placed: list[SceneObject], attempts: list[Attempt]
) -> SceneReplay:
    """The replay of a round from its world's recorder."""
    arrays = world.recorder.arrays()
    k = len(placed)
    poses = np.asarray(world.scene_poses, dtype=np.float64).reshape(-1, k, 7)
    return SceneReplay(
        times=arrays["times"],
        gripper_poses=arrays["gripper_poses"],
        finger_openings=arrays["finger_openings"],
        object_poses=poses,
        object_names=[o.obj.name for o in placed],
        object_sources=[o.obj.source for o in placed],
        object_scales=[o.scale for o in placed],
        table_z=world.config.table_z,
        phases=list(world.recorder.phases),
        attempts=[a.to_dict() for a in attempts],
        rate_hz=world.config.replay_hz,
    )
