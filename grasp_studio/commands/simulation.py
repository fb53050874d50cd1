"""``grasp-studio trials``: simulated grasp trials (the paper's Table I), and the batch machinery
that ``grasp-studio sweep`` (:mod:`grasp_studio.commands.sweep`) shares."""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NoReturn

from grasp_studio.commands import DEFAULT_CHECKPOINT, JsonFlag
from grasp_studio.errors import GraspStudioError
from grasp_studio.files import atomic_write_text

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject
    from grasp_studio.simulation import TrialConfig, TrialResult
    from grasp_studio.simulation.batch import TrialsSummary

GENERATED_DEFAULT_PER_CATEGORY = 50


def load_trial_objects(
    spec: str,
    *,
    size: float | None = None,
    per_category: int = 0,
    split: str | None = None,
    checkpoint: Path | None = None,
) -> list[GraspObject]:
    """Objects named by ``--objects``.

    ``generated`` (50 per known category, the paper's 250 trials) or ``generated:K``; a file or
    folder in the paper's dataset layout (every model an object); a folder of mesh files; or one
    mesh file. ``per_category`` > 0 keeps the first that many objects of each category.
    ``split`` (train, val or test) keeps the models of a dataset that ``checkpoint`` records in
    that part of its split (the data must be what it was trained on).

    Raises:
        GraspStudioError: nothing usable at ``spec``, or a split that cannot apply.
    """
    from grasp_studio.objects import (
        KNOWN_CATEGORIES,
        generate_object,
        list_object_files,
        load_object,
    )
    from grasp_studio.objects.records import LABEL_SUFFIX

    if split is not None and (spec == "generated" or spec.startswith("generated:")):
        raise GraspStudioError("--split needs --objects in the dataset layout, not generated")
    if spec == "generated" or spec.startswith("generated:"):
        count_text = spec.partition(":")[2] or str(GENERATED_DEFAULT_PER_CATEGORY)
        if not count_text.isdigit() or int(count_text) < 1:
            raise GraspStudioError(f"--objects {spec}: use generated or generated:K with K ≥ 1")
        count = int(count_text)
        objects = [generate_object(c, s, size=size) for c in KNOWN_CATEGORIES for s in range(count)]
    else:
        path = Path(spec)
        if not path.exists():
            from grasp_studio.resources import missing_dataset_hint

            hint = f"; {missing_dataset_hint()}" if path.suffix == ".zip" else ""
            raise GraspStudioError(f"{path}: no such file or folder{hint}")
        dataset_like = path.suffix == ".zip" or (
            path.name.endswith(".npy") and "_point_cloud_" in path.name
        )
        if path.is_dir() and any(path.rglob("*_point_cloud_models.npy")):
            dataset_like = True
        if split is not None and not dataset_like:
            raise GraspStudioError(f"--split needs --objects in the dataset layout, got {path}")
        if split is not None:
            objects = _split_objects(path, split, checkpoint, size=size)
        elif dataset_like:
            objects = _dataset_objects(path, size=size, per_category=per_category)
        elif path.is_dir():
            files = [f for f in list_object_files(path) if not f.name.endswith(LABEL_SUFFIX)]
            objects = [load_object(f, size=size) for f in files]
        else:
            objects = [load_object(path, size=size)]
    if per_category > 0:
        kept: dict[str | None, int] = {}
        selected = []
        for obj in objects:
            if kept.get(obj.category, 0) < per_category:
                kept[obj.category] = kept.get(obj.category, 0) + 1
                selected.append(obj)
        objects = selected
    missing = [o.name for o in objects if o.mesh is None]
    if missing:
        raise GraspStudioError(f"{missing[0]}: a point cloud without a mesh cannot be simulated")
    if not objects:
        raise GraspStudioError(f"--objects {spec}: no objects found")
    return objects


