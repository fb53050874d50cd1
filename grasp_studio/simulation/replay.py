"""Replay records: what a trial did, sampled at a fixed rate, for the studio to play back.

Poses are ``(x, y, z, qw, qx, qy, qz)`` in world coordinates (metres):

* ``gripper_poses``: the grasp frame of :mod:`grasp_studio.grasp` (origin between the
  fingertips, +z approach, +y closing); a finger pad sits at ``±finger_openings / 2`` on y;
* ``object_poses``: the object's resting (mesh) frame, so the studio applies the pose to the
  :class:`~grasp_studio.objects.GraspObject` mesh as it is.

:meth:`Replay.save` writes ``<stem>.npz`` (arrays) and ``<stem>.json`` (everything else),
each atomically.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.safe_files import atomic_write_bytes

_ARRAYS = ("times", "gripper_poses", "finger_openings", "object_poses")


class ReplayError(GraspStudioError):
    """A replay file is missing, broken or inconsistent."""


@dataclass
class Replay:
    """Sampled poses of one trial plus the plan it executed.

    Attributes:
        times: (T,) seconds since the start of the physics.
        gripper_poses: (T, 7) grasp-frame poses, xyz + wxyz (empty rows before the gripper
            exists are NaN).
        finger_openings: (T,) pad distance in metres (NaN before the gripper exists).
        object_poses: (T, 7) object resting-frame poses, xyz + wxyz.
        object_name: The object's name.
        object_source: Where the object came from (file, ``generated:...``), to reload its mesh.
        table_z: Height of the table top.
        phases: ``(name, start time)`` of each phase: settle, approach, close, lift, hold,
            shake, judge.
        plan: The executed plan: ``grasp`` (dict), ``pregrasp`` (xyz), ``grasp_depth``, and
            the planner's summary where there was one.
        outcome: ``success`` (bool) and ``failure_mode`` (str or None).
        rate_hz: Sampling rate.
    """

    times: np.ndarray
    gripper_poses: np.ndarray
    finger_openings: np.ndarray
    object_poses: np.ndarray
    object_name: str
    object_source: str
    table_z: float
    phases: list[tuple[str, float]] = field(default_factory=list)
    plan: dict[str, Any] = field(default_factory=dict)
    outcome: dict[str, Any] = field(default_factory=dict)
    rate_hz: float = 60.0

    def __len__(self) -> int:
        return len(self.times)

    def metadata(self) -> dict[str, Any]:
        """The JSON part (everything but the arrays)."""
        return {
            "object_name": self.object_name,
            "object_source": self.object_source,
            "table_z": self.table_z,
            "phases": [[name, float(t)] for name, t in self.phases],
            "plan": self.plan,
            "outcome": self.outcome,
            "rate_hz": self.rate_hz,
            "n_frames": len(self),
        }

    def save(self, path: str | Path) -> tuple[Path, Path]:
        """Write ``<stem>.npz`` and ``<stem>.json`` (a ``.npz``/``.json`` suffix is dropped).

        Returns:
            The two paths written.
        """
        stem = _stem(path)
        stem.parent.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **{name: getattr(self, name) for name in _ARRAYS})
        npz = atomic_write_bytes(stem.with_name(stem.name + ".npz"), buffer.getvalue())
        text = json.dumps(self.metadata(), indent=1).encode()
        meta = atomic_write_bytes(stem.with_name(stem.name + ".json"), text)
        return npz, meta

    @classmethod
    def load(cls, path: str | Path) -> Replay:
        """Read a replay written by :meth:`save` (give the stem, the ``.npz`` or the ``.json``).

        Raises:
            ReplayError: a file is missing or broken, or the arrays disagree in length.
        """
        stem = _stem(path)
        npz, meta = stem.with_name(stem.name + ".npz"), stem.with_name(stem.name + ".json")
        try:
            with np.load(npz, allow_pickle=False) as data:
                arrays = {name: np.asarray(data[name], dtype=np.float64) for name in _ARRAYS}
            metadata = json.loads(meta.read_text())
        except (OSError, ValueError, KeyError) as error:
            raise ReplayError(f"{stem}: cannot read replay ({error})") from None
        n = len(arrays["times"])
        shapes_ok = (
            arrays["gripper_poses"].shape == (n, 7)
            and arrays["object_poses"].shape == (n, 7)
            and arrays["finger_openings"].shape == (n,)
        )
        if not shapes_ok:
            raise ReplayError(f"{stem}: replay arrays disagree in length or width")
        try:
            return cls(
                **arrays,
                object_name=str(metadata["object_name"]),
                object_source=str(metadata["object_source"]),
                table_z=float(metadata["table_z"]),
                phases=[(str(name), float(t)) for name, t in metadata["phases"]],
                plan=dict(metadata["plan"]),
                outcome=dict(metadata["outcome"]),
                rate_hz=float(metadata["rate_hz"]),
            )
        except (KeyError, TypeError, ValueError) as error:
            raise ReplayError(f"{meta}: broken replay metadata ({error})") from None

    def frame_at(self, t: float) -> int:
        """Index of the last frame at or before time ``t`` (clipped to the record)."""
        return int(
            np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, max(len(self) - 1, 0))
        )


def _stem(path: str | Path) -> Path:
    path = Path(path)
    return path.with_suffix("") if path.suffix in (".npz", ".json") else path


class ReplayRecorder:
    """Collects frames at ``rate_hz`` while a trial steps its world."""

    def __init__(self, rate_hz: float, time_step: float) -> None:
        self.rate_hz = rate_hz
        self.every = max(1, round(1.0 / (rate_hz * time_step)))
        self.time_step = time_step
        self.step = 0
        self.rows: dict[str, list[Any]] = {name: [] for name in _ARRAYS}
        self.phases: list[tuple[str, float]] = []

    @property
    def time(self) -> float:
        """Simulated seconds so far."""
        return self.step * self.time_step

    def phase(self, name: str) -> None:
        """Mark the start of a phase at the current time."""
        self.phases.append((name, self.time))

    def due(self) -> bool:
        """Whether the current step is one to record."""
        return self.step % self.every == 0

    def advance(self) -> None:
        """Count one physics step."""
        self.step += 1

    def record(
        self, gripper_pose: np.ndarray | None, opening: float, object_pose: np.ndarray
    ) -> None:
        """Store one frame at the current time (``gripper_pose`` None: no gripper yet)."""
        self.rows["times"].append(self.time)
        self.rows["gripper_poses"].append(
            np.full(7, np.nan) if gripper_pose is None else gripper_pose
        )
        self.rows["finger_openings"].append(opening)
        self.rows["object_poses"].append(object_pose)

    def arrays(self) -> dict[str, np.ndarray]:
        """The collected frames as arrays."""
        return {
            "times": np.asarray(self.rows["times"], dtype=np.float64),
            "gripper_poses": np.asarray(self.rows["gripper_poses"], dtype=np.float64).reshape(
                -1, 7
            ),
            "finger_openings": np.asarray(self.rows["finger_openings"], dtype=np.float64),
            "object_poses": np.asarray(self.rows["object_poses"], dtype=np.float64).reshape(-1, 7),
        }
