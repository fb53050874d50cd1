"""How a batch of trials runs (:class:`BatchConfig`); light, so the command line can build its
options from it without importing PyBullet or torch."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import tyro

from grasp_studio.errors import GraspStudioError

Backend = Literal["local", "ray"]
# Seconds a stopped batch waits for its running trials before ending their workers.
STOP_GRACE_S = 20.0


@dataclass(frozen=True)
class BatchConfig:
    """Which seeded trials a batch runs, and on which workers.

    The workers and the backend never change a result (see :mod:`grasp_studio.simulation.batch`).

    Attributes:
        trials_per_object: Trials per object (different seeds).
        seed: Base seed; trial k of object i uses seed + i * trials_per_object + k.
        workers: Parallel worker processes (or Ray actors); 1 runs in this process.
        backend: local (process pool) or ray.
        ray_address: Address of a Ray cluster (empty: start or reuse a local Ray).
        grace_s: Seconds a stopped batch waits for its running trials.
    """

    trials_per_object: int = 1
    seed: int = 0
    workers: int = 1
    backend: Backend = "local"
    # The tyro hint only words the default of the command-line option built from this class.
    ray_address: Annotated[str, tyro.conf.arg(help_behavior_hint="(default: a local Ray)")] = ""
    grace_s: float = STOP_GRACE_S

    def __post_init__(self) -> None:
        if self.trials_per_object < 1 or self.workers < 1:
            raise GraspStudioError("trials per object and workers must be at least 1")
        if self.backend not in ("local", "ray"):
            raise GraspStudioError(f"unknown backend {self.backend!r}: use local or ray")
