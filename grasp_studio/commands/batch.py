"""The options and machinery that every command running a batch of seeded trials shares
(``trials``, ``sweep``): where the objects come from, what shapes a trial, how the batch runs,
where its records go. Each group is a frozen dataclass that tyro turns into options, as
``train`` does with its ``TrainConfig``; see docs/simulation.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, NoReturn

import tyro

from grasp_studio.errors import GraspStudioError
from grasp_studio.planner import Method
from grasp_studio.resources import DEFAULT_CHECKPOINT, missing_dataset_hint
from grasp_studio.simulation import BatchConfig

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject
    from grasp_studio.simulation import TrialConfig, TrialLog, TrialResult, TrialsSummary

Split = Literal["train", "val", "test"]
GENERATED_DEFAULT_PER_CATEGORY = 50
# The same value as grasp_studio.pipeline.BEST_GUESS_FRACTION (a test holds them equal); the
# pipeline pulls in torch, which --help must not.
BEST_GUESS_FRACTION = 0.5
# An option group inside a command's config: its options flattened in, without a prefix.
Group = tyro.conf.arg(name="")


def _hint(text: str) -> Any:
    """An option's ``(default: …)`` in words, for defaults that a bare value would not explain."""
    return tyro.conf.arg(help_behavior_hint=f"(default: {text})")


@dataclass(frozen=True)
class ObjectSource:
    """The objects of a batch.

    Attributes:
        objects: A folder of meshes (with label files), one mesh file, a file or folder in the
            paper's dataset layout (every model an object), or generated / generated:K (K
            generated objects per known category; generated = 50 each).
        per_category: Keep only the first M objects of each category (0: all).
        split: Only the models of a dataset-layout --objects in this part of the split the
            checkpoint records (test: models it was never trained on).
        size: Longest side in metres for every object (0: the size rule).
    """

    objects: str
    per_category: int = 0
    split: Annotated[
        Split | None, tyro.conf.arg(metavar="{train,val,test}"), _hint("every model")
    ] = None
    size: float = 0.0

    def load(self, checkpoint: Path) -> list[GraspObject]:
        """The objects (``checkpoint``: the network whose recorded split ``split`` means).

        Raises:
            GraspStudioError: nothing usable at ``objects``, or a split that cannot apply.
        """
        return _load_objects(self, checkpoint)


@dataclass(frozen=True)
class PointOptions:
    """How the perceived points are degraded (the paper's robustness knobs).

    Attributes:
        density: Fraction of perceived points kept (paper: 1.0 … 0.5).
        noise: Gaussian noise σ in voxels of the 32³ grid (paper: 0.3, 0.6, 0.9).
    """

    density: float = 1.0
    noise: float = 0.0


@dataclass(frozen=True)
class TrialOptions:
    """What shapes each trial besides the object, its seed and how its points are degraded.

    Attributes:
        perception: cameras (simulated depth cameras) or complete (the whole surface).
        checkpoint: Network checkpoint (.safetensors).
        planner: paper (the paper's procedure), improved, or learned (the improved one's
            checked paths ranked by predicted success).
        success_model: Learned planner: the success-model checkpoint (.safetensors).
        graspable: What the planner plans on: learned (the network's part), geometry, or
            learned+fallback (geometry when the learned part gives no grasp).
        denoise: Clean the perceived points before voxelizing (table crop, statistical
            outliers, surface projection); --no-denoise: plan on them as perceived.
        collision: Object collision shapes: voxels (merged boxes) or vhacd.
        best_guess_fraction: When no voxel reaches 0.5, plan on those within this fraction
            of the highest probability (0: report "no graspable part" instead).
    """

    perception: Literal["cameras", "complete"] = "cameras"
    checkpoint: Path = DEFAULT_CHECKPOINT
    planner: Method = "improved"
    success_model: Annotated[
        Path | None, tyro.conf.arg(metavar="PATH"), _hint("the shipped one")
    ] = None
    graspable: Annotated[
        Literal["learned", "learned+fallback", "geometry"] | None,
        tyro.conf.arg(metavar="{learned,learned+fallback,geometry}"),
        _hint("by planner: paper learned, improved learned+fallback"),
    ] = None
    denoise: Annotated[bool, _hint("cleaned")] = True
    collision: Literal["voxels", "vhacd"] = "voxels"
    best_guess_fraction: float = BEST_GUESS_FRACTION

    def trial_config(self, *, density: float, noise: float) -> TrialConfig:
        """The trial settings, with the points degraded to ``density`` and ``noise``."""
        from grasp_studio.denoise import DenoiseConfig
        from grasp_studio.planner import PlannerConfig
        from grasp_studio.simulation import PhysicsConfig, TrialConfig

        return TrialConfig(
            perception=self.perception,
            density=density,
            noise=noise,
            planner=PlannerConfig(
                method=self.planner,
                graspable=self.graspable,
                success_model=None if self.success_model is None else str(self.success_model),
            ),
            physics=PhysicsConfig(collision=self.collision),
            best_guess_fraction=self.best_guess_fraction,
            denoise=DenoiseConfig() if self.denoise else None,
        )