def _dataset_objects(path: Path, *, size: float | None, per_category: int) -> list[GraspObject]:
    """Dataset models as objects; with ``per_category`` only the first that many are meshed."""
    from grasp_studio.objects import ObjectLoadError, load_dataset_objects

    if per_category > 0:
        try:
            return load_dataset_objects(path, size=size, indices=range(per_category))
        except ObjectLoadError:
            pass  # a category has fewer models: mesh them all and keep the first ones below
    return load_dataset_objects(path, size=size)


def _split_objects(
    path: Path, split: str, checkpoint: Path | None, *, size: float | None
) -> list[GraspObject]:
    """The models of ``path`` in one part of the split that ``checkpoint`` records."""
    from grasp_studio.checkpoints import read_checkpoint_info, recorded_split
    from grasp_studio.dataset import load_dataset
    from grasp_studio.objects import dataset_split_objects

    if split not in ("train", "val", "test"):
        raise GraspStudioError(f"--split must be train, val or test, got {split!r}")
    if checkpoint is None:
        raise GraspStudioError("--split needs the checkpoint whose split it is")
    info = read_checkpoint_info(checkpoint)
    data = load_dataset(path)
    indices = recorded_split(checkpoint, info, data).indices(split)
    return dataset_split_objects(data, indices, size=size)


def _trial_config(
    perception: str,
    density: float,
    noise: float,
    planner: str,
    collision: str,
    best_guess_fraction: float = 0.5,
    graspable: str | None = None,
    denoise: bool = True,
) -> TrialConfig:
    from grasp_studio.denoise import DenoiseConfig
    from grasp_studio.planner import PlannerConfig
    from grasp_studio.simulation import PhysicsConfig, TrialConfig

    return TrialConfig(
        perception=perception,  # type: ignore[arg-type]
        density=density,
        noise=noise,
        planner=PlannerConfig(method=planner, graspable=graspable),  # type: ignore[arg-type]
        physics=PhysicsConfig(collision=collision),  # type: ignore[arg-type]
        best_guess_fraction=best_guess_fraction,
        denoise=DenoiseConfig() if denoise else None,
    )


