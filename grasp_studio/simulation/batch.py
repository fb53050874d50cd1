"""Many seeded trials: in this process, on a local process pool, or as Ray tasks, with the same
results whatever the backend (see docs/simulation.md). A stopped batch cancels what has not
started, gives running trials ``BatchConfig.grace_s`` seconds, ends its workers and returns
what finished, marked ``interrupted``; ``completed`` trials are not run again (resume)."""

from __future__ import annotations

import dataclasses
import functools
import statistics
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from grasp_studio.errors import GraspStudioError
from grasp_studio.grasp import Grasp
from grasp_studio.simulation.batch_config import BatchConfig
from grasp_studio.simulation.task_pool import run_on_pool, run_on_ray
from grasp_studio.simulation.trial import FAILURE_MODES, TrialConfig, TrialResult, run_trial

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject

# How often a waiting batch looks at its stop event.


@dataclass
class TrialsSummary:
    """The outcome of a batch, the paper's Table I.

    Attributes:
        results: Every trial, in trial order (light: no pipeline record).
        wall_s: Wall-clock seconds of the batch.
        config: The trial settings used.
        n_planned: Trials the batch was asked for (``n_trials`` is less when interrupted).
        interrupted: Whether the batch was stopped before every trial finished.
    """

    results: list[TrialResult]
    wall_s: float = 0.0
    config: TrialConfig = field(default_factory=TrialConfig)
    n_planned: int = 0
    interrupted: bool = False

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

    def fallbacks(self) -> dict[str, int]:
        """``{"success": int, "total": int}`` of the trials planned on the geometric fallback."""
        fell_back = [r for r in self.results if r.graspable_source == "fallback"]
        return {"success": sum(r.success for r in fell_back), "total": len(fell_back)}

    def median_timings(self) -> dict[str, float]:
        """Median milliseconds per trial of each timing key."""
        keys = self.results[0].timings if self.results else {}
        return {k: statistics.median(r.timings[k] for r in self.results) for k in keys}

    def to_dict(self) -> dict[str, Any]:
        """``success_rate``, ``per_category``, ``failure_modes``, ``n_trials`` (+ timings)."""
        return {
            "success_rate": self.success_rate,
            "per_category": self.per_category(),
            "failure_modes": self.failure_modes(),
            "best_guess": self.best_guesses(),
            "fallback": self.fallbacks(),
            "n_trials": self.n_trials,
            "n_planned": max(self.n_planned, self.n_trials),
            "interrupted": self.interrupted,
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
        fell_back = self.fallbacks()
        if fell_back["total"]:
            lines.append(
                f"planned on the geometric fallback (the learned part gave no grasp): "
                f"{fell_back['success']} / {fell_back['total']} succeeded"
            )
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


def result_from_record(record: Mapping[str, Any]) -> TrialResult:
    """A light :class:`TrialResult` back from its trials-log line (:meth:`TrialResult.to_dict`),
    for the summary of a resumed batch: no replay, no points (their count only).

    Raises:
        GraspStudioError: the record lacks a field or holds one of the wrong type.
    """
    try:
        grasp = record["grasp"]
        return TrialResult(
            object_name=str(record["object_name"]),
            category=record["category"],
            seed=int(record["seed"]),
            success=bool(record["success"]),
            failure_mode=record["failure_mode"],
            pipeline=None,
            grasp=None if grasp is None else Grasp.from_dict(grasp),
            replay=None,  # type: ignore[arg-type]  # replays are saved when the trial ends
            timings={str(k): float(v) for k, v in record["timings"].items()},
            placement={str(k): float(v) for k, v in record["placement"].items()},
            points=np.zeros((int(record["n_points"]), 0)),
            message=str(record.get("message", "")),
            plan_summary=record.get("plan"),
            best_guess=bool(record.get("best_guess", False)),
        )
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise GraspStudioError(f"not a trial record ({type(error).__name__}: {error})") from None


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


class _TrialWorker:
    """A pool or Ray worker: ``(number, object index, seed)`` tasks under one config."""

    def __init__(
        self, objects: Sequence[GraspObject], checkpoint: str, config: TrialConfig
    ) -> None:
        self.runner = _TrialRunner(objects, checkpoint, threads=1)
        self.config = config

    def __call__(self, task: tuple[int, int, int]) -> TrialResult:
        _, index, seed = task
        return self.runner.run(index, seed, self.config)


def run_trials(
    objects: Sequence[GraspObject],
    checkpoint_path: str | Path,
    config: TrialConfig | None = None,
    batch: BatchConfig | None = None,
    *,
    progress: Callable[[TrialResult], None] | None = None,
    completed: Mapping[int, TrialResult] | None = None,
    stop: threading.Event | None = None,
) -> TrialsSummary:
    """Run ``batch.trials_per_object`` seeded trials of every object.

    Args:
        objects: The objects (each needs a mesh).
        checkpoint_path: Network checkpoint each worker loads.
        config: Trial settings (default: :class:`TrialConfig`).
        batch: Seeds, counts and workers (default: :class:`BatchConfig`).
        progress: Called with each finished trial (in completion order; not for ``completed``).
        completed: Results of trials already run, by trial number (their order in
            :func:`trial_seeds`): kept as they are, not run again.
        stop: When set, the batch stops (see the module docstring).

    Returns:
        The summary, results in trial order; ``interrupted`` when stopped before the end.

    Raises:
        CheckpointError: the checkpoint is missing, corrupt or does not fit its network.
        GraspStudioError: no objects, or Ray requested but not installed.
    """
    if not objects:
        raise GraspStudioError("no objects to run trials on")
    config = config or TrialConfig()
    batch = batch or BatchConfig()
    workers = batch.workers
    specs = trial_seeds(len(objects), batch.trials_per_object, batch.seed)
    results: dict[int, TrialResult] = {
        number: result for number, result in (completed or {}).items() if 0 <= number < len(specs)
    }
    todo = [number for number in range(len(specs)) if number not in results]
    stop = stop or threading.Event()
    report = progress or (lambda _result: None)

    def finished(number: int, result: TrialResult) -> None:
        results[number] = result
        report(result)

    tick = time.perf_counter()
    if todo and (batch.backend == "ray" or workers > 1):
        # Workers load the checkpoint in other processes, where a CheckpointError would surface
        # as a BrokenProcessPool (or a Ray actor error): check it here, once, before spawning.
        from grasp_studio.checkpoints import load_checkpoint

        load_checkpoint(checkpoint_path)
    tasks = [(number, *specs[number]) for number in todo]
    make_worker = functools.partial(_TrialWorker, list(objects), str(checkpoint_path), config)

    def task_finished(task: tuple[int, int, int], result: TrialResult) -> None:
        finished(task[0], result)

    if not todo:
        pass
    elif batch.backend == "ray":
        run_on_ray(
            tasks,
            make_worker,
            workers=workers,
            ray_address=batch.ray_address or None,
            finished=task_finished,
            stop=stop,
            grace_s=batch.grace_s,
        )
    elif workers == 1:
        runner = _TrialRunner(objects, str(checkpoint_path), threads=None)
        for number in todo:
            if stop.is_set():
                break
            finished(number, runner.run(*specs[number], config))
    else:
        run_on_pool(
            tasks,
            make_worker,
            workers=workers,
            finished=task_finished,
            stop=stop,
            grace_s=batch.grace_s,
        )
    ordered = [results[number] for number in sorted(results)]
    return TrialsSummary(
        results=ordered,
        wall_s=time.perf_counter() - tick,
        config=config,
        n_planned=len(specs),
        interrupted=len(ordered) < len(specs),
    )
