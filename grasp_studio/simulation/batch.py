"""Many trials: in this process, on a local process pool, or as Ray tasks.

Trial ``k`` of object ``i`` gets seed ``seed + i · trials_per_object + k``; every trial builds
its own world from its seed alone, so the backends and the worker count give the same results
(workers use one torch thread each). Results come back in trial order whatever the backend.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from grasp_studio.errors import GraspStudioError
from grasp_studio.simulation.trial import FAILURE_MODES, TrialConfig, TrialResult, run_trial

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject

Backend = Literal["local", "ray"]


@dataclass
class TrialsSummary:
    """The outcome of a batch, the paper's Table I.

    Attributes:
        results: Every trial, in trial order (light: no pipeline record).
        wall_s: Wall-clock seconds of the batch.
        config: The trial settings used.
    """

    results: list[TrialResult]
    wall_s: float = 0.0
    config: TrialConfig = field(default_factory=TrialConfig)

    @property
    def n_trials(self) -> int:
        """Number of trials."""
        return len(self.results)

    @property
    def success_rate(self) -> float:
        """Fraction of successful trials (0 for an empty batch)."""
        return sum(r.success for r in self.results) / max(1, self.n_trials)

    def per_category(self) -> dict[str, dict[str, int]]:
        """``{category: {"success": int, "total": int}}`` in order of first appearance."""
        table: dict[str, dict[str, int]] = {}
        for result in self.results:
            row = table.setdefault(result.category or "unknown", {"success": 0, "total": 0})
            row["success"] += int(result.success)
            row["total"] += 1
        return table

    def failure_modes(self) -> dict[str, int]:
        """Count of every failure mode (zeros included)."""
        counts = Counter(r.failure_mode for r in self.results if r.failure_mode)
        return {mode: counts.get(mode, 0) for mode in FAILURE_MODES}

    def best_guesses(self) -> dict[str, int]:
        """``{"success": int, "total": int}`` of the trials planned on a best guess."""
        guessed = [r for r in self.results if r.best_guess]
        return {"success": sum(r.success for r in guessed), "total": len(guessed)}

    def median_timings(self) -> dict[str, float]:
        """Median milliseconds per trial of each timing key."""
        keys = self.results[0].timings if self.results else {}
        return {k: statistics.median(r.timings[k] for r in self.results) for k in keys}

    def to_json(self) -> dict[str, Any]:
        """``success_rate``, ``per_category``, ``failure_modes``, ``n_trials`` (+ timings)."""
        return {
            "success_rate": self.success_rate,
            "per_category": self.per_category(),
            "failure_modes": self.failure_modes(),
            "best_guess": self.best_guesses(),
            "n_trials": self.n_trials,
            "median_timings_ms": self.median_timings(),
            "wall_s": self.wall_s,
        }

    def table(self) -> str:
        """The per-category table, like the paper's Table I."""
        lines = [f"{'category':<14}{'success rate':>13}{'success / total':>18}"]
        for name, row in self.per_category().items():
            rate = row["success"] / max(1, row["total"])
            lines.append(f"{name:<14}{rate:>13.2f}{row['success']:>10d} / {row['total']:<5d}")
        total = sum(r.success for r in self.results)
        lines.append(f"{'all':<14}{self.success_rate:>13.3f}{total:>10d} / {self.n_trials:<5d}")
        modes = ", ".join(f"{m} {n}" for m, n in self.failure_modes().items() if n)
        lines.append(f"failures: {modes or 'none'}")
        guesses = self.best_guesses()
        if guesses["total"]:
            lines.append(
                f"planned on a best guess (no voxel at the threshold): {guesses['success']} / "
                f"{guesses['total']} succeeded"
            )
        return "\n".join(lines)


def trial_seeds(n_objects: int, trials_per_object: int, seed: int) -> list[tuple[int, int]]:
    """``(object index, trial seed)`` of every trial, in trial order."""
    return [
        (i, seed + i * trials_per_object + k)
        for i in range(n_objects)
        for k in range(trials_per_object)
    ]


def light(result: TrialResult) -> TrialResult:
    """The result without its heaviest record (the pipeline's grids and plan), for batches."""
    return dataclasses.replace(result, pipeline=None)


class _TrialRunner:
    """A worker's state: the objects, the loaded network and a collision-shape memo."""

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

    def run(self, index: int, seed: int, config: TrialConfig) -> TrialResult:
        result = run_trial(
            self.objects[index],
            self.predictor,
            seed=seed,
            config=config,
            collision_cache=self.cache,
        )
        return light(result)


_WORKER: _TrialRunner | None = None


def _init_process(objects: Sequence[GraspObject], checkpoint: str) -> None:
    global _WORKER  # one runner per pool process, built once by the pool's initializer
    _WORKER = _TrialRunner(objects, checkpoint, threads=1)


