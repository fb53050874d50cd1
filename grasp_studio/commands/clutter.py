"""``grasp-studio clutter``: clear cluttered tables, one grasp after another (VGN's protocol)."""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import tyro

from grasp_studio.commands import DEFAULT_CHECKPOINT, JsonFlag
from grasp_studio.errors import GraspStudioError
from grasp_studio.planner import Method
from grasp_studio.safe_files import atomic_write_text
from grasp_studio.segmentation import ClusterMethod

if TYPE_CHECKING:
    from grasp_studio.simulation import ClutterConfig, RoundResult

ROUNDS_NOTE = "one line per round (scene) in OUT/trials.jsonl"


@dataclass(frozen=True)
class ClutterOptions:
    """Options of ``grasp-studio clutter``; every default is the measured setting.

    Attributes:
        objects: Where the objects come from, as for ``trials``: a folder of meshes (with
            ``masses.csv`` beside them for their masses, as in vgn-objects), one mesh, a file or
            folder in the paper's dataset layout, or generated / generated:K.
        layout: pile (dropped into a box that is then removed) or packed (upright, apart).
        objects_per_scene: Objects placed per scene.
        scenes: Number of scenes (rounds); scene k uses seed + k.
        seed: Base seed.
        planner: paper, improved or learned (as for trials).
        segmentation: clusters (table removal and clustering of the cloud) or true (the
            simulator's segmentation, an ablation).
        clustering: regions (smooth convex patches of a 4 mm grid, merged where most of the
            boundary between two is convex), convex (touching cells joined unless they meet
            in a concave crease), voxels (touching cells joined) or dbscan.
        denoise: Clean each segment's points before voxelizing, as trials do.
        shake: Shake each lifted object, as trials do (VGN does not).
        plan_all: Plan every segment before choosing (default: highest first, stopping at
            the first grasp 2 cm clear of the rest of the scene).
        split: Only the models of a dataset-layout --objects in this part of the split the
            checkpoint records (test: never trained on).
        size: Longest side in metres for every object (default: the size rule; a mesh folder
            keeps its files' real sizes).
        checkpoint: Network checkpoint (.safetensors).
        workers: Parallel worker processes (or Ray actors).
        backend: local (process pool) or ray.
        ray_address: Address of a Ray cluster (default: a local Ray).
        out: Folder for trials.jsonl (one line per round, written as each ends),
            summary.json and run.json (the settings, for --resume).
        replays: With --out, also write every round's replay under OUT/replays/.
        resume: With --out, run only the rounds not yet in OUT/trials.jsonl.
        json_output: Print one JSON object: grasp_success_rate, declutter_rate, n_scenes,
            n_attempts, failure_modes, median_decision_ms.
    """

    objects: str = "generated:2"
    layout: Literal["pile", "packed"] = "pile"
    objects_per_scene: int = 5
    scenes: int = 10
    seed: int = 0
    planner: Method = "improved"
    segmentation: Literal["clusters", "true"] = "clusters"
    clustering: ClusterMethod = "regions"
    denoise: bool = False
    shake: bool = True
    plan_all: bool = False
    split: Literal["train", "val", "test"] | None = None
    size: float | None = None
    checkpoint: Path = DEFAULT_CHECKPOINT
    workers: int = 1
    backend: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    out: Path | None = None
    replays: bool = False
    resume: bool = False
    json_output: JsonFlag = False

    def __post_init__(self) -> None:
        if self.scenes < 1 or self.objects_per_scene < 1 or self.workers < 1:
            raise GraspStudioError("--scenes, --objects-per-scene and --workers must be ≥ 1")
        if self.resume and self.out is None:
            raise GraspStudioError("--resume needs the --out folder of the run to complete")
        if self.replays and self.out is None:
            raise GraspStudioError("--replays needs --out")

    def settings(self, checkpoint_sha256: str, objects_sha256: str) -> dict[str, Any]:
        """What shapes the results (a resumed run must match them): the checkpoint and the
        objects by content. The scene count does not: rounds are independent, so a resumed
        run may add scenes."""
        shaping = dataclasses.asdict(self)
        dropped = ("scenes", "workers", "backend", "ray_address", "out", "replays", "resume")
        for key in (*dropped, "json_output"):
            shaping.pop(key)
        shaping["checkpoint"] = str(shaping["checkpoint"])
        shaping["objects"] = objects_sha256
        return {"command": "clutter", **shaping, "checkpoint_sha256": checkpoint_sha256}


def clutter_config(options: ClutterOptions, *, record_replay: bool) -> ClutterConfig:
    """The round settings the options stand for."""
    from grasp_studio.segmentation import SegmentationConfig
    from grasp_studio.simulation import ClutterConfig, SceneConfig, clutter_trial_config

    return ClutterConfig(
        scene=SceneConfig(layout=options.layout, n_objects=options.objects_per_scene),
        trial=clutter_trial_config(
            options.planner,
            denoise=options.denoise,
            shake=options.shake,
            record_replay=record_replay,
        ),
        segmentation=options.segmentation,
        segmenter=SegmentationConfig(method=options.clustering),
        plan_all=options.plan_all,
    )