@dataclass(frozen=True)
class OutputOptions:
    """Where a batch's records go and what it prints.

    Attributes:
        out: Folder (created, or an existing one) for trials.jsonl (one line per trial,
            written as each ends), summary.json and run.json (the settings, for --resume).
        resume: With --out, run only the trials not yet in OUT/trials.jsonl (same settings).
        json_output: Print one JSON object instead of a table.
    """

    out: Annotated[Path | None, tyro.conf.arg(metavar="PATH"), _hint("no files")] = None
    resume: bool = False
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False

    def check(self) -> None:
        """Refuse a resume without a folder, a folder that is a file, or one that another run
        holds (at once, before any object is loaded)."""
        if self.resume and self.out is None:
            raise GraspStudioError("--resume needs the --out folder of the run to complete")
        if self.out is not None and self.out.exists() and not self.out.is_dir():
            raise GraspStudioError(f"--out {self.out}: is a file, not a folder")
        if self.out is not None:
            from grasp_studio.folder_lock import check_not_held

            check_not_held(self.out)


# Options that never change a result: left out of run.json, so that a batch may be resumed
# with other workers. The checkpoint is recorded by its digest, not its path.
NOT_RECORDED = frozenset(
    {"workers", "backend", "ray_address", "grace_s", "out", "resume", "json_output", "replays"}
)


def run_settings(command: str, options: object, objects: Sequence[GraspObject]) -> dict[str, Any]:
    """``run.json`` of a batch: its command and every option of ``options`` (a dataclass of
    option groups) that shapes the results, with the checkpoint's SHA-256 for its path (and
    the success model's, for the learned planner) and the objects' content digest for their
    source (a moved object folder still resumes)."""
    from grasp_studio.planner import PlannerConfig, success_model_path
    from grasp_studio.simulation import objects_digest

    settings: dict[str, Any] = {"command": command}

    def add(record: object) -> None:
        for item in dataclasses.fields(record):  # type: ignore[arg-type]
            value = getattr(record, item.name)
            if dataclasses.is_dataclass(value):
                add(value)
            elif item.name == "checkpoint":
                settings["checkpoint_sha256"] = checkpoint_digest(Path(value))
            elif item.name == "success_model":
                if getattr(record, "planner", None) == "learned":
                    chosen = PlannerConfig(success_model=None if value is None else str(value))
                    settings["success_model_sha256"] = checkpoint_digest(success_model_path(chosen))
            elif item.name not in NOT_RECORDED:
                settings[item.name] = str(value) if isinstance(value, Path) else value

    add(options)
    settings["objects"] = objects_digest(objects)
    return settings


def _is_generated(spec: str) -> bool:
    return spec == "generated" or spec.startswith("generated:")


