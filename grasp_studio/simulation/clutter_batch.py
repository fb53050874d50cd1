"""Many clearing rounds: in this process, on a local process pool, or as Ray actors.

Round ``k`` uses scene seed ``seed + k``; every round builds its world from its seed alone, so
backends and worker counts give the same rounds (workers use one torch thread each). A stop
event ends a batch as :mod:`grasp_studio.simulation.batch` does (rounds not started are
cancelled, running ones get a grace period, workers are ended); rounds already done
(``completed``) are not run again.
"""

from __future__ import annotations

import functools
import statistics
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from grasp_studio.errors import GraspStudioError
from grasp_studio.simulation.batch_config import STOP_GRACE_S, Backend
from grasp_studio.simulation.clutter_round import ClutterConfig, RoundResult, run_round
from grasp_studio.simulation.outcome import FAILURE_MODES
from grasp_studio.simulation.task_pool import run_on_pool, run_on_ray

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject


def check_round_record(record: Mapping[str, Any]) -> None:
    """Check a round record read back on ``--resume``: its seed, counts and attempts.

    Raises:
        ValueError: the problem, in a few words.
    """
    for name in ("seed", "n_objects", "n_removed"):
        value = record.get(name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name!r} is {value!r}, not a count")
    attempts = record.get("attempts")
    if not isinstance(attempts, list) or not all(
        isinstance(a, dict) and isinstance(a.get("success"), bool) for a in attempts
    ):
        raise ValueError("'attempts' is not a list of attempts with a true/false success")


@dataclass
class ClutterSummary:
    """The outcome of a batch of rounds (from their log records).

    Attributes:
        records: Each round's :meth:`RoundResult.to_dict`, in round order.
        n_planned: Rounds the batch was asked for.
        interrupted: Stopped before every round finished.
        wall_s: Wall-clock seconds of the batch.
    """

    records: list[dict[str, Any]]
    n_planned: int = 0
    interrupted: bool = False
    wall_s: float = 0.0
    config: ClutterConfig = field(default_factory=ClutterConfig)

    def attempts(self) -> list[dict[str, Any]]:
        return [a for r in self.records for a in r["attempts"]]

    def to_dict(self) -> dict[str, Any]:
        """``grasp_success_rate``, ``declutter_rate``, counts, failure modes, decision time."""
        attempts = self.attempts()
        successes = sum(bool(a["success"]) for a in attempts)
        placed = sum(int(r["n_objects"]) for r in self.records)
        removed = sum(int(r["n_removed"]) for r in self.records)
        modes = Counter(a["failure_mode"] for a in attempts if a["failure_mode"])
        decisions = [float(a["timings"]["decision_ms"]) for a in attempts]
        cpu = [float(a["timings"]["decision_cpu_ms"]) for a in attempts]
        renders = [float(a["timings"]["render_ms"]) for a in attempts]
        ends = Counter(str(r["end"]) for r in self.records)
        return {
            "grasp_success_rate": successes / max(1, len(attempts)),
            "declutter_rate": removed / max(1, placed),
            "n_scenes": len(self.records),
            "n_planned": max(self.n_planned, len(self.records)),
            "n_attempts": len(attempts),
            "n_successes": successes,
            "n_objects": placed,
            "n_removed": removed,
            "n_pushed_off": sum(int(r.get("n_pushed_off", 0)) for r in self.records),
            "failure_modes": {m: modes.get(m, 0) for m in FAILURE_MODES},
            "round_ends": {e: ends.get(e, 0) for e in ("cleared", "no_grasp", "failures")},
            "median_decision_ms": statistics.median(decisions) if decisions else None,
            "median_decision_cpu_ms": statistics.median(cpu) if cpu else None,
            "median_render_ms": statistics.median(renders) if renders else None,
            "interrupted": self.interrupted,
            "wall_s": self.wall_s,
        }


class _RoundRunner:
    """A worker's state: the objects, the network and a collision-shape memo."""

    def __init__(self, objects: Sequence[GraspObject], checkpoint: str, threads: int) -> None:
        import torch

        from grasp_studio.predict import Predictor

        torch.set_num_threads(threads)
        self.objects = list(objects)
        self.predictor = Predictor.from_checkpoint(checkpoint)
        self.cache: dict[str, Any] = {}

    def run(self, seed: int, config: ClutterConfig) -> RoundResult:
        result = run_round(
            self.objects, self.predictor, seed=seed, config=config, collision_cache=self.cache
        )
        return result


class _RoundWorker:
    """A pool or Ray worker: ``(number, seed)`` rounds under one config."""

    def __init__(
        self, objects: Sequence[GraspObject], checkpoint: str, config: ClutterConfig
    ) -> None:
        self.runner = _RoundRunner(objects, checkpoint, threads=1)
        self.config = config

    def __call__(self, task: tuple[int, int]) -> RoundResult:
        return self.runner.run(task[1], self.config)


def run_rounds(
    objects: Sequence[GraspObject],
    checkpoint_path: str | Path,
    *,
    n_scenes: int,
    seed: int = 0,
    config: ClutterConfig | None = None,
    workers: int = 1,
    backend: Backend = "local",
    ray_address: str | None = None,
    on_round: Callable[[int, RoundResult], None] | None = None,
    completed: Mapping[int, dict[str, Any]] | None = None,
    stop: threading.Event | None = None,
    grace_s: float = STOP_GRACE_S,
) -> ClutterSummary:
    """Run rounds ``0 … n_scenes - 1`` (scene seed ``seed + k``) not already ``completed``.

    Raises:
        GraspStudioError: no objects, bad counts, or Ray requested but not installed.
    """
    if not objects:
        raise GraspStudioError("no objects to build scenes of")
    if n_scenes < 1 or workers < 1:
        raise GraspStudioError("scenes and workers must be at least 1")
    config = config or ClutterConfig()
    records: dict[int, dict[str, Any]] = {
        k: r for k, r in (completed or {}).items() if 0 <= k < n_scenes
    }
    todo = [k for k in range(n_scenes) if k not in records]
    stop = stop or threading.Event()

    def finished(number: int, result: RoundResult) -> None:
        records[number] = result.to_dict()
        if on_round is not None:
            on_round(number, result)

    tick = time.perf_counter()
    tasks = [(k, seed + k) for k in todo]
    if todo and (backend == "ray" or workers > 1):
        from grasp_studio.checkpoints import load_checkpoint

        load_checkpoint(checkpoint_path)
    make_worker = functools.partial(_RoundWorker, list(objects), str(checkpoint_path), config)

    def task_finished(task: tuple[int, int], result: RoundResult) -> None:
        finished(task[0], result)

    if not todo:
        pass
    elif backend == "ray":
        run_on_ray(
            tasks,
            make_worker,
            workers=workers,
            ray_address=ray_address,
            finished=task_finished,
            stop=stop,
            grace_s=grace_s,
        )
    elif workers == 1:
        runner = _RoundRunner(objects, str(checkpoint_path), threads=1)
        for number, round_seed in tasks:
            if stop.is_set():
                break
            finished(number, runner.run(round_seed, config))
    else:
        run_on_pool(
            tasks,
            make_worker,
            workers=workers,
            finished=task_finished,
            stop=stop,
            grace_s=grace_s,
        )
    ordered = [records[k] for k in sorted(records)]
    return ClutterSummary(
        records=ordered,
        n_planned=n_scenes,
        interrupted=len(ordered) < n_scenes,
        wall_s=time.perf_counter() - tick,
        config=config,
    )
