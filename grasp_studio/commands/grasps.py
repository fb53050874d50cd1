"""``grasp-studio grasps collect`` and ``grasp-studio grasps train``: grasp outcomes from the
simulator, and the success model learned from them."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

from grasp_studio.errors import GraspStudioError
from grasp_studio.resources import CHECKPOINT_DIR, DEFAULT_CHECKPOINT
from grasp_studio.simulation import CollectConfig
from grasp_studio.success import SuccessTrainConfig

if TYPE_CHECKING:
    from grasp_studio.objects import GraspObject
    from grasp_studio.simulation import SceneOutcomes, SceneTask

# ``generated-train:K``: K generated objects of every generator category, from seed
# GENERATED_TRAIN_SEED on, none of them among the ``generated:K`` objects trials report on.
GENERATED_TRAIN = "generated-train"
GENERATED_TRAIN_SEED = 1000


@dataclass(frozen=True)
class CollectOptions:
    """Collect grasp outcomes: per scene, many candidate grasps executed from one saved world.

    Ctrl-C stops cleanly (no new scene; running ones finish); --resume completes the run.

    Attributes:
        objects: Object sources, interleaved: generated:K, generated-train:K (K objects of
            every generator category, none of those trials report on), a dataset .zip (with
            --split, only that part of the checkpoint's split), a folder of meshes (a
            masses.csv beside them gives each object's mass) or one mesh file.
        out: Output folder (trials.jsonl, scenes/*.npz, run.json).
        collect: What each scene executes and how it perceives.
        split: The part of the checkpoint's split that dataset sources keep (train, val, test).
        checkpoint: The graspable-part network the planner plans on.
        limit: Run only the first N scenes (0: all).
        workers: Parallel worker processes (or Ray actors).
        backend: local (process pool) or ray.
        ray_address: Address of a Ray cluster (default: a local Ray).
        resume: Run only the scenes not yet in OUT/trials.jsonl (same settings).
    """

    objects: tuple[str, ...]
    out: Path
    collect: Annotated[CollectConfig, tyro.conf.arg(name="")] = field(default_factory=CollectConfig)
    split: Literal["train", "val", "test"] | None = None
    checkpoint: Path = DEFAULT_CHECKPOINT
    limit: int = 0
    workers: int = 1
    backend: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    resume: bool = False


@dataclass(frozen=True)
class TrainOptions:
    """Train the grasp-success model on collected outcomes; also fits the analytic baseline.

    Attributes:
        data: Collection folders (grasps collect --out).
        out: Output stem: OUT.safetensors (the model) and OUT.json (its held-out figures).
        train: The training settings.
        json_output: Print the held-out figures as one JSON object.
    """

    data: tuple[Path, ...]
    out: Path = CHECKPOINT_DIR / "success"
    train: Annotated[SuccessTrainConfig, tyro.conf.arg(name="")] = field(
        default_factory=SuccessTrainConfig
    )
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False


def grasps(
    command: Annotated[
        Annotated[CollectOptions, tyro.conf.subcommand("collect", prefix_name=False)]
        | Annotated[TrainOptions, tyro.conf.subcommand("train", prefix_name=False)],
        tyro.conf.arg(name=""),
    ],
) -> None:
    """Grasp outcomes from the simulator (collect) and the success model (train)."""
    if isinstance(command, CollectOptions):
        collect(command)
    else:
        train(command)


def _generated_train(spec: str) -> list[GraspObject]:
    from grasp_studio.objects import GENERATED_CATEGORIES, generate_object

    count = spec.partition(":")[2]
    if not count.isdigit() or int(count) < 1:
        raise GraspStudioError(f"--objects {spec}: use {GENERATED_TRAIN}:K with K >= 1")
    return [
        generate_object(category, GENERATED_TRAIN_SEED + k)
        for k in range(int(count))
        for category in GENERATED_CATEGORIES
    ]


def load_sources(
    specs: tuple[str, ...], split: Literal["train", "val", "test"] | None, checkpoint: Path
) -> tuple[list[GraspObject], list[float | None], list[str]]:
    """The objects of every source, interleaved (one of each in turn), their masses and sources.

    Raises:
        GraspStudioError: a source with nothing usable.
    """
    from grasp_studio.commands.batch import ObjectSource
    from grasp_studio.simulation import read_masses

    if not specs:
        raise GraspStudioError("--objects: name at least one object source")
    groups = []
    for spec in specs:
        dataset = spec.endswith(".zip")
        if spec.startswith(f"{GENERATED_TRAIN}:"):
            loaded = _generated_train(spec)
        else:
            loaded = ObjectSource(objects=spec, split=split if dataset else None).load(checkpoint)
        folder = Path(spec) if Path(spec).is_dir() else Path(spec).parent
        masses = read_masses(folder) if not spec.startswith("generated") else {}
        groups.append([(obj, masses.get(obj.name), spec) for obj in loaded])
    objects, masses_out, sources = [], [], []
    for rank in range(max(len(g) for g in groups)):
        for group in groups:
            if rank < len(group):
                obj, mass, spec = group[rank]
                objects.append(obj)
                masses_out.append(mass)
                sources.append(spec)
    return objects, masses_out, sources


def collect(options: CollectOptions) -> None:
    """``grasps collect`` (see :class:`CollectOptions`)."""
    from tqdm import tqdm

    from grasp_studio.commands.batch import checkpoint_digest, stop_on_interrupt
    from grasp_studio.folder_lock import check_not_held
    from grasp_studio.simulation import OutcomeStore, run_collection, scene_tasks

    if options.out.exists() and not options.out.is_dir():
        raise GraspStudioError(f"--out {options.out}: is a file, not a folder")
    check_not_held(options.out)  # a second run on --out is refused before any work
    objects, masses, sources = load_sources(options.objects, options.split, options.checkpoint)
    tasks = scene_tasks(len(objects), options.collect, masses)
    if options.limit > 0:
        tasks = tasks[: options.limit]
    settings = {
        "command": "grasps collect",
        "objects": list(options.objects),
        "split": options.split,
        "limit": options.limit,
        "collect": asdict(options.collect),
        "checkpoint_sha256": checkpoint_digest(options.checkpoint),
        "object_names": [o.name for o in objects],
    }
    store = OutcomeStore(options.out, settings, resume=options.resume)
    todo = [t for t in tasks if t.number not in store.done]
    outcomes = sum(int(r.get("n_candidates", 0)) for r in store.records)
    successes = sum(int(r.get("n_success", 0)) for r in store.records)
    bar = tqdm(
        total=len(tasks),
        initial=len(tasks) - len(todo),
        desc="collect",
        unit="scene",
        file=sys.stderr,
    )

    def finished(task: SceneTask, scene: SceneOutcomes) -> None:
        nonlocal outcomes, successes
        scene.record["source"] = sources[task.object_index]
        store.write(task, scene)
        outcomes += int(scene.record.get("n_candidates", 0))
        successes += int(scene.record.get("n_success", 0))
        bar.update(1)
        bar.set_postfix(outcomes=outcomes, success=f"{successes / max(1, outcomes):.2f}")

    try:
        with stop_on_interrupt() as stop:
            run_collection(
                objects,
                options.checkpoint,
                options.collect,
                todo,
                finished,
                workers=options.workers,
                backend=options.backend,
                ray_address=options.ray_address,
                stop=stop,
            )
    except KeyboardInterrupt:
        pass
    finally:
        bar.close()
        store.close()
    done = len(tasks) - len([t for t in tasks if t.number not in store.done])
    print(f"{done} of {len(tasks)} scenes, {outcomes} outcomes ({successes} held) in {options.out}")
    if done < len(tasks):
        print(f"interrupted: --resume completes the run in {options.out}", file=sys.stderr)
        raise SystemExit(130)


def train(options: TrainOptions) -> None:
    """``grasps train`` (see :class:`TrainOptions`)."""
    from grasp_studio.success import train_success_model

    report = train_success_model(list(options.data), options.out, options.train)
    if options.json_output:
        print(json.dumps(report))
    else:
        for name, value in report.items():
            print(f"{name}: {value}")
