"""``grasp-studio trials``: simulated grasp trials (the paper's Table I); see docs/simulation.md.
The options it shares with ``sweep`` are in :mod:`grasp_studio.commands.batch`."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

from grasp_studio.commands.batch import (
    Group,
    ObjectSource,
    OutputOptions,
    PointOptions,
    TrialOptions,
    check_checkpoint,
    completed_trials,
    interrupted_exit,
    open_log,
    run_batch,
    run_settings,
    stop_on_interrupt,
)
from grasp_studio.safe_files import atomic_write_text
from grasp_studio.simulation import BatchConfig

if TYPE_CHECKING:
    from grasp_studio.simulation import TrialResult


@dataclass(frozen=True)
class TrialsConfig:
    """Every option of ``grasp-studio trials``.

    Attributes:
        source: The objects.
        points: How the perceived points are degraded.
        n: Run exactly N trials, cycling through the objects (overrides trials-per-object).
        trial: What shapes each trial.
        batch: Seeds, counts and workers.
        output: Where the records go.
        replays: With --out, also write every trial's replay under OUT/replays/.
    """

    source: Annotated[ObjectSource, Group]
    points: Annotated[PointOptions, Group] = PointOptions()
    n: int = 0
    trial: Annotated[TrialOptions, Group] = TrialOptions()
    batch: Annotated[BatchConfig, Group] = BatchConfig()
    output: Annotated[OutputOptions, Group] = OutputOptions()
    replays: bool = False


def trials(config: Annotated[TrialsConfig, Group]) -> None:
    """Simulated grasp trials: place, perceive, predict, plan, grasp, lift, shake, judge.

    Ctrl-C stops cleanly: no new trials start, running ones finish, OUT/summary.json covers
    the finished trials (exit status 130); a second Ctrl-C stops at once.

    Args:
        config: The options.
    """
    output, checkpoint, batch = config.output, config.trial.checkpoint, config.batch
    output.check()
    loaded = config.source.load(checkpoint)
    if config.n > 0:
        loaded = [loaded[j % len(loaded)] for j in range(config.n)]
        batch = dataclasses.replace(batch, trials_per_object=1)
    points = config.points
    trial_config = config.trial.trial_config(density=points.density, noise=points.noise)
    check_checkpoint(checkpoint)
    settings = run_settings("trials", config, loaded)
    log = open_log(output.out, settings, resume=output.resume)
    completed = {} if log is None else completed_trials(log.records, loaded, batch)

    def keep(result: TrialResult) -> None:
        if log is not None:
            log.write(result.to_dict())
        if output.out is not None and config.replays:
            result.replay.save(output.out / "replays" / f"{result.object_name}-seed{result.seed}")

    try:
        with stop_on_interrupt() as stop:
            summary = run_batch(
                loaded,
                checkpoint,
                trial_config,
                batch,
                label="trials",
                stop=stop,
                completed=completed,
                on_result=keep,
            )
    finally:
        if log is not None:
            log.close()
    summary_path = None if output.out is None else output.out / "summary.json"
    if summary_path is not None:
        atomic_write_text(summary_path, json.dumps(summary.to_dict(), indent=1))
    if output.json_output:
        print(json.dumps(summary.to_dict()))
    else:
        print(summary.table())
        timings = summary.median_timings()
        print("median ms per trial: " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items()))
        print(f"{summary.n_trials} trials in {summary.wall_s:.1f} s with {batch.workers} worker(s)")
    if summary.interrupted:
        interrupted_exit(summary_path, summary.n_trials, summary.n_planned)