def _completed(records: list[dict[str, Any]], options: ClutterOptions) -> dict[int, dict[str, Any]]:
    done = {}
    for record in records:
        try:
            number = int(record["seed"]) - options.seed
            record["n_objects"], record["attempts"]  # the summary reads them
        except (KeyError, TypeError, ValueError):
            raise GraspStudioError("--resume: the log holds a line that is not a round") from None
        if not 0 <= number < options.scenes:
            raise GraspStudioError(
                f"--resume: the log's round of seed {record['seed']} is not one of this run's"
            )
        done[number] = record
    return done


def clutter(
    # A default instance: tyro reads the defaults from it; nothing mutates it.
    options: Annotated[ClutterOptions, tyro.conf.arg(name="")] = ClutterOptions(),
) -> None:
    """Clear cluttered tables: build a pile or packed scene, perceive it, grasp one object
    after another until the table is clear, no grasp is found, or 2 grasps in a row failed.

    Ctrl-C stops cleanly: no new rounds start, running ones finish, OUT/summary.json covers
    the finished rounds (exit status 130); --resume completes the run.
    """
    from tqdm import tqdm

    from grasp_studio.commands.batch import (
        ObjectSource,
        check_checkpoint,
        checkpoint_digest,
        interrupted_exit,
        stop_on_interrupt,
    )
    from grasp_studio.folder_lock import check_not_held
    from grasp_studio.simulation import (
        ClutterSummary,
        TrialLog,
        check_round_record,
        objects_digest,
        run_rounds,
    )

    o = options
    if o.out is not None and o.out.exists() and not o.out.is_dir():
        raise GraspStudioError(f"--out {o.out}: is a file, not a folder")
    if o.out is not None:
        check_not_held(o.out)  # a second run on --out is refused before any work
    source = ObjectSource(objects=o.objects, split=o.split, size=o.size or 0.0)
    loaded = source.load(o.checkpoint)
    config = clutter_config(o, record_replay=o.replays)
    check_checkpoint(o.checkpoint)
    log, completed = None, {}
    if o.out is not None:
        settings = o.settings(checkpoint_digest(o.checkpoint), objects_digest(loaded))
        log = TrialLog(o.out, settings, resume=o.resume, check=check_round_record)
        completed = _completed(log.records, o)
    bar = tqdm(
        total=o.scenes, initial=len(completed), desc="clutter", unit="scene", file=sys.stderr
    )
    counts = {
        "ok": sum(bool(a["success"]) for r in completed.values() for a in r["attempts"]),
        "tries": sum(len(r["attempts"]) for r in completed.values()),
        "removed": sum(int(r["n_removed"]) for r in completed.values()),
        "placed": sum(int(r["n_objects"]) for r in completed.values()),
    }

    def keep(number: int, result: RoundResult) -> None:
        if log is not None:
            log.write(result.to_dict())
        if o.out is not None and o.replays and result.replay is not None:
            result.replay.save(o.out / "replays" / f"scene-{result.seed}")
        counts["ok"] += sum(a.success for a in result.attempts)
        counts["tries"] += len(result.attempts)
        counts["removed"] += result.n_removed
        counts["placed"] += result.n_objects
        bar.update(1)
        bar.set_postfix(
            success=f"{counts['ok'] / max(1, counts['tries']):.2f}",
            cleared=f"{counts['removed'] / max(1, counts['placed']):.2f}",
        )

    try:
        with stop_on_interrupt() as stop:
            try:
                summary = run_rounds(
                    loaded,
                    o.checkpoint,
                    n_scenes=o.scenes,
                    seed=o.seed,
                    config=config,
                    workers=o.workers,
                    backend=o.backend,
                    ray_address=o.ray_address,
                    on_round=keep,
                    completed=completed,
                    stop=stop,
                )
            except KeyboardInterrupt:
                stop.set()
                records = list(completed.values())
                summary = ClutterSummary(records=records, n_planned=o.scenes, interrupted=True)
    finally:
        bar.close()
        if log is not None:
            log.close()
    if summary.interrupted and log is not None:
        # Everything the log holds, the finished rounds of this run included.
        from grasp_studio.simulation import TRIALS_FILE

        lines = (o.out / TRIALS_FILE).read_text(encoding="utf-8").splitlines()  # type: ignore[operator]
        summary.records = [json.loads(line) for line in lines if line.strip()]
    result = summary.to_dict()
    summary_path = None if o.out is None else o.out / "summary.json"
    if summary_path is not None:
        atomic_write_text(summary_path, json.dumps(result, indent=1))
    if o.json_output:
        print(json.dumps(result))
    else:
        print(_table(result))
    if summary.interrupted:
        interrupted_exit(summary_path, result["n_scenes"], o.scenes)


def _table(result: dict[str, Any]) -> str:
    modes = ", ".join(f"{m} {n}" for m, n in result["failure_modes"].items() if n)
    ends = ", ".join(f"{e} {n}" for e, n in result["round_ends"].items())
    decision = result["median_decision_ms"]
    return "\n".join(
        [
            f"grasp success rate {result['grasp_success_rate']:.3f} "
            f"({result['n_successes']} / {result['n_attempts']} attempts)",
            f"declutter rate {result['declutter_rate']:.3f} "
            f"({result['n_removed']} / {result['n_objects']} objects, {result['n_scenes']} scenes)",
            f"failures: {modes or 'none'}; rounds ended: {ends}",
            "median decision time per grasp: "
            + ("n/a" if decision is None else f"{decision:.1f} ms"),
        ]
    )