def _run_in_process(index: int, seed: int, config: TrialConfig) -> tuple[int, TrialResult]:
    assert _WORKER is not None
    return index, _WORKER.run(index, seed, config)


def run_trials(
    objects: Sequence[GraspObject],
    checkpoint_path: str | Path,
    *,
    trials_per_object: int = 1,
    seed: int = 0,
    config: TrialConfig | None = None,
    workers: int = 1,
    backend: Backend = "local",
    ray_address: str | None = None,
    progress: Callable[[TrialResult], None] | None = None,
) -> TrialsSummary:
    """Run ``trials_per_object`` seeded trials of every object.

    Args:
        objects: The objects (each needs a mesh).
        checkpoint_path: Network checkpoint each worker loads.
        trials_per_object: Trials per object.
        seed: Base seed (see the module docstring for each trial's seed).
        config: Trial settings (default: :class:`TrialConfig`).
        workers: Parallel workers (processes or Ray actors); 1 runs locally in this process.
        backend: ``"local"`` (process pool) or ``"ray"``.
        ray_address: Ray cluster address; None starts or reuses a local Ray.
        progress: Called with each finished trial (in completion order).

    Returns:
        The summary, results in trial order.

    Raises:
        CheckpointError: the checkpoint is missing, corrupt or does not fit its network.
        GraspStudioError: no objects, bad counts, or Ray requested but not installed.
    """
    if not objects:
        raise GraspStudioError("no objects to run trials on")
    if trials_per_object < 1 or workers < 1:
        raise GraspStudioError("trials per object and workers must be at least 1")
    if backend == "ray" or workers > 1:
        # Workers load the checkpoint in other processes, where a CheckpointError would surface
        # as a BrokenProcessPool (or a Ray actor error): check it here, once, before spawning.
        from grasp_studio.checkpoints import load_checkpoint

        load_checkpoint(checkpoint_path)
    config = config or TrialConfig()
    specs = trial_seeds(len(objects), trials_per_object, seed)
    report = progress or (lambda _result: None)
    tick = time.perf_counter()
    results: dict[int, TrialResult] = {}
    if backend == "ray":
        _run_ray(
            objects, str(checkpoint_path), specs, config, workers, ray_address, results, report
        )
    elif backend != "local":
        raise GraspStudioError(f"unknown backend {backend!r}: use local or ray")
    elif workers == 1:
        runner = _TrialRunner(objects, str(checkpoint_path), threads=None)
        for number, (index, trial_seed) in enumerate(specs):
            results[number] = runner.run(index, trial_seed, config)
            report(results[number])
    else:
        import multiprocessing

        # spawn, not fork: torch and pybullet state must not be inherited mid-flight.
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_process,
            initargs=(list(objects), str(checkpoint_path)),
        ) as pool:
            futures = {
                pool.submit(_run_in_process, index, trial_seed, config): number
                for number, (index, trial_seed) in enumerate(specs)
            }
            for future in as_completed(futures):
                _, result = future.result()
                results[futures[future]] = result
                report(result)
    ordered = [results[number] for number in range(len(specs))]
    return TrialsSummary(results=ordered, wall_s=time.perf_counter() - tick, config=config)


def _run_ray(
    objects: Sequence[GraspObject],
    checkpoint: str,
    specs: list[tuple[int, int]],
    config: TrialConfig,
    workers: int,
    ray_address: str | None,
    results: dict[int, TrialResult],
    report: Callable[[TrialResult], None],
) -> None:
    try:
        import ray
        from ray.util import ActorPool
    except ImportError:
        raise GraspStudioError("the ray backend needs ray: pip install 'ray[default]'") from None
    if not ray.is_initialized():
        ray.init(address=ray_address, include_dashboard=False, log_to_driver=False)
    actor_class = ray.remote(num_cpus=1)(_RayTrialActor)
    objects_ref = ray.put(list(objects))
    pool = ActorPool([actor_class.remote(objects_ref, checkpoint) for _ in range(workers)])
    tasks = [(number, index, trial_seed) for number, (index, trial_seed) in enumerate(specs)]
    for number, result in pool.map_unordered(
        lambda actor, task: actor.run.remote(*task, config), tasks
    ):
        results[number] = result
        report(result)


class _RayTrialActor:
    """Ray actor around :class:`_TrialRunner` (one network load per actor)."""

    def __init__(self, objects: Sequence[GraspObject], checkpoint: str) -> None:
        self.runner = _TrialRunner(objects, checkpoint, threads=1)

    def run(
        self, number: int, index: int, seed: int, config: TrialConfig
    ) -> tuple[int, TrialResult]:
        return number, self.runner.run(index, seed, config)