def _load_objects(source: ObjectSource, checkpoint: Path) -> list[GraspObject]:
    from grasp_studio.objects import (
        KNOWN_CATEGORIES,
        LABEL_SUFFIX,
        generate_object,
        list_object_files,
        load_object,
    )

    spec, split = source.objects, source.split
    size = source.size or None
    if split is not None and _is_generated(spec):
        raise GraspStudioError("--split needs --objects in the dataset layout, not generated")
    if _is_generated(spec):
        count_text = spec.partition(":")[2] or str(GENERATED_DEFAULT_PER_CATEGORY)
        if not count_text.isdigit() or int(count_text) < 1:
            raise GraspStudioError(f"--objects {spec}: use generated or generated:K with K ≥ 1")
        count = int(count_text)
        objects = [generate_object(c, s, size=size) for c in KNOWN_CATEGORIES for s in range(count)]
    else:
        path = Path(spec)
        if not path.exists():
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
            objects = _dataset_objects(path, size=size, per_category=source.per_category)
        elif path.is_dir():
            files = [f for f in list_object_files(path) if not f.name.endswith(LABEL_SUFFIX)]
            objects = [load_object(f, size=size) for f in files]
        else:
            objects = [load_object(path, size=size)]
    if source.per_category > 0:
        kept: dict[str | None, int] = {}
        selected = []
        for obj in objects:
            if kept.get(obj.category, 0) < source.per_category:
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
    path: Path, split: str, checkpoint: Path, *, size: float | None
) -> list[GraspObject]:
    """The models of ``path`` in one part of the split that ``checkpoint`` records."""
    from grasp_studio.checkpoints import read_checkpoint_info, recorded_split
    from grasp_studio.dataset import load_dataset
    from grasp_studio.objects import dataset_split_objects

    if split not in ("train", "val", "test"):
        raise GraspStudioError(f"--split must be train, val or test, got {split!r}")
    info = read_checkpoint_info(checkpoint)
    data = load_dataset(path)
    indices = recorded_split(checkpoint, info, data).indices(split)
    return dataset_split_objects(data, indices, size=size)


@contextlib.contextmanager
def stop_on_interrupt() -> Iterator[threading.Event]:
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


def check_checkpoint(path: Path) -> None:
    """Load the checkpoint once before anything is written: a bad one leaves no output."""
    from grasp_studio.checkpoints import load_checkpoint

    load_checkpoint(path)


def checkpoint_digest(path: Path) -> str:
    """SHA-256 of a checkpoint file: a resumed batch must use the same network."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as error:
        raise GraspStudioError(f"{path}: cannot be read ({error.strerror or error})") from None


def open_log(out: Path | None, settings: Mapping[str, Any], *, resume: bool) -> TrialLog | None:
    """The trials log of ``out`` (None: no folder, no log)."""
    if out is None:
        return None
    from grasp_studio.simulation import TrialLog

    return TrialLog(out, settings, resume=resume)


def completed_trials(
    records: list[dict[str, Any]], objects: list[GraspObject], batch: BatchConfig
) -> dict[int, TrialResult]:
    """Trial number → result of the records of a resumed log, checked against this batch.

    Raises:
        GraspStudioError: a record of a trial this batch does not have.
    """
    from grasp_studio.simulation import result_from_record, trial_seeds

    numbers = {
        trial_seed: (number, objects[index].name)
        for number, (index, trial_seed) in enumerate(
            trial_seeds(len(objects), batch.trials_per_object, batch.seed)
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


def run_batch(
    objects: list[GraspObject],
    checkpoint: Path,
    config: TrialConfig,
    batch: BatchConfig,
    *,
    label: str,
    stop: threading.Event,
    completed: dict[int, TrialResult] | None = None,
    on_result: Callable[[TrialResult], None] | None = None,
) -> TrialsSummary:
    """One batch with a progress bar. A second Ctrl-C ends it at once: the summary then holds
    the trials finished so far, and is marked interrupted."""
    from tqdm import tqdm

    from grasp_studio.simulation import TrialsSummary, run_trials, trial_seeds

    completed = dict(completed or {})
    planned = len(objects) * batch.trials_per_object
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
            objects, checkpoint, config, batch, progress=report, completed=completed, stop=stop
        )
    except KeyboardInterrupt:
        stop.set()
        seeds = trial_seeds(len(objects), batch.trials_per_object, batch.seed)
        numbers = {s: n for n, (_, s) in enumerate(seeds)}
        results = {**completed, **{numbers[r.seed]: r for r in finished}}
        return TrialsSummary(
            results=[results[n] for n in sorted(results)],
            config=config,
            n_planned=planned,
            interrupted=True,
        )
    finally:
        bar.close()


def interrupted_exit(summary_path: Path | None, done: int, planned: int) -> NoReturn:
    """Say how far an interrupted batch got and exit with status 130."""
    where = (
        f"; finished trials are in {summary_path.parent}, --resume completes the run"
        if (summary_path is not None)
        else ""
    )
    print(f"interrupted: {done} of {planned} trials finished{where}", file=sys.stderr)
    raise SystemExit(130)
