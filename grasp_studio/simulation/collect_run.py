"""A collection run: scenes of many objects, in this process, on a process pool or on Ray,
streamed to an output folder as each scene ends.

Layout of the folder (:class:`OutcomeStore`):

* ``run.json``: the settings; ``--resume`` continues only a run with the same ones;
* ``trials.jsonl``: one line per finished scene (its record, with ``scene`` and ``file``),
  appended and flushed after the scene's shard is on disk;
* ``scenes/scene-NNNNNN.npz``: the scene's arrays (:func:`collect_scene`), written atomically.

A scene's results depend on its seed alone, so a stopped run resumed later, with any worker
count or backend, holds what an uninterrupted one would (lines in completion order).
"""

from __future__ import annotations

import functools
import io
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.safe_files import atomic_write_bytes
from grasp_studio.simulation.collect import CollectConfig, SceneOutcomes, collect_scene
from grasp_studio.simulation.task_pool import run_on_pool, run_on_ray
from grasp_studio.simulation.trial_log import TrialLog

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject

SCENES_FOLDER = "scenes"
# Seconds a stopped run waits for its running scenes before ending their workers.
STOP_GRACE_S = 30.0


@dataclass(frozen=True)
class SceneTask:
    """One scene to run: its number in the run, the object, the seed and the object's mass."""

    number: int
    object_index: int
    seed: int
    mass: float | None = None


def scene_tasks(
    n_objects: int, config: CollectConfig, masses: Sequence[float | None] | None = None
) -> list[SceneTask]:
    """Every scene of a run, in order: the scenes of object 0, then object 1, …"""
    tasks: list[SceneTask] = []
    for i in range(n_objects):
        for k in range(config.scenes_per_object):
            mass = None if masses is None else masses[i]
            tasks.append(SceneTask(len(tasks), i, config.scene_seed(i, k), mass))
    return tasks


def check_scene_record(record: Mapping[str, Any]) -> None:
    """Check a scene record read back on ``--resume``: its number, counts and shard.

    Raises:
        ValueError: the problem, in a few words.
    """
    for name in ("scene", "n_candidates", "n_success"):
        value = record.get(name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name!r} is {value!r}, not a count")
    if record["n_success"] > record["n_candidates"]:
        raise ValueError("more successes than candidates")
    if not isinstance(record.get("file"), (str, type(None))):
        raise ValueError(f"'file' is {record.get('file')!r}, not a path")


class OutcomeStore:
    """The output folder of a run (module docstring); ``done`` holds the finished scenes."""

    def __init__(self, folder: Path, settings: Mapping[str, Any], *, resume: bool) -> None:
        self.folder = folder
        self.log = TrialLog(folder, settings, resume=resume, check=check_scene_record)
        self.done = {int(r["scene"]) for r in self.log.records}
        self.records = list(self.log.records)

    def write(self, task: SceneTask, outcomes: SceneOutcomes) -> None:
        """The scene's shard (atomically), then its line."""
        record = {"scene": task.number, **outcomes.record, "file": None}
        if outcomes.arrays:
            name = f"{SCENES_FOLDER}/scene-{task.number:06d}.npz"
            buffer = io.BytesIO()
            np.savez_compressed(buffer, **outcomes.arrays)  # type: ignore[arg-type]
            atomic_write_bytes(self.folder / name, buffer.getvalue())
            record["file"] = name
        self.log.write(record)
        self.done.add(task.number)
        self.records.append(record)

    def close(self) -> None:
        self.log.close()


class _SceneRunner:
    """A worker's state: the objects, the network and a collision-shape memo."""

    def __init__(
        self, objects: Sequence[GraspObject], checkpoint: str, threads: int | None
    ) -> None:
        import torch

        from grasp_studio.predict import Predictor

        if threads is not None:
            torch.set_num_threads(threads)
        self.objects = list(objects)
        self.predictor = Predictor.from_checkpoint(checkpoint)
        self.cache: dict[str, Any] = {}

    def run(self, task: SceneTask, config: CollectConfig) -> tuple[SceneTask, SceneOutcomes]:
        obj = self.objects[task.object_index]
        outcomes = collect_scene(
            obj, self.predictor, task.seed, config, mass=task.mass, collision_cache=self.cache
        )
        return task, outcomes


class _SceneWorker:
    """A pool or Ray worker: scenes under one config."""

    def __init__(
        self, objects: Sequence[GraspObject], checkpoint: str, config: CollectConfig
    ) -> None:
        self.runner = _SceneRunner(objects, checkpoint, threads=1)
        self.config = config

    def __call__(self, task: SceneTask) -> SceneOutcomes:
        return self.runner.run(task, self.config)[1]


def run_collection(
    objects: Sequence[GraspObject],
    checkpoint: str | Path,
    config: CollectConfig,
    tasks: Sequence[SceneTask],
    finished: Callable[[SceneTask, SceneOutcomes], None],
    *,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    stop: threading.Event | None = None,
) -> None:
    """Run ``tasks``, handing each finished scene to ``finished`` (in completion order).

    When ``stop`` is set no new scene starts; running ones get :data:`STOP_GRACE_S` seconds.

    Raises:
        GraspStudioError: bad worker count or backend, or Ray requested but not installed.
    """
    if workers < 1:
        raise GraspStudioError("workers must be at least 1")
    if backend not in ("local", "ray"):
        raise GraspStudioError(f"unknown backend {backend!r}: use local or ray")
    stop = stop or threading.Event()
    if not tasks:
        return
    make_worker = functools.partial(_SceneWorker, list(objects), str(checkpoint), config)
    if backend == "ray":
        run_on_ray(
            tasks,
            make_worker,
            workers=workers,
            ray_address=ray_address,
            finished=finished,
            stop=stop,
            grace_s=STOP_GRACE_S,
        )
    elif workers == 1:
        runner = _SceneRunner(objects, str(checkpoint), threads=None)
        for task in tasks:
            if stop.is_set():
                break
            finished(*runner.run(task, config))
    else:
        run_on_pool(
            tasks,
            make_worker,
            workers=workers,
            finished=finished,
            stop=stop,
            grace_s=STOP_GRACE_S,
        )