@contextlib.contextmanager
def _stop_on_interrupt() -> Iterator[threading.Event]:
    """An event the first Ctrl-C sets (the batch then stops cleanly); a second one interrupts."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handle(_signal: int, _frame: object) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        with contextlib.suppress(OSError):  # a closed terminal must not break the stop
            print(
                "\nstopping: no new trials; waiting for the running ones (Ctrl-C again: now)",
                file=sys.stderr,
                flush=True,
            )

    previous = signal.signal(signal.SIGINT, handle)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


def _check_checkpoint(path: Path) -> None:
    """Load the checkpoint once before anything is written: a bad one leaves no output."""
    from grasp_studio.checkpoints import load_checkpoint

    load_checkpoint(path)


def _checkpoint_digest(path: Path) -> str:
    """SHA-256 of a checkpoint file: a resumed batch must use the same network."""
    import hashlib

    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as error:
        raise GraspStudioError(f"{path}: cannot be read ({error.strerror or error})") from None


def _completed_trials(
    records: list[dict[str, Any]], objects: list[GraspObject], trials_per_object: int, seed: int
) -> dict[int, TrialResult]:
    """Trial number → result of the records of a resumed log, checked against this batch.

    Raises:
        GraspStudioError: a record of a trial this batch does not have.
    """
    from grasp_studio.simulation.batch import result_from_record, trial_seeds

    numbers = {
        trial_seed: (number, objects[index].name)
        for number, (index, trial_seed) in enumerate(
            trial_seeds(len(objects), trials_per_object, seed)
        )
    }
    completed = {}
    for record in records:
        result = result_from_record(record)
        number, name = numbers.get(result.seed, (None, None))
        if number is None or name != result.object_name:
            raise GraspStudioError(
                f"--resume: the log's trial {result.object_name} seed {result.seed} is not one "
                "of this batch's trials"
            )
        completed[number] = result
    return completed


def _run_batch(
    objects: list[GraspObject],
    checkpoint: Path,
    config: TrialConfig,
    *,
    trials_per_object: int,
    seed: int,
    workers: int,
    backend: str,
    ray_address: str | None,
    label: str,
    stop: threading.Event,
    completed: dict[int, TrialResult] | None = None,
    on_result: Callable[[TrialResult], None] | None = None,
) -> TrialsSummary:
    """One batch with a progress bar. A second Ctrl-C ends it at once: the summary then holds
    the trials finished so far, and is marked interrupted."""
    from tqdm import tqdm

    from grasp_studio.simulation.batch import TrialsSummary, run_trials, trial_seeds

    completed = dict(completed or {})
    planned = len(objects) * trials_per_object
    bar = tqdm(total=planned, initial=len(completed), desc=label, unit="trial", file=sys.stderr)
    successes = sum(r.success for r in completed.values())
    finished: list[TrialResult] = []

    def report(result: TrialResult) -> None:
        nonlocal successes
        finished.append(result)
        successes += int(result.success)
        bar.update(1)
        bar.set_postfix(success=f"{successes / bar.n:.2f}")
        if on_result is not None:
            on_result(result)

    try:
        return run_trials(
            objects,
            checkpoint,
            trials_per_object=trials_per_object,
            seed=seed,
            config=config,
            workers=workers,
            backend=backend,  # type: ignore[arg-type]
            ray_address=ray_address,
            progress=report,
            completed=completed,
            stop=stop,
        )
    except KeyboardInterrupt:
        stop.set()
        numbers = {
            s: n for n, (_, s) in enumerate(trial_seeds(len(objects), trials_per_object, seed))
        }
        results = {**completed, **{numbers[r.seed]: r for r in finished}}
        return TrialsSummary(
            results=[results[n] for n in sorted(results)],
            config=config,
            n_planned=planned,
            interrupted=True,
        )
    finally:
        bar.close()


def _interrupted_exit(summary_path: Path | None, done: int, planned: int) -> NoReturn:
    where = (
        f"; finished trials are in {summary_path.parent}, --resume completes the run"
        if (summary_path is not None)
        else ""
    )
    print(f"interrupted: {done} of {planned} trials finished{where}", file=sys.stderr)
    raise SystemExit(130)


def trials(
    *,
    objects: str,
    trials_per_object: int = 1,
    n: int = 0,
    per_category: int = 0,
    split: Literal["train", "val", "test"] | None = None,
    seed: int = 0,
    density: float = 1.0,
    noise: float = 0.0,
    perception: Literal["cameras", "complete"] = "cameras",
    checkpoint: Path = DEFAULT_CHECKPOINT,
    planner: Literal["paper", "improved", "learned"] = "improved",
    graspable: Literal["learned", "learned+fallback", "geometry"] | None = None,
    denoise: bool = True,
    collision: Literal["voxels", "vhacd"] = "voxels",
    size: float | None = None,
    best_guess_fraction: float = 0.5,
    workers: int = 1,
    backend: Literal["local", "ray"] = "local",
    ray_address: str | None = None,
    json_output: JsonFlag = False,
    out: Path | None = None,
    replays: bool = False,
    resume: bool = False,
) -> None:
    """Simulated grasp trials: place, perceive, predict, plan, grasp, lift, shake, judge.

    Ctrl-C stops cleanly: no new trials start, running ones finish, OUT/summary.json covers
    the finished trials (exit status 130); a second Ctrl-C stops at once.

    Args:
        objects: A folder of meshes (with label files), one mesh file, a file or folder in the
            paper's dataset layout (every model an object), or generated / generated:K (K
            generated objects per known category; generated = 50 each).
        trials_per_object: Trials per object (different seeds).
        n: Run exactly N trials, cycling through the objects (overrides trials-per-object).
        per_category: Keep only the first M objects of each category (0: all).
        split: Only the models of a dataset-layout --objects in this part (train, val, test)
            of the split the checkpoint records (test: models it was never trained on).
        seed: Base seed; trial k of object i uses seed + i * trials_per_object + k.
        density: Fraction of perceived points kept (paper: 1.0 … 0.5).
        noise: Gaussian noise σ in voxels of the 32³ grid (paper: 0.3, 0.6, 0.9).
        perception: cameras (simulated depth cameras) or complete (the whole surface).
        checkpoint: Network checkpoint (.safetensors).
        planner: paper (the paper's procedure), improved, or learned (the improved one's
            checked paths ranked by predicted success).
        graspable: What the planner plans on: learned (the network's part), learned+fallback
            (geometry when the learned part gives no grasp) or geometry (default: by planner,
            paper learned, improved learned+fallback).
        denoise: Clean the perceived points before voxelizing (table crop, statistical
            outliers, surface projection); --no-denoise: as perceived.
        collision: Object collision shapes: voxels (merged boxes) or vhacd.
        size: Longest side in metres for every object (default: the size rule).
        best_guess_fraction: When no voxel reaches 0.5, plan on those within this fraction
            of the highest probability (0: report "no graspable part" instead).
        workers: Parallel worker processes (or Ray actors).
        backend: local (process pool) or ray.
        ray_address: Address of a Ray cluster (default: a local Ray).
        json_output: Print one JSON object: success_rate, per_category, failure_modes, n_trials.
        out: Folder (created, or an existing one) for trials.jsonl (one line per trial, written
            as each ends), summary.json and run.json (the settings, for --resume).
        replays: With --out, also write every trial's replay under OUT/replays/.
        resume: With --out, run only the trials not yet in OUT/trials.jsonl (same settings).
    """
    if resume and out is None:
        raise GraspStudioError("--resume needs the --out folder of the run to complete")
    if out is not None and out.exists() and not out.is_dir():
        raise GraspStudioError(f"--out {out}: is a file, not a folder")
    loaded = load_trial_objects(
        objects, size=size, per_category=per_category, split=split, checkpoint=checkpoint
    )
    if n > 0:
        loaded = [loaded[j % len(loaded)] for j in range(n)]
        trials_per_object = 1
    config = _trial_config(
        perception, density, noise, planner, collision, best_guess_fraction, graspable, denoise
    )
    _check_checkpoint(checkpoint)
    log = None
    completed: dict[int, TrialResult] = {}
    if out is not None:
        from grasp_studio.simulation.trial_log import TrialLog

        settings = {
            "command": "trials",
            "objects": objects,
            "n": n,
            "trials_per_object": trials_per_object,
            "per_category": per_category,
            "split": split,
            "seed": seed,
            "density": density,
            "noise": noise,
            "perception": perception,
            "checkpoint_sha256": _checkpoint_digest(checkpoint),
            "planner": planner,
            "collision": collision,
            "size": size,
            "best_guess_fraction": best_guess_fraction,
            "graspable": graspable,
            "denoise": denoise,
        }
        log = TrialLog(out, settings, resume=resume)
        completed = _completed_trials(log.records, loaded, trials_per_object, seed)

    def keep(result: TrialResult) -> None:
        if log is not None:
            log.write(result.to_json())
        if out is not None and replays:
            result.replay.save(out / "replays" / f"{result.object_name}-seed{result.seed}")

    try:
        with _stop_on_interrupt() as stop:
            summary = _run_batch(
                loaded,
                checkpoint,
                config,
                trials_per_object=trials_per_object,
                seed=seed,
                workers=workers,
                backend=backend,
                ray_address=ray_address,
                label="trials",
                stop=stop,
                completed=completed,
                on_result=keep,
            )
    finally:
        if log is not None:
            log.close()
    summary_path = None if out is None else out / "summary.json"
    if summary_path is not None:
        atomic_write_text(summary_path, json.dumps(summary.to_json(), indent=1))
    if json_output:
        print(json.dumps(summary.to_json()))
    else:
        print(summary.table())
        timings = summary.median_timings()
        print("median ms per trial: " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items()))
        print(f"{summary.n_trials} trials in {summary.wall_s:.1f} s with {workers} worker(s)")
    if summary.interrupted:
        _interrupted_exit(summary_path, summary.n_trials, summary.n_planned)
