"""Tasks on a local process pool or on Ray actors, stoppable: the one worker loop of the
batches (trials, clearing rounds, grasp collection).

A worker is built once per process or actor by ``make_worker()`` (picklable: a
``functools.partial`` of a module-level class) and then called once per task. Each worker
holds one task at a time, so that a stop drops every task not yet started; running ones get
``grace_s`` seconds, then their workers are ended.
"""

from __future__ import annotations

import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from grasp_studio.errors import GraspStudioError

_POLL_S = 0.2

Worker = Callable[[Any], Any]


def ignore_interrupts() -> None:
    """Leave Ctrl-C to the batch's owner: a terminal sends it to every worker as well, and a
    worker interrupted mid-task would lose the task instead of finishing it."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


_WORKER: Worker | None = None


def _init_process(make_worker: Callable[[], Worker]) -> None:
    global _WORKER  # one worker per pool process, built once by the pool's initializer
    ignore_interrupts()
    _WORKER = make_worker()


def _run_in_process(task: Any) -> Any:
    assert _WORKER is not None
    return _WORKER(task)


def run_on_pool(
    tasks: Sequence[Any],
    make_worker: Callable[[], Worker],
    *,
    workers: int,
    finished: Callable[[Any, Any], None],
    stop: threading.Event,
    grace_s: float,
) -> None:
    """Run ``tasks`` on ``workers`` spawned processes; ``finished(task, result)`` as each ends."""
    import multiprocessing

    # spawn, not fork: torch and pybullet state must not be inherited mid-flight.
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_process,
        initargs=(make_worker,),
    )
    clean = False
    try:
        # A task handed to the pool is queued to a worker and can no longer be cancelled, so
        # the rest wait here, where a stop drops them.
        queue = deque(tasks)
        pending: dict[Future, Any] = {}
        deadline: float | None = None
        while queue or pending:
            if stop.is_set() and deadline is None:
                queue.clear()
                deadline = time.monotonic() + grace_s
            if deadline is not None and time.monotonic() >= deadline:
                break
            while queue and len(pending) < workers:
                task = queue.popleft()
                pending[pool.submit(_run_in_process, task)] = task
            if not pending:
                break
            done, _ = wait(pending, timeout=_POLL_S, return_when=FIRST_COMPLETED)
            for future in done:
                finished(pending.pop(future), future.result())
        clean = not pending
    finally:
        end_pool(pool, wait_for_workers=clean)


def end_pool(pool: ProcessPoolExecutor, *, wait_for_workers: bool) -> None:
    """Shut the pool down; when tasks are still running, end its worker processes too."""
    # The executor has no public way to end running workers (before Python 3.14): its process
    # table is the only handle on them, and leaving them would leave orphans.
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=wait_for_workers, cancel_futures=True)
    if not wait_for_workers:
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(timeout=5.0)
            if process.is_alive():
                process.kill()
                process.join()


class _RayWorker:
    """Ray actor around one worker (one network load per actor)."""

    def __init__(self, make_worker: Callable[[], Worker]) -> None:
        ignore_interrupts()
        self.worker = make_worker()

    def run(self, task: Any) -> Any:
        return self.worker(task)


def run_on_ray(
    tasks: Sequence[Any],
    make_worker: Callable[[], Worker],
    *,
    workers: int,
    ray_address: str | None,
    finished: Callable[[Any, Any], None],
    stop: threading.Event,
    grace_s: float,
) -> None:
    """Run ``tasks`` on ``workers`` Ray actors, one at a time each; ``finished`` as each ends.

    Raises:
        GraspStudioError: ray is not installed.
    """
    try:
        import ray
    except ImportError:
        raise GraspStudioError("the ray backend needs ray: pip install 'ray[default]'") from None
    if not ray.is_initialized():
        # Left running for the next batch (a sweep runs many); Ray ends it when this exits.
        ray.init(address=ray_address, include_dashboard=False, log_to_driver=False)
    actor_class = ray.remote(num_cpus=1)(_RayWorker)
    actors: list[Any] = []
    try:
        maker = ray.put(make_worker)
        actors = [actor_class.remote(maker) for _ in range(workers)]
        queue = deque(tasks)
        idle = list(actors)
        in_flight: dict[Any, tuple[Any, Any]] = {}
        deadline: float | None = None
        while queue or in_flight:
            if stop.is_set() and deadline is None:
                queue.clear()  # not started: cancelled
                deadline = time.monotonic() + grace_s
            if deadline is not None and time.monotonic() >= deadline:
                break
            while idle and queue:
                actor, task = idle.pop(), queue.popleft()
                in_flight[actor.run.remote(task)] = (actor, task)
            if not in_flight:
                break
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=_POLL_S)
            for ref in ready:
                actor, task = in_flight.pop(ref)
                idle.append(actor)
                finished(task, ray.get(ref))
    finally:
        # Actors of this batch end with it, done or stopped: no worker is left running.
        for actor in actors:
            ray.kill(actor)
