"""Many clearing rounds: in this process, on a local process pool, or as Ray actors.

Round ``k`` uses scene seed ``seed + k``; every round builds its world from its seed alone, so
backends and worker counts give the same rounds (workers use one torch thread each). A stop
event ends a batch as :mod:`grasp_studio.simulation.batch` does (rounds not started are
cancelled, running ones get a grace period, workers are ended); rounds already done
(``completed``) are not run again.
"""

from __future__ import annotations

import statistics
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from grasp_studio.errors import GraspStudioError
from grasp_studio.simulation.batch import _end_pool, _ignore_interrupts
from grasp_studio.simulation.batch_config import STOP_GRACE_S, Backend
from grasp_studio.simulation.clutter_round import ClutterConfig, RoundResult, run_round
from grasp_studio.simulation.outcome import FAILURE_MODES

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject

_POLL_S = 0.2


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


_WORKER: _RoundRunner | None = None


def _init_process(objects: Sequence[GraspObject], checkpoint: str) -> None:
    global _WORKER  # one runner per pool process, built once by the pool's initializer
    _ignore_interrupts()
    _WORKER = _RoundRunner(objects, checkpoint, threads=1)


def _run_in_process(number: int, seed: int, config: ClutterConfig) -> tuple[int, RoundResult]:
    assert _WORKER is not None
    return number, _WORKER.run(seed, config)


class _RayRoundActor:
    def __init__(self, objects: Sequence[GraspObject], checkpoint: str) -> None:
        _ignore_interrupts()
        self.runner = _RoundRunner(objects, checkpoint, threads=1)

    def run(self, number: int, seed: int, config: ClutterConfig) -> tuple[int, RoundResult]:
        return number, self.runner.run(seed, config)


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
    if not todo:
        pass
    elif backend == "ray":
        _run_ray(
            objects,
            str(checkpoint_path),
            tasks,
            config,
            workers,
            ray_address,
            finished,
            stop,
            grace_s,
        )
    elif workers == 1:
        runner = _RoundRunner(objects, str(checkpoint_path), threads=1)
        for number, round_seed in tasks:
            if stop.is_set():
                break
            finished(number, runner.run(round_seed, config))
    else:
        _run_pool(objects, str(checkpoint_path), tasks, config, workers, finished, stop, grace_s)
    ordered = [records[k] for k in sorted(records)]
    return ClutterSummary(
        records=ordered,
        n_planned=n_scenes,
        interrupted=len(ordered) < n_scenes,
        wall_s=time.perf_counter() - tick,
        config=config,
    )


def _run_pool(
    objects: Sequence[GraspObject],
    checkpoint: str,
    tasks: list[tuple[int, int]],
    config: ClutterConfig,
    workers: int,
    finished: Callable[[int, RoundResult], None],
    stop: threading.Event,
    grace_s: float,
) -> None:
    import multiprocessing

    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_process,
        initargs=(list(objects), checkpoint),
    )
    clean = False
    try:
        queue = deque(tasks)
        pending: dict[Future, int] = {}
        deadline: float | None = None
        while queue or pending:
            if stop.is_set() and deadline is None:
                queue.clear()
                deadline = time.monotonic() + grace_s
            if deadline is not None and time.monotonic() >= deadline:
                break
            while queue and len(pending) < workers:
                number, round_seed = queue.popleft()
                pending[pool.submit(_run_in_process, number, round_seed, config)] = number
            if not pending:
                break
            done, _ = wait(pending, timeout=_POLL_S, return_when=FIRST_COMPLETED)
            for future in done:
                pending.pop(future)
                finished(*future.result())
        clean = not pending
    finally:
        _end_pool(pool, wait_for_workers=clean)


def _run_ray(
    objects: Sequence[GraspObject],
    checkpoint: str,
    tasks: list[tuple[int, int]],
    config: ClutterConfig,
    workers: int,
    ray_address: str | None,
    finished: Callable[[int, RoundResult], None],
    stop: threading.Event,
    grace_s: float,
) -> None:
    try:
        import ray
    except ImportError:
        raise GraspStudioError("the ray backend needs ray: pip install 'ray[default]'") from None
    if not ray.is_initialized():
        ray.init(address=ray_address, include_dashboard=False, log_to_driver=False)
    actor_class = ray.remote(num_cpus=1)(_RayRoundActor)
    actors: list[Any] = []
    try:
        objects_ref = ray.put(list(objects))
        actors = [actor_class.remote(objects_ref, checkpoint) for _ in range(workers)]
        queue = deque(tasks)
        idle = list(actors)
        in_flight: dict[Any, Any] = {}
        deadline: float | None = None
        while queue or in_flight:
            if stop.is_set() and deadline is None:
                queue.clear()
                deadline = time.monotonic() + grace_s
            if deadline is not None and time.monotonic() >= deadline:
                break
            while idle and queue:
                actor = idle.pop()
                in_flight[actor.run.remote(*queue.popleft(), config)] = actor
            if not in_flight:
                break
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=_POLL_S)
            for ref in ready:
                idle.append(in_flight.pop(ref))
                finished(*ray.get(ref))
    finally:
        for actor in actors:
            ray.kill(actor)
